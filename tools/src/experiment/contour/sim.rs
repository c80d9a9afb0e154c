//! In-process lockstep runs of the daemon's own tick
//! ([`controller::daemon::core::ControlCore`]: frame intake, estimator,
//! reference governor, PID, clamp) on the real sim-plant code, one control
//! period per tick, with the true state recorded for evaluation.
//! Deterministic: the plant's noise and jitter streams come from its
//! `sim.seed`.

use std::time::Instant;

use controller::daemon::core::ControlCore;
use controller::estimator::{Estimate, Estimator};
use controller::feedback::Pid;
use controller::governor::{Governor, Setpoint};
use controller::path::{Point, Spline, error::nearest};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{
    ActuatorCommand, EncoderFrame, Header, MAX_AXES, PlantTruth, Source, Telemetry, frame_flags,
    status_bits,
};
use sim_plant::Plant;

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
    /// Contour error the governor reports (eq. 4.8 on its measurement).
    pub governor_contour_error: f64,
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

/// The loop's parts for one run.
pub struct LoopParts {
    /// The estimator.
    pub estimator: Box<dyn Estimator>,
    /// The reference governor.
    pub governor: Box<dyn Governor>,
    /// The feedback law.
    pub pid: Pid,
}

impl std::fmt::Debug for LoopParts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopParts")
            .field("estimator", &self.estimator.name())
            .field("governor", &self.governor.name())
            .finish_non_exhaustive()
    }
}

/// Run the daemon's tick on `plant` until the governor reports the contour
/// done (plus `settle_s`) or `max_s` of simulated time. The contour axes are
/// outputs 0 and 1. `per_tick` sees the core after every tick (progress,
/// allocation counting).
pub fn run(
    plant_desc: &PlantDescription,
    parts: LoopParts,
    period_ns: u64,
    max_s: f64,
    settle_s: f64,
    per_tick: &mut dyn FnMut(u64),
) -> Trace {
    run_with(
        plant_desc,
        parts,
        period_ns,
        max_s,
        settle_s,
        per_tick,
        &mut |_, f| f(),
    )
}

/// [`run`] with `wrap` around every tick's `compute` (e.g. to count its
/// allocations): `wrap(tick, compute)`.
pub fn run_with(
    plant_desc: &PlantDescription,
    parts: LoopParts,
    period_ns: u64,
    max_s: f64,
    settle_s: f64,
    per_tick: &mut dyn FnMut(u64),
    wrap: &mut dyn FnMut(u64, &mut dyn FnMut()),
) -> Trace {
    let (_, m, _) = plant_desc.dims();
    let mut plant = Plant::new(plant_desc).expect("validated plant description");
    let mut core = control_core(plant_desc, parts, period_ns);
    let mut frame = EncoderFrame::default();
    let mut cmd = ActuatorCommand::default();
    let mut tel = Telemetry::default();
    let mut truth = PlantTruth::default();
    let dt = period_ns as f64 * 1e-9;
    let max_ticks = (max_s / dt).ceil() as u64;
    let mut trace = Trace::default();
    let mut prev_pos = [0.0; 2];
    let mut settle_until = None;
    for k in 0..max_ticks {
        let t_ns = k * period_ns;
        for a in frame.axes.iter_mut() {
            a.clear_edges();
        }
        plant.advance_to(t_ns, &mut frame);
        frame.header = Header::new(Source::SimPlant, 1, k, t_ns);
        frame.flags = frame_flags::LOCKSTEP;
        frame.command_seq = if k == 0 { u64::MAX } else { k - 1 };
        // A frame the core refuses shows as a missing tick below.
        let _ = core.ingest(&frame);
        plant.truth(&mut truth);
        let t0 = Instant::now();
        wrap(k, &mut || {
            core.step(k, t_ns, t_ns, false, &mut cmd, &mut tel)
        });
        let step_ns = t0.elapsed().as_nanos() as u64;
        plant.set_input(cmd.voltage());
        core.after_publish(t_ns);
        let rec = record(
            k as f64 * dt,
            dt,
            &truth,
            (k > 0).then_some(prev_pos),
            (&cmd, &tel, m),
            step_ns,
        );
        prev_pos = rec.pos;
        trace.ticks.push(rec);
        per_tick(k);
        if trace.done_s.is_none() && tel.status & status_bits::DONE != 0 {
            trace.done_s = Some(k as f64 * dt);
            settle_until = Some(k + (settle_s / dt).ceil() as u64);
        }
        if settle_until.is_some_and(|s| k >= s) {
            break;
        }
    }
    trace
}

/// The daemon's tick for `plant_desc` from `parts`.
fn control_core(plant_desc: &PlantDescription, parts: LoopParts, period_ns: u64) -> ControlCore {
    let (_, m, p) = plant_desc.dims();
    let res: Vec<f64> = plant_desc.outputs.iter().map(|o| o.resolution).collect();
    let limit: Vec<f64> = plant_desc.inputs.iter().map(|i| i.limit).collect();
    ControlCore::new(
        m.min(p),
        period_ns,
        &res,
        &limit,
        parts.estimator,
        parts.governor,
        parts.pid,
    )
}

/// The record of the tick at `t` from the plant's truth and the loop's
/// command and telemetry (`m` inputs); `prev_pos` is the previous tick's
/// true position (`None` on the first tick).
fn record(
    t: f64,
    dt: f64,
    truth: &PlantTruth,
    prev_pos: Option<[f64; 2]>,
    (cmd, tel, m): (&ActuatorCommand, &Telemetry, usize),
    step_ns: u64,
) -> TickRecord {
    let pos = [truth.y[0], truth.y[1]];
    let vel_avg = prev_pos.map_or([0.0; 2], |prev| {
        [(pos[0] - prev[0]) / dt, (pos[1] - prev[1]) / dt]
    });
    let mut drive = [0.0; MAX_AXES];
    drive[..m].copy_from_slice(&cmd.voltage()[..m]);
    TickRecord {
        t,
        pos,
        vel: [truth.v[0], truth.v[1]],
        vel_avg,
        reference: [tel.reference[0], tel.reference[1]],
        drive,
        saturated: tel.status & status_bits::SATURATED != 0,
        contour_error: 0.0,
        tau: tel.path_param,
        governor_contour_error: tel.contour_error,
        qp_status: tel.qp_status,
        qp_iterations: tel.qp_iterations,
        qp_ns: tel.qp_solve_ns,
        step_ns,
        fallback: tel.status & status_bits::QP_FALLBACK != 0,
    }
}

/// Where a relative contour starts: the first estimate (counts times
/// resolution) of a plant at its initial state, minus `S(0)`. This is the
/// translation the contour MPC and the baseline apply at their reset.
pub fn start_shift(plant_desc: &PlantDescription, spline: &Spline) -> Point {
    let mut plant = Plant::new(plant_desc).expect("validated plant description");
    let mut frame = EncoderFrame::default();
    plant.advance_to(0, &mut frame);
    let res = |i: usize| plant_desc.outputs[i].resolution;
    Point::new(
        frame.axes[0].count as f64 * res(0),
        frame.axes[1].count as f64 * res(1),
    ) - spline.point(0.0)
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
