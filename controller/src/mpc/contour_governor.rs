//! The time-optimal contour MPC as the daemon's reference governor
//! (chapter 4): every tick it builds the QP of section 4.6 from the
//! observer's state (eq. 4.5) and the nodal points of the previous solution
//! (figure 4.3), solves it under an iteration cap and a deadline, checks the
//! solution, and either follows the new plan or, if the solve failed or was
//! refused, the last feasible plan shifted by one step (`fallback` in the
//! setpoint, `QP_FALLBACK` in the telemetry). It never waits for anything
//! and never commands an unchecked reference.
//!
//! The QP solver is a [`ContourBackend`]: the daemon uses the fixed-size
//! interior-point solver of [`crate::qp`] warm-started by residual
//! regulation; tools can plug in an offline reference solver.
//!
//! # Configuration (`[governor.contour-mpc]`)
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

use nalgebra::{Const, DMatrix, DVectorView, DefaultAllocator, Dim, Dyn, U0};
use serde::Deserialize;
use shared_msgs::MAX_AXES;
use shared_msgs::plant::PlantDescription;

use super::contour::{ContourLimits, ContourQp, ContourQpSpec, ContourWeights};
use super::contour_plan::{ContourPlanner, ObserverNoise, PlanOutput};
use super::prediction::ClosedLoop;
use crate::contour::{ContourError, Spline, file, preset};
use crate::estimator::Estimate;
use crate::governor::{Governor, QpStats, Setpoint};
use crate::qp::{Kkt, Problem, QpAllocator, Settings, Solver, Start, Status};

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

/// `[governor.contour-mpc.solver]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct SolverConfig {
    /// Interior-point iteration cap per tick.
    pub max_iterations: u32,
    /// Time budget per solve, microseconds; 0 = none.
    pub deadline_us: u64,
    /// Largest violation of a normalised constraint row (1 = the bound)
    /// for a solution to be followed.
    pub accept_tolerance: f64,
    /// Start of every solve: `warm` (residual regulation, eq. 4.15),
    /// `cold` or `naive-warm`.
    pub start: StartConfig,
    /// Feasibility and absolute gap tolerance of the solver (relative gap:
    /// ten times this). The rows are normalised by their bounds and the
    /// variables are changes in units of the contour bound, so 1e-5 is a
    /// hundred-thousandth of each bound; CVXOPT's 1e-7 is past what the
    /// reduced (eq. 4.16) system resolves on the full 50-step horizon,
    /// where its dual residual stalls.
    pub tolerance: f64,
    /// Iterative-refinement steps after each Newton-step solve. The
    /// down-sampled QP is small and well scaled: refinement doubles the
    /// solve time (it re-evaluates the whole KKT residual) without changing
    /// the iterates, so the preset uses none.
    pub refine_steps: u32,
}

/// `solver.start`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartConfig {
    /// Residual regulation from the previous solution (eq. 4.15).
    #[default]
    Warm,
    /// CVXOPT's cold start every tick.
    Cold,
    /// The previous solution as it is.
    NaiveWarm,
}

impl SolverConfig {
    /// The solver settings with the KKT method `kkt`.
    pub fn settings(&self, kkt: Kkt) -> Settings {
        Settings {
            max_iter: self.max_iterations,
            deadline_ns: (self.deadline_us > 0).then_some(self.deadline_us * 1000),
            kkt,
            feastol: self.tolerance,
            abstol: self.tolerance,
            reltol: 10.0 * self.tolerance,
            refine_steps: self.refine_steps,
            ..Settings::default()
        }
    }
}

impl StartConfig {
    /// The solver's start.
    pub fn start(self) -> Start {
        match self {
            StartConfig::Warm => Start::Warm,
            StartConfig::Cold => Start::Cold,
            StartConfig::NaiveWarm => Start::NaiveWarm,
        }
    }
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            deadline_us: 500,
            accept_tolerance: 1e-3,
            start: StartConfig::Warm,
            tolerance: 1e-5,
            refine_steps: 0,
        }
    }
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
    /// Solver limits.
    pub solver: SolverConfig,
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
    /// A key holds a value outside its range.
    #[error("`governor.contour-mpc.{key}` = {value}: {allowed}")]
    Invalid {
        /// Key below `governor.contour-mpc`.
        key: String,
        /// The value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The contour could not be built.
    #[error("`governor.contour-mpc` contour: {0}")]
    Contour(#[from] ContourError),
}

fn bad(key: &str, value: impl ToString, allowed: impl ToString) -> ContourMpcError {
    ContourMpcError::Invalid {
        key: key.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

impl ContourMpcConfig {
    /// The contour it names.
    pub fn spline(&self) -> Result<Spline, ContourMpcError> {
        if !self.contour_file.as_os_str().is_empty() {
            return Ok(file::from_csv_file(&self.contour_file)?);
        }
        if !(self.size.is_finite() && self.size > 0.0) {
            return Err(bad("size", self.size, "a length > 0"));
        }
        Ok(preset::by_name(&self.contour, self.size)?)
    }

    /// The QP spec for a plant at period `dt`.
    pub fn spec(
        &self,
        plant: &PlantDescription,
        dt: f64,
    ) -> Result<ContourQpSpec, ContourMpcError> {
        let m = plant.model.m();
        let drive = if self.drive_bound.is_empty() {
            plant.inputs.iter().map(|i| i.limit).collect()
        } else if self.drive_bound.len() == m {
            self.drive_bound.clone()
        } else {
            return Err(bad(
                "drive-bound",
                format!("{:?}", self.drive_bound),
                format!("[] or {m} bounds, one per input of plant {:?}", plant.name),
            ));
        };
        let steps = (self.horizon_s / dt).round();
        if !(self.horizon_s.is_finite() && steps >= 1.0 && steps <= 2000.0) {
            return Err(bad(
                "horizon-s",
                self.horizon_s,
                format!("1 to 2000 periods of {dt} s"),
            ));
        }
        if !(self.f_max.is_finite() && self.f_max >= 0.0) {
            return Err(bad("f-max", self.f_max, "0 (none) or a feed > 0"));
        }
        for (k, v) in [
            ("observer.input-noise", self.observer.input_noise),
            ("observer.position-noise", self.observer.position_noise),
            ("solver.accept-tolerance", self.solver.accept_tolerance),
            ("solver.tolerance", self.solver.tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, v, "a finite number > 0"));
            }
        }
        if !(1..=1000).contains(&self.solver.max_iterations) {
            return Err(bad(
                "solver.max-iterations",
                self.solver.max_iterations,
                "1 to 1000",
            ));
        }
        for (k, v) in [
            ("margin.contour", self.margin.contour),
            ("margin.velocity", self.margin.velocity),
            ("margin.drive", self.margin.drive),
        ] {
            if !(v.is_finite() && (0.0..0.9).contains(&v)) {
                return Err(bad(k, v, "a fraction of the bound, 0 <= margin < 0.9"));
            }
        }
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
        if d.d.abs().max() != 0.0 {
            return Err(bad(
                "(plant)",
                format!("{:?} has D != 0", plant.name),
                "a strictly proper plant (the position must not see this tick's drive)",
            ));
        }
        let lp = ClosedLoop::new((&d.ad, &d.bd, &d.c), feedback);
        let qp = ContourQp::new(spec, &lp, feedback, spline).map_err(|e| match e {
            super::contour::ContourQpError::Invalid {
                key,
                value,
                allowed,
            } => bad(key, value, allowed),
        })?;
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

/// What a backend's solve produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    /// Status code for the telemetry (see the backend; 0 = none).
    pub status: u32,
    /// The solver converged (not just stopped).
    pub solved: bool,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Active inequality rows at the returned point.
    pub active: u32,
    /// Solve time, ns.
    pub solve_ns: u64,
    /// Largest violation of `G z <= h` at the returned point.
    pub violation: f64,
}

/// A QP solver for the contour MPC: owns the problem storage, lets the
/// planner fill it, solves it. Real-time backends allocate in their
/// constructor only.
pub trait ContourBackend: Send {
    /// Short name for reports.
    fn name(&self) -> &'static str;
    /// Write `Q` and the constant rows of `G` (once, after construction).
    fn init(&mut self, planner: &ContourPlanner);
    /// Let the planner correct its observer with `y` and fill this tick's data.
    fn begin(&mut self, planner: &mut ContourPlanner, y: &[f64]);
    /// Solve this tick's problem.
    fn solve(&mut self) -> SolveReport;
    /// The solution of the last solve.
    fn solution(&self) -> &[f64];
    /// Forget the previous solution (the next solve starts cold).
    fn forget(&mut self);
}

/// The contour MPC governor over a QP backend.
#[derive(Debug)]
pub struct ContourMpc<B> {
    planner: ContourPlanner,
    backend: B,
    accept_tolerance: f64,
    p: usize,
    y: [f64; MAX_AXES],
    last: PlanOutput,
    last_report: SolveReport,
}

impl<B: ContourBackend> ContourMpc<B> {
    /// Governor with `planner` solving on `backend`; solutions violating a
    /// normalised row by more than `accept_tolerance` are refused.
    pub fn new(planner: ContourPlanner, mut backend: B, accept_tolerance: f64) -> Self {
        backend.init(&planner);
        let p = planner.outputs();
        Self {
            planner,
            backend,
            accept_tolerance,
            p,
            y: [0.0; MAX_AXES],
            last: PlanOutput::default(),
            last_report: SolveReport::default(),
        }
    }

    /// The planner (QP formulation, plan, counters).
    pub fn planner(&self) -> &ContourPlanner {
        &self.planner
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// Report of the last solve.
    pub fn last_report(&self) -> &SolveReport {
        &self.last_report
    }

    /// What the planner decided last tick.
    pub fn last_output(&self) -> &PlanOutput {
        &self.last
    }
}

impl<B: ContourBackend> Governor for ContourMpc<B> {
    fn name(&self) -> &'static str {
        "contour-mpc"
    }

    fn reset(&mut self, _t_ns: u64, _estimate: &Estimate) {
        self.planner.reset();
        self.backend.forget();
        self.last = PlanOutput::default();
    }

    fn step(&mut self, _tick: u64, _t_ns: u64, estimate: &Estimate, out: &mut Setpoint) {
        let p = self.p;
        self.y[..p].copy_from_slice(&estimate.position[..p]);
        self.backend.begin(&mut self.planner, &self.y[..p]);
        let report = if self.planner.is_done() {
            // Finished: the plan holds the end point; nothing to optimise.
            SolveReport::default()
        } else {
            self.backend.solve()
        };
        let accept = report.status != 0
            && report.violation.is_finite()
            && report.violation <= self.accept_tolerance
            && self.backend.solution().iter().all(|v| v.is_finite());
        self.last = if accept {
            let z = self.backend.solution();
            let view = DVectorView::from_slice(z, z.len());
            self.planner.finish(Some(&view))
        } else {
            self.planner.finish_without_solution()
        };
        self.last_report = report;
        out.position = self.last.reference;
        out.feedforward = [0.0; MAX_AXES];
        out.path_param = self.last.tau;
        out.contour_error = self.last.contour_error;
        out.qp = QpStats {
            status: report.status,
            iterations: report.iterations,
            active: report.active,
            solve_ns: report.solve_ns,
        };
        out.fallback = self.last.fallback && !self.planner.is_done();
        out.done = self.last.done;
    }
}

/// The QP solver of [`crate::qp`] as the contour MPC's backend: the problem
/// and the whole workspace are allocated (boxed) in [`FixedQp::new`]; a
/// solve allocates nothing. `Const` sizes for the shipped preset, `Dyn`
/// otherwise (same code).
#[derive(Debug)]
pub struct FixedQp<N: Dim, M: Dim>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    problem: Box<Problem<N, M, U0>>,
    solver: Box<Solver<N, M, U0>>,
    start: Start,
}

impl<N: Dim, M: Dim> FixedQp<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    /// Solver for `n` variables and `m` rows with `settings`, starting
    /// every solve from `start`.
    pub fn new(
        n: usize,
        m: usize,
        settings: Settings,
        start: Start,
    ) -> Result<Self, crate::qp::SettingsError> {
        Ok(Self {
            problem: Box::new(Problem::zeros(n, m, 0)?),
            solver: Box::new(Solver::new(n, m, 0, settings)?),
            start,
        })
    }

    /// The problem of the last tick.
    pub fn problem(&self) -> &Problem<N, M, U0> {
        &self.problem
    }
}

impl<N: Dim, M: Dim> ContourBackend for FixedQp<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
    Problem<N, M, U0>: Send,
    Solver<N, M, U0>: Send,
{
    fn name(&self) -> &'static str {
        "qp"
    }

    fn init(&mut self, planner: &ContourPlanner) {
        let p = &mut *self.problem;
        planner.qp().fill_constant(&mut p.Q, &mut p.G);
    }

    fn begin(&mut self, planner: &mut ContourPlanner, y: &[f64]) {
        let p = &mut *self.problem;
        planner.begin(y, &mut p.q, &mut p.G, &mut p.h);
    }

    fn solve(&mut self) -> SolveReport {
        let info = self.solver.solve(&self.problem, self.start);
        // A stopped solve (cap, deadline) returns its best iterate; it is
        // followed only if it is feasible, which the violation tells.
        let usable = matches!(
            info.status,
            Status::Solved | Status::MaxIterations | Status::Deadline
        );
        SolveReport {
            status: info.status.code(),
            solved: info.status.is_solved(),
            iterations: info.iterations,
            active: self.solver.active_count(),
            solve_ns: info.solve_ns,
            violation: if usable {
                info.primal_residual
            } else {
                f64::INFINITY
            },
        }
    }

    fn solution(&self) -> &[f64] {
        self.solver.x().as_slice()
    }

    fn forget(&mut self) {
        self.solver.reset();
    }
}

/// A contour MPC governor whatever its backend: the governor plus what
/// tools want to look at.
pub trait ContourGovernor: Governor {
    /// The planner (formulation, plan, counters).
    fn planner(&self) -> &ContourPlanner;
    /// Report of the last solve.
    fn last_report(&self) -> &SolveReport;
    /// Name of the QP backend.
    fn backend_name(&self) -> &'static str;
}

impl<B: ContourBackend> ContourGovernor for ContourMpc<B> {
    fn planner(&self) -> &ContourPlanner {
        &self.planner
    }
    fn last_report(&self) -> &SolveReport {
        &self.last_report
    }
    fn backend_name(&self) -> &'static str {
        self.backend.name()
    }
}

/// Variables and rows of the MAPS preset's QP (horizon 0.05 s at 1 kHz,
/// 5 nodes, 2 dense samples): compiled with fixed sizes.
pub const PRESET_DIMS: (usize, usize) = (13, 78);

/// The contour MPC on the fixed-size solver for `planner`: `Const` sizes
/// when the QP has the preset's dimensions, `Dyn` otherwise.
pub fn with_fixed_qp(
    planner: ContourPlanner,
    cfg: &SolverConfig,
    kkt: Kkt,
) -> Result<Box<dyn ContourGovernor>, crate::qp::SettingsError> {
    let (n, m) = planner.qp().dims();
    let settings = cfg.settings(kkt);
    let start = cfg.start.start();
    let tol = cfg.accept_tolerance;
    Ok(if (n, m) == PRESET_DIMS {
        let b = FixedQp::<Const<{ PRESET_DIMS.0 }>, Const<{ PRESET_DIMS.1 }>>::new(
            n, m, settings, start,
        )?;
        Box::new(ContourMpc::new(planner, b, tol))
    } else {
        let b = FixedQp::<Dyn, Dyn>::new(n, m, settings, start)?;
        Box::new(ContourMpc::new(planner, b, tol))
    })
}

/// Build the daemon's contour MPC from its configuration: plant, feedback
/// `(Ac, Bc, Cc, Dc)` of the loop and period.
pub fn build(
    cfg: &ContourMpcConfig,
    plant: &PlantDescription,
    feedback: (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
    dt: f64,
) -> Result<Box<dyn ContourGovernor>, ContourMpcError> {
    let planner = cfg.planner(plant, feedback, dt)?;
    with_fixed_qp(planner, &cfg.solver, Kkt::Reduced)
        .map_err(|e| bad("solver", e, "valid solver settings"))
}
