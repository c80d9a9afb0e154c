//! The time-optimal contour MPC as the daemon's reference governor
//! (chapter 4): every tick it builds the QP of section 4.6 from the
//! observer's state (eq. 4.5) and the nodal points of the previous solution
//! (figure 4.3), solves it under an iteration cap and a deadline, checks the
//! solution, and either follows the new plan or, if the solve failed or was
//! refused, the last feasible plan shifted by one step (`fallback` in the
//! setpoint, `QP_FALLBACK` in the telemetry). It never waits for anything
//! and never commands an unchecked reference.
//!
//! The QP solver is a [`QpBackend`]: the daemon uses the fixed-size
//! interior-point solver of [`crate::qp`] warm-started by residual
//! regulation ([`crate::mpc::backend::Fixed`]); tools can plug in an
//! offline reference solver. The settings are in [`super::settings`].

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVectorView};
use shared_msgs::MAX_AXES;
use shared_msgs::plant::PlantDescription;

use super::plan::{ContourPlanner, PlanOutput};
use super::settings::{ContourMpcConfig, ContourMpcError};
use crate::estimator::Estimate;
use crate::governor::{Governor, QpStats, Setpoint};
use crate::mpc::backend::{QpBackend, Shape, SolveReport, backend};

/// The contour MPC governor over a QP backend.
#[derive(Debug)]
pub struct ContourMpc {
    planner: ContourPlanner,
    backend: Box<dyn QpBackend>,
    accept_tolerance: f64,
    p: usize,
    y: [f64; MAX_AXES],
    last: PlanOutput,
    last_report: SolveReport,
    /// After a fault: the contour is abandoned and the reference holds the
    /// position measured at the re-arm (a stage that stopped off the contour
    /// cannot rejoin it inside the contour bound without a step; the job is
    /// restarted on purpose, as a machine tool's program after an amplifier
    /// fault).
    held: Option<[f64; MAX_AXES]>,
}

impl ContourMpc {
    /// Governor with `planner` solving on `backend`; solutions violating a
    /// normalised row by more than `accept_tolerance` are refused.
    pub fn new(
        planner: ContourPlanner,
        mut backend: Box<dyn QpBackend>,
        accept_tolerance: f64,
    ) -> Self {
        let d = backend.data();
        let (mut Q, mut G) = (d.Q, d.G);
        planner.qp().fill_constant(&mut Q, &mut G);
        // The combinations fit the QP they come from by construction; a
        // backend that refused them would still solve, from `G` alone.
        let taken = backend.set_combinations(planner.qp().combinations());
        debug_assert!(taken.is_ok(), "combinations refused: {taken:?}");
        if let Ok(true) = taken {
            // Factor `Q`, the constant rows and the basis now, not in the
            // first tick (on the full horizon that build alone overran the
            // solve's deadline): a solve of the constant part (`q`, `h`
            // and the turning rows zero, so `z = 0`), kept through resets.
            backend.solve();
            backend.reset();
        }
        let p = planner.outputs();
        Self {
            planner,
            backend,
            accept_tolerance,
            p,
            y: [0.0; MAX_AXES],
            last: PlanOutput::default(),
            last_report: SolveReport::default(),
            held: None,
        }
    }

    /// The planner (QP formulation, plan, counters).
    pub fn planner(&self) -> &ContourPlanner {
        &self.planner
    }

    /// The backend.
    pub fn backend(&self) -> &dyn QpBackend {
        self.backend.as_ref()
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

impl Governor for ContourMpc {
    fn name(&self) -> &'static str {
        "contour-mpc"
    }

    fn reset(&mut self, _t_ns: u64, _estimate: &Estimate) {
        self.planner.reset();
        self.backend.reset();
        self.last = PlanOutput::default();
        self.held = None;
    }

    fn resume(&mut self, _t_ns: u64, estimate: &Estimate) {
        self.planner.resume();
        self.backend.reset();
        self.last = PlanOutput::default();
        self.held = Some(estimate.position);
    }

    fn step(&mut self, _tick: u64, _t_ns: u64, estimate: &Estimate, out: &mut Setpoint) {
        if let Some(held) = self.held {
            *out = Setpoint {
                position: held,
                done: true,
                ..Setpoint::default()
            };
            return;
        }
        let p = self.p;
        self.y[..p].copy_from_slice(&estimate.position[..p]);
        let d = self.backend.data();
        let (mut q, mut G, mut h) = (d.q, d.G, d.h);
        self.planner
            .begin(&self.y[..p], &mut q, &mut G, &mut h, d.combinations);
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
        out.qp = QpStats::from(report);
        out.fallback = self.last.fallback && !self.planner.is_done();
        out.done = self.last.done;
        out.exhausted = self.last.exhausted && !self.planner.is_done();
    }
}

/// Build the daemon's contour MPC from its settings: plant, feedback
/// `(Ac, Bc, Cc, Dc)` of the loop, period, and whether solves get their
/// time budget (real time).
pub fn build(
    cfg: &ContourMpcConfig,
    plant: &PlantDescription,
    feedback: (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
    dt: f64,
    deadlines: bool,
) -> Result<ContourMpc, ContourMpcError> {
    let planner = cfg.planner(plant, feedback, dt)?;
    let (n, m) = planner.qp().dims();
    // The linearised contour rows of `G` change every tick; the rows move
    // one point per tick when the points are consecutive samples.
    let shape = Shape {
        horizon: planner.qp().horizon(),
        constant_matrices: false,
    };
    let backend = backend(&cfg.solver, n, m, deadlines, shape)
        .map_err(|e| ContourMpcError::from(e.under("solver")))?;
    Ok(ContourMpc::new(
        planner,
        backend,
        cfg.solver.accept_tolerance,
    ))
}
