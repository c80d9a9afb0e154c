//! The QP backend both MPC governors solve on: one type, [`Fixed`], over the
//! interior-point solver of [`crate::qp`] (section 4.7), generic over the
//! nalgebra sizes, with the warm start of eq. 4.15 and, for receding
//! horizons, the previous solution shifted one step along the horizon
//! ([`Horizon`]). Governors hold it as `Box<dyn QpBackend>` so tools can put
//! an offline reference solver in its place (Clarabel, behind the
//! `reference` feature: `crate::reference`).
//!
//! A governor fills the problem in place every tick through
//! [`QpBackend::data`] (views of the backend's own storage, so the loop
//! copies nothing twice), calls [`QpBackend::solve`] and reads
//! [`QpBackend::solution`]. Whether a solution may be followed is the
//! governor's decision, from the [`SolveReport`].
//!
//! Sizes: a problem whose `(variables, rows)` are in [`COMPILED`] runs on
//! `Const` sizes (the loops' trip counts known to the compiler: the FF-MPC
//! preset measured 1.2x faster than on `Dyn`); any other size runs on `Dyn`
//! with the same code. Add a line to [`COMPILED`] (and to the `dispatch!`
//! list in [`fixed`]) to compile another size.
//!
//! # Configuration (`[solver]` of a governor)
//!
//! ```toml
//! max-iterations = 30       # iteration cap per tick
//! deadline-us = 500         # time budget per solve, us; 0 = none (lockstep always none)
//! tolerance = 1.0e-5        # feasibility and absolute gap (rows normalised by their bounds)
//! relative-gap = 1.0e-4     # relative duality gap; default: the governor's ratio x tolerance
//! refine-steps = 0          # iterative refinement per Newton step
//! start = "warm"            # "warm" (eq. 4.15), "cold", "naive-warm"
//! accept-tolerance = 1e-3   # largest violation of a normalised row for a solution to be used
//! ```
//!
//! The shape is the same for every governor; the defaults are each
//! governor's own ([`SolverDefaults`]).

use std::marker::PhantomData;

use nalgebra::{Const, DMatrixViewMut, DVectorViewMut, DefaultAllocator, Dim, Dyn, OVector, U0};
use serde::Deserialize;

use crate::governor::QpStats;
use crate::qp::{Kkt, Problem, QpAllocator, Settings, SettingsError, Solver, Start, Status};
use crate::validate::{Checked, in_range, positive};

/// What one solve produced, for the governor and the telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    /// Status code ([`Status::code`]; 0 = no QP this tick).
    pub status: u32,
    /// The solver converged (not just stopped).
    pub solved: bool,
    /// Iterations.
    pub iterations: u32,
    /// Inequality rows active at the returned point (0 if unknown).
    pub active: u32,
    /// Wall time of the solve, ns.
    pub solve_ns: u64,
    /// Largest violation of `G z <= h` at the returned point; infinite when
    /// the status gives no usable point.
    pub violation: f64,
}

impl SolveReport {
    /// A report for `status` from the solver's figures.
    pub fn new(
        status: Status,
        iterations: u32,
        active: u32,
        solve_ns: u64,
        violation: f64,
    ) -> Self {
        Self {
            status: status.code(),
            solved: status.is_solved(),
            iterations,
            active,
            solve_ns,
            violation: if status.is_usable() {
                violation
            } else {
                f64::INFINITY
            },
        }
    }
}

impl From<SolveReport> for QpStats {
    fn from(r: SolveReport) -> Self {
        Self {
            status: r.status,
            iterations: r.iterations,
            active: r.active,
            solve_ns: r.solve_ns,
        }
    }
}

/// The problem data of a backend, writable in place:
/// `min 1/2 z'Qz + q'z  s.t.  Gz <= h`.
#[allow(non_snake_case)]
#[derive(Debug)]
pub struct QpView<'a> {
    /// Hessian `Q` (n x n).
    pub Q: DMatrixViewMut<'a, f64>,
    /// Linear term `q` (n).
    pub q: DVectorViewMut<'a, f64>,
    /// Constraint matrix `G` (m x n).
    pub G: DMatrixViewMut<'a, f64>,
    /// Right-hand side `h` (m).
    pub h: DVectorViewMut<'a, f64>,
}

/// A QP solver a governor can solve on. Real-time backends allocate in
/// their constructor only.
pub trait QpBackend: Send + std::fmt::Debug {
    /// Short name for reports.
    fn name(&self) -> &'static str;
    /// `(variables, inequality rows)`.
    fn dims(&self) -> (usize, usize);
    /// The problem storage, to fill in place before [`QpBackend::solve`].
    fn data(&mut self) -> QpView<'_>;
    /// Solve the problem as it is in the storage now.
    fn solve(&mut self) -> SolveReport;
    /// The point the last solve returned.
    fn solution(&self) -> &[f64];
    /// Forget any previous solution (the next solve starts cold).
    fn reset(&mut self);
}

/// How a receding-horizon QP's variables and rows move one step on: the
/// first `plan_blocks` blocks of `n` variables and the first `row_blocks`
/// blocks of `n` inequality rows are time series over the horizon (what was
/// planned for step `j + 1` becomes the guess for step `j`; the last step
/// repeats); everything after them (slacks, their bounds) stays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Horizon {
    /// Steps per block.
    pub n: usize,
    /// Time-series blocks at the start of the variables.
    pub plan_blocks: usize,
    /// Time-series blocks at the start of the rows of `G` (`z`, `s`).
    pub row_blocks: usize,
}

impl Horizon {
    fn shift(n: usize, blocks: usize, v: &mut [f64]) {
        for b in 0..blocks {
            v.copy_within(b * n + 1..(b + 1) * n, b * n);
        }
    }
}

/// This project's interior-point solver ([`crate::qp`]) as a backend: the
/// problem and the whole workspace live in the struct (box it: for `Const`
/// sizes they are inline), `solve()` allocates nothing. Every solve starts
/// from `start`; with a [`Horizon`], a warm start takes the previous
/// solution shifted one step.
#[derive(Debug)]
pub struct Fixed<N: Dim, M: Dim>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    problem: Problem<N, M, U0>,
    solver: Solver<N, M, U0>,
    start: Start,
    horizon: Option<Horizon>,
    have_previous: bool,
    x: OVector<f64, N>,
    y: OVector<f64, U0>,
    z: OVector<f64, M>,
    s: OVector<f64, M>,
}

impl<N: Dim, M: Dim> Fixed<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    /// A backend for `n` variables and `m` rows (they must match `Const`
    /// sizes), the problem all zeros.
    pub fn new(
        n: usize,
        m: usize,
        settings: Settings,
        start: Start,
        horizon: Option<Horizon>,
    ) -> Result<Self, SettingsError> {
        let problem = Problem::<N, M, U0>::zeros(n, m, 0)?;
        let (x, y, z) = (problem.q.clone(), problem.b, problem.h.clone());
        Ok(Self {
            solver: Solver::new(n, m, 0, settings)?,
            start,
            horizon,
            have_previous: false,
            s: z.clone(),
            x,
            y,
            z,
            problem,
        })
    }

    /// The problem as last filled.
    pub fn problem(&self) -> &Problem<N, M, U0> {
        &self.problem
    }

    /// The solver (its figures, iterates).
    pub fn solver(&self) -> &Solver<N, M, U0> {
        &self.solver
    }
}

impl<N: Dim, M: Dim> QpBackend for Fixed<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
    Problem<N, M, U0>: Send,
    Solver<N, M, U0>: Send,
    OVector<f64, N>: Send,
    OVector<f64, M>: Send,
{
    fn name(&self) -> &'static str {
        "qp"
    }

    fn dims(&self) -> (usize, usize) {
        let (n, m, _) = self.problem.dims();
        (n, m)
    }

    fn data(&mut self) -> QpView<'_> {
        let (n, m) = self.dims();
        let p = &mut self.problem;
        QpView {
            Q: DMatrixViewMut::from_slice(p.Q.as_mut_slice(), n, n),
            q: DVectorViewMut::from_slice(p.q.as_mut_slice(), n),
            G: DMatrixViewMut::from_slice(p.G.as_mut_slice(), m, n),
            h: DVectorViewMut::from_slice(p.h.as_mut_slice(), m),
        }
    }

    fn solve(&mut self) -> SolveReport {
        if let (Some(hz), true, Start::Warm) = (self.horizon, self.have_previous, self.start) {
            self.x.copy_from(self.solver.x());
            self.z.copy_from(self.solver.z());
            self.s.copy_from(self.solver.s());
            Horizon::shift(hz.n, hz.plan_blocks, self.x.as_mut_slice());
            Horizon::shift(hz.n, hz.row_blocks, self.z.as_mut_slice());
            Horizon::shift(hz.n, hz.row_blocks, self.s.as_mut_slice());
            self.solver
                .set_warm_start(&self.x, &self.y, &self.z, &self.s);
        }
        let info = self.solver.solve(&self.problem, self.start);
        self.have_previous = info.status.is_usable();
        SolveReport::new(
            info.status,
            info.iterations,
            self.solver.active_count(),
            info.solve_ns,
            info.primal_residual,
        )
    }

    fn solution(&self) -> &[f64] {
        self.solver.x().as_slice()
    }

    fn reset(&mut self) {
        self.solver.reset();
        self.have_previous = false;
    }
}

/// A problem size compiled with `Const` dimensions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CompiledSize {
    /// Variables.
    pub n: usize,
    /// Inequality rows.
    pub m: usize,
    /// Which preset's QP has it.
    pub preset: &'static str,
}

/// The compiled sizes, once: the list [`COMPILED`] and the dispatch in
/// [`fixed`] come from the same lines.
macro_rules! compiled_sizes {
    ($(($N:literal, $M:literal, $what:literal)),* $(,)?) => {
        /// The sizes [`fixed`] runs on `Const` dimensions; every other size
        /// runs on `Dyn`.
        pub const COMPILED: &[CompiledSize] = &[$(CompiledSize { n: $N, m: $M, preset: $what }),*];

        /// [`Fixed`] for an `n x m` problem, boxed: `Const` sizes when
        /// `(n, m)` is in [`COMPILED`], `Dyn` otherwise. A `Const` workspace
        /// passes through the stack once while it is boxed (up to ~0.7 MB:
        /// fine on a main or test thread; the loop thread only receives the
        /// box).
        pub fn fixed(
            n: usize,
            m: usize,
            settings: Settings,
            start: Start,
            horizon: Option<Horizon>,
        ) -> Result<Box<dyn QpBackend>, SettingsError> {
            Ok(match (n, m) {
                $(($N, $M) => Box::new(Fixed::<Const<$N>, Const<$M>>::new(n, m, settings, start, horizon)?),)*
                _ => Box::new(Fixed::<Dyn, Dyn>::new(n, m, settings, start, horizon)?),
            })
        }
    };
}

compiled_sizes!(
    (
        13,
        78,
        "maps contour MPC: 0.05 s horizon at 1 kHz, 5 nodes, 2 dense samples"
    ),
    (
        47,
        287,
        "fts FF-MPC: two stages of n = 20 inputs and 7 slacks; 7 groups of 2n rows and 7 slack bounds"
    ),
);

/// The defaults of a governor's `[solver]` section.
pub trait SolverDefaults {
    /// The values a missing key takes.
    const DEFAULT: SolverValues;
}

/// The values of a `[solver]` section (see [`SolverConfig`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverValues {
    /// Iteration cap per tick.
    pub max_iterations: u32,
    /// Time budget per solve, us; 0 = none.
    pub deadline_us: u64,
    /// Feasibility and absolute gap tolerance.
    pub tolerance: f64,
    /// Relative gap tolerance; `None`: `gap_ratio x tolerance`.
    pub relative_gap: Option<f64>,
    /// Relative gap over tolerance when `relative_gap` is not given.
    pub gap_ratio: f64,
    /// Iterative-refinement steps per Newton step.
    pub refine_steps: u32,
    /// How every solve starts.
    pub start: StartConfig,
    /// Largest violation of a normalised row for a solution to be used.
    pub accept_tolerance: f64,
}

/// `[solver]` of a governor: the same keys everywhere, the defaults `D`'s.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case", bound = "")]
pub struct SolverConfig<D: SolverDefaults> {
    /// Iteration cap per tick.
    pub max_iterations: u32,
    /// Time budget per solve, microseconds; 0 = none. Lockstep runs have
    /// none whatever this says (a deterministic run must not depend on the
    /// wall clock).
    pub deadline_us: u64,
    /// Feasibility and absolute gap tolerance (the rows are normalised by
    /// their bounds, so this is a share of each bound).
    pub tolerance: f64,
    /// Relative duality gap tolerance; absent: the governor's ratio times
    /// `tolerance`.
    pub relative_gap: Option<f64>,
    /// Iterative-refinement steps after each Newton-step solve.
    pub refine_steps: u32,
    /// Start of every solve.
    pub start: StartConfig,
    /// Largest violation of a normalised constraint row (1 = the bound) for
    /// a solution to be followed.
    pub accept_tolerance: f64,
    #[serde(skip)]
    _defaults: PhantomData<D>,
}

impl<D: SolverDefaults> Default for SolverConfig<D> {
    fn default() -> Self {
        let v = D::DEFAULT;
        Self {
            max_iterations: v.max_iterations,
            deadline_us: v.deadline_us,
            tolerance: v.tolerance,
            relative_gap: v.relative_gap,
            refine_steps: v.refine_steps,
            start: v.start,
            accept_tolerance: v.accept_tolerance,
            _defaults: PhantomData,
        }
    }
}

impl<D: SolverDefaults> SolverConfig<D> {
    /// Check the keys (relative to the `[solver]` table).
    pub fn validate(&self) -> Checked {
        in_range("max-iterations", self.max_iterations, 1..=1000)?;
        positive("tolerance", self.tolerance)?;
        if let Some(r) = self.relative_gap {
            positive("relative-gap", r)?;
        }
        in_range("refine-steps", self.refine_steps, 0..=20)?;
        crate::validate::check(
            self.accept_tolerance > 0.0 && !self.accept_tolerance.is_nan(),
            "accept-tolerance",
            self.accept_tolerance,
            "a number > 0 (inf: follow any finite point)",
        )
    }

    /// The solver settings: the time budget only when `deadlines` (real
    /// time).
    pub fn settings(&self, kkt: Kkt, deadlines: bool) -> Settings {
        Settings {
            max_iter: self.max_iterations,
            deadline_ns: (deadlines && self.deadline_us > 0).then_some(self.deadline_us * 1000),
            kkt,
            feastol: self.tolerance,
            abstol: self.tolerance,
            reltol: self
                .relative_gap
                .unwrap_or(D::DEFAULT.gap_ratio * self.tolerance),
            refine_steps: self.refine_steps,
            ..Settings::default()
        }
    }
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

/// The backend a `[solver]` section describes, for an `n x m` problem.
pub fn backend<D: SolverDefaults>(
    cfg: &SolverConfig<D>,
    n: usize,
    m: usize,
    deadlines: bool,
    horizon: Option<Horizon>,
) -> Result<Box<dyn QpBackend>, SettingsError> {
    fixed(
        n,
        m,
        cfg.settings(Kkt::Reduced, deadlines),
        cfg.start.start(),
        horizon,
    )
}
