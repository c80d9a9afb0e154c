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
//! Two methods, chosen by `solver.method` ([`Method`]): the interior point
//! ([`Fixed`]) and the dual active set of [`crate::qp::active_set`]
//! ([`ActiveSet`]: warm-started from the last tick's working set, shifted
//! one step along a [`Horizon`], with factors computed once when `Q` and
//! `G` are constant; a solve that hits its cap on working-set changes is
//! finished by the interior point in the same tick).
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
//! method = "auto"           # "ipm", "active-set", or "auto" (the default; see Method::resolve)
//! max-iterations = 30       # iteration cap per tick (interior point)
//! max-changes = 200         # working-set changes per tick (active set), then the interior point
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
use crate::qp::active_set::{self, ActiveSetSolver, Combinations, Shift};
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
    /// Rows of `G` the backend takes as combinations of constant rows
    /// (see [`QpBackend::set_combinations`]), to be written along with `G`
    /// (`None`: it reads `G` alone).
    pub combinations: Option<&'a mut Combinations>,
}

#[allow(non_snake_case)]
impl<'a> QpView<'a> {
    /// Views of `(Q, q, G, h)` held in any nalgebra storage
    /// (`n = q.len()`, `m = h.len()`).
    pub fn of<SQ, Sq, SG, Sh, N: Dim, M: Dim>(
        Q: &'a mut nalgebra::Matrix<f64, N, N, SQ>,
        q: &'a mut nalgebra::Matrix<f64, N, nalgebra::U1, Sq>,
        G: &'a mut nalgebra::Matrix<f64, M, N, SG>,
        h: &'a mut nalgebra::Matrix<f64, M, nalgebra::U1, Sh>,
    ) -> Self
    where
        SQ: nalgebra::RawStorageMut<f64, N, N> + nalgebra::IsContiguous,
        Sq: nalgebra::RawStorageMut<f64, N> + nalgebra::IsContiguous,
        SG: nalgebra::RawStorageMut<f64, M, N> + nalgebra::IsContiguous,
        Sh: nalgebra::RawStorageMut<f64, M> + nalgebra::IsContiguous,
    {
        let (n, m) = (q.len(), h.len());
        Self {
            Q: DMatrixViewMut::from_slice(Q.as_mut_slice(), n, n),
            q: DVectorViewMut::from_slice(q.as_mut_slice(), n),
            G: DMatrixViewMut::from_slice(G.as_mut_slice(), m, n),
            h: DVectorViewMut::from_slice(h.as_mut_slice(), m),
            combinations: None,
        }
    }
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
    /// Take the rows `c.rows()` of `G` as combinations of constant rows
    /// from now on, with the promises of [`Combinations`]; the governor
    /// then writes their terms into [`QpView::combinations`] along with
    /// `G` every tick, and `Q` and the other rows of `G` stay as they are
    /// for the backend's life (so [`QpBackend::reset`] may keep what it
    /// built from them). `Ok(false)`: this backend reads `G` alone (the
    /// default), and the view has no combinations. At set-up only.
    fn set_combinations(&mut self, c: Combinations) -> Result<bool, SettingsError> {
        let _ = c;
        Ok(false)
    }
}

/// How a receding-horizon QP's variables and rows move one step on: what
/// was planned (or active, or the multiplier) for stage `k + 1` becomes the
/// guess for stage `k`, each series' last stage repeats, and everything in
/// no series (slacks, their bounds) stays. Both backends shift their warm
/// start with it: the interior point its `x`, `z`, `s`, the active set its
/// working set and multipliers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Horizon {
    /// Time series among the variables.
    pub plan: Shift,
    /// Time series among the rows of `G`.
    pub rows: Shift,
}

impl Horizon {
    /// Blocks of `n` stages, one entry per stage: the first `plan_blocks`
    /// blocks of the variables and the first `row_blocks` blocks of the
    /// rows.
    pub fn blocks(n: usize, plan_blocks: usize, row_blocks: usize) -> Self {
        Self {
            plan: Shift::blocks(plan_blocks, n),
            rows: Shift::blocks(row_blocks, n),
        }
    }

    /// Does it fit `n` variables and `m` rows?
    fn check(&self, n: usize, m: usize) -> Result<(), SettingsError> {
        for (what, shift, size) in [("variables", &self.plan, n), ("rows", &self.rows, m)] {
            shift.check(size).map_err(|e| {
                SettingsError::OutOfRange(crate::validate::Invalid::new(
                    "horizon",
                    format!("series over {} {what}", shift.rows()),
                    e.to_string(),
                ))
            })?;
        }
        Ok(())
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
    // Boxed one by one (see `boxed_part`): for `Const` sizes each is up to
    // ~0.5 MB, and a struct holding both inline passed through a 2 MB test
    // thread's stack more than once while it was built and boxed.
    problem: Box<Problem<N, M, U0>>,
    solver: Box<Solver<N, M, U0>>,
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
        if let Some(hz) = &horizon {
            hz.check(n, m)?;
        }
        let problem = boxed_part(|| Problem::<N, M, U0>::zeros(n, m, 0).map_err(Into::into))?;
        let (x, y, z) = (problem.q.clone(), problem.b, problem.h.clone());
        Ok(Self {
            solver: boxed_part(|| Solver::new(n, m, 0, settings))?,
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
        view(&mut self.problem)
    }

    fn solve(&mut self) -> SolveReport {
        if let (Some(hz), true, Start::Warm) = (self.horizon, self.have_previous, self.start) {
            self.x.copy_from(self.solver.x());
            self.z.copy_from(self.solver.z());
            self.s.copy_from(self.solver.s());
            hz.plan.apply(self.x.as_mut_slice());
            hz.rows.apply(self.z.as_mut_slice());
            hz.rows.apply(self.s.as_mut_slice());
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

/// Views of `p`'s storage.
fn view<N: Dim, M: Dim>(p: &mut Problem<N, M, U0>) -> QpView<'_>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    QpView::of(&mut p.Q, &mut p.q, &mut p.G, &mut p.h)
}

/// The dual active-set solver ([`crate::qp::active_set`]) as a backend,
/// with the interior point as its fallback. Every solve starts from the
/// previous working set (with a [`Horizon`]: shifted one step; `Cold`:
/// from the unconstrained optimum). A solve that ends at its cap on
/// working-set changes (or in a numerical failure) is solved again by the
/// interior point, warm from its own last point, in the same tick: the
/// report is then the interior point's, and [`ActiveSet::fallbacks`] counts
/// it. A deadline is not retried (the time is spent). Allocates nothing
/// after `new()`.
#[derive(Debug)]
pub struct ActiveSet<N: Dim, M: Dim>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    // Boxed one by one, so that `Const` sizes pass through the stack one
    // workspace at a time while they are built.
    problem: Box<Problem<N, M, U0>>,
    solver: Box<ActiveSetSolver<N, M, U0>>,
    fallback: Box<Solver<N, M, U0>>,
    start: Start,
    shift: Option<Shift>,
    have_previous: bool,
    used_fallback: bool,
    fallbacks: u64,
    /// Combinations are installed: `Q` and the other rows of `G` are
    /// constant for the backend's life, so a reset keeps the factors.
    keep_factors: bool,
}

impl<N: Dim, M: Dim> ActiveSet<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
{
    /// A backend for `n` variables and `m` rows: the active set with
    /// `settings`, the interior point with `fallback`.
    pub fn new(
        n: usize,
        m: usize,
        settings: active_set::Settings,
        fallback: Settings,
        start: Start,
        horizon: Option<Horizon>,
    ) -> Result<Self, SettingsError> {
        Ok(Self {
            problem: boxed_part(|| Problem::<N, M, U0>::zeros(n, m, 0).map_err(Into::into))?,
            solver: boxed_part(|| ActiveSetSolver::new(n, m, 0, settings))?,
            fallback: boxed_part(|| Solver::new(n, m, 0, fallback))?,
            start,
            shift: match horizon {
                Some(hz) => {
                    hz.check(n, m)?;
                    Some(hz.rows)
                }
                None => None,
            },
            have_previous: false,
            used_fallback: false,
            fallbacks: 0,
            keep_factors: false,
        })
    }

    /// Solves finished by the interior point.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }
}

impl<N: Dim, M: Dim> QpBackend for ActiveSet<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0>,
    Problem<N, M, U0>: Send,
    Solver<N, M, U0>: Send,
    ActiveSetSolver<N, M, U0>: Send,
{
    fn name(&self) -> &'static str {
        "active-set"
    }

    fn dims(&self) -> (usize, usize) {
        let (n, m, _) = self.problem.dims();
        (n, m)
    }

    fn data(&mut self) -> QpView<'_> {
        QpView {
            combinations: self.solver.combinations_mut(),
            ..view(&mut self.problem)
        }
    }

    fn set_combinations(&mut self, c: Combinations) -> Result<bool, SettingsError> {
        self.solver.set_combinations(c)?;
        self.keep_factors = true;
        Ok(true)
    }

    fn solve(&mut self) -> SolveReport {
        if let (Some(shift), true, Start::Warm) = (&self.shift, self.have_previous, self.start) {
            // The shifted set is a guess: if it does not fit, the solve
            // starts from the previous set as it is.
            let _ = self.solver.shift_working_set(shift);
        }
        let info = self.solver.solve(&self.problem, self.start);
        self.used_fallback = matches!(info.status, Status::MaxIterations | Status::NumericalError);
        let (info, active) = if self.used_fallback {
            self.fallbacks += 1;
            let f = self.fallback.solve(&self.problem, Start::Warm);
            (f, self.fallback.active_count())
        } else {
            (info, self.solver.working_set().count() as u32)
        };
        self.have_previous = info.status.is_usable();
        SolveReport::new(
            info.status,
            info.iterations,
            active,
            info.solve_ns,
            info.primal_residual,
        )
    }

    fn solution(&self) -> &[f64] {
        if self.used_fallback {
            self.fallback.x().as_slice()
        } else {
            self.solver.x().as_slice()
        }
    }

    fn reset(&mut self) {
        if self.keep_factors {
            self.solver.forget_start();
        } else {
            self.solver.reset();
        }
        self.fallback.reset();
        self.have_previous = false;
        self.used_fallback = false;
    }
}

/// `make()` boxed, in a frame of its own: a `Const` workspace (up to
/// ~0.7 MB) then passes through the stack alone, not next to the
/// temporaries of every other size and method a caller could have built
/// (the dispatch below inlined into one frame overflowed a 2 MB test
/// thread).
#[inline(never)]
fn boxed<B: QpBackend + 'static>(
    make: impl FnOnce() -> Result<B, SettingsError>,
) -> Result<Box<dyn QpBackend>, SettingsError> {
    Ok(Box::new(make()?))
}

/// `make()` boxed in a frame of its own (see [`boxed`]).
#[inline(never)]
fn boxed_part<T>(make: impl FnOnce() -> Result<T, SettingsError>) -> Result<Box<T>, SettingsError> {
    Ok(Box::new(make()?))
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
            match (n, m) {
                $(($N, $M) => boxed(|| Fixed::<Const<$N>, Const<$M>>::new(n, m, settings, start, horizon)),)*
                _ => boxed(|| Fixed::<Dyn, Dyn>::new(n, m, settings, start, horizon)),
            }
        }

        /// [`ActiveSet`] for an `n x m` problem, boxed, on the sizes
        /// [`fixed`] would use.
        pub fn active_set(
            n: usize,
            m: usize,
            settings: active_set::Settings,
            fallback: Settings,
            start: Start,
            horizon: Option<Horizon>,
        ) -> Result<Box<dyn QpBackend>, SettingsError> {
            match (n, m) {
                $(($N, $M) => boxed(|| ActiveSet::<Const<$N>, Const<$M>>::new(n, m, settings, fallback, start, horizon)),)*
                _ => boxed(|| ActiveSet::<Dyn, Dyn>::new(n, m, settings, fallback, start, horizon)),
            }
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
    /// Which method solves.
    pub method: Method,
    /// Cap on the active set's working-set changes per tick.
    pub max_changes: u32,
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
    /// Which method solves (`ipm`, `active-set`, `auto`).
    pub method: Method,
    /// Cap on the active set's working-set changes (additions and removals)
    /// per tick; a solve that reaches it is finished by the interior point.
    pub max_changes: u32,
    /// Iteration cap per tick (interior point).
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
            method: v.method,
            max_changes: v.max_changes,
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
        in_range("max-changes", self.max_changes, 1..=100_000)?;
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

impl<D: SolverDefaults> SolverConfig<D> {
    /// The active set's settings: its own tolerances (DAQP's), the cap
    /// `max-changes`, the same time budget.
    pub fn active_set_settings(
        &self,
        deadlines: bool,
        constant_matrices: bool,
    ) -> active_set::Settings {
        active_set::Settings {
            max_iter: self.max_changes,
            deadline_ns: (deadlines && self.deadline_us > 0).then_some(self.deadline_us * 1000),
            constant_matrices,
            ..active_set::Settings::default()
        }
    }
}

/// `solver.method`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The interior point of section 4.7 ([`Fixed`]).
    Ipm,
    /// The dual active set ([`ActiveSet`]), the interior point as fallback.
    ActiveSet,
    /// Chosen per problem by [`Method::resolve`]: the default of both
    /// governors (`docs/solver.md` has the figures behind the rule).
    #[default]
    Auto,
}

impl Method {
    /// The method `auto` stands for: the active set, for every shape.
    /// Measured on the presets (`docs/solver.md`): the FF-MPC (constant
    /// `Q`, `G`: factors once) 18 us against the interior point's 330 us
    /// median; the contour MPC, whose feed and contour rows of `G` turn
    /// every tick (only those rows of `M` are solved again), in the 1 kHz
    /// loop on the `maps` preset tick compute p50 / p99 / p99.9 24 / 77 /
    /// 94 us against 25 / 129 / 160 us, the same cycle (4.523 s against
    /// 4.515 s), 0 fallbacks on both.
    pub fn resolve(self) -> Method {
        match self {
            Method::Auto => Method::ActiveSet,
            m => m,
        }
    }
}

/// What a governor knows of its QPs beyond their size.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Shape {
    /// The receding-horizon layout, for warm starts shifted one step.
    pub horizon: Option<Horizon>,
    /// `Q` and `G` never change after the first solve (FF-MPC).
    pub constant_matrices: bool,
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

/// The backend a `[solver]` section describes, for an `n x m` problem of
/// `shape`; time budgets only with `deadlines` (real time).
pub fn backend<D: SolverDefaults>(
    cfg: &SolverConfig<D>,
    n: usize,
    m: usize,
    deadlines: bool,
    shape: Shape,
) -> Result<Box<dyn QpBackend>, SettingsError> {
    let ipm = cfg.settings(Kkt::Reduced, deadlines);
    let start = cfg.start.start();
    match cfg.method.resolve() {
        // The working set is shifted only where the factors change every
        // tick anyway: with `Q` and `G` constant the unshifted set keeps
        // its `L D L'` from the last tick (no refactor), and on the `fts`
        // piston profile it also needed fewer changes (mean 0.29 against
        // 0.63 shifted; p99.9 of the solve 67 against 168 us: a shift
        // moves a working set of 20-30 rows on the profile's hard ticks,
        // and unwinding it took 56-76 changes where the unshifted set took
        // 13-19). `docs/solver.md` has the figures.
        Method::ActiveSet => active_set(
            n,
            m,
            cfg.active_set_settings(deadlines, shape.constant_matrices),
            ipm,
            start,
            shape.horizon.filter(|_| !shape.constant_matrices),
        ),
        _ => fixed(n, m, ipm, start, shape.horizon),
    }
}
