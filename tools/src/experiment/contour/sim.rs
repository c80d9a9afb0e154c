//! In-process lockstep runs of the daemon's loop on the real sim-plant code:
//! encoder frames -> estimator -> reference governor -> PID -> clamp ->
//! plant, one control period per tick, with the true state recorded for
//! evaluation. Deterministic: the plant's noise and jitter streams come from
//! its `sim.seed`.

use std::time::Instant;

use controller::contour::{Point, Spline, error::nearest};
use controller::estimator::{EdgeBatch, Estimate, Estimator, Quantized};
use controller::governor::{Governor, Setpoint};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{EncoderFrame, MAX_AXES, PlantTruth};
use sim_plant::Plant;

/// Gains of one PID axis, the daemon's law (`controller::feedback`):
/// `i += T e`, `d = b (e - e_prev)` (no filter), `u = kp e + ki i + d`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidAxis {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain (per second).
    pub ki: f64,
    /// Derivative gain (seconds).
    pub kd: f64,
}

/// The per-axis PID in discrete state-space form `(Ac, Bc, Cc, Dc)`, states
/// `[i, d, e_prev]` per axis, exactly as the loop runs it.
pub fn pid_state_space(
    axes: &[PidAxis],
    t: f64,
) -> (
    nalgebra::DMatrix<f64>,
    nalgebra::DMatrix<f64>,
    nalgebra::DMatrix<f64>,
    nalgebra::DMatrix<f64>,
) {
    use nalgebra::DMatrix;
    let n = axes.len();
    let mut ac = DMatrix::zeros(3 * n, 3 * n);
    let mut bc = DMatrix::zeros(3 * n, n);
    let mut cc = DMatrix::zeros(n, 3 * n);
    let mut dc = DMatrix::zeros(n, n);
    for (k, ax) in axes.iter().enumerate() {
        let s = 3 * k;
        let b = ax.kd / t;
        ac[(s, s)] = 1.0;
        ac[(s + 1, s + 2)] = -b;
        bc[(s, k)] = t;
        bc[(s + 1, k)] = b;
        bc[(s + 2, k)] = 1.0;
        cc[(k, s)] = ax.ki;
        cc[(k, s + 2)] = -b;
        dc[(k, k)] = ax.kp + ax.ki * t + b;
    }
    (ac, bc, cc, dc)
}

#[derive(Clone, Copy, Debug, Default)]
struct PidState {
    i: f64,
    e_prev: f64,
}

/// One tick's record.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickRecord {
    /// Tick time, s.
    pub t: f64,
    /// True position (contour axes).
    pub pos: [f64; 2],
    /// True velocity (contour axes), instantaneous.
    pub vel: [f64; 2],
    /// Velocity over the previous tick, `(y_k - y_(k-1)) / T` (eq. 4.7's `D_p y`).
    pub vel_avg: [f64; 2],
    /// Reference (contour axes).
    pub reference: [f64; 2],
    /// Drive commanded (after the clamp), per input.
    pub drive: [f64; MAX_AXES],
    /// The PID asked for more than the limit (the clamp engaged).
    pub saturated: bool,
    /// Exact signed contour error of the true position (filled by
    /// [`evaluate`]).
    pub contour_error: f64,
    /// Path parameter the governor reports.
    pub tau: f64,
    /// QP status code, iterations, solve time.
    pub qp_status: u32,
    /// Iterations.
    pub qp_iterations: u32,
    /// Solve time, ns.
    pub qp_ns: u64,
    /// Governor step time (build + solve + bookkeeping), ns.
    pub step_ns: u64,
    /// Following the fallback plan.
    pub fallback: bool,
}

/// A whole run.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// Per tick.
    pub ticks: Vec<TickRecord>,
    /// Time the cycle finished (stage within half the contour bound of the
    /// end point with the path parameter at its end), s; set by [`evaluate`].
    pub cycle_time_s: Option<f64>,
    /// The governor reported `done` at this time, s.
    pub done_s: Option<f64>,
}

/// What a run is evaluated against.
#[derive(Clone, Debug)]
pub struct Evaluation<'a> {
    /// The contour (untranslated).
    pub spline: &'a Spline,
    /// Its translation (the stage starts at `S(0) + shift`).
    pub shift: Point,
    /// Contour bound (for the cycle-end test).
    pub contour_bound: f64,
}

/// Run the loop on `plant` with `governor` until the governor reports the
/// contour done (plus `settle_s`) or `max_s` of simulated time. The contour
/// axes are outputs 0 and 1. `progress` is called once per tick.
pub fn run(
    plant_desc: &PlantDescription,
    pid: &[PidAxis],
    governor: &mut dyn Governor,
    period_ns: u64,
    max_s: f64,
    settle_s: f64,
    progress: &mut dyn FnMut(),
) -> Trace {
    let (_, m, p) = plant_desc.dims();
    let mut plant = Plant::new(plant_desc).expect("validated plant description");
    let res: Vec<f64> = plant_desc.outputs.iter().map(|o| o.resolution).collect();
    let limit: Vec<f64> = plant_desc.inputs.iter().map(|i| i.limit).collect();
    let mut estimator = Quantized::new(&res);
    let mut frame = EncoderFrame::default();
    let mut batch = EdgeBatch {
        n_axes: p,
        ..Default::default()
    };
    plant.advance_to(0, &mut frame);
    let counts: Vec<i64> = frame.axes[..p].iter().map(|a| a.count).collect();
    estimator.reset(0, &counts);
    let mut est = Estimate::default();
    for i in 0..p {
        est.position[i] = counts[i] as f64 * res[i];
        batch.counts[i] = counts[i];
    }
    governor.reset(0, &est);
    let mut pid_state = [PidState::default(); MAX_AXES];
    let mut sp = Setpoint::default();
    let mut truth = PlantTruth::default();
    let dt = period_ns as f64 * 1e-9;
    let max_ticks = (max_s / dt).ceil() as u64;
    let mut trace = Trace::default();
    let mut prev_pos = [0.0; 2];
    let mut settle_until = None;
    for k in 0..max_ticks {
        let t_ns = k * period_ns;
        if k > 0 {
            for a in frame.axes.iter_mut() {
                a.clear_edges();
            }
            plant.advance_to(t_ns, &mut frame);
            batch.clear();
            for i in 0..p {
                for e in frame.axes[i].edges() {
                    batch.push(i, *e);
                }
                batch.counts[i] = frame.axes[i].count;
            }
            batch.frame_t_ns = t_ns;
        }
        plant.truth(&mut truth);
        estimator.update(t_ns, &batch, &mut est);
        let t0 = Instant::now();
        governor.step(k, t_ns, &est, &mut sp);
        let step_ns = t0.elapsed().as_nanos() as u64;
        let mut u = [0.0; MAX_AXES];
        let mut saturated = false;
        for i in 0..m.min(p) {
            let e = sp.position[i] - est.position[i];
            let g = &pid[i];
            let s = &mut pid_state[i];
            s.i += dt * e;
            let d = g.kd / dt * (e - s.e_prev);
            s.e_prev = e;
            let raw = g.kp * e + g.ki * s.i + d + sp.feedforward[i];
            let v = if raw.is_finite() {
                raw.clamp(-limit[i], limit[i])
            } else {
                0.0
            };
            saturated |= v != raw;
            u[i] = v;
        }
        plant.set_input(&u[..m]);
        estimator.apply_input(t_ns, &u[..m]);
        let pos = [truth.y[0], truth.y[1]];
        let vel_avg = if k == 0 {
            [0.0; 2]
        } else {
            [(pos[0] - prev_pos[0]) / dt, (pos[1] - prev_pos[1]) / dt]
        };
        prev_pos = pos;
        trace.ticks.push(TickRecord {
            t: k as f64 * dt,
            pos,
            vel: [truth.v[0], truth.v[1]],
            vel_avg,
            reference: [sp.position[0], sp.position[1]],
            drive: u,
            saturated,
            contour_error: 0.0,
            tau: sp.path_param,
            qp_status: sp.qp.status,
            qp_iterations: sp.qp.iterations,
            qp_ns: sp.qp.solve_ns,
            step_ns,
            fallback: sp.fallback,
        });
        progress();
        if trace.done_s.is_none() && sp.done {
            trace.done_s = Some(k as f64 * dt);
            settle_until = Some(k + (settle_s / dt).ceil() as u64);
        }
        if settle_until.is_some_and(|s| k >= s) {
            break;
        }
    }
    trace
}

/// Fill the exact contour errors and the cycle time of `trace`.
pub fn evaluate(trace: &mut Trace, eval: &Evaluation<'_>) {
    let end = eval.spline.point(eval.spline.tau_end()) + eval.shift;
    trace.cycle_time_s = None;
    for r in trace.ticks.iter_mut() {
        let pos = Point::new(r.pos[0], r.pos[1]);
        r.contour_error = nearest(eval.spline, &(pos - eval.shift)).signed;
        if trace.cycle_time_s.is_none()
            && (pos - end).norm() <= 0.5 * eval.contour_bound
            && r.tau >= eval.spline.tau_end() - 1e-3
        {
            trace.cycle_time_s = Some(r.t);
        }
    }
}

/// The constant-feed reference a user would otherwise pick: `r(t) = S(tau)`
/// with the arc length growing at `feed` from the start, holding the end.
#[derive(Clone, Debug)]
pub struct ConstantFeed {
    spline: Spline,
    shift: Point,
    feed: f64,
    t0_ns: u64,
    started: bool,
}

impl ConstantFeed {
    /// Along `spline` (relative to where the stage starts) at `feed`.
    pub fn new(spline: &Spline, feed: f64) -> Self {
        Self {
            spline: spline.clone(),
            shift: Point::zeros(),
            feed,
            t0_ns: 0,
            started: false,
        }
    }

    /// The contour's translation after the reset.
    pub fn shift(&self) -> Point {
        self.shift
    }
}

impl Governor for ConstantFeed {
    fn name(&self) -> &'static str {
        "constant-feed"
    }

    fn reset(&mut self, t_ns: u64, estimate: &Estimate) {
        let here = Point::new(estimate.position[0], estimate.position[1]);
        self.shift = here - self.spline.point(0.0);
        self.t0_ns = t_ns;
        self.started = true;
    }

    fn step(&mut self, _tick: u64, t_ns: u64, _estimate: &Estimate, out: &mut Setpoint) {
        let s = self.feed * (t_ns.saturating_sub(self.t0_ns)) as f64 * 1e-9;
        let tau = self.spline.tau_at_length(s);
        let r = self.spline.point(tau) + self.shift;
        out.position = [0.0; MAX_AXES];
        out.position[0] = r.x;
        out.position[1] = r.y;
        out.feedforward = [0.0; MAX_AXES];
        out.path_param = tau;
        out.done = s >= self.spline.length();
        out.fallback = false;
        out.qp = Default::default();
    }
}
