//! Fixed-size, warm-started primal-dual interior-point QP solver
//! (dissertation section 4.7).
//!
//! Solves
//!
//! ```text
//! minimize    1/2 x'Qx + q'x + r
//! subject to  G x <= h     (m rows)
//!             A x  = b     (p rows)
//! ```
//!
//! with `Q` symmetric positive semidefinite (singular is fine) by a
//! Mehrotra predictor-corrector interior-point method of the CVXOPT
//! `coneqp` family. One implementation, generic over nalgebra dimensions:
//! `Const<N>` sizes in the 1 kHz loop, `Dyn` in tools and tests.
//!
//! # API (stable: the MPC governors code against it)
//!
//! * [`Settings`] (`Default`, [`Settings::validate`]): `max_iter`,
//!   `feastol`, `abstol`, `reltol` (CVXOPT's 1e-7, 1e-7, 1e-6), `kkt`
//!   ([`Kkt::Full`] or [`Kkt::Reduced`]), `deadline_ns`, `static_reg`,
//!   `refine_steps`, `step_fraction`, `infeasibility_tol`.
//! * [`Problem<N, M, P>`]: public fields `Q, q, G, h, A, b` (and the
//!   constant `r`, default 0); overwrite them
//!   in place each tick. [`Problem::zeros`] builds one.
//! * [`Solver<N, M, P>`]: [`Solver::new`]`(n, m, p, settings)` allocates the
//!   workspace; [`Solver::solve`]`(&problem, start) -> Info` with
//!   [`Start::Cold`], [`Start::Warm`] (residual regulation, eq. 4.15, from
//!   the solver's own previous solution) or [`Start::NaiveWarm`]; then
//!   [`Solver::x`], [`Solver::z`], [`Solver::s`], [`Solver::y`].
//! * [`Info`] `{ status, iterations, primal_residual, dual_residual, gap,
//!   objective, solve_ns }` and [`Status`] `{ Solved, MaxIterations,
//!   Deadline, PrimalInfeasible, DualInfeasible, NumericalError,
//!   InvalidInput }` with a stable [`Status::code`] (0 = no QP).
//! * Aliases: [`DynProblem`], [`DynSolver`] (heap sizes) and
//!   [`ConstProblem<N, M, P>`](ConstProblem), [`ConstSolver<N, M, P>`](ConstSolver)
//!   (compile-time sizes).
//! * [`active_set`]: a dual active-set backend (DAQP) on the same
//!   `Problem`, `Start`, `Info` and `Status`, warm-started from a working set.
//! * [`problem_file`]: the JSON exchange format of `shared/qp-problems`.
//!
//! # Memory
//!
//! Everything is sized in `new()`; `solve()` never allocates (a test proves
//! it with the counting allocator). For `Const` sizes the reduced-method
//! workspace is inline in the `Solver` (about `8 (3 n^2 + 3 m n + ...)`
//! bytes: ~100 KB for 50 x 100), so build large solvers at start-up and
//! keep them boxed, not on a real-time thread's stack:
//!
//! ```
//! use controller::qp::{ConstSolver, Settings};
//! let solver: Box<ConstSolver<50, 100, 0>> =
//!     Box::new(ConstSolver::new(50, 100, 0, Settings::default()).unwrap());
//! # let _ = solver;
//! ```
//!
//! The [`Kkt::Full`] matrix (`(n + p + 2m)^2` doubles) is always on the
//! heap, allocated in `new()` (nalgebra cannot name `N + P + 2M` for
//! `Const` sizes past 127).
//!
//! # Example
//!
//! ```
//! use controller::qp::{DynProblem, DynSolver, Settings, Start, Status};
//! // minimize (x0 - 1)^2 + (x1 - 2)^2  s.t.  x0 + x1 <= 1
//! let mut qp = DynProblem::zeros(2, 1, 0).unwrap();
//! qp.Q[(0, 0)] = 2.0;
//! qp.Q[(1, 1)] = 2.0;
//! qp.q[0] = -2.0;
//! qp.q[1] = -4.0;
//! qp.G[(0, 0)] = 1.0;
//! qp.G[(0, 1)] = 1.0;
//! qp.h[0] = 1.0;
//! let mut solver = DynSolver::new(2, 1, 0, Settings::default()).unwrap();
//! let info = solver.solve(&qp, Start::Cold);
//! assert_eq!(info.status, Status::Solved);
//! assert!((solver.x()[0] - 0.0).abs() < 1e-6 && (solver.x()[1] - 1.0).abs() < 1e-6);
//! ```

// `!(a < b)` is deliberate throughout: it is true for NaN, which must
// count as failure.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod active_set;
mod convexity;
mod kkt;
mod linalg;
mod problem;
pub mod problem_file;
mod settings;
mod solver;
mod start;
mod status;
mod structure;

pub use problem::{DimensionError, Problem};
pub use settings::{Kkt, Settings, SettingsError};
pub use solver::Solver;
pub use start::Start;
pub use status::{Info, Status};

use nalgebra::allocator::Allocator;
use nalgebra::{Const, Dim, Dyn};

/// The allocator bounds a QP of dimensions `(N, M, P)` needs, in one name.
/// Implemented for nalgebra's `DefaultAllocator` for every `Const`/`Dyn` mix.
pub trait QpAllocator<N: Dim, M: Dim, P: Dim>:
    Allocator<N, N>
    + Allocator<M, N>
    + Allocator<P, N>
    + Allocator<N, P>
    + Allocator<P, P>
    + Allocator<N>
    + Allocator<M>
    + Allocator<P>
{
}

impl<N: Dim, M: Dim, P: Dim, T> QpAllocator<N, M, P> for T where
    T: Allocator<N, N>
        + Allocator<M, N>
        + Allocator<P, N>
        + Allocator<N, P>
        + Allocator<P, P>
        + Allocator<N>
        + Allocator<M>
        + Allocator<P>
{
}

/// A QP with sizes known at run time.
pub type DynProblem = Problem<Dyn, Dyn, Dyn>;
/// A solver with sizes known at run time.
pub type DynSolver = Solver<Dyn, Dyn, Dyn>;
/// A QP with `N` variables, `M` inequalities, `P` equalities fixed at compile time.
pub type ConstProblem<const N: usize, const M: usize, const P: usize> =
    Problem<Const<N>, Const<M>, Const<P>>;
/// A solver with sizes fixed at compile time (zero allocation in `solve()`).
pub type ConstSolver<const N: usize, const M: usize, const P: usize> =
    Solver<Const<N>, Const<M>, Const<P>>;
