//! Clarabel (native Rust, 0.11), an independent interior-point solver: the
//! reference the fixed-size solver is checked against, in tests, in `tools
//! qp bench` and in the experiments. Behind the `reference` feature: the
//! daemon never runs it (it allocates on every solve).
//!
//! * [`solve`] a [`crate::qp::Problem`] (equalities too) into a
//!   [`Reference`] in this crate's sign conventions;
//! * [`ClarabelBackend`]: Clarabel as an MPC governor's
//!   [`QpBackend`], so a governor can run on it in place of the on-line
//!   solver;
//! * [`csc`]: the one dense-to-CSC conversion.

#![allow(non_snake_case)]

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim};

use crate::mpc::backend::{QpBackend, QpView, SolveReport};
use crate::qp::{Problem, QpAllocator, Status};

/// The matrix `at(i, j)` of `rows x cols` in compressed sparse columns,
/// zeros dropped; with `upper_only`, only the upper triangle (Clarabel's
/// form of `P`).
pub fn csc(
    rows: usize,
    cols: usize,
    at: impl Fn(usize, usize) -> f64,
    upper_only: bool,
) -> CscMatrix<f64> {
    let (mut I, mut J, mut V) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..cols {
        for i in 0..rows {
            if upper_only && i > j {
                continue;
            }
            let v = at(i, j);
            if v != 0.0 {
                I.push(i);
                J.push(j);
                V.push(v);
            }
        }
    }
    CscMatrix::new_from_triplets(rows, cols, I, J, V)
}

/// Clarabel's answer, in this crate's sign conventions
/// (`Qx + q + A'y + G'z = 0`).
#[derive(Clone, Debug)]
pub struct Reference {
    /// Clarabel's status, e.g. `Solved`.
    pub status: SolverStatus,
    /// Primal point.
    pub x: Vec<f64>,
    /// Equality multipliers.
    pub y: Vec<f64>,
    /// Inequality multipliers.
    pub z: Vec<f64>,
    /// Primal objective including the constant `r`.
    pub objective: f64,
    /// Iterations.
    pub iterations: u32,
}

impl Reference {
    /// Clarabel reports `Solved`.
    pub fn solved(&self) -> bool {
        matches!(self.status, SolverStatus::Solved)
    }
}

/// Clarabel's default settings, quiet.
pub fn default_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .expect("valid Clarabel settings")
}

/// Quiet, with tolerances comparable to `qp::Settings::default()`.
pub fn matched_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_feas(1e-7)
        .tol_gap_abs(1e-7)
        .tol_gap_rel(1e-6)
        .build()
        .expect("valid Clarabel settings")
}

/// Quiet, gap and feasibility tolerances `tol`, up to 200 iterations, the
/// data kept as given (no presolve, no dropped zeros) so that `q` and `h`
/// can be updated in place between solves.
pub fn tolerance_settings(tol: f64) -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_feas(tol)
        .tol_ktratio(tol.sqrt().min(1e-6))
        .max_iter(200)
        .build()
        .expect("valid Clarabel settings")
}

/// Build Clarabel for `prob`: `[A; G] x + s = [b; h]`, `s` in
/// `{0}^p x R+^m`.
///
/// # Panics
/// If Clarabel refuses the data (it accepts any finite problem of
/// consistent dimensions).
pub fn build<N: Dim, M: Dim, P: Dim>(
    prob: &Problem<N, M, P>,
    settings: DefaultSettings<f64>,
) -> DefaultSolver<f64>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let (n, m, p) = prob.dims();
    let Pm = csc(n, n, |i, j| 0.5 * (prob.Q[(i, j)] + prob.Q[(j, i)]), true);
    let Am = csc(
        p + m,
        n,
        |i, j| {
            if i < p {
                prob.A[(i, j)]
            } else {
                prob.G[(i - p, j)]
            }
        },
        false,
    );
    let mut b = Vec::with_capacity(p + m);
    b.extend(prob.b.iter());
    b.extend(prob.h.iter());
    let q: Vec<f64> = prob.q.iter().copied().collect();
    let mut cones = Vec::new();
    if p > 0 {
        cones.push(SupportedConeT::ZeroConeT(p));
    }
    if m > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(m));
    }
    DefaultSolver::new(&Pm, &q, &Am, &b, &cones, settings).expect("Clarabel accepts the problem")
}

/// Solve a built Clarabel instance and translate its solution.
pub fn solve_built<N: Dim, M: Dim, P: Dim>(
    solver: &mut DefaultSolver<f64>,
    prob: &Problem<N, M, P>,
) -> Reference
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let (_, _, p) = prob.dims();
    solver.solve();
    let sol = &solver.solution;
    Reference {
        status: sol.status,
        x: sol.x.clone(),
        y: sol.z[..p].to_vec(),
        z: sol.z[p..].to_vec(),
        objective: sol.obj_val + prob.r,
        iterations: sol.iterations,
    }
}

/// Build and solve.
pub fn solve<N: Dim, M: Dim, P: Dim>(
    prob: &Problem<N, M, P>,
    settings: DefaultSettings<f64>,
) -> Reference
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let mut s = build(prob, settings);
    solve_built(&mut s, prob)
}

/// Clarabel as an MPC governor's backend, on dense storage of its own.
/// Clarabel is built for the data of the first solve and rebuilt whenever
/// `Q` or `G` changed since; otherwise only `q` and `h` are updated in
/// place (the FF-MPC's case: `Q`, `G` constant).
pub struct ClarabelBackend {
    settings: DefaultSettings<f64>,
    Q: DMatrix<f64>,
    q: DVector<f64>,
    G: DMatrix<f64>,
    h: DVector<f64>,
    z: DVector<f64>,
    /// The solver and the `(Q, G)` it was built with.
    built: Option<(DefaultSolver<f64>, DMatrix<f64>, DMatrix<f64>)>,
}

impl std::fmt::Debug for ClarabelBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClarabelBackend")
            .field("n", &self.q.len())
            .field("m", &self.h.len())
            .finish_non_exhaustive()
    }
}

impl ClarabelBackend {
    /// For `n` variables and `m` rows, the data all zeros.
    pub fn new(n: usize, m: usize, settings: DefaultSettings<f64>) -> Self {
        Self {
            settings,
            Q: DMatrix::zeros(n, n),
            q: DVector::zeros(n),
            G: DMatrix::zeros(m, n),
            h: DVector::zeros(m),
            z: DVector::zeros(n),
            built: None,
        }
    }

    /// Build Clarabel now, for the data as it is (later solves with the
    /// same `Q` and `G` update `q` and `h` only).
    pub fn prebuild(&mut self) {
        let (n, m) = (self.q.len(), self.h.len());
        let P = csc(n, n, |i, j| self.Q[(i, j)], true);
        let A = csc(m, n, |i, j| self.G[(i, j)], false);
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        let solver = DefaultSolver::new(
            &P,
            self.q.as_slice(),
            &A,
            self.h.as_slice(),
            &cones,
            self.settings.clone(),
        )
        .ok();
        self.built = solver.map(|s| (s, self.Q.clone(), self.G.clone()));
    }

    /// This tick's data `(Q, q, G, h)`.
    pub fn problem(&self) -> (&DMatrix<f64>, &DVector<f64>, &DMatrix<f64>, &DVector<f64>) {
        (&self.Q, &self.q, &self.G, &self.h)
    }
}

impl QpBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn dims(&self) -> (usize, usize) {
        (self.q.len(), self.h.len())
    }

    fn data(&mut self) -> QpView<'_> {
        QpView::of(&mut self.Q, &mut self.q, &mut self.G, &mut self.h)
    }

    fn solve(&mut self) -> SolveReport {
        let t0 = Instant::now();
        // Update `q` and `h` in place when `Q` and `G` are those Clarabel
        // was built with and its settings allow it; otherwise build anew.
        let updated = match &mut self.built {
            Some((s, Q, G)) if *Q == self.Q && *G == self.G => {
                let (q, h) = (self.q.as_slice().to_vec(), self.h.as_slice().to_vec());
                s.update_q(&q).is_ok() && s.update_b(&h).is_ok()
            }
            _ => false,
        };
        if !updated {
            self.prebuild();
        }
        let Some((solver, _, _)) = self.built.as_mut() else {
            return SolveReport::new(Status::NumericalError, 0, 0, 0, f64::INFINITY);
        };
        solver.solve();
        let solve_ns = t0.elapsed().as_nanos() as u64;
        let sol = &solver.solution;
        self.z.copy_from_slice(&sol.x);
        let ok = matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        );
        let violation = (&self.G * &self.z - &self.h).max().max(0.0);
        let status = if ok {
            Status::Solved
        } else {
            Status::NumericalError
        };
        let mut r = SolveReport::new(status, sol.iterations, 0, solve_ns, violation);
        // Clarabel's point is a reference even when it did not converge.
        r.violation = violation;
        r
    }

    fn solution(&self) -> &[f64] {
        self.z.as_slice()
    }

    fn reset(&mut self) {}
}
