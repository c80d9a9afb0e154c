//! `tools experiment subcount`: the chapter 2 experiments (section 2.7) on
//! the real sim-plant code in lockstep, in-process.
//!
//! * **Speed sweep** (figures 2.9-2.12): the stage tracks triangular
//!   references with ramp speeds 0.5 to 64 um/ms under the table 2.2 PID
//!   closed on the 5 nm encoder (the truth quantized to 5 nm, "the original
//!   encoder"), while every estimator runs on the coarse (5 um) edges and the
//!   applied input. Position and velocity RMS error (eqs. 2.10, 2.12) and
//!   correlation (eqs. 2.11, 2.13) against the exact truth, over every tick
//!   after a [`WARMUP_TICKS`] start-up and both encoders, and every
//!   estimator's RMS ratio to each baseline.
//! * **Continuity order** (table 2.3): orders 1, 2, 3, on the translational
//!   element (as the dissertation) and the whole plant, with 0, 1 or 2
//!   disturbance states per input, with `R = 0` (eq. 2.7 as printed) and
//!   with the presets' covariance `R` (eq. 2.8); RMS in counts and whether
//!   the estimator diverged (its guard restarts it). Measured: with
//!   `R = 0` order 1 stays bounded, orders 2 and 3 diverge (order 3 far
//!   more often, with singular corrections); with the covariance `R` no
//!   order diverges and order 2 has the lowest RMS on the translational
//!   element. The dissertation's table has order 2 converging at `R = 0`;
//!   here it does not: with `R = 0` the rows treat the estimate at the
//!   anchor (the previous tick) as exact, so the residual `r` at an edge
//!   `tau` later becomes a velocity `r / tau` (order 1, shown exactly in
//!   controller/tests/estimator_analytic.rs) or an acceleration
//!   `2 r / tau^2` (order 2), unbounded as edges come just after ticks.
//! * **Closed loop** (figures 2.13-2.14): the same PID closed on the
//!   quantized coarse count vs on `continuity_pos_vel`; RMS of the true
//!   tracking error.
//! * **Quantization sweep** (figures 2.15-2.16): the closed loop at several
//!   encoder resolutions.
//!
//! **Model and stage.** The estimators and the controller use the
//! identified model (`--plant`, default config/pilm-coarse.toml); the
//! sim-plant emulates the stage as built (`--stage`, default
//! config/pilm-coarse-stage.toml): mass, force constants, friction and
//! negative stiffness a few to twenty per cent off, and a band-limited
//! force disturbance of 0.2 N rms per motor (20 ms correlation). The
//! dissertation's experiment ran on the real machine, which has both; a
//! stage that is exactly the estimator's model with no disturbance (the
//! `--ideal` world) makes the event-based correction the optimal filter and
//! every model-based estimate some 1000 times better than the count, which
//! says nothing about a real stage. Evidence for the choice of both, in
//! this experiment: the disturbance is what matters at low speed and in the
//! closed loop (without it `continuity_pos_vel` is 0.23 of the count's
//! position RMS at 0.5 um/ms instead of 0.36, and the closed-loop ratio
//! 0.29 instead of 0.52); the model errors matter to an estimator whose
//! noise model does not allow for them (with the earlier settings, no gain
//! uncertainty and a thousandth of the disturbance intensity, the Kalman
//! filter's position RMS at 64 um/ms is 1.60 of the count's on this stage,
//! 0.48 on the exact model; with the shipped settings 0.32 on this stage,
//! 0.26 in the `--ideal` world). The
//! disturbance level is set by the one closed-loop figure the dissertation
//! gives: with the PID on the 5 nm encoder the stage tracks the 1 um/ms
//! triangle to 1.22 um RMS (0.76 um without the disturbance, 0.72 um in the
//! `--ideal` world; printed as
//! `fine_rms`), below the 1.484 um the dissertation reports with the
//! estimate as feedback, which bounds what its stage's disturbance can have
//! been.
//!
//! **Settings.** The controller configuration (`--controller`, default
//! config/controller-pilm-subcount.toml) gives the PID (`[feedback]`,
//! built exactly as the daemon builds it) and the estimator settings
//! (`[estimator.subcount]`, applied to every model-based estimator alike, the
//! kinds differing only in continuity order and triggers). They are set from
//! physical figures, the same for every speed; see
//! `controller::estimator::ContinuitySettings`.
//!
//! Reference: each ramp lasts [`RAMP_S`], so the amplitude is the speed
//! times 100 ms (50 um at 0.5 um/ms, 6.4 mm at 64 um/ms); every speed sees
//! the same number of reversals, which is where the estimators differ
//! (figure 2.9). Both encoders get the same reference (pure translation).
//!
//! **Against `event_based`** (the same filter without the continuity rows,
//! the strongest baseline here): `continuity_pos_vel` is better in
//! velocity RMS at 2-64 um/ms and within 2 % but above it at 0.5 and
//! 1 um/ms (1.006 and 1.016 at seed 3; 1.01-1.02 at seeds 1, 2, 5), and
//! above it in position RMS at 32 and 64 um/ms. With `R` from the anchor's
//! covariance a continuity row restates what the prior already knew, so
//! against an event-based correction with the same noise model the rows
//! buy robustness (table 2.3), not accuracy; the issue's "velocity below
//! every baseline" is therefore not met against `event_based` at the two
//! lowest speeds, and the report says so.
//!
//! Deterministic: the stage's noise, jitter and disturbance come from its
//! `sim.seed` (or `--seed`); nothing else is random. Between seeds the
//! closed-loop ratio varies by about +-0.02.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use controller::config::{ConfigError, ConfigFileError, ControllerConfig};
use controller::estimator::continuity::ContinuityR;
use controller::estimator::{
    EdgeBatch, Estimate, Estimator, EstimatorConfig, EstimatorError, EstimatorKind, build, status,
};
use controller::factory::{BuildContext, build_feedback};
use controller::feedback::{Decoupling, Pid};
use serde::Serialize;
use shared_msgs::plant::{PlantDescription, PlantFileError};
use shared_msgs::{EncoderFrame, MAX_AXES, PlantTruth};
use sim_plant::{Plant, PlantSimError};

use crate::plot::{Figure, PlotError, save_grid};

/// Ramp speeds of the sweep, um/ms (figure 2.10).
pub const SPEEDS_UM_PER_MS: [f64; 8] = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0];
/// Speeds of the short (CI) form.
pub const SHORT_SPEEDS_UM_PER_MS: [f64; 2] = [2.0, 32.0];
/// Triangle periods of each run of the full form (the short form runs
/// one): 4 s, two hundred correlation times of the stage's disturbance.
pub const FULL_PERIODS: u64 = 20;
/// Ticks the time-domain figures show: the warm-up and two triangle periods.
const PLOT_TICKS: usize = WARMUP_TICKS + 400;
/// Ticks at the start of every run left out of every metric: each estimator
/// starts from the count at rest while the triangle starts at full ramp
/// speed, and that start-up transient (one tick of up to a tenth of a count
/// at 64 um/ms) is not what the comparison is about. The metrics cover the
/// whole triangle periods after it.
pub const WARMUP_TICKS: usize = 20;
/// Duration of one ramp, s.
pub const RAMP_S: f64 = 0.1;
/// Control period, ns (1 kHz, section 2.6).
pub const TICK_NS: u64 = 1_000_000;
/// The fine encoder the speed-sweep loop is closed on, m (section 2.6).
pub const FINE_RESOLUTION: f64 = 5e-9;
/// Speed of the closed-loop and quantization-sweep runs, um/ms.
pub const CLOSED_LOOP_SPEED_UM_PER_MS: f64 = 1.0;
/// Speed of the continuity-order run, um/ms.
pub const ORDER_SPEED_UM_PER_MS: f64 = 4.0;
/// Encoder resolutions of the quantization sweep, um.
pub const RESOLUTIONS_UM: [f64; 6] = [0.5, 1.0, 2.0, 5.0, 10.0, 20.0];
/// Resolutions of the short form, um.
pub const SHORT_RESOLUTIONS_UM: [f64; 2] = [2.0, 5.0];

/// The estimators of the speed sweep, in report order.
pub const SWEEP: [EstimatorKind; 8] = [
    EstimatorKind::Quantized,
    EstimatorKind::Kalman,
    EstimatorKind::CurveFitR1,
    EstimatorKind::CurveFitR3,
    EstimatorKind::EventBased,
    EstimatorKind::ContinuityPos,
    EstimatorKind::ContinuityPosVel,
    EstimatorKind::ContinuityPosVelR3,
];

/// The baselines `continuity_pos_vel` must beat in velocity RMS.
pub const BASELINES: [EstimatorKind; 5] = [
    EstimatorKind::Quantized,
    EstimatorKind::Kalman,
    EstimatorKind::CurveFitR1,
    EstimatorKind::CurveFitR3,
    EstimatorKind::EventBased,
];

/// Command line of `tools experiment subcount`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SubcountArgs {
    /// The plant model the estimators (and the controller) use (TOML, the
    /// documented plant format). Default: the `pilm-coarse` preset (5 um
    /// quantization).
    #[arg(long)]
    pub plant: Option<PathBuf>,
    /// The stage the sim-plant emulates, when it differs from the model (a
    /// real stage is never its identified model). Same dimensions and
    /// encoders as `--plant`. Default: `config/pilm-coarse-stage.toml` (the
    /// PILM stage as built, with model errors and an input disturbance)
    /// when `--plant` is not given, else the `--plant` file itself.
    #[arg(long)]
    pub stage: Option<PathBuf>,
    /// The idealised world: the stage is exactly the model and has no
    /// input disturbance (`--stage` is ignored, `sim.input-disturbance` is
    /// set to 0).
    #[arg(long)]
    pub ideal: bool,
    /// Controller configuration whose `[feedback]` (the table 2.2 PID) and
    /// `[estimator.subcount]` settings the experiment uses. Default:
    /// `config/controller-pilm-subcount.toml`.
    #[arg(long)]
    pub controller: Option<PathBuf>,
    /// Write the JSON summary here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write PNG and SVG plots into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Short form (CI): two speeds, one period, two resolutions.
    #[arg(long)]
    pub short: bool,
    /// Seed of the plant's noise and timestamp jitter (default: the plant's
    /// `sim.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Why the experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum SubcountError {
    /// The plant file.
    #[error(transparent)]
    PlantFile(#[from] PlantFileError),
    /// The controller configuration file.
    #[error(transparent)]
    ControllerFile(#[from] ConfigFileError),
    /// The controller configuration does not fit the plant.
    #[error("controller config {path}: {source}")]
    Controller {
        /// The file.
        path: String,
        /// What is wrong.
        source: ConfigError,
    },
    /// The sim-plant refused the description.
    #[error("sim-plant: {0}")]
    Plant(#[from] PlantSimError),
    /// An estimator could not be built for this plant.
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorError),
    /// The stage does not match the model's dimensions or encoders.
    #[error("stage {stage} does not fit model {model}: {what}")]
    Stage {
        /// Stage name.
        stage: String,
        /// Model name.
        model: String,
        /// What differs.
        what: String,
    },
    /// The plant's shape does not suit the experiment.
    #[error("plant {name}: {what}")]
    Shape {
        /// Plant name.
        name: String,
        /// What is wrong.
        what: String,
    },
    /// The closed loop left the stroke: the table 2.2 PID does not
    /// stabilise this plant with this feedback.
    #[error(
        "plant {name}: closed loop on `{feedback}` unstable (tracking error {error_m:.3e} m at {t_s:.3} s); the experiment uses the [feedback] of the controller config (table 2.2 PID, config/controller-pilm-subcount.toml)"
    )]
    Unstable {
        /// Plant name.
        name: String,
        /// The feedback source.
        feedback: String,
        /// Error when stopped, m.
        error_m: f64,
        /// Time, s.
        t_s: f64,
    },
    /// A plot could not be written.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The JSON could not be written.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
}

/// Per estimator, metrics over the speeds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Metrics {
    /// Position RMS error per speed, um (eq. 2.10).
    pub pos_rms: Vec<f64>,
    /// Position correlation per speed (eq. 2.11).
    pub pos_corr: Vec<f64>,
    /// Velocity RMS error per speed, um/ms (eq. 2.12).
    pub vel_rms: Vec<f64>,
    /// Velocity correlation per speed (eq. 2.13).
    pub vel_corr: Vec<f64>,
    /// Ticks on which the estimator restarted after divergence, per speed.
    pub divergences: Vec<u64>,
}

/// One row of table 2.3.
#[derive(Debug, Clone, Serialize)]
pub struct OrderRow {
    /// Continuity order.
    pub order: usize,
    /// Position RMS error in counts (with the divergence guard in effect).
    pub pos_rms_counts: f64,
    /// True if the estimator diverged at least once.
    pub diverged: bool,
    /// Restarts after divergence.
    pub divergences: u64,
    /// Corrections skipped as singular.
    pub singular: u64,
}

/// Table 2.3 for one model structure.
#[derive(Debug, Clone, Serialize)]
pub struct OrderVariant {
    /// `translational` (the SISO translational element, as the
    /// dissertation's table) or `mimo` (the whole plant).
    pub plant: String,
    /// Disturbance states per input (0, 1 or 2).
    pub disturbance_order: usize,
    /// `R` of every row: `zero` (eq. 2.7 as printed, every row exact) or
    /// `covariance` (eq. 2.8: the continuity rows weighted by the
    /// uncertainty the estimate had at the anchor, the edge row exact).
    pub r: &'static str,
    /// Estimator states (plant plus disturbance).
    pub states: usize,
    /// Orders 1, 2, 3.
    pub rows: Vec<OrderRow>,
}

/// Figures 2.13-2.14.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoop {
    /// RMS of the true tracking error with quantized feedback.
    pub quantized_rms: f64,
    /// RMS of the true tracking error with `continuity_pos_vel` feedback.
    pub estimated_rms: f64,
    /// `estimated_rms / quantized_rms`.
    pub ratio: f64,
    /// The same PID on the 5 nm encoder: what the stage's disturbance and
    /// the PID alone leave, the floor for any coarse feedback.
    pub fine_rms: f64,
    /// Unit of the RMS values.
    pub unit: &'static str,
    /// Ramp speed, um/ms.
    pub speed_um_per_ms: f64,
}

/// Figures 2.15-2.16.
#[derive(Debug, Clone, Default, Serialize)]
pub struct QuantizationSweep {
    /// Encoder resolutions, um.
    pub resolution_um: Vec<f64>,
    /// Tracking RMS with quantized feedback, um.
    pub quantized_rms: Vec<f64>,
    /// Tracking RMS with `continuity_pos_vel` feedback, um.
    pub estimated_rms: Vec<f64>,
    /// Velocity RMS error of the quantized feedback, um/ms.
    pub quantized_vel_rms: Vec<f64>,
    /// Velocity RMS error of the estimate, um/ms.
    pub estimated_vel_rms: Vec<f64>,
    /// Ramp speed, um/ms.
    pub speed_um_per_ms: f64,
}

/// The targets, evaluated.
#[derive(Debug, Clone, Serialize)]
pub struct Targets {
    /// `continuity_pos_vel` position RMS / `quantized`, per speed.
    pub pos_ratio: Vec<f64>,
    /// Every ratio <= 0.5.
    pub pos_ratio_ok: bool,
    /// `continuity_pos_vel` velocity RMS below every baseline (quantized,
    /// kalman, both curve fits, event_based) at every speed.
    pub vel_below_baselines: bool,
    /// The same without `event_based` (the fixed-rate and curve-fitting
    /// methods).
    pub vel_below_fixed_rate_and_curve_fit: bool,
    /// `continuity_pos_vel` position RMS below `curve_fit_r3` at >= 16 um/ms.
    pub beats_curve_fit_r3_fast: bool,
    /// Closed-loop ratio <= 0.55.
    pub closed_loop_ok: bool,
}

/// Ratios of one estimator's RMS errors to a baseline's, per speed.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Ratio {
    /// Position RMS ratio.
    pub pos: Vec<f64>,
    /// Velocity RMS ratio.
    pub vel: Vec<f64>,
}

/// The emulated stage, as the report records it.
#[derive(Debug, Clone, Serialize)]
pub struct Stage {
    /// Its name.
    pub name: String,
    /// `--ideal`: the stage is the model, without disturbance.
    pub ideal: bool,
    /// Its dynamics are exactly the model's.
    pub identical_model: bool,
    /// `sim.input-disturbance`, input unit.
    pub input_disturbance: f64,
    /// `sim.input-disturbance-correlation-s`.
    pub input_disturbance_correlation_s: f64,
}

/// The JSON summary (stable keys).
#[derive(Debug, Clone, Serialize)]
pub struct SubcountReport {
    /// Name of the model the estimators use.
    pub plant: String,
    /// The emulated stage.
    pub stage: Stage,
    /// Coarse encoder resolution per output, m.
    pub resolution_m: Vec<f64>,
    /// Seed of the plant's noise and jitter.
    pub seed: u64,
    /// Short (CI) form.
    pub short: bool,
    /// Ramp speeds, um/ms.
    pub speeds_um_per_ms: Vec<f64>,
    /// Per estimator name.
    pub estimators: BTreeMap<String, Metrics>,
    /// `ratios.<estimator>.<baseline>`: RMS ratios per speed against
    /// `quantized`, `kalman`, `curve_fit_r1`, `curve_fit_r3`, `event_based`.
    pub ratios: BTreeMap<String, BTreeMap<String, Ratio>>,
    /// Table 2.3: orders 1 to 3 with `R = 0` on the translational element
    /// with disturbance states (the first of `continuity_order_variants`).
    pub continuity_order: Vec<OrderRow>,
    /// Table 2.3 for every model structure.
    pub continuity_order_variants: Vec<OrderVariant>,
    /// Figures 2.13-2.14.
    pub closed_loop: ClosedLoop,
    /// Figures 2.15-2.16.
    pub quantization_sweep: QuantizationSweep,
    /// The targets.
    pub targets: Targets,
}

/// Triangle between 0 and `amplitude`, each ramp `RAMP_S` long.
#[derive(Clone, Copy, Debug)]
struct Triangle {
    amplitude: f64,
}

impl Triangle {
    fn at_speed(speed_um_per_ms: f64) -> Self {
        // um/ms is mm/s.
        Self {
            amplitude: speed_um_per_ms * 1e-3 * RAMP_S,
        }
    }

    fn at(&self, t: f64) -> f64 {
        let phase = (t / RAMP_S).rem_euclid(2.0);
        let f = if phase < 1.0 { phase } else { 2.0 - phase };
        self.amplitude * f
    }
}

/// Everything a run needs besides its estimators: the model the estimators
/// and the controller use, the stage the sim-plant emulates, and the
/// controller configuration (its PID and estimator settings).
#[derive(Clone, Debug)]
pub struct Setup {
    /// The identified model (estimators, PID checks).
    pub model: PlantDescription,
    /// The emulated stage.
    pub stage: PlantDescription,
    /// The controller configuration.
    pub controller: ControllerConfig,
    /// Where it came from, for errors.
    pub controller_path: String,
}

impl Setup {
    /// The table 2.2 PID exactly as the daemon builds it from `[feedback]`.
    fn pid(&self) -> Result<Pid, SubcountError> {
        let ctx = BuildContext {
            config: &self.controller,
            plant: &self.model,
            period_s: TICK_NS as f64 * 1e-9,
            lockstep: true,
        };
        build_feedback(&ctx).map_err(|source| SubcountError::Controller {
            path: self.controller_path.clone(),
            source,
        })
    }

    /// The estimator config of `kind` with the controller's
    /// `[estimator.subcount]` settings (all but `order` and `triggers`,
    /// which define the kinds), so every model-based estimator shares the
    /// same noise model and Taylor order.
    pub fn estimator(&self, kind: EstimatorKind) -> EstimatorConfig {
        EstimatorConfig {
            kind,
            order: None,
            triggers: None,
            ..self.controller.estimator.subcount.clone()
        }
    }

    /// The translational element of a two-motor, two-encoder plant
    /// (section 2.7's "simplified SISO simulation by using the translational
    /// element of the MIMO plant"): both motors driven alike, `B_T = B 1`,
    /// and the mean of the encoders measured, `C_T = (C_1 + C_2)/2`, for
    /// model and stage, closed by the translational PID (control axis 0).
    /// The yaw states stay in the model (the asymmetry couples them). A
    /// one-axis plant is its own translational element; other shapes have
    /// none.
    pub fn translational_element(&self) -> Option<Self> {
        let (_, m, p) = self.model.dims();
        if m == 1 && p == 1 {
            return Some(self.clone());
        }
        if m != 2
            || p != 2
            || self.controller.feedback.decoupling != Decoupling::TranslationRotation
        {
            return None;
        }
        let reduce = |d: &PlantDescription| {
            let mut t = d.clone();
            let b = &d.model.b;
            let n = d.model.n();
            t.model.b = nalgebra::DMatrix::from_fn(n, 1, |i, _| b[(i, 0)] + b[(i, 1)]);
            t.model.c = nalgebra::DMatrix::from_fn(1, n, |_, j| {
                0.5 * (d.model.c[(0, j)] + d.model.c[(1, j)])
            });
            t.model.d = nalgebra::DMatrix::zeros(1, 1);
            t.inputs.truncate(1);
            t.inputs[0].name = "translation".into();
            t.inputs[0].limit = d.inputs[0].limit.min(d.inputs[1].limit);
            t.outputs.truncate(1);
            t.outputs[0].name = "mean encoder".into();
            t.name = format!("{} (translational element)", d.name);
            t
        };
        let mut controller = self.controller.clone();
        controller.feedback.decoupling = Decoupling::None;
        controller.feedback.axis.truncate(1);
        Some(Self {
            model: reduce(&self.model),
            stage: reduce(&self.stage),
            controller,
            controller_path: format!("{} (axis 0)", self.controller_path),
        })
    }

    /// Both descriptions with every encoder at `resolution` m.
    fn with_resolution(&self, resolution: f64) -> Self {
        let mut s = self.clone();
        for d in [&mut s.model, &mut s.stage] {
            for o in &mut d.outputs {
                o.resolution = resolution;
            }
        }
        s
    }
}

/// What the PID is closed on.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Feedback {
    /// The truth quantized to [`FINE_RESOLUTION`].
    Fine,
    /// The estimator at this index.
    Estimator(usize),
}

/// Everything one run recorded, per tick.
#[derive(Debug, Default)]
struct Trace {
    t: Vec<f64>,
    r: Vec<f64>,
    y: Vec<[f64; MAX_AXES]>,
    v: Vec<[f64; MAX_AXES]>,
    est: Vec<Vec<Estimate>>,
    divergences: Vec<u64>,
    singular: Vec<u64>,
    /// Per estimator, wall time of each `update` + `apply_input`, ns.
    compute_ns: Vec<Vec<u64>>,
}

/// One lockstep run: the emulated stage, the estimators (on the model), the
/// PID, `ticks` ticks.
fn simulate(
    setup: &Setup,
    ests: &mut [Box<dyn Estimator>],
    feedback: Feedback,
    tri: Triangle,
    ticks: u64,
) -> Result<Trace, SubcountError> {
    let desc = &setup.model;
    let p = desc.outputs.len();
    let mut plant = Plant::new(&setup.stage)?;
    let mut frame = EncoderFrame::default();
    let mut truth = PlantTruth::default();
    let mut batch = EdgeBatch {
        n_axes: p,
        ..Default::default()
    };
    let counts = plant.counts();
    for i in 0..p {
        batch.counts[i] = counts[i];
    }
    for e in ests.iter_mut() {
        e.reset(0, &counts[..p]);
        e.apply_input(0, &vec![0.0; desc.inputs.len()]);
    }
    let mut pid = setup.pid()?;
    let mut u = [0.0; MAX_AXES];
    let mut tr = Trace {
        est: vec![Vec::with_capacity(ticks as usize); ests.len()],
        divergences: vec![0; ests.len()],
        singular: vec![0; ests.len()],
        compute_ns: vec![Vec::with_capacity(ticks as usize); ests.len()],
        ..Default::default()
    };
    let mut out = Estimate::default();
    for k in 1..=ticks {
        let t_ns = k * TICK_NS;
        let t = t_ns as f64 * 1e-9;
        for a in frame.axes.iter_mut() {
            a.clear_edges();
        }
        plant.advance_to(t_ns, &mut frame);
        batch.clear();
        for i in 0..p {
            let a = &frame.axes[i];
            for e in a.edges() {
                batch.push(i, *e);
            }
            batch.counts[i] = a.count;
            batch.overflow[i] |= a.overflow != 0;
        }
        batch.frame_t_ns = t_ns;
        plant.truth(&mut truth);
        for (j, e) in ests.iter_mut().enumerate() {
            let t0 = std::time::Instant::now();
            e.update(t_ns, &batch, &mut out);
            tr.compute_ns[j].push(t0.elapsed().as_nanos() as u64);
            if out.status & status::DIVERGED != 0 {
                tr.divergences[j] += 1;
            }
            if out.status & status::SINGULAR != 0 {
                tr.singular[j] += 1;
            }
            tr.est[j].push(out);
        }
        let r = tri.at(t);
        let mut err = [0.0; MAX_AXES];
        for i in 0..p {
            let meas = match feedback {
                Feedback::Fine => (truth.y[i] / FINE_RESOLUTION).floor() * FINE_RESOLUTION,
                Feedback::Estimator(j) => tr.est[j][(k - 1) as usize].position[i],
            };
            err[i] = r - meas;
            let true_err = r - truth.y[i];
            if !true_err.is_finite() || true_err.abs() > 1e-3 + 10.0 * desc.outputs[i].resolution {
                return Err(SubcountError::Unstable {
                    name: desc.name.clone(),
                    feedback: match feedback {
                        Feedback::Fine => "5 nm encoder".into(),
                        Feedback::Estimator(j) => ests[j].name().into(),
                    },
                    error_m: true_err,
                    t_s: t,
                });
            }
        }
        // The plant clamps to the input limits like the amplifier (and the
        // daemon) does.
        pid.step(&err[..p], &mut u[..p]);
        plant.set_input(&u[..desc.inputs.len()]);
        for e in ests.iter_mut() {
            e.apply_input(t_ns, plant.input());
        }
        tr.t.push(t);
        tr.r.push(r);
        let mut y = [0.0; MAX_AXES];
        let mut v = [0.0; MAX_AXES];
        y[..p].copy_from_slice(&truth.y[..p]);
        v[..p].copy_from_slice(&truth.v[..p]);
        tr.y.push(y);
        tr.v.push(v);
    }
    Ok(tr)
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in xs {
        s += x * x;
        n += 1;
    }
    if n == 0 { 0.0 } else { (s / n as f64).sqrt() }
}

/// Pearson correlation (eqs. 2.11, 2.13).
fn corr(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()) as f64;
    if n < 2.0 {
        return 0.0;
    }
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Truth and estimate of estimator `j`, flattened over axes: position (um)
/// and velocity (um/ms).
fn flat(tr: &Trace, j: usize, p: usize) -> [Vec<f64>; 4] {
    let mut out: [Vec<f64>; 4] = Default::default();
    for (k, e) in tr.est[j].iter().enumerate().skip(WARMUP_TICKS) {
        for i in 0..p {
            out[0].push(tr.y[k][i] * 1e6);
            out[1].push(e.position[i] * 1e6);
            out[2].push(tr.v[k][i] * 1e3);
            out[3].push(e.velocity[i] * 1e3);
        }
    }
    out
}

fn tracking_rms(tr: &Trace, p: usize) -> f64 {
    rms(tr
        .y
        .iter()
        .zip(&tr.r)
        .skip(WARMUP_TICKS)
        .flat_map(|(y, r)| (0..p).map(move |i| (r - y[i]) * 1e6)))
}

/// Table 2.3 on one setup: orders 1 to 3, one trigger, every row exact
/// (`R = 0`, no relaxation), at [`ORDER_SPEED_UM_PER_MS`].
fn continuity_order(
    setup: &Setup,
    plant: &str,
    disturbance_order: usize,
    r: ContinuityR,
    ticks: u64,
) -> Result<OrderVariant, SubcountError> {
    let cfgs: Vec<EstimatorConfig> = (1..=3)
        .map(|o| EstimatorConfig {
            order: Some(o),
            disturbance: disturbance_order > 0,
            disturbance_order: Some(disturbance_order.max(1)),
            edge_sigma: Some(0.0),
            edge_noise: Some(0.0),
            continuity_sigma: Some([0.0; 3]),
            continuity_r: Some(r),
            ..setup.estimator(EstimatorKind::ContinuityPosVel)
        })
        .collect();
    let mut ests = build_all(&cfgs, &setup.model)?;
    let tr = simulate(
        setup,
        &mut ests,
        Feedback::Fine,
        Triangle::at_speed(ORDER_SPEED_UM_PER_MS),
        ticks,
    )?;
    let p = setup.model.outputs.len();
    let res_um = setup.model.outputs[0].resolution * 1e6;
    let rows = (0..3)
        .map(|j| {
            let [y, yh, _, _] = flat(&tr, j, p);
            OrderRow {
                order: j + 1,
                pos_rms_counts: rms(y.iter().zip(&yh).map(|(a, b)| a - b)) / res_um,
                diverged: tr.divergences[j] > 0,
                divergences: tr.divergences[j],
                singular: tr.singular[j],
            }
        })
        .collect();
    let (n, m, _) = setup.model.dims();
    Ok(OrderVariant {
        plant: plant.into(),
        disturbance_order,
        r: match r {
            ContinuityR::Fixed => "zero",
            ContinuityR::Covariance => "covariance",
        },
        states: n + disturbance_order * m,
        rows,
    })
}

fn build_all(
    kinds: &[EstimatorConfig],
    desc: &PlantDescription,
) -> Result<Vec<Box<dyn Estimator>>, SubcountError> {
    kinds
        .iter()
        .map(|c| build(c, desc).map_err(SubcountError::from))
        .collect()
}

fn config_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(name)
}

/// The model, the stage and the controller configuration the arguments
/// select, checked against each other.
pub fn load_setup(args: &SubcountArgs) -> Result<Setup, SubcountError> {
    let model_path = args
        .plant
        .clone()
        .unwrap_or_else(|| config_file("pilm-coarse.toml"));
    let model = PlantDescription::from_file(&model_path)?;
    let mut stage = if args.ideal {
        model.clone()
    } else {
        match (&args.stage, &args.plant) {
            (Some(s), _) => PlantDescription::from_file(s)?,
            (None, None) => PlantDescription::from_file(&config_file("pilm-coarse-stage.toml"))?,
            (None, Some(_)) => model.clone(),
        }
    };
    if args.ideal {
        stage.sim.input_disturbance = 0.0;
    }
    if let Some(seed) = args.seed {
        stage.sim.seed = seed;
    }
    let (_, m, p) = model.dims();
    if m != p {
        return Err(SubcountError::Shape {
            name: model.name.clone(),
            what: format!("{m} inputs and {p} outputs; the PID needs one input per encoder"),
        });
    }
    let stage_err = |what: String| SubcountError::Stage {
        stage: stage.name.clone(),
        model: model.name.clone(),
        what,
    };
    if stage.dims() != model.dims() {
        return Err(stage_err(format!(
            "(states, inputs, outputs) = {:?}, the model has {:?}",
            stage.dims(),
            model.dims()
        )));
    }
    for (i, (a, b)) in stage.outputs.iter().zip(&model.outputs).enumerate() {
        if a.resolution != b.resolution {
            return Err(stage_err(format!(
                "output[{i}].resolution = {} m, the model's encoder has {} m",
                a.resolution, b.resolution
            )));
        }
    }
    let controller_path = args
        .controller
        .clone()
        .unwrap_or_else(|| config_file("controller-pilm-subcount.toml"));
    let controller = ControllerConfig::from_file(&controller_path)?;
    let setup = Setup {
        model,
        stage,
        controller,
        controller_path: controller_path.display().to_string(),
    };
    // Fail here, not after the first sweep, if the PID does not fit.
    setup.pid()?;
    Ok(setup)
}

fn progress(total: u64, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(total);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:40}] {pos}/{len} {msg}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_prefix("subcount");
    pb
}

/// Run every part of the experiment; write the JSON and the plots if asked.
pub fn run(args: &SubcountArgs) -> Result<SubcountReport, SubcountError> {
    let setup = load_setup(args)?;
    let desc = &setup.model;
    let p = desc.outputs.len();
    let speeds: Vec<f64> = if args.short {
        SHORT_SPEEDS_UM_PER_MS.to_vec()
    } else {
        SPEEDS_UM_PER_MS.to_vec()
    };
    let resolutions: Vec<f64> = if args.short {
        SHORT_RESOLUTIONS_UM.to_vec()
    } else {
        RESOLUTIONS_UM.to_vec()
    };
    let periods = if args.short { 1 } else { FULL_PERIODS };
    let ticks = (periods as f64 * 2.0 * RAMP_S * 1e3) as u64 + WARMUP_TICKS as u64;
    let pb = progress(
        (speeds.len() + 1 + 2 + 2 * resolutions.len()) as u64,
        args.quiet,
    );

    // Speed sweep.
    let sweep_cfgs: Vec<EstimatorConfig> = SWEEP.iter().map(|k| setup.estimator(*k)).collect();
    let mut estimators: BTreeMap<String, Metrics> = SWEEP
        .iter()
        .map(|k| (k.name().to_string(), Metrics::default()))
        .collect();
    let mut time_traces = Vec::new();
    for &speed in &speeds {
        pb.set_message(format!("speed {speed} um/ms"));
        let mut ests = build_all(&sweep_cfgs, desc)?;
        let tr = simulate(
            &setup,
            &mut ests,
            Feedback::Fine,
            Triangle::at_speed(speed),
            ticks,
        )?;
        for (j, kind) in SWEEP.iter().enumerate() {
            let [y, yh, v, vh] = flat(&tr, j, p);
            let m = estimators
                .get_mut(kind.name())
                .expect("every kind has an entry");
            m.pos_rms.push(rms(y.iter().zip(&yh).map(|(a, b)| a - b)));
            m.pos_corr.push(corr(&y, &yh));
            m.vel_rms.push(rms(v.iter().zip(&vh).map(|(a, b)| a - b)));
            m.vel_corr.push(corr(&v, &vh));
            m.divergences.push(tr.divergences[j]);
        }
        time_traces.push((speed, tr));
        pb.inc(1);
    }

    // Continuity order, table 2.3 (R = 0, one trigger), on the
    // translational element (as the dissertation) and on the full plant,
    // with and without the disturbance states.
    pb.set_message("continuity order");
    let siso = setup.translational_element();
    let mut order_variants = Vec::new();
    for (plant, s) in [("translational", siso.as_ref()), ("mimo", Some(&setup))] {
        let Some(s) = s else { continue };
        for r in [ContinuityR::Fixed, ContinuityR::Covariance] {
            for disturbance_order in [1, 0, 2] {
                order_variants.push(continuity_order(s, plant, disturbance_order, r, ticks)?);
            }
        }
    }
    let continuity_order = order_variants[0].rows.clone();
    pb.inc(1);

    // Closed loop, figures 2.13-2.14.
    let cl_cfgs = [
        setup.estimator(EstimatorKind::Quantized),
        setup.estimator(EstimatorKind::ContinuityPosVel),
    ];
    let closed = |setup: &Setup, fb: usize| -> Result<Trace, SubcountError> {
        let mut ests = build_all(&cl_cfgs, &setup.model)?;
        simulate(
            setup,
            &mut ests,
            Feedback::Estimator(fb),
            Triangle::at_speed(CLOSED_LOOP_SPEED_UM_PER_MS),
            ticks,
        )
    };
    pb.set_message("closed loop");
    let cl_q = closed(&setup, 0)?;
    pb.inc(1);
    let cl_e = closed(&setup, 1)?;
    pb.inc(1);
    let cl_f = simulate(
        &setup,
        &mut build_all(&cl_cfgs[..1], desc)?,
        Feedback::Fine,
        Triangle::at_speed(CLOSED_LOOP_SPEED_UM_PER_MS),
        ticks,
    )?;
    let (q_rms, e_rms) = (tracking_rms(&cl_q, p), tracking_rms(&cl_e, p));
    let closed_loop = ClosedLoop {
        quantized_rms: q_rms,
        estimated_rms: e_rms,
        ratio: e_rms / q_rms,
        fine_rms: tracking_rms(&cl_f, p),
        unit: "um",
        speed_um_per_ms: CLOSED_LOOP_SPEED_UM_PER_MS,
    };

    // Quantization sweep, figures 2.15-2.16.
    let mut qs = QuantizationSweep {
        speed_um_per_ms: CLOSED_LOOP_SPEED_UM_PER_MS,
        ..Default::default()
    };
    for &res_um in &resolutions {
        pb.set_message(format!("resolution {res_um} um"));
        let d = setup.with_resolution(res_um * 1e-6);
        let tq = closed(&d, 0)?;
        pb.inc(1);
        let te = closed(&d, 1)?;
        pb.inc(1);
        let vel_err = |tr: &Trace, j: usize| {
            let [_, _, v, vh] = flat(tr, j, p);
            rms(v.iter().zip(&vh).map(|(a, b)| a - b))
        };
        qs.resolution_um.push(res_um);
        qs.quantized_rms.push(tracking_rms(&tq, p));
        qs.estimated_rms.push(tracking_rms(&te, p));
        qs.quantized_vel_rms.push(vel_err(&tq, 0));
        qs.estimated_vel_rms.push(vel_err(&te, 1));
    }
    pb.finish_and_clear();

    let m = |k: EstimatorKind| &estimators[k.name()];
    let cpv = m(EstimatorKind::ContinuityPosVel);
    let quant = m(EstimatorKind::Quantized);
    let cf3 = m(EstimatorKind::CurveFitR3);
    let pos_ratio: Vec<f64> = cpv
        .pos_rms
        .iter()
        .zip(&quant.pos_rms)
        .map(|(a, b)| a / b)
        .collect();
    let targets = Targets {
        pos_ratio_ok: pos_ratio.iter().all(|r| *r <= 0.5),
        vel_below_baselines: (0..speeds.len())
            .all(|s| BASELINES.iter().all(|b| cpv.vel_rms[s] < m(*b).vel_rms[s])),
        vel_below_fixed_rate_and_curve_fit: (0..speeds.len()).all(|s| {
            BASELINES
                .iter()
                .filter(|b| **b != EstimatorKind::EventBased)
                .all(|b| cpv.vel_rms[s] < m(*b).vel_rms[s])
        }),
        beats_curve_fit_r3_fast: (0..speeds.len())
            .filter(|s| speeds[*s] >= 16.0)
            .all(|s| cpv.pos_rms[s] < cf3.pos_rms[s]),
        closed_loop_ok: closed_loop.ratio <= 0.55,
        pos_ratio,
    };
    let ratios = estimators
        .iter()
        .map(|(name, e)| {
            let per_base = BASELINES
                .iter()
                .map(|b| {
                    let base = m(*b);
                    let div = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x / y).collect();
                    (
                        b.name().to_string(),
                        Ratio {
                            pos: div(&e.pos_rms, &base.pos_rms),
                            vel: div(&e.vel_rms, &base.vel_rms),
                        },
                    )
                })
                .collect();
            (name.clone(), per_base)
        })
        .collect();
    let st = &setup.stage;
    let report = SubcountReport {
        plant: desc.name.clone(),
        stage: Stage {
            name: st.name.clone(),
            ideal: args.ideal,
            identical_model: st.model == desc.model,
            input_disturbance: st.sim.input_disturbance,
            input_disturbance_correlation_s: st.sim.input_disturbance_correlation_s,
        },
        resolution_m: desc.outputs.iter().map(|o| o.resolution).collect(),
        seed: st.sim.seed,
        short: args.short,
        speeds_um_per_ms: speeds,
        estimators,
        ratios,
        continuity_order,
        continuity_order_variants: order_variants,
        closed_loop,
        quantization_sweep: qs,
        targets,
    };
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    if let Some(dir) = &args.plots {
        plots(dir, &report, &time_traces, &cl_q, &cl_e, p)?;
    }
    Ok(report)
}

fn write_json(path: &Path, report: &SubcountReport) -> Result<(), SubcountError> {
    let err = |e: String| SubcountError::Write {
        path: path.display().to_string(),
        reason: e,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let text = serde_json::to_string_pretty(report).map_err(|e| err(e.to_string()))?;
    std::fs::write(path, text).map_err(|e| err(e.to_string()))
}

fn plots(
    dir: &Path,
    rep: &SubcountReport,
    traces: &[(f64, Trace)],
    cl_q: &Trace,
    cl_e: &Trace,
    p: usize,
) -> Result<(), SubcountError> {
    let speeds = &rep.speeds_um_per_ms;
    // Figures 2.11 and 2.12: metrics over speed.
    let mut panels = Vec::new();
    for (title, unit, get, log) in [
        ("Position RMS error (eq. 2.10)", "RMS error [um]", 0, true),
        (
            "Position correlation (eq. 2.11)",
            "correlation [-]",
            1,
            false,
        ),
        (
            "Velocity RMS error (eq. 2.12)",
            "RMS error [um/ms]",
            2,
            true,
        ),
        (
            "Velocity correlation (eq. 2.13)",
            "correlation [-]",
            3,
            false,
        ),
    ] {
        let mut f = Figure::new(title)
            .x_label("ramp speed [um/ms]")
            .y_label(unit)
            .log_x();
        if log {
            f = f.log_y();
        }
        for (name, m) in &rep.estimators {
            let ys = match get {
                0 => &m.pos_rms,
                1 => &m.pos_corr,
                2 => &m.vel_rms,
                _ => &m.vel_corr,
            };
            f = f.line(name.as_str(), speeds, ys);
        }
        panels.push(f);
    }
    save_grid(&panels[..2], 2, dir, "fig2_11_position_vs_speed")?;
    save_grid(&panels[2..], 2, dir, "fig2_12_velocity_vs_speed")?;

    // Figures 2.8-2.9: time domain at a middle speed, encoder 1.
    if let Some((speed, tr)) = traces.get(traces.len() / 2) {
        let t_ms: Vec<f64> = tr.t.iter().take(PLOT_TICKS).map(|t| t * 1e3).collect();
        let truth: Vec<f64> = tr.y.iter().take(PLOT_TICKS).map(|y| y[0] * 1e6).collect();
        let mut whole = Figure::new(format!(
            "Triangle tracking at {speed} um/ms, encoder 1 (fig. 2.9)"
        ))
        .x_label("time [ms]")
        .y_label("position [um]")
        .line("truth", &t_ms, &truth);
        // Zoom on the first reversal.
        let (t0, t1) = (RAMP_S * 1e3 - 15.0, RAMP_S * 1e3 + 15.0);
        let idx: Vec<usize> = (0..t_ms.len())
            .filter(|&k| t_ms[k] >= t0 && t_ms[k] <= t1)
            .collect();
        let zt: Vec<f64> = idx.iter().map(|&k| t_ms[k]).collect();
        let zy: Vec<f64> = idx.iter().map(|&k| truth[k]).collect();
        let mut zoom = Figure::new("Reversal, encoder 1 (fig. 2.8)")
            .x_label("time [ms]")
            .y_label("position [um]")
            .line("truth", &zt, &zy);
        let mut err = Figure::new("Position error, encoder 1")
            .x_label("time [ms]")
            .y_label("estimate - truth [um]");
        for (j, kind) in SWEEP.iter().enumerate() {
            if !matches!(
                kind,
                EstimatorKind::Quantized
                    | EstimatorKind::Kalman
                    | EstimatorKind::CurveFitR3
                    | EstimatorKind::EventBased
                    | EstimatorKind::ContinuityPosVel
            ) {
                continue;
            }
            let est: Vec<f64> = tr.est[j]
                .iter()
                .take(PLOT_TICKS)
                .map(|e| e.position[0] * 1e6)
                .collect();
            let ze: Vec<f64> = idx.iter().map(|&k| est[k]).collect();
            let e: Vec<f64> = est.iter().zip(&truth).map(|(a, b)| a - b).collect();
            let ee: Vec<f64> = idx.iter().map(|&k| e[k]).collect();
            if *kind == EstimatorKind::Quantized {
                whole = whole.step(kind.name(), &t_ms, &est);
                zoom = zoom.step(kind.name(), &zt, &ze);
            } else {
                whole = whole.line(kind.name(), &t_ms, &est);
                zoom = zoom.line(kind.name(), &zt, &ze);
            }
            err = err.line(kind.name(), &zt, &ee);
        }
        save_grid(&[whole, zoom, err], 1, dir, "fig2_8_9_time_domain")?;
    }

    // Figures 2.13-2.14: closed loop.
    let mut cl = Vec::new();
    for (name, tr, j) in [
        ("quantized", cl_q, 0usize),
        ("continuity_pos_vel", cl_e, 1usize),
    ] {
        let t_ms: Vec<f64> = tr.t.iter().take(PLOT_TICKS).map(|t| t * 1e3).collect();
        let y: Vec<f64> = tr.y.iter().take(PLOT_TICKS).map(|y| y[0] * 1e6).collect();
        let r: Vec<f64> = tr.r.iter().take(PLOT_TICKS).map(|r| r * 1e6).collect();
        let fb: Vec<f64> = tr.est[j]
            .iter()
            .take(PLOT_TICKS)
            .map(|e| e.position[0] * 1e6)
            .collect();
        let f = Figure::new(format!("PID on {name} feedback, encoder 1"))
            .x_label("time [ms]")
            .y_label("position [um]")
            .line("reference", &t_ms, &r)
            .line("true position", &t_ms, &y);
        cl.push(if j == 0 {
            f.step("feedback", &t_ms, &fb)
        } else {
            f.line("feedback", &t_ms, &fb)
        });
        let e: Vec<f64> = y.iter().zip(&r).map(|(y, r)| r - y).collect();
        cl.push(
            Figure::new(format!(
                "Tracking error, {name} feedback (RMS {:.3} um over {p} encoders)",
                tracking_rms(tr, p)
            ))
            .x_label("time [ms]")
            .y_label("reference - true position [um]")
            .line("error", &t_ms, &e),
        );
    }
    save_grid(&cl, 2, dir, "fig2_13_14_closed_loop")?;

    // Figures 2.15-2.16: quantization sweep.
    let q = &rep.quantization_sweep;
    let lr = &q.resolution_um;
    let f1 = Figure::new("Tracking error vs encoder resolution (fig. 2.15)")
        .x_label("encoder resolution [um]")
        .y_label("tracking RMS [um]")
        .log_x()
        .log_y()
        .line("quantized feedback", lr, &q.quantized_rms)
        .line("continuity_pos_vel feedback", lr, &q.estimated_rms);
    let f2 = Figure::new("Velocity error vs encoder resolution (fig. 2.16)")
        .x_label("encoder resolution [um]")
        .y_label("velocity RMS error [um/ms]")
        .log_x()
        .log_y()
        .line("quantized (backward difference)", lr, &q.quantized_vel_rms)
        .line("continuity_pos_vel", lr, &q.estimated_vel_rms);
    save_grid(&[f1, f2], 2, dir, "fig2_15_16_quantization")?;
    Ok(())
}

/// Print the tables and the targets.
pub fn print_summary(rep: &SubcountReport) {
    let st = &rep.stage;
    println!(
        "subcount: model {} (resolution {:?} m), stage {}{}, input disturbance {} (correlation {} s), seed {}{}",
        rep.plant,
        rep.resolution_m,
        st.name,
        if st.identical_model {
            " (= the model)"
        } else {
            " (differs from the model)"
        },
        st.input_disturbance,
        st.input_disturbance_correlation_s,
        rep.seed,
        if rep.short { ", short form" } else { "" }
    );
    println!("\nposition RMS error [um] (eq. 2.10)");
    print_table(rep, |m| &m.pos_rms);
    println!("\nvelocity RMS error [um/ms] (eq. 2.12)");
    print_table(rep, |m| &m.vel_rms);
    println!("\nposition correlation (eq. 2.11)");
    print_table(rep, |m| &m.pos_corr);
    println!("\nvelocity correlation (eq. 2.13)");
    print_table(rep, |m| &m.vel_corr);
    for base in BASELINES {
        let b = base.name();
        for (label, pos) in [("position", true), ("velocity", false)] {
            println!("\n{label} RMS ratio to {b}");
            print_rows(
                rep,
                rep.ratios
                    .iter()
                    .filter(|(name, _)| name.as_str() != b)
                    .map(|(name, r)| {
                        let r = &r[b];
                        (name.as_str(), if pos { &r.pos } else { &r.vel })
                    }),
            );
        }
    }
    println!(
        "\ncontinuity order (table 2.3) at {ORDER_SPEED_UM_PER_MS} um/ms, RMS in counts; \
         R zero: every row exact (eq. 2.7 as printed), R covariance: eq. 2.8 as the presets use it"
    );
    for v in &rep.continuity_order_variants {
        println!(
            "  {} plant, {} estimator states ({} disturbance states per input), R {}",
            v.plant, v.states, v.disturbance_order, v.r
        );
        for r in &v.rows {
            println!(
                "    order {}: RMS {:.4} counts, diverged: {} ({} restarts, {} singular)",
                r.order, r.pos_rms_counts, r.diverged, r.divergences, r.singular
            );
        }
    }
    let c = &rep.closed_loop;
    println!(
        "\nclosed loop at {} um/ms: quantized feedback {:.3} {}, continuity_pos_vel feedback {:.3} {}, ratio {:.3} (dissertation 2.904 / 1.484 um, 0.51); 5 nm encoder feedback {:.3} {}",
        c.speed_um_per_ms,
        c.quantized_rms,
        c.unit,
        c.estimated_rms,
        c.unit,
        c.ratio,
        c.fine_rms,
        c.unit
    );
    let q = &rep.quantization_sweep;
    println!("\nquantization sweep at {} um/ms", q.speed_um_per_ms);
    println!("  resolution [um]  tracking q / est [um]  velocity err q / est [um/ms]");
    for i in 0..q.resolution_um.len() {
        println!(
            "  {:>15} {:>10.3} {:>10.3} {:>14.3} {:>10.3}",
            q.resolution_um[i],
            q.quantized_rms[i],
            q.estimated_rms[i],
            q.quantized_vel_rms[i],
            q.estimated_vel_rms[i]
        );
    }
    let t = &rep.targets;
    let ok = |b: bool| if b { "PASS" } else { "FAIL" };
    println!("\ntargets");
    println!(
        "  {} position RMS continuity_pos_vel <= 50% of quantized at every speed (ratios {:?})",
        ok(t.pos_ratio_ok),
        t.pos_ratio
            .iter()
            .map(|r| (r * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    println!(
        "  {} velocity RMS below every baseline (quantized, kalman, curve_fit_r1, curve_fit_r3, event_based) at every speed",
        ok(t.vel_below_baselines)
    );
    println!(
        "  {} velocity RMS below quantized, kalman, curve_fit_r1, curve_fit_r3 at every speed",
        ok(t.vel_below_fixed_rate_and_curve_fit)
    );
    println!(
        "  {} position RMS below curve_fit_r3 at >= 16 um/ms",
        ok(t.beats_curve_fit_r3_fast)
    );
    println!(
        "  {} closed-loop ratio {:.3} <= 0.55",
        ok(t.closed_loop_ok),
        rep.closed_loop.ratio
    );
}

fn print_table(rep: &SubcountReport, get: impl Fn(&Metrics) -> &Vec<f64>) {
    print_rows(
        rep,
        rep.estimators
            .iter()
            .map(|(name, m)| (name.as_str(), get(m))),
    );
}

fn print_rows<'a>(rep: &SubcountReport, rows: impl Iterator<Item = (&'a str, &'a Vec<f64>)>) {
    print!("{:>24}", "speed [um/ms]");
    for s in &rep.speeds_um_per_ms {
        print!("{s:>9}");
    }
    println!();
    for (name, values) in rows {
        print!("{name:>24}");
        for v in values {
            if v.abs() >= 1e4 || (v.abs() < 1e-2 && *v != 0.0) {
                print!("{v:>9.1e}");
            } else {
                print!("{v:>9.4}");
            }
        }
        println!();
    }
}

/// Command line of `tools bench estimator`.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimatorBenchArgs {
    /// Plant description (default: the `pilm-coarse` preset).
    #[arg(long)]
    pub plant: Option<PathBuf>,
    /// Ramp speed of the triangle, um/ms (edges per tick grow with it).
    #[arg(long, default_value_t = 16.0)]
    pub speed: f64,
    /// Triangle periods to run (200 ticks each).
    #[arg(long, default_value_t = 10)]
    pub periods: u64,
}

/// `tools bench estimator`: per-tick compute time (`update`, all edges of the
/// tick plus the propagation to the tick) of every estimator in the speed
/// sweep's loop, median and max, with the mean edges per tick. Figures, not
/// assertions: a VM's pre-emptions show in the max, compare medians.
pub fn bench(args: &EstimatorBenchArgs) -> Result<(), SubcountError> {
    let setup = load_setup(&SubcountArgs {
        plant: args.plant.clone(),
        ..Default::default()
    })?;
    let desc = &setup.model;
    let cfgs: Vec<EstimatorConfig> = EstimatorKind::ALL
        .iter()
        .map(|k| setup.estimator(*k))
        .collect();
    let mut ests = build_all(&cfgs, desc)?;
    let ticks = args.periods.max(1) * (2.0 * RAMP_S * 1e3) as u64;
    let tr = simulate(
        &setup,
        &mut ests,
        Feedback::Fine,
        Triangle::at_speed(args.speed),
        ticks,
    )?;
    let res = desc.outputs[0].resolution;
    let edges_per_tick = args.speed * 1e-3 * 1e-3 / res * desc.outputs.len() as f64;
    println!(
        "estimator per-tick compute time, plant {}, triangle at {} um/ms (~{:.1} edges per tick), {} ticks",
        desc.name, args.speed, edges_per_tick, ticks
    );
    println!(
        "{:>24} {:>12} {:>12} {:>12}",
        "estimator", "median [us]", "p99 [us]", "max [us]"
    );
    for (j, e) in ests.iter().enumerate() {
        let mut t = tr.compute_ns[j].clone();
        t.sort_unstable();
        let q = |f: f64| t[((t.len() - 1) as f64 * f) as usize] as f64 * 1e-3;
        println!(
            "{:>24} {:>12.2} {:>12.2} {:>12.2}",
            e.name(),
            q(0.5),
            q(0.99),
            q(1.0)
        );
    }
    Ok(())
}
