//! Clarabel (an independent interior-point solver) as a contour-MPC
//! backend: the offline reference the fixed-size solver is checked
//! against. It allocates on every solve, so it is for tools only, never
//! the daemon.

#![allow(non_snake_case)]

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use controller::mpc::contour_governor::{ContourBackend, SolveReport};
use controller::mpc::contour_plan::ContourPlanner;
use nalgebra::{DMatrix, DVector};

/// Dense problem data solved by Clarabel.
#[derive(Debug)]
pub struct ClarabelBackend {
    Q: DMatrix<f64>,
    q: DVector<f64>,
    G: DMatrix<f64>,
    h: DVector<f64>,
    z: Vec<f64>,
}

fn csc(m: &DMatrix<f64>, upper_only: bool) -> CscMatrix<f64> {
    let (r, c) = m.shape();
    let (mut i, mut j, mut v) = (Vec::new(), Vec::new(), Vec::new());
    for col in 0..c {
        for row in 0..r {
            let x = m[(row, col)];
            if x != 0.0 && (!upper_only || row <= col) {
                i.push(row);
                j.push(col);
                v.push(x);
            }
        }
    }
    CscMatrix::new_from_triplets(r, c, i, j, v)
}

impl ClarabelBackend {
    /// For a planner's QP dimensions.
    pub fn new(planner: &ContourPlanner) -> Self {
        let (n, m) = planner.qp().dims();
        Self {
            Q: DMatrix::zeros(n, n),
            q: DVector::zeros(n),
            G: DMatrix::zeros(m, n),
            h: DVector::zeros(m),
            z: vec![0.0; n],
        }
    }

    /// This tick's data `(Q, q, G, h)`.
    pub fn data(&self) -> (&DMatrix<f64>, &DVector<f64>, &DMatrix<f64>, &DVector<f64>) {
        (&self.Q, &self.q, &self.G, &self.h)
    }
}

/// Solve `min 1/2 x'Qx + q'x s.t. Gx <= h` with Clarabel's defaults.
pub fn solve(
    Q: &DMatrix<f64>,
    q: &DVector<f64>,
    G: &DMatrix<f64>,
    h: &DVector<f64>,
) -> (SolverStatus, Vec<f64>, u32) {
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let cones = [NonnegativeConeT(G.nrows())];
    match DefaultSolver::new(
        &csc(Q, true),
        q.as_slice(),
        &csc(G, false),
        h.as_slice(),
        &cones,
        settings,
    ) {
        Ok(mut s) => {
            s.solve();
            (
                s.solution.status,
                s.solution.x.clone(),
                s.solution.iterations,
            )
        }
        Err(_) => (SolverStatus::NumericalError, vec![0.0; q.len()], 0),
    }
}

impl ContourBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn init(&mut self, planner: &ContourPlanner) {
        planner.qp().fill_constant(&mut self.Q, &mut self.G);
    }

    fn begin(&mut self, planner: &mut ContourPlanner, y: &[f64]) {
        planner.begin(y, &mut self.q, &mut self.G, &mut self.h);
    }

    fn solve(&mut self) -> SolveReport {
        let t0 = Instant::now();
        let (status, x, iterations) = solve(&self.Q, &self.q, &self.G, &self.h);
        let solve_ns = t0.elapsed().as_nanos() as u64;
        self.z = x;
        let z = DVector::from_column_slice(&self.z);
        let viol = (&self.G * &z - &self.h).max().max(0.0);
        let solved = matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved);
        SolveReport {
            status: if solved { 1 } else { 6 },
            solved,
            iterations,
            active: 0,
            solve_ns,
            violation: viol,
        }
    }

    fn solution(&self) -> &[f64] {
        &self.z
    }

    fn forget(&mut self) {}
}
