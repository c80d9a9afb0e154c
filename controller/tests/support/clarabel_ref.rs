//! Clarabel (native Rust, 0.11) on a `qp::Problem`: the independent
//! reference solver of the QP property tests and of `tools qp bench`.
//! Included by path from both (`#[path = ...] mod clarabel_ref;`), so the
//! conversion exists once.

#![allow(non_snake_case, dead_code)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use controller::qp::{Problem, QpAllocator};
use nalgebra::{DefaultAllocator, Dim};

/// Clarabel's answer, in this crate's sign conventions
/// (`Qx + q + A'y + G'z = 0`).
#[derive(Clone, Debug)]
pub struct Reference {
    /// Clarabel's status, e.g. `Solved`.
    pub status: SolverStatus,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    /// Primal objective including the constant `r`.
    pub objective: f64,
    pub iterations: u32,
}

impl Reference {
    pub fn solved(&self) -> bool {
        matches!(self.status, SolverStatus::Solved)
    }
}

/// Clarabel's default settings, quiet.
pub fn default_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .unwrap()
}

/// Quiet, with tolerances comparable to `qp::Settings::default()`.
pub fn matched_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_feas(1e-7)
        .tol_gap_abs(1e-7)
        .tol_gap_rel(1e-6)
        .build()
        .unwrap()
}

fn csc(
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

/// Build Clarabel for `prob`: `[A; G] x + s = [b; h]`, `s` in
/// `{0}^p x R+^m`.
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
