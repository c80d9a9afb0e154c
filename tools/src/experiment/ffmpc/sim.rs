//! In-process lockstep runs of the fast tool servo on the real code: the
//! sim-plant library ([`sim_plant::Plant`]: exact ZOH propagation, encoder
//! edges and counts) and the daemon's own tick ([`ControlCore`]: frame
//! validation, estimator, governor, PID, clamp), one control period per
//! tick, exactly as `tools launch --mode lockstep` runs them in two
//! processes, minus the transport. Deterministic. Records the true
//! positions and what the law demanded (checked against the limits in
//! [`super::metrics`]).

use controller::config::{ConfigError, ControllerConfig, GovernorKind};
use controller::daemon::core::ControlCore;
use controller::factory::{self, BuildContext};
use controller::governor::Governor;
use controller::mpc::fts::FtsConfig;
use shared_msgs::plant::PlantDescription;
use shared_msgs::{ActuatorCommand, EncoderFrame, Header, PlantTruth, Source, Telemetry};
use sim_plant::Plant;

/// Why a run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The configuration was refused (names the key).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The plant could not be built.
    #[error(transparent)]
    Plant(#[from] sim_plant::PlantSimError),
}

/// Which loops run and what drives them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The cascade alone (`fts-feedback`).
    FeedbackOnly,
    /// The cascade plus the FF-MPC on the on-line solver (`ffmpc`).
    Ffmpc,
}

/// A configuration for one run: `base` with the governor kind of
/// `variant`, only the stages `active` (indices of `[[governor.fts.stage]]`,
/// slowest first) and the PID of every other axis switched off (single
/// stage: the piezo held at rest).
pub fn configure(base: &ControllerConfig, variant: Variant, active: &[usize]) -> ControllerConfig {
    let mut c = base.clone();
    c.governor.kind = match variant {
        Variant::FeedbackOnly => GovernorKind::FtsFeedback,
        Variant::Ffmpc => GovernorKind::Ffmpc,
    };
    let stages: Vec<_> = active
        .iter()
        .map(|&s| base.governor.fts.stage[s].clone())
        .collect();
    for (ax, g) in c.feedback.axis.iter_mut().enumerate() {
        if !stages.iter().any(|s| s.axis == ax) {
            *g = Default::default();
        }
    }
    c.governor.fts.stage = stages;
    c
}

/// What one run recorded, per tick.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Sampling period, s.
    pub dt: f64,
    /// Reference (the profile).
    pub r: Vec<f64>,
    /// True position per active stage.
    pub y: Vec<Vec<f64>>,
    /// Demanded drive per active stage, before the clamp.
    pub u: Vec<Vec<f64>>,
    /// FF-MPC feedforward per active stage (zero without it).
    pub ff: Vec<Vec<f64>>,
    /// Tool-tip error `sum y - r`.
    pub error: Vec<f64>,
    /// Per tick: QP status code (0: none), iterations, solve time (ns).
    pub qp: Vec<(u32, u32, u64)>,
    /// Per tick: wall time of the controller's tick (ingest, compute,
    /// after-publish), ns.
    pub tick_ns: Vec<u64>,
}

impl Trajectory {
    /// 2-norm of the tool-tip error (figure 3.8).
    pub fn error_2norm(&self) -> f64 {
        self.error.iter().map(|e| e * e).sum::<f64>().sqrt()
    }

    /// Largest absolute tool-tip error.
    pub fn error_max(&self) -> f64 {
        self.error.iter().fold(0.0, |m, e| m.max(e.abs()))
    }

    /// Ticks whose QP did not converge (status other than solved).
    pub fn unsolved(&self) -> usize {
        self.qp.iter().filter(|q| q.0 != 0 && q.0 != 1).count()
    }
}

/// The daemon's loop parts for `ctrl` on `plant`, built by the factory
/// (or with `governor` instead of the configured one).
pub fn control_core(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    governor: Option<Box<dyn Governor>>,
) -> Result<ControlCore, SimError> {
    ctrl.validate()?;
    let period_ns = ctrl.loop_.period_ns();
    let ctx = BuildContext {
        config: ctrl,
        plant,
        period_s: period_ns as f64 * 1e-9,
        // The experiment is simulated time: no wall-clock budgets.
        lockstep: true,
    };
    let estimator = factory::build_estimator(&ctx)?;
    let governor = match governor {
        Some(g) => g,
        None => factory::build_governor(&ctx)?,
    };
    let pid = factory::build_feedback(&ctx)?;
    let (_, _, p) = plant.dims();
    let resolution: Vec<f64> = plant.outputs.iter().map(|o| o.resolution).collect();
    let limits: Vec<f64> = plant.inputs.iter().map(|i| i.limit).collect();
    Ok(ControlCore::new(
        p,
        period_ns,
        &resolution,
        &limits,
        estimator,
        governor,
        pid,
    ))
}

/// The lockstep pair: the plant and the controller's tick.
pub struct Lockstep {
    plant: Plant,
    core: ControlCore,
    frame: EncoderFrame,
    truth: PlantTruth,
    cmd: ActuatorCommand,
    tel: Telemetry,
    period_ns: u64,
    tick: u64,
}

impl std::fmt::Debug for Lockstep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lockstep")
            .field("tick", &self.tick)
            .finish()
    }
}

impl Lockstep {
    /// Plant and controller at time 0, the plant at rest (`governor`:
    /// instead of the configured one).
    pub fn new(
        ctrl: &ControllerConfig,
        plant: &PlantDescription,
        governor: Option<Box<dyn Governor>>,
    ) -> Result<Self, SimError> {
        Ok(Self {
            plant: Plant::new(plant)?,
            core: control_core(ctrl, plant, governor)?,
            frame: EncoderFrame::default(),
            truth: PlantTruth::default(),
            cmd: ActuatorCommand::default(),
            tel: Telemetry::default(),
            period_ns: ctrl.loop_.period_ns(),
            tick: 0,
        })
    }

    /// The plant latches its frame at the tick time (the truth of that
    /// instant is kept), the controller takes it in and computes the
    /// command, and the plant holds it from then on. Allocates nothing.
    pub fn controller_tick(&mut self) {
        let t = self.tick * self.period_ns;
        for a in &mut self.frame.axes {
            a.clear_edges();
        }
        self.plant.advance_to(t, &mut self.frame);
        self.frame.header = Header::new(Source::SimPlant, 1, self.tick, t);
        self.frame.command_seq = self.cmd.header.seq;
        self.plant.truth(&mut self.truth);
        // A refused frame is counted inside; the tick still runs on the
        // last good data, as in the daemon.
        let _ = self.core.ingest(&self.frame);
        self.core
            .step(self.tick, t, t, false, &mut self.cmd, &mut self.tel);
        self.plant.set_input(self.cmd.voltage());
        self.core.after_publish(t);
        self.tick += 1;
    }

    /// The controller's state after the last tick.
    pub fn core(&self) -> &ControlCore {
        &self.core
    }

    /// The plant's truth at the last tick's time.
    pub fn truth(&self) -> &PlantTruth {
        &self.truth
    }

    /// The last tick's telemetry.
    pub fn telemetry(&self) -> &Telemetry {
        &self.tel
    }
}

/// The configured profile of `cfg`, one sample per period; errors name the
/// key (`governor.fts.profile`).
pub fn profile_of(cfg: &FtsConfig) -> Result<Vec<f64>, SimError> {
    cfg.profile()
        .map_err(|e| ConfigError::from(e.under("governor.fts")).into())
}

/// Run `ticks` ticks of `ctrl` (built with [`configure`]) on `plant` and
/// record the stages of `ctrl`'s `[governor.fts]` against `profile` (the
/// configured one if `None`); `governor` replaces the configured governor.
pub fn run(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    ticks: usize,
    profile: Option<&[f64]>,
    governor: Option<Box<dyn Governor>>,
) -> Result<Trajectory, SimError> {
    let cfg = factory::fts_config(ctrl, plant)?;
    let axes: Vec<usize> = cfg.stages.iter().map(|s| s.axis).collect();
    let profile = match profile {
        Some(p) => p.to_vec(),
        None => profile_of(&cfg)?,
    };
    let mut ls = Lockstep::new(ctrl, plant, governor)?;
    let ns = axes.len();
    let mut tr = Trajectory {
        dt: cfg.dt,
        y: vec![Vec::with_capacity(ticks); ns],
        u: vec![Vec::with_capacity(ticks); ns],
        ff: vec![Vec::with_capacity(ticks); ns],
        ..Default::default()
    };
    for k in 0..ticks {
        let t0 = std::time::Instant::now();
        ls.controller_tick();
        tr.tick_ns.push(t0.elapsed().as_nanos() as u64);
        let r = profile[k.min(profile.len() - 1)];
        let mut tip = 0.0;
        for (s, &ax) in axes.iter().enumerate() {
            let y = ls.truth().y[ax];
            tr.y[s].push(y);
            tr.u[s].push(ls.core().demanded()[ax]);
            tr.ff[s].push(ls.core().setpoint().feedforward[ax]);
            tip += y;
        }
        tr.r.push(r);
        tr.error.push(tip - r);
        let tel = ls.telemetry();
        tr.qp
            .push((tel.qp_status, tel.qp_iterations, tel.qp_solve_ns));
    }
    Ok(tr)
}
