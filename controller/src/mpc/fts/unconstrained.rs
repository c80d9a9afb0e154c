//! The unconstrained optimum of the FF-MPC (eq. 3.6), as a QP backend: the
//! input block of `Q` factored once, each solve one pair of triangular
//! solves. Section 3.2's convergence study runs the FF-MPC without its
//! inequalities on it (which `n_d` keeps the plan bounded).

#![allow(non_snake_case)]

use std::time::Instant;

use nalgebra::{DMatrix, DVector};

use super::ffmpc::QpData;
use crate::mpc::backend::{QpBackend, QpView, SolveReport};
use crate::qp::Status;

/// `Q_uu u = -q_u`, slacks zero.
#[derive(Debug)]
pub struct UnconstrainedBackend {
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    Q: DMatrix<f64>,
    q: DVector<f64>,
    G: DMatrix<f64>,
    h: DVector<f64>,
    z: DVector<f64>,
    rhs: DVector<f64>,
    nu: usize,
}

impl UnconstrainedBackend {
    /// Factor the input block (the first `nu` variables) of `data`'s `Q`
    /// once.
    ///
    /// # Panics
    /// If that block is not positive definite (it is by construction).
    pub fn new(data: &QpData, nu: usize) -> Self {
        let quu = data.Q.view((0, 0), (nu, nu)).into_owned();
        Self {
            chol: quu.cholesky().expect("Q is positive definite"),
            Q: data.Q.clone(),
            q: data.q.clone(),
            G: data.G.clone(),
            h: data.h.clone(),
            z: DVector::zeros(data.q.len()),
            rhs: DVector::zeros(nu),
            nu,
        }
    }
}

impl QpBackend for UnconstrainedBackend {
    fn name(&self) -> &'static str {
        "unconstrained"
    }

    fn dims(&self) -> (usize, usize) {
        (self.q.len(), self.h.len())
    }

    fn data(&mut self) -> QpView<'_> {
        QpView::of(&mut self.Q, &mut self.q, &mut self.G, &mut self.h)
    }

    fn solve(&mut self) -> SolveReport {
        let t0 = Instant::now();
        self.rhs.copy_from(&self.q.rows(0, self.nu));
        self.rhs.neg_mut();
        self.chol.solve_mut(&mut self.rhs);
        self.z.fill(0.0);
        self.z.rows_mut(0, self.nu).copy_from(&self.rhs);
        SolveReport::new(Status::Solved, 1, 0, t0.elapsed().as_nanos() as u64, 0.0)
    }

    fn solution(&self) -> &[f64] {
        self.z.as_slice()
    }

    fn reset(&mut self) {}
}
