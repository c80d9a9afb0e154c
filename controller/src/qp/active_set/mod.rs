//! Dual active-set QP backend, beside the interior-point solver: the same
//! [`Problem`](crate::qp::Problem), [`Start`](crate::qp::Start),
//! [`Info`](crate::qp::Info) and [`Status`](crate::qp::Status), the same
//! fixed-size design (everything sized in `new()`, nothing allocated in
//! `solve()`, one implementation generic over `Const` and `Dyn`), for the
//! small dense receding-horizon QPs where a warm-started active-set method
//! needs a handful of cheap iterations per tick and an interior point
//! cannot start on the boundary.
//!
//! # Algorithm and why
//!
//! DAQP (Arnstrom, Bemporad, Axehill, IEEE TAC 2022): with `Q + rho I =
//! L L'` the QP becomes the least-distance problem `min 1/2 |u|^2 s.t.
//! M u <= d` (`factors.rs`), solved by a dual active-set method that starts
//! at the unconstrained optimum (always dual feasible: no phase one), adds
//! the most violated constraint, and removes a constraint whose multiplier
//! would turn negative, keeping `M_W M_W' = L D L'` of the working set up
//! to date by row appends and rank-one downdates (`ldl.rs`). Chosen over
//!
//! * Goldfarb-Idnani (quadprog): the same dual method, but it updates a
//!   QR factor of `L^-1 G_W'` with `O(n^2)` Givens rotations per change;
//!   DAQP's factor is `|W| x |W|`, `O(|W|^2)` per change after an
//!   `O(n |W|)` Gram row, which is less when few constraints are active,
//!   as in MPC.
//! * the parametric online active set (qpOASES): it warm-starts along a
//!   homotopy in the data, which needs a primal-dual feasible start and
//!   a factor of the reduced Hessian `Z'QZ` (`O(n^2)` per change); the dual
//!   method takes any working set with nonnegative multipliers as a start,
//!   so the previous tick's (or a shifted) set is used as it is.
//!
//! `L` and `M` depend only on `Q`, `G`, `A`: with those constant (FF-MPC)
//! they are computed once and a solve costs `O(n^2 + m n)` plus its
//! iterations (see `factors.rs` for how a change is detected).
//!
//! # Equalities, degeneracy, cycling, infeasibility
//!
//! * Equality rows enter the working set first and never leave (their
//!   multipliers are free); an equality row dependent on earlier ones is
//!   *redundant*: left out, and if its residual does not vanish at the
//!   optimum the equalities are inconsistent (`PrimalInfeasible`).
//! * A zero row of `G` never binds, or is infeasible on its own
//!   (`h_i < 0`); a zero row of `A` likewise with `b_e != 0`.
//! * A constraint whose row of `M` is linearly dependent on the working
//!   set (duplicated rows, redundant active constraints, more than `n`
//!   candidates) is not factored: the dual step moves along the null
//!   direction of `M_W'` until a multiplier reaches zero, which leaves the
//!   working set (DAQP section 4.2). If none can, the null direction is a
//!   Farkas certificate: `PrimalInfeasible`, with `z`, `y` holding it.
//! * Ties in every ratio test and in the choice of the most violated
//!   constraint go to the lowest row (Bland's rule), and every pass of the
//!   loop counts against `max_iter`, so degenerate zero steps cannot
//!   cycle forever: the cap returns `MaxIterations` and the governor falls
//!   back to the interior point.
//!
//! # Semidefinite and non-convex `Q`
//!
//! A plain Cholesky of `Q` with a pivot not clearly positive triggers a
//! pivoted-Cholesky test of semidefiniteness (`qp::convexity`). An
//! indefinite `Q` returns `Status::NonConvex` (a dual method would
//! otherwise return a stationary point, maybe a saddle, as "solved"). A
//! semidefinite singular `Q` is solved by proximal-point outer iterations
//! (DAQP's extension for LPs and semidefinite QPs): `Q + rho I` is factored
//! once and each outer iteration changes only the linear term
//! `q - rho x_k`, so it warm-starts from the previous working set with the
//! same `L D L'`; it stops when the stationarity error `rho |x_k+1 - x_k|`
//! is below `prox_tol`, or when the step is an unbounded ray
//! (`DualInfeasible`).
//!
//! # Warm starts
//!
//! [`Start::Warm`](crate::qp::Start::Warm) starts from the previous
//! solution's working set and multipliers (same `L D L'` when the factors
//! are unchanged: zero iterations if the set is still optimal), from one
//! given by [`ActiveSetSolver::set_working_set`], or from the previous one
//! moved one stage along the horizon by
//! [`ActiveSetSolver::shift_working_set`] ([`Shift`]). A shifted set is a
//! prediction: when its own subproblem gives rows negative multipliers,
//! the rows violated at that subproblem's optimum enter first (with zero
//! multipliers, so the dual loop stays correct), for at most two rounds,
//! before the dual loop drops any row (on the full-horizon contour MPC it
//! otherwise dropped every other row of a chain and added them back).
//!
//! # Example
//!
//! ```
//! use controller::qp::active_set::{DynActiveSetSolver, Settings};
//! use controller::qp::{DynProblem, Start, Status};
//! // minimize (x0 - 1)^2 + (x1 - 2)^2  s.t.  x0 + x1 <= 1
//! let mut qp = DynProblem::zeros(2, 1, 0).unwrap();
//! qp.Q[(0, 0)] = 2.0;
//! qp.Q[(1, 1)] = 2.0;
//! qp.q[0] = -2.0;
//! qp.q[1] = -4.0;
//! qp.G[(0, 0)] = 1.0;
//! qp.G[(0, 1)] = 1.0;
//! qp.h[0] = 1.0;
//! let mut solver = DynActiveSetSolver::new(2, 1, 0, Settings::default()).unwrap();
//! let info = solver.solve(&qp, Start::Cold);
//! assert_eq!(info.status, Status::Solved);
//! assert!((solver.x()[0] - 0.0).abs() < 1e-9 && (solver.x()[1] - 1.0).abs() < 1e-9);
//! // Same problem again from its own working set: no iteration needed.
//! assert_eq!(solver.solve(&qp, Start::Warm).iterations, 0);
//! ```

mod combos;
mod factors;
mod ldl;
mod order;
mod settings;
mod shift;
mod solver;

pub use combos::Combinations;
pub use settings::Settings;
pub use shift::{MAX_SERIES, Series, Shift, ShiftError};
pub use solver::{ActiveSetSolver, WorkingSetError};

use nalgebra::{Const, Dyn};

/// An active-set solver with sizes known at run time.
pub type DynActiveSetSolver = ActiveSetSolver<Dyn, Dyn, Dyn>;
/// An active-set solver with sizes fixed at compile time.
pub type ConstActiveSetSolver<const N: usize, const M: usize, const P: usize> =
    ActiveSetSolver<Const<N>, Const<M>, Const<P>>;
