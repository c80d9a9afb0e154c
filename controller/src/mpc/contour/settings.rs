//! `[governor.contour-mpc]`: the chapter 4 contour MPC's settings, the
//! checks that need no plant ([`ContourMpcConfig::validate`]), and the QP
//! specification and planner they describe for a plant.
//!
//! ```toml
//! [governor.contour-mpc]
//! contour = "diamond"          # preset (see contour::preset), or
//! contour-file = ""            # a CSV of knots (x, y per line); overrides `contour`
//! size = 5.0e-7                # preset scale: the diamond's half diagonal, length unit
//! relative = true              # start the contour where the stage is
//! contour-bound = 1.0e-8       # eps, length unit (table 4.2: 10 nm)
//! velocity-bound = 5.0e-7      # v_max per axis, length unit / s (table 4.2: 0.5 um/s)
//! drive-bound = []             # u_max per input; [] = the plant's input limits
//! f-max = 0.0                  # maximum feed, length unit / s; 0 = bounded by the velocity only
//! horizon-s = 0.05             # prediction horizon (section 4.8: 0.05 s)
//! downsample = 13              # alpha; 13 gives section 4.7's 5 points over 50 steps
//! tighten = true               # inter-sample tightening, eqs. 4.12-4.14
//! axes = [0, 1]                # the plant outputs spanning the contour plane
//! dense-samples = 2            # samples after the present constrained at the full rate
//! [governor.contour-mpc.weights]
//! end = 1.0                    # eq. 4.11
//! smooth = 0.01
//! anchor = 0.01
//! slack-linear = 1000.0
//! slack-quadratic = 100.0
//! [governor.contour-mpc.margin]    # back-off, fraction of each bound
//! contour = 0.0
//! velocity = 0.08
//! drive = 0.0
//! [governor.contour-mpc.observer]
//! input-noise = 0.01           # input unit
//! position-noise = 1.0e-9      # length unit
//! [governor.contour-mpc.solver]
//! max-iterations = 30
//! deadline-us = 500            # per solve; 0 = none
//! accept-tolerance = 1.0e-3    # largest violation of a (normalised) row to follow a plan
//! start = "warm"               # "warm" (eq. 4.15), "cold", "naive-warm"
//! tolerance = 1.0e-5           # feasibility and gap tolerance (rows are normalised)
//! refine-steps = 0             # iterative refinement per Newton step
//! ```

use std::path::PathBuf;

use nalgebra::DMatrix;
use serde::Deserialize;
use shared_msgs::plant::PlantDescription;

use super::plan::{ContourPlanner, ObserverNoise};
use super::qp::{ContourLimits, ContourQp, ContourQpSpec, ContourWeights};
use crate::mpc::backend::{Method, SolverConfig, SolverDefaults, SolverValues, StartConfig};
use crate::mpc::prediction::ClosedLoop;
use crate::path::{ContourError, Spline, file, preset};
use crate::validate::{Checked, Invalid, check, fraction, in_range, positive};

/// `[governor.contour-mpc.weights]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct WeightsConfig {
    /// Eq. 4.11's end-position term.
    pub end: f64,
    /// Reference smoothness.
    pub smooth: f64,
    /// First node to the previous plan.
    pub anchor: f64,
    /// Linear slack penalty.
    pub slack_linear: f64,
    /// Quadratic slack penalty.
    pub slack_quadratic: f64,
}

impl Default for WeightsConfig {
    fn default() -> Self {
        let w = ContourWeights::default();
        Self {
            end: w.end,
            smooth: w.smooth,
            anchor: w.anchor,
            slack_linear: w.slack_linear,
            slack_quadratic: w.slack_quadratic,
        }
    }
}

/// `[governor.contour-mpc.observer]`: noise levels the observer is designed for.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct ObserverConfig {
    /// Input disturbance, input unit.
    pub input_noise: f64,
    /// Position measurement noise, length unit.
    pub position_noise: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            input_noise: 0.01,
            position_noise: 1e-9,
        }
    }
}

/// `[governor.contour-mpc.margin]`: back-off from each bound, as a fraction
/// of it, for what the model does not predict. The QP plans to
/// `bound (1 - margin)`; runs are judged against the bound itself.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct MarginConfig {
    /// Contour error.
    pub contour: f64,
    /// Axis velocity.
    pub velocity: f64,
    /// Drive.
    pub drive: f64,
}

impl Default for MarginConfig {
    fn default() -> Self {
        // Velocity: with a derivative gain of 1e7 V/m per tick (the MAPS
        // PID), every 0.31 nm count the estimate moves kicks the drive by
        // 3 mV, which moves the stage by up to 5 % of 0.5 um/s within the
        // tick; the model cannot predict quantisation.
        Self {
            contour: 0.0,
            velocity: 0.08,
            drive: 0.0,
        }
    }
}

/// The defaults of `[governor.contour-mpc.solver]`. The rows are
/// normalised by their bounds and the variables are changes in units of the
/// contour bound, so a tolerance of 1e-5 is a hundred-thousandth of each
/// bound; CVXOPT's 1e-7 is past what the reduced (eq. 4.16) system resolves
/// on the full 50-step horizon, where its dual residual stalls. The
/// down-sampled QP is small and well scaled: iterative refinement doubles
/// the solve time (it re-evaluates the whole KKT residual) without changing
/// the iterates, so none by default. A solve that stops early (cap,
/// deadline) is followed only if its point violates no normalised row by
/// more than 1e-3; otherwise the governor follows its last plan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ContourSolver;

impl SolverDefaults for ContourSolver {
    const DEFAULT: SolverValues = SolverValues {
        method: Method::Auto,
        max_changes: 200,
        max_iterations: 30,
        deadline_us: 500,
        tolerance: 1e-5,
        relative_gap: None,
        gap_ratio: 10.0,
        refine_steps: 0,
        start: StartConfig::Warm,
        accept_tolerance: 1e-3,
    };
}

/// `[governor.contour-mpc]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct ContourMpcConfig {
    /// Preset contour name.
    pub contour: String,
    /// CSV of knots; overrides `contour` when not empty.
    pub contour_file: PathBuf,
    /// Preset scale (the diamond's half diagonal), length unit.
    pub size: f64,
    /// Start the contour where the stage is.
    pub relative: bool,
    /// Contour error bound, length unit.
    pub contour_bound: f64,
    /// Axis velocity bound, length unit / s.
    pub velocity_bound: f64,
    /// Drive bound per input; empty: the plant's input limits.
    pub drive_bound: Vec<f64>,
    /// Maximum feed, length unit / s; 0: bounded by the velocity only.
    pub f_max: f64,
    /// Prediction horizon, s.
    pub horizon_s: f64,
    /// Down-sampling ratio alpha.
    pub downsample: usize,
    /// Inter-sample tightening (eqs. 4.12-4.14).
    pub tighten: bool,
    /// Plant outputs spanning the contour plane.
    pub axes: [usize; 2],
    /// Samples after the present constrained at the full rate before the
    /// down-sampled nodes take over.
    pub dense_samples: usize,
    /// Objective weights.
    pub weights: WeightsConfig,
    /// Back-off from the bounds.
    pub margin: MarginConfig,
    /// Observer design.
    pub observer: ObserverConfig,
    /// Solver limits (`[governor.contour-mpc.solver]`).
    pub solver: SolverConfig<ContourSolver>,
}

impl Default for ContourMpcConfig {
    fn default() -> Self {
        Self {
            contour: "diamond".into(),
            contour_file: PathBuf::new(),
            size: 5e-7,
            relative: true,
            contour_bound: 1e-8,
            velocity_bound: 5e-7,
            drive_bound: Vec::new(),
            f_max: 0.0,
            horizon_s: 0.05,
            downsample: 13,
            tighten: true,
            axes: [0, 1],
            dense_samples: 2,
            weights: WeightsConfig::default(),
            margin: MarginConfig::default(),
            observer: ObserverConfig::default(),
            solver: SolverConfig::default(),
        }
    }
}

/// A contour MPC configuration cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContourMpcError {
    /// A key (relative to `[governor.contour-mpc]`) holds a value outside
    /// its range.
    #[error("{}", .0.clone().under("governor.contour-mpc"))]
    Invalid(#[from] Invalid),
    /// The contour could not be built.
    #[error("`governor.contour-mpc` contour: {0}")]
    Contour(#[from] ContourError),
}

impl ContourMpcConfig {
    /// Every check that needs no plant (keys relative to
    /// `[governor.contour-mpc]`).
    pub fn validate(&self) -> Checked {
        if self.contour_file.as_os_str().is_empty() {
            check(
                self.size.is_finite() && self.size > 0.0,
                "size",
                self.size,
                "a length > 0",
            )?;
        }
        positive("contour-bound", self.contour_bound)?;
        positive("velocity-bound", self.velocity_bound)?;
        for (i, u) in self.drive_bound.iter().enumerate() {
            positive(&format!("drive-bound[{i}]"), *u)?;
        }
        check(
            self.f_max.is_finite() && self.f_max >= 0.0,
            "f-max",
            self.f_max,
            "0 (none) or a feed > 0",
        )?;
        positive("horizon-s", self.horizon_s)?;
        in_range("downsample", self.downsample, 1..=1000)?;
        check(
            self.axes[0] != self.axes[1],
            "axes",
            format!("{:?}", self.axes),
            "two different plant outputs",
        )?;
        positive("observer.input-noise", self.observer.input_noise)?;
        positive("observer.position-noise", self.observer.position_noise)?;
        for (k, v) in [
            ("margin.contour", self.margin.contour),
            ("margin.velocity", self.margin.velocity),
            ("margin.drive", self.margin.drive),
        ] {
            fraction(k, v, 0.0, 0.9, "a fraction of the bound")?;
        }
        self.solver.validate().map_err(|e| e.under("solver"))
    }

    /// The contour it names.
    pub fn spline(&self) -> Result<Spline, ContourMpcError> {
        if !self.contour_file.as_os_str().is_empty() {
            return Ok(file::from_csv_file(&self.contour_file)?);
        }
        self.validate()?;
        Ok(preset::by_name(&self.contour, self.size)?)
    }

    /// The QP spec for a plant at period `dt`.
    pub fn spec(
        &self,
        plant: &PlantDescription,
        dt: f64,
    ) -> Result<ContourQpSpec, ContourMpcError> {
        self.validate()?;
        let m = plant.model.m();
        let drive = if self.drive_bound.is_empty() {
            plant.inputs.iter().map(|i| i.limit).collect()
        } else if self.drive_bound.len() == m {
            self.drive_bound.clone()
        } else {
            return Err(Invalid::new(
                "drive-bound",
                format!("{:?}", self.drive_bound),
                format!("[] or {m} bounds, one per input of plant {:?}", plant.name),
            )
            .into());
        };
        let steps = (self.horizon_s / dt).round();
        check(
            (1.0..=2000.0).contains(&steps),
            "horizon-s",
            self.horizon_s,
            &format!("1 to 2000 periods of {dt} s"),
        )?;
        let w = self.weights;
        let m = self.margin;
        Ok(ContourQpSpec {
            dt,
            horizon_steps: steps as usize,
            alpha: self.downsample,
            limits: ContourLimits {
                contour: self.contour_bound * (1.0 - m.contour),
                velocity: self.velocity_bound * (1.0 - m.velocity),
                drive: drive.iter().map(|u| u * (1.0 - m.drive)).collect(),
            },
            weights: ContourWeights {
                end: w.end,
                smooth: w.smooth,
                anchor: w.anchor,
                slack_linear: w.slack_linear,
                slack_quadratic: w.slack_quadratic,
            },
            tighten: self.tighten,
            axes: self.axes,
            dense_samples: self.dense_samples,
        })
    }

    /// The maximum feed, if any.
    pub fn f_max(&self) -> Option<f64> {
        (self.f_max > 0.0).then_some(self.f_max)
    }

    /// Build the planner for `plant` under `feedback` `(Ac, Bc, Cc, Dc)` at
    /// period `dt`.
    pub fn planner(
        &self,
        plant: &PlantDescription,
        feedback: (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        dt: f64,
    ) -> Result<ContourPlanner, ContourMpcError> {
        self.planner_for(&self.spline()?, plant, feedback, dt)
    }

    /// [`ContourMpcConfig::planner`] for a given contour (instead of the
    /// one the configuration names).
    pub fn planner_for(
        &self,
        spline: &Spline,
        plant: &PlantDescription,
        feedback: (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        dt: f64,
    ) -> Result<ContourPlanner, ContourMpcError> {
        let spec = self.spec(plant, dt)?;
        let d = plant.model.zoh(dt);
        check(
            d.d.abs().max() == 0.0,
            "(plant)",
            format!("{:?} has D != 0", plant.name),
            "a strictly proper plant (the position must not see this tick's drive)",
        )?;
        let lp = ClosedLoop::new((&d.ad, &d.bd, &d.c), feedback);
        let qp = ContourQp::new(spec, &lp, feedback, spline)?;
        let noise = ObserverNoise {
            input: self.observer.input_noise,
            position: self.observer.position_noise,
        };
        Ok(ContourPlanner::new(
            qp,
            (&d.ad, &d.bd, &d.c),
            feedback,
            noise,
            self.f_max(),
            self.relative,
        ))
    }
}
