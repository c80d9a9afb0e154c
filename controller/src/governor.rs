//! Reference governors: what the loop should do next, from the estimate.
//!
//! A governor runs once per tick before the feedback law. It writes a
//! [`Setpoint`]: the position reference the feedback law tracks and a
//! feedforward added to the feedback's command. The chapter 4 contour MPC
//! (reference `r`) and the chapter 3 FF-MPC (feedforward `u3`, `u4` and
//! reference) are governors, as is the plain trajectory of the demo.
//! Implementations allocate in their constructor only and never wait: a
//! governor that cannot finish in time says so in the setpoint and keeps a
//! safe plan.

use crate::estimator::Estimate;
use shared_msgs::MAX_AXES;

/// QP figures of this tick, for the telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct QpStats {
    /// Solver status code (0 = no QP this tick).
    pub status: u32,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Active inequality constraints at the returned point.
    pub active: u32,
    /// Solve time, ns.
    pub solve_ns: u64,
}

/// A governor's output for one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Setpoint {
    /// Position reference per plant output.
    pub position: [f64; MAX_AXES],
    /// Feedforward per plant input, added to the feedback command before
    /// clamping.
    pub feedforward: [f64; MAX_AXES],
    /// Path parameter (chapter 4's `tau`) or trajectory time, s.
    pub path_param: f64,
    /// Contour error the governor predicts or measures (0 if not used).
    pub contour_error: f64,
    /// QP figures (zero if the governor solves none).
    pub qp: QpStats,
    /// The governor could not produce a fresh plan and follows its last
    /// feasible one.
    pub fallback: bool,
    /// The trajectory or contour is finished; the reference holds still.
    pub done: bool,
    /// The governor has no plan left to follow (its QP failed for longer
    /// than its last plan reaches): the loop must stop driving.
    pub exhausted: bool,
}

/// Computes the setpoint of every tick.
pub trait Governor: Send {
    /// Short stable name, as used in configs and reports.
    fn name(&self) -> &'static str;

    /// Restart at tick 0 from the current estimate.
    fn reset(&mut self, t_ns: u64, estimate: &Estimate);

    /// Start again after a fault, from the current estimate at rest, where
    /// the stage is now: bumpless (the first reference is the measured
    /// position). The default restarts the job ([`Governor::reset`]); a
    /// governor whose job is tied to absolute positions (a contour) resumes
    /// from the point nearest the stage instead.
    fn resume(&mut self, t_ns: u64, estimate: &Estimate) {
        self.reset(t_ns, estimate);
    }

    /// The setpoint for tick `tick` at time `t_ns`.
    fn step(&mut self, tick: u64, t_ns: u64, estimate: &Estimate, out: &mut Setpoint);
}
