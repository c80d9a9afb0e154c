//! One tick of the control law, apart from transport and waiting: frame
//! intake with validation, estimate, governor, feedback, clamp, command and
//! telemetry records, and the fault supervision. Everything is
//! preallocated; no method allocates.
//!
//! # Frame validation
//!
//! A frame is taken in only if it passes, in this order: the structural
//! checks of `EncoderFrame::validate` (version, non-zero epoch, axes, flags,
//! edge lists); the clock mode ([`Supervision::lockstep`]); the time
//! horizon (no frame ahead of the controller's clock plus
//! `loop.frame-window-ms`, in lockstep none past the time the last command
//! asked for); and the history of the accepted stream: the same epoch,
//! sequence advancing and time not going back, a sequence jump no larger
//! than the time since the previous frame allows (at most one frame per
//! microsecond, plus the subscriber buffer), and per axis a count change no
//! larger than the edges since the previous frame (each edge moves the count
//! by one, so `|dcount| <= dedges` with the same parity) and, where the
//! plant file gives `max-velocity`, no larger than the stage can travel.
//! A refused frame changes nothing but the counters, so one crafted frame
//! (a time 3 s ahead, a sequence of 2^62) never blocks the genuine ones
//! after it.
//!
//! # The fault state
//!
//! `Running -> Fault(reason)` ([`shared_msgs::fault_codes`]) on: frames stale
//! beyond the frame timeout, [`Supervision::max_invalid_frames`] refused
//! frames in a row, a new plant epoch (the plant restarted), frames of the
//! other clock mode, a non-finite estimate or command, the governor's plan
//! exhausted, a following error beyond the axis limit, missed deadlines
//! beyond the budget, a plant that flags a fault of its own. In `Fault` the
//! output is zero with `SAFE_STOP` in every command, the reason and time are
//! in every telemetry sample, and only a re-arm leaves it
//! ([`ControlCore::request_rearm`], or [`Supervision::auto_rearm_ticks`]),
//! and only once the cause is gone: the newest frames are valid among
//! themselves (whatever epoch), recent, and without the plant's fault flag,
//! and the stage has come to rest (no axis moved more than a few counts over
//! the last 10 ms).
//! A re-arm starts over from the measured position as at start-up (the
//! newest epoch adopted, the count taken as it is, estimator, feedback and
//! governor reset, the governor resumed where the stage is).

use shared_msgs::{
    ActuatorCommand, EncoderFrame, Header, MAX_AXES, MsgError, Source, Telemetry, command_flags,
    fault_codes, frame_flags, status_bits,
};

use super::flight::tap::Tap;
use crate::estimator::{EdgeBatch, Estimate, Estimator};
use crate::feedback::Pid;
use crate::governor::{Governor, Setpoint};

/// Number of [`MsgError`] variants, for per-reason counters (index:
/// [`MsgError::index`], name: [`MsgError::name`]).
pub const MSG_ERROR_KINDS: usize = MsgError::ALL.len();

/// Message counters since start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Valid frames taken in.
    pub frames_received: u64,
    /// Frames missing (sequence gaps between accepted frames).
    pub frames_lost: u64,
    /// Frames refused.
    pub frames_invalid: u64,
    /// Edges missing (from `edge_total` jumps: lost frames or frame overflow).
    pub edges_lost: u64,
    /// Refusals per reason.
    pub invalid_by_reason: [u64; MSG_ERROR_KINDS],
    /// `receive()` calls that failed.
    pub receive_errors: u64,
    /// Faults latched since start.
    pub faults: u64,
    /// Re-arms since start.
    pub rearms: u64,
    /// Re-arm requests refused (no fault latched, or its cause not gone).
    pub rearms_refused: u64,
    /// The first fault of the run.
    pub first_fault: Option<Fault>,
}

/// A latched fault: why, and when.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fault {
    /// [`shared_msgs::fault_codes`].
    pub code: u32,
    /// Tick at which it latched.
    pub tick: u64,
    /// Tick (or frame) time at which it latched, ns.
    pub t_ns: u64,
}

impl Fault {
    /// The code's stable name.
    pub fn name(&self) -> &'static str {
        fault_codes::name(self.code)
    }
}

/// What the supervision watches, and its limits. [`Supervision::off`]
/// leaves only the frame validation (in-process experiments); the daemon
/// builds it from `[loop]` and the plant file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supervision {
    /// Latch the faults of the module docs (the daemon). Off, only the
    /// frame validation runs and a stale input is the one fault.
    pub supervised: bool,
    /// The `LOCKSTEP` frame flag expected (`None`: not checked).
    pub lockstep: Option<bool>,
    /// Refused frames in a row that latch `invalid_frames`.
    pub max_invalid_frames: u32,
    /// Per output, the largest |reference - estimate|.
    pub following_error: [f64; MAX_AXES],
    /// Per output, the largest speed (length unit per s) a count change
    /// may imply (`INFINITY`: unchecked).
    pub max_velocity: [f64; MAX_AXES],
    /// Deadlines missed in one go that latch `deadlines`.
    pub max_missed_consecutive: u64,
    /// Largest share of missed deadlines over a window of `window_ticks`.
    pub max_missed_share: f64,
    /// Length of that window, ticks (one second).
    pub window_ticks: u64,
    /// Ticks without a cause after which a fault re-arms on its own (0:
    /// never).
    pub auto_rearm_ticks: u64,
    /// How long a frame that shows the cause gone stays recent, ns.
    pub frame_timeout_ns: u64,
}

impl Supervision {
    /// Validation only: no fault latches but a stale input.
    pub const fn off() -> Self {
        Self {
            supervised: false,
            lockstep: None,
            max_invalid_frames: u32::MAX,
            following_error: [f64::INFINITY; MAX_AXES],
            max_velocity: [f64::INFINITY; MAX_AXES],
            max_missed_consecutive: u64::MAX,
            max_missed_share: f64::INFINITY,
            window_ticks: u64::MAX,
            auto_rearm_ticks: 0,
            frame_timeout_ns: u64::MAX,
        }
    }
}

/// The newest frame of a stream, to check the next one against.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct History {
    valid: bool,
    epoch: u64,
    seq: u64,
    t_ns: u64,
    count: [i64; MAX_AXES],
    edge_total: [u64; MAX_AXES],
}

/// Rest detection window, ns of frame time, and the largest count change
/// over it that still counts as rest (position noise of a count or two, and
/// below 1 um/s on the presets' finest encoders).
const REST_WINDOW_NS: u64 = 10_000_000;
const REST_COUNTS: u64 = 8;

/// Frames the subscriber buffers and some: a sequence jump this large is a
/// burst of lost frames whatever the time between them.
const SEQ_SLACK: u64 = shared_msgs::ipc::ENCODER_BUFFER as u64 * 4;

impl History {
    /// `f` against the newest frame (structure checked already). `Ok(gap)`:
    /// frames missing in between.
    fn check(
        &self,
        f: &EncoderFrame,
        resolution: &[f64],
        max_velocity: &[f64],
    ) -> Result<u64, MsgError> {
        if !self.valid {
            return Ok(0);
        }
        let h = &f.header;
        if h.epoch != self.epoch {
            return Err(MsgError::Epoch);
        }
        if h.seq <= self.seq {
            return Err(MsgError::Sequence);
        }
        if h.t_ns < self.t_ns {
            return Err(MsgError::TimeBackwards);
        }
        let gap = h.seq - self.seq - 1;
        let dt_ns = h.t_ns - self.t_ns;
        // At most one frame per microsecond (the plant file's limit).
        if gap > dt_ns / 1_000 + SEQ_SLACK {
            return Err(MsgError::Future);
        }
        for (i, ax) in f.axes().iter().enumerate() {
            let Some(de) = ax
                .edge_total
                .checked_sub(self.edge_total[i])
                .filter(|de| *de >= ax.n_edges as u64)
            else {
                return Err(MsgError::CountJump);
            };
            let dc = ax.count.abs_diff(self.count[i]);
            if dc > de || (de - dc) % 2 != 0 {
                return Err(MsgError::Motion);
            }
            let v = max_velocity[i];
            if v.is_finite()
                && dc as f64 * resolution[i] > v * dt_ns as f64 * 1e-9 + 2.0 * resolution[i]
            {
                return Err(MsgError::Motion);
            }
        }
        Ok(gap)
    }

    fn record(&mut self, f: &EncoderFrame) {
        self.valid = true;
        self.epoch = f.header.epoch;
        self.seq = f.header.seq;
        self.t_ns = f.header.t_ns;
        for (i, ax) in f.axes().iter().enumerate() {
            self.count[i] = ax.count;
            self.edge_total[i] = ax.edge_total;
        }
    }
}

/// Where the control law is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// No valid frame since start (or since frames stopped): zero output.
    Waiting,
    /// Estimator, governor and feedback run from the measured start.
    Running,
    /// A fault latched: zero output with `SAFE_STOP` until re-armed.
    Fault,
}

/// The loop's state.
pub struct ControlCore {
    n: usize,
    period_ns: u64,
    resolution: [f64; MAX_AXES],
    limit: [f64; MAX_AXES],
    estimator: Box<dyn Estimator>,
    governor: Box<dyn Governor>,
    pid: Pid,
    batch: EdgeBatch,
    /// The accepted stream (what the law runs on).
    accepted: History,
    /// Every frame that passed the structural checks: tells whether the
    /// newest frames are valid among themselves (a fault's cause gone).
    seen: History,
    sup: Supervision,
    fault: Option<Fault>,
    /// The newest seen frame was valid among the frames seen, recent, and
    /// without the plant's fault flag.
    frame_ok: bool,
    /// Tick time at which `frame_ok` was last set, ns.
    ok_seen_t_ns: u64,
    /// Frames since the last tick that were `frame_ok`.
    ok_frames: u32,
    /// Frames received since the last tick, valid or not.
    arrived_frames: u32,
    /// Refused frames in a row.
    invalid_run: u32,
    /// Latest time a frame may carry (lockstep: set by the clock before a
    /// drain).
    horizon_ns: u64,
    /// Real time: frames may be this far ahead of `CLOCK_MONOTONIC`, read
    /// when a frame looks late (a loop pre-empted between a clock read and
    /// the drain must not refuse the frames of that gap).
    clock_window_ns: Option<u64>,
    rearm_requested: bool,
    /// Ticks in a row the cause of the fault has been gone.
    cause_gone_ticks: u64,
    /// Rest detection on the seen frames: the time and counts at the start
    /// of the current window, and whether the last full window was still.
    rest_ref: Option<(u64, [i64; MAX_AXES])>,
    at_rest: bool,
    /// Resume the governor (after a re-arm) rather than start it.
    resume: bool,
    last_tick: Option<u64>,
    last_t_ns: u64,
    window_ticks: u64,
    window_missed: u64,
    /// A valid frame has been taken in since start (or since the last
    /// restart after frames stopped).
    have_frame: bool,
    /// Frames taken in since the last tick.
    fresh_frames: u32,
    newest_edge_ns: u64,
    plant_flags: u32,
    phase: Phase,
    status: u32,
    estimate: Estimate,
    setpoint: Setpoint,
    u: [f64; MAX_AXES],
    demanded: [f64; MAX_AXES],
    command_seq: u64,
    telemetry_seq: u64,
    /// This controller's source epoch in its commands and telemetry.
    epoch: u64,
    /// The flight recorder's tap: every input the core takes is recorded
    /// through it ([`super::flight`]).
    flight: Option<Tap>,
    /// Replay: the clock reading the next check takes (recorded).
    scripted_now: Option<u64>,
    /// Counters since start.
    pub counters: Counters,
}

impl core::fmt::Debug for ControlCore {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ControlCore")
            .field("estimator", &self.estimator.name())
            .field("governor", &self.governor.name())
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl ControlCore {
    /// `n` axes (outputs = inputs), per-output resolution, per-input limit.
    ///
    /// # Panics
    /// If the slices are shorter than `n` or `n > MAX_AXES`.
    pub fn new(
        n: usize,
        period_ns: u64,
        resolution: &[f64],
        limit: &[f64],
        estimator: Box<dyn Estimator>,
        governor: Box<dyn Governor>,
        pid: Pid,
    ) -> Self {
        assert!(n <= MAX_AXES && resolution.len() >= n && limit.len() >= n);
        let mut r = [0.0; MAX_AXES];
        r[..n].copy_from_slice(&resolution[..n]);
        let mut l = [0.0; MAX_AXES];
        l[..n].copy_from_slice(&limit[..n]);
        Self {
            n,
            period_ns,
            resolution: r,
            limit: l,
            estimator,
            governor,
            pid,
            batch: EdgeBatch {
                n_axes: n,
                ..Default::default()
            },
            accepted: History::default(),
            seen: History::default(),
            sup: Supervision::off(),
            fault: None,
            frame_ok: false,
            ok_seen_t_ns: 0,
            ok_frames: 0,
            arrived_frames: 0,
            invalid_run: 0,
            horizon_ns: u64::MAX,
            clock_window_ns: None,
            rearm_requested: false,
            cause_gone_ticks: 0,
            rest_ref: None,
            at_rest: false,
            resume: false,
            last_tick: None,
            last_t_ns: 0,
            window_ticks: 0,
            window_missed: 0,
            have_frame: false,
            fresh_frames: 0,
            newest_edge_ns: 0,
            plant_flags: 0,
            phase: Phase::Waiting,
            status: 0,
            estimate: Estimate::default(),
            setpoint: Setpoint::default(),
            u: [0.0; MAX_AXES],
            demanded: [0.0; MAX_AXES],
            command_seq: 0,
            telemetry_seq: 0,
            epoch: 1,
            flight: None,
            scripted_now: None,
            counters: Counters::default(),
        }
    }

    /// Record every input from now on through `tap`.
    pub fn record_to(&mut self, tap: Tap) {
        self.flight = Some(tap);
    }

    /// The flight recorder's tap, if recording.
    #[inline]
    pub fn flight_mut(&mut self) -> Option<&mut Tap> {
        self.flight.as_mut()
    }

    /// Replay: the next clock reading the core takes is `t_ns` (the one the
    /// recording holds), not `CLOCK_MONOTONIC`.
    pub fn script_now(&mut self, t_ns: u64) {
        self.scripted_now = Some(t_ns);
    }

    /// The core's own clock reading (the real-time frame horizon):
    /// scripted in a replay, recorded when recording.
    #[inline]
    fn now(&mut self, window_ns: Option<u64>) -> u64 {
        let t = self
            .scripted_now
            .take()
            .unwrap_or_else(crate::rt::clock::now_ns);
        if let Some(tap) = &mut self.flight {
            tap.clock(t, window_ns);
        }
        t
    }

    /// This controller's epoch (stamped on its commands).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// Names of the estimator and the governor.
    pub fn part_names(&self) -> (&'static str, &'static str) {
        (self.estimator.name(), self.governor.name())
    }

    /// The estimator's divergences, fallbacks and restarts so far.
    pub fn estimator_stats(&self) -> crate::estimator::EstimatorStats {
        self.estimator.stats()
    }

    /// Axes.
    pub fn n_axes(&self) -> usize {
        self.n
    }

    /// A valid frame has been seen.
    pub fn have_frame(&self) -> bool {
        self.have_frame
    }

    /// Frames taken in since the last tick.
    pub fn fresh_frames(&self) -> u32 {
        self.fresh_frames
    }

    /// Latch time of the newest valid frame, ns.
    pub fn frame_t_ns(&self) -> u64 {
        self.batch.frame_t_ns
    }

    /// Newest edge time (or frame time if no edge) of this tick's input.
    pub fn newest_input_ns(&self) -> u64 {
        self.newest_edge_ns
    }

    /// This tick's setpoint (what the governor wrote).
    pub fn setpoint(&self) -> &Setpoint {
        &self.setpoint
    }

    /// This tick's command per input before the clamp (feedback plus
    /// feedforward): what the law asked the amplifier for.
    pub fn demanded(&self) -> &[f64] {
        &self.demanded[..self.n]
    }

    /// Supervise with `sup` (the daemon; the default is
    /// [`Supervision::off`]).
    pub fn supervise(&mut self, sup: Supervision) {
        self.sup = sup;
    }

    /// Stamp this controller's commands and telemetry with `epoch`.
    pub fn set_epoch(&mut self, epoch: u64) {
        self.epoch = epoch.max(1);
    }

    /// The latest time a frame taken in from now on may carry (lockstep:
    /// the time the last command asked for).
    pub fn set_horizon(&mut self, t_ns: u64) {
        if let Some(tap) = &mut self.flight {
            tap.horizon(t_ns);
        }
        self.horizon_ns = t_ns;
        self.clock_window_ns = None;
    }

    /// Real time: no frame may be more than `window_ns` ahead of
    /// `CLOCK_MONOTONIC` (read when a frame is later than the last read).
    pub fn set_clock_horizon(&mut self, window_ns: u64) {
        self.clock_window_ns = Some(window_ns);
        self.horizon_ns = self.now(Some(window_ns)) + window_ns;
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Ask for a re-arm: honoured at the next tick if a fault is latched and
    /// its cause is gone, refused (counted) otherwise.
    pub fn request_rearm(&mut self) {
        if let Some(tap) = &mut self.flight {
            tap.arm();
        }
        self.rearm_requested = true;
    }

    /// Frames received since the last tick, valid or not (lockstep: the
    /// plant has answered).
    pub fn arrived_frames(&self) -> u32 {
        self.arrived_frames
    }

    /// Frames since the last tick that show a healthy plant (valid among
    /// the frames seen, whatever the accepted stream says): what keeps the
    /// input from going stale.
    pub fn ok_frames(&self) -> u32 {
        self.ok_frames
    }

    fn latch(&mut self, code: u32, t_ns: u64) {
        if self.fault.is_some() {
            return;
        }
        let tick = self.last_tick.map_or(0, |t| t + 1);
        let f = Fault { code, tick, t_ns };
        if let Some(tap) = &mut self.flight {
            tap.fault(code, tick, t_ns);
        }
        self.fault = Some(f);
        self.counters.faults += 1;
        self.counters.first_fault.get_or_insert(f);
        self.phase = Phase::Fault;
        self.cause_gone_ticks = 0;
    }

    /// Validate `f` and take its edges into the tick's batch. A refused
    /// frame changes nothing but the counters (and may latch a fault).
    #[inline]
    pub fn ingest(&mut self, f: &EncoderFrame) -> Result<(), MsgError> {
        if let Some(tap) = &mut self.flight {
            tap.frame(f);
        }
        self.arrived_frames = self.arrived_frames.saturating_add(1);
        let r = self.check(f);
        if let Err(e) = r {
            self.counters.frames_invalid += 1;
            self.counters.invalid_by_reason[e.index()] += 1;
            self.status |= status_bits::INVALID_INPUT;
            self.invalid_run = self.invalid_run.saturating_add(1);
            match e {
                MsgError::Mode => {
                    self.latch(fault_codes::MODE_MISMATCH, f.header.t_ns);
                }
                MsgError::Epoch if f.header.epoch != 0 && self.sup.supervised => {
                    self.latch(fault_codes::NEW_EPOCH, f.header.t_ns);
                }
                _ => {}
            }
            if self.invalid_run >= self.sup.max_invalid_frames {
                self.latch(fault_codes::INVALID_FRAMES, f.header.t_ns);
            }
            return Err(e);
        }
        self.invalid_run = 0;
        let gap = r.unwrap_or(0);
        if gap > 0 {
            self.counters.frames_lost += gap;
            self.status |= status_bits::LOST_INPUT;
        }
        let first = !self.accepted.valid;
        for (i, ax) in f.axes().iter().enumerate() {
            if !first {
                let expected = self.accepted.edge_total[i] + ax.n_edges as u64;
                if ax.edge_total > expected {
                    self.counters.edges_lost += ax.edge_total - expected;
                    self.batch.overflow[i] = true;
                    self.status |= status_bits::LOST_INPUT;
                }
            }
            for e in ax.edges() {
                self.batch.push(i, *e);
                self.newest_edge_ns = self.newest_edge_ns.max(e.t_ns);
            }
            self.batch.counts[i] = ax.count;
        }
        self.accepted.record(f);
        if f.axes().iter().all(|a| a.n_edges == 0) {
            self.newest_edge_ns = self.newest_edge_ns.max(f.header.t_ns);
        }
        self.batch.frame_t_ns = f.header.t_ns;
        self.plant_flags = f.flags;
        if f.flags & frame_flags::FAULT != 0 && self.sup.supervised {
            self.latch(fault_codes::PLANT_FAULT, f.header.t_ns);
        }
        self.have_frame = true;
        self.fresh_frames += 1;
        self.counters.frames_received += 1;
        Ok(())
    }

    /// The checks of the module docs; `Ok(gap)` with the frames missing
    /// before `f`. Also keeps the seen stream (whether the newest frames
    /// are valid among themselves).
    fn check(&mut self, f: &EncoderFrame) -> Result<u64, MsgError> {
        f.validate(self.n)?;
        if let Some(lockstep) = self.sup.lockstep
            && (f.flags & frame_flags::LOCKSTEP != 0) != lockstep
        {
            return Err(MsgError::Mode);
        }
        if f.header.t_ns > self.horizon_ns
            && let Some(w) = self.clock_window_ns
        {
            self.horizon_ns = self.now(None) + w;
        }
        if f.header.t_ns > self.horizon_ns {
            return Err(MsgError::Future);
        }
        let n = self.n;
        let (res, vmax) = (self.resolution, self.sup.max_velocity);
        let (res, vmax) = (&res[..n], &vmax[..n]);
        let consistent = self.seen.check(f, res, vmax).is_ok();
        if !consistent {
            self.rest_ref = None;
            self.at_rest = false;
        }
        self.watch_rest(f);
        self.seen.record(f);
        self.frame_ok = consistent && f.flags & frame_flags::FAULT == 0;
        if self.frame_ok {
            self.ok_frames += 1;
        }
        self.accepted.check(f, res, vmax)
    }

    /// Rest detection: over every window of [`REST_WINDOW_NS`] of frame
    /// time, no axis moved more than [`REST_COUNTS`] counts. A re-arm waits
    /// for a stage at rest: starting over "from the measured position, at
    /// rest" on a stage still coasting would brake it with a step.
    fn watch_rest(&mut self, f: &EncoderFrame) {
        let counts = |f: &EncoderFrame| {
            let mut c = [0i64; MAX_AXES];
            for (i, a) in f.axes().iter().enumerate() {
                c[i] = a.count;
            }
            c
        };
        match self.rest_ref {
            Some((t0, c0)) if f.header.t_ns >= t0 => {
                if f.header.t_ns - t0 >= REST_WINDOW_NS {
                    let c = counts(f);
                    self.at_rest = (0..self.n).all(|i| c[i].abs_diff(c0[i]) <= REST_COUNTS);
                    self.rest_ref = Some((f.header.t_ns, c));
                }
            }
            _ => self.rest_ref = Some((f.header.t_ns, counts(f))),
        }
    }

    /// Where the control law is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Start the control law at tick time `t_ns` from the measured position
    /// (the counts of the newest frame), at rest: estimator, governor (reset
    /// at start-up, resumed after a re-arm) and feedback reset; the edges
    /// seen so far are consumed.
    pub fn start(&mut self, t_ns: u64) {
        let n = self.n;
        let counts = self.batch.counts;
        self.estimator.reset(self.batch.frame_t_ns, &counts[..n]);
        self.batch.clear();
        for i in 0..n {
            self.estimate.position[i] = counts[i] as f64 * self.resolution[i];
            self.estimate.velocity[i] = 0.0;
        }
        if self.resume {
            self.governor.resume(t_ns, &self.estimate);
        } else {
            self.governor.reset(t_ns, &self.estimate);
        }
        self.resume = false;
        self.pid.reset();
        self.phase = Phase::Running;
    }

    /// Deadline budget: `tick` jumps where deadlines were missed.
    fn account_deadlines(&mut self, tick: u64, t_ns: u64) {
        if let Some(last) = self.last_tick {
            let missed = tick.saturating_sub(last + 1);
            let running = self.phase == Phase::Running;
            if running && missed > self.sup.max_missed_consecutive {
                self.latch(fault_codes::DEADLINES, t_ns);
            }
            self.window_missed += missed;
            self.window_ticks += missed + 1;
            if self.window_ticks >= self.sup.window_ticks {
                let share = self.window_missed as f64 / self.window_ticks as f64;
                if running && share > self.sup.max_missed_share {
                    self.latch(fault_codes::DEADLINES, t_ns);
                }
                self.window_ticks = 0;
                self.window_missed = 0;
            }
        }
        self.last_tick = Some(tick);
        self.last_t_ns = t_ns;
    }

    /// In `Fault`: re-arm if asked (or on its own after the hold-off) and
    /// the cause is gone. `true` if re-armed.
    fn try_rearm(&mut self, t_ns: u64, stale: bool) -> bool {
        let recent = t_ns.saturating_sub(self.ok_seen_t_ns) <= self.sup.frame_timeout_ns;
        let gone = self.frame_ok && recent && !stale && self.at_rest;
        self.cause_gone_ticks = if gone { self.cause_gone_ticks + 1 } else { 0 };
        let auto =
            self.sup.auto_rearm_ticks > 0 && self.cause_gone_ticks >= self.sup.auto_rearm_ticks;
        let asked = core::mem::take(&mut self.rearm_requested);
        if !(gone && (asked || auto)) {
            if asked {
                self.counters.rearms_refused += 1;
            }
            return false;
        }
        self.fault = None;
        self.counters.rearms += 1;
        self.phase = Phase::Waiting;
        self.have_frame = false;
        // The newest frames are the truth now: a new epoch, a count that
        // jumped, a sequence that restarted.
        self.accepted = History::default();
        self.batch.clear();
        self.invalid_run = 0;
        self.window_ticks = 0;
        self.window_missed = 0;
        self.resume = true;
        true
    }

    /// Tick `tick` at tick time `t_ns`, the estimate taken at `t_est_ns`
    /// (>= every edge of the batch): with `stale` input (no healthy frame
    /// for longer than the timeout, real time) the fault `frame_timeout`;
    /// in a fault zero output with `SAFE_STOP` until re-armed; waiting
    /// without a frame, zero output with `STARTING`; at the first frame the
    /// law starts ([`ControlCore::start`]); then the command. Writes `cmd`
    /// and the per-tick part of `tel`.
    #[inline]
    pub fn step(
        &mut self,
        tick: u64,
        t_ns: u64,
        t_est_ns: u64,
        stale: bool,
        cmd: &mut ActuatorCommand,
        tel: &mut Telemetry,
    ) {
        if self.ok_frames > 0 {
            self.ok_seen_t_ns = t_ns;
        }
        self.account_deadlines(tick, t_ns);
        if stale && self.phase != Phase::Fault {
            self.latch(fault_codes::FRAME_TIMEOUT, t_ns);
        }
        if self.phase == Phase::Fault {
            if !self.try_rearm(t_ns, stale) {
                self.safe_stop_tick(tick, t_ns, cmd, tel);
                return;
            }
        } else if core::mem::take(&mut self.rearm_requested) {
            // Nothing to re-arm.
            self.counters.rearms_refused += 1;
        }
        if self.phase == Phase::Waiting {
            if !self.have_frame {
                self.idle(
                    tick,
                    t_ns,
                    command_flags::STARTING,
                    status_bits::NO_FRAMES,
                    cmd,
                    tel,
                );
                return;
            }
            self.start(t_ns);
        }
        self.control(tick, t_ns, t_est_ns, cmd, tel);
    }

    /// The control law of one tick (running).
    #[inline]
    fn control(
        &mut self,
        tick: u64,
        t_ns: u64,
        t_est_ns: u64,
        cmd: &mut ActuatorCommand,
        tel: &mut Telemetry,
    ) {
        let n = self.n;
        self.estimator.update(
            t_est_ns.max(self.batch.frame_t_ns),
            &self.batch,
            &mut self.estimate,
        );
        if self.estimate.status != 0 {
            self.status |= status_bits::ESTIMATOR_FAULT;
        }
        self.governor
            .step(tick, t_ns, &self.estimate, &mut self.setpoint);
        let mut e = [0.0; MAX_AXES];
        for i in 0..n {
            e[i] = self.setpoint.position[i] - self.estimate.position[i];
            let finite =
                self.estimate.position[i].is_finite() && self.estimate.velocity[i].is_finite();
            if !finite && self.sup.supervised {
                self.latch(fault_codes::NON_FINITE, t_ns);
            } else if e[i].abs() > self.sup.following_error[i] {
                self.latch(fault_codes::FOLLOWING_ERROR, t_ns);
            }
        }
        if self.setpoint.exhausted && self.sup.supervised {
            self.latch(fault_codes::QP_EXHAUSTED, t_ns);
        }
        let mut u = [0.0; MAX_AXES];
        self.pid.step(&e[..n], &mut u[..n]);
        for i in 0..n {
            let raw = u[i] + self.setpoint.feedforward[i];
            self.demanded[i] = raw;
            let l = self.limit[i];
            // A non-finite command (a diverged estimator) becomes zero, and
            // a fault where supervised.
            let v = if raw.is_finite() {
                raw.clamp(-l, l)
            } else {
                if self.sup.supervised {
                    self.latch(fault_codes::NON_FINITE, t_ns);
                }
                0.0
            };
            if v != raw {
                self.status |= status_bits::SATURATED;
            }
            u[i] = v;
        }
        if self.setpoint.fallback {
            self.status |= status_bits::QP_FALLBACK;
        }
        if self.setpoint.done {
            self.status |= status_bits::DONE;
        }
        if self.phase == Phase::Fault {
            // Latched this tick: nothing of this law goes out.
            self.safe_stop_tick(tick, t_ns, cmd, tel);
            return;
        }
        self.u = u;
        self.fill_command(tick, t_ns, 0, cmd);
        self.fill_telemetry(tick, t_ns, tel);
    }

    /// A tick in the fault state: zero output with `SAFE_STOP`.
    fn safe_stop_tick(
        &mut self,
        tick: u64,
        t_ns: u64,
        cmd: &mut ActuatorCommand,
        tel: &mut Telemetry,
    ) {
        self.idle(
            tick,
            t_ns,
            command_flags::SAFE_STOP,
            status_bits::SAFE_STOP,
            cmd,
            tel,
        );
    }

    /// A tick without control: zero output with `flags` (STARTING before the
    /// first frame, SAFE_STOP in a fault or on shutdown).
    fn idle(
        &mut self,
        tick: u64,
        t_ns: u64,
        flags: u32,
        status: u32,
        cmd: &mut ActuatorCommand,
        tel: &mut Telemetry,
    ) {
        self.u = [0.0; MAX_AXES];
        self.status |= status;
        self.fill_command(tick, t_ns, flags, cmd);
        self.fill_telemetry(tick, t_ns, tel);
    }

    fn fill_command(&mut self, tick: u64, t_ns: u64, flags: u32, cmd: &mut ActuatorCommand) {
        *cmd = ActuatorCommand {
            header: Header::new(Source::Controller, self.epoch, self.command_seq, t_ns),
            tick,
            frame_seq: if self.accepted.valid {
                self.accepted.seq
            } else {
                u64::MAX
            },
            next_t_ns: t_ns + self.period_ns,
            n_axes: self.n as u32,
            flags,
            voltage: self.u,
        };
        self.command_seq += 1;
    }

    fn fill_telemetry(&mut self, tick: u64, t_ns: u64, tel: &mut Telemetry) {
        let n = self.n;
        if self.plant_flags & frame_flags::WATCHDOG != 0 {
            self.status |= status_bits::PLANT_WATCHDOG;
        }
        tel.header = Header::new(Source::Controller, self.epoch, self.telemetry_seq, t_ns);
        self.telemetry_seq += 1;
        tel.tick = tick;
        tel.frames_received = self.counters.frames_received;
        tel.frames_lost = self.counters.frames_lost;
        tel.frames_invalid = self.counters.frames_invalid;
        tel.n_axes = n as u32;
        if let Some(f) = self.fault {
            self.status |= status_bits::FAULT | status_bits::SAFE_STOP;
            tel.fault = f.code;
            tel.fault_t_ns = f.t_ns;
        } else {
            tel.fault = fault_codes::NONE;
            tel.fault_t_ns = 0;
        }
        tel.rearms = self.counters.rearms as u32;
        tel.status = self.status;
        for i in 0..n {
            tel.measured[i] = self.batch.counts[i] as f64 * self.resolution[i];
            tel.position[i] = self.estimate.position[i];
            tel.velocity[i] = self.estimate.velocity[i];
            tel.reference[i] = self.setpoint.position[i];
            tel.command[i] = self.u[i];
        }
        tel.estimator_status = self.estimate.status;
        tel.qp_status = self.setpoint.qp.status;
        tel.qp_iterations = self.setpoint.qp.iterations;
        tel.qp_active = self.setpoint.qp.active;
        tel.qp_solve_ns = self.setpoint.qp.solve_ns;
        tel.path_param = self.setpoint.path_param;
        tel.contour_error = self.setpoint.contour_error;
    }

    /// After the command went out at `t_ns`: tell the estimator the input
    /// now held, and start the next tick's batch.
    #[inline]
    pub fn after_publish(&mut self, t_ns: u64) {
        if let Some(tap) = &mut self.flight {
            tap.input_time(t_ns);
        }
        if self.phase == Phase::Running {
            self.estimator.apply_input(t_ns, &self.u[..self.n]);
        }
        self.batch.clear();
        self.fresh_frames = 0;
        self.ok_frames = 0;
        self.arrived_frames = 0;
        self.newest_edge_ns = 0;
        self.status = 0;
    }

    /// Lockstep command 0: zero output, `STARTING`, `next_t_ns = 0` (the
    /// plant answers with its frame at time 0 without advancing).
    pub fn starting_command(&mut self) -> ActuatorCommand {
        self.u = [0.0; MAX_AXES];
        let mut c = ActuatorCommand::default();
        self.fill_command(0, 0, command_flags::STARTING, &mut c);
        c.next_t_ns = 0;
        c
    }

    /// The safe-stop command that ends a run.
    pub fn safe_stop_command(&mut self, tick: u64, t_ns: u64) -> ActuatorCommand {
        self.u = [0.0; MAX_AXES];
        let mut c = ActuatorCommand::default();
        self.fill_command(tick, t_ns, command_flags::SAFE_STOP, &mut c);
        // Lockstep: do not advance the plant any further.
        c.next_t_ns = t_ns;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo_path::Hold;
    use crate::estimator::Quantized;
    use crate::feedback::PidGains;
    use shared_msgs::Edge;

    fn core() -> ControlCore {
        ControlCore::new(
            1,
            1_000_000,
            &[1e-6],
            &[0.5],
            Box::new(Quantized::new(&[1e-6])),
            Box::<Hold>::default(),
            Pid::new(
                &[PidGains {
                    kp: 1e5,
                    ..Default::default()
                }],
                1e-3,
            ),
        )
    }

    fn frame(seq: u64, t: u64, total: u64, edges: &[(u64, i64)], count: i64) -> EncoderFrame {
        let mut f = EncoderFrame {
            header: Header::new(Source::SimPlant, 1, seq, t),
            n_axes: 1,
            ..Default::default()
        };
        f.axes[0].edge_total = total - edges.len() as u64;
        f.axes[0].count = count;
        for &(t_ns, count) in edges {
            f.axes[0].push_edge(Edge { t_ns, count });
        }
        f
    }

    #[test]
    fn counts_lost_frames_lost_edges_and_refuses_bad_ones() {
        let mut c = core();
        assert!(c.ingest(&frame(0, 100, 0, &[], 0)).is_ok());
        assert!(c.ingest(&frame(1, 200, 1, &[(150, 1)], 1)).is_ok());
        // Frame 2 lost (with its 2 edges): seq 3 shows the gap, edge_total the edges.
        assert!(c.ingest(&frame(3, 400, 4, &[(390, 2)], 2)).is_ok());
        assert_eq!(c.counters.frames_lost, 1);
        assert_eq!(c.counters.edges_lost, 2);
        // Replay, time going backwards, wrong axis count: refused, counted by reason.
        assert_eq!(c.ingest(&frame(3, 500, 4, &[], 2)), Err(MsgError::Sequence));
        assert_eq!(
            c.ingest(&frame(4, 300, 4, &[], 2)),
            Err(MsgError::TimeBackwards)
        );
        let mut bad = frame(4, 500, 4, &[], 2);
        bad.n_axes = 2;
        assert_eq!(c.ingest(&bad), Err(MsgError::AxisCount));
        assert_eq!(c.counters.frames_invalid, 3);
        assert_eq!(c.counters.invalid_by_reason[MsgError::Sequence.index()], 1);
        assert_eq!(c.counters.frames_received, 3);
        assert_eq!(c.frame_t_ns(), 400);
    }

    #[test]
    fn holds_the_start_and_pushes_back_with_a_clamped_command() {
        let mut c = core();
        let mut cmd = ActuatorCommand::default();
        let mut tel = Telemetry::default();
        c.ingest(&frame(0, 1_000, 0, &[], 10)).unwrap();
        c.step(0, 1_000, 1_000, false, &mut cmd, &mut tel);
        assert_eq!(cmd.voltage[0], 0.0);
        assert_eq!(tel.reference[0], 10.0 * 1e-6);
        assert_eq!(cmd.validate(1), Ok(()));
        c.after_publish(1_000);
        // Displaced by 2 counts: P pushes back, 1e5 * 2e-6 = 0.2 V.
        c.ingest(&frame(1, 2_000, 2, &[(1_500, 11), (1_800, 12)], 12))
            .unwrap();
        c.step(1, 2_000, 2_000, false, &mut cmd, &mut tel);
        assert!((cmd.voltage[0] + 0.2).abs() < 1e-12);
        assert_eq!(cmd.header.seq, 1);
        assert_eq!(cmd.next_t_ns, 1_002_000);
        c.after_publish(2_000);
        // Displaced by 10 counts: 1 V wanted, clamped to the 0.5 V limit.
        let edges: Vec<(u64, i64)> = (13..=20).map(|k| (2_000 + k as u64, k)).collect();
        c.ingest(&frame(2, 3_000, 10, &edges, 20)).unwrap();
        c.step(2, 3_000, 3_000, false, &mut cmd, &mut tel);
        assert_eq!(cmd.voltage[0], -0.5);
        assert!(tel.status & status_bits::SATURATED != 0);
        let stop = c.safe_stop_command(3, 4_000);
        assert!(stop.safe_stop() && stop.voltage[0] == 0.0 && stop.next_t_ns == 4_000);
    }

    fn supervised() -> ControlCore {
        let mut c = core();
        c.supervise(Supervision {
            supervised: true,
            lockstep: Some(true),
            max_invalid_frames: 3,
            following_error: [50e-6; MAX_AXES],
            max_velocity: [f64::INFINITY; MAX_AXES],
            max_missed_consecutive: 5,
            max_missed_share: 0.5,
            window_ticks: 100,
            auto_rearm_ticks: 0,
            frame_timeout_ns: 3_000_000,
        });
        c
    }

    /// A lockstep frame of one axis at rest at `count`, `total` edges so far.
    fn lock_frame(seq: u64, t: u64, total: u64, count: i64) -> EncoderFrame {
        let mut f = frame(seq, t, total, &[], count);
        f.flags = frame_flags::LOCKSTEP;
        f
    }

    /// One tick at `k` ms with frame `f` (seq `k`, rest at `count`).
    fn tick(c: &mut ControlCore, k: u64, f: &EncoderFrame) -> (ActuatorCommand, Telemetry) {
        let (mut cmd, mut tel) = (ActuatorCommand::default(), Telemetry::default());
        let _ = c.ingest(f);
        let t = k * 1_000_000;
        c.step(k, t, t, false, &mut cmd, &mut tel);
        c.after_publish(t);
        (cmd, tel)
    }

    fn faulted(cmd: &ActuatorCommand, tel: &Telemetry, code: u32) -> bool {
        cmd.safe_stop()
            && cmd.voltage[0] == 0.0
            && tel.status & status_bits::FAULT != 0
            && tel.fault == code
    }

    #[test]
    fn a_count_change_without_edges_is_refused_and_repeated_ones_latch_a_fault() {
        let mut c = supervised();
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        // 10^6 counts, no edge: refused (the edges bound the count change).
        let jump = lock_frame(1, 1_000_000, 0, 1_000_000);
        assert_eq!(c.ingest(&jump), Err(MsgError::Motion));
        assert_eq!(c.counters.invalid_by_reason[MsgError::Motion.index()], 1);
        // Parity: 3 edges cannot net 2 counts.
        let mut odd = frame(1, 1_000_000, 3, &[(10, 1), (20, 2)], 2);
        odd.flags = frame_flags::LOCKSTEP;
        assert_eq!(c.ingest(&odd), Err(MsgError::Motion));
        // The genuine frame after them is taken.
        let (cmd, _) = tick(&mut c, 1, &lock_frame(1, 1_000_000, 0, 0));
        assert!(!cmd.safe_stop() && c.phase() == Phase::Running);
        // A plant that keeps reporting the jump: three in a row latch.
        let mut last = (cmd, Telemetry::default());
        for k in 2..5 {
            last = tick(&mut c, k, &lock_frame(k, k * 1_000_000, 0, 1_000_000));
        }
        assert!(faulted(&last.0, &last.1, fault_codes::INVALID_FRAMES));
    }

    #[test]
    fn one_crafted_frame_in_the_future_or_far_ahead_in_sequence_blocks_nothing() {
        let mut c = supervised();
        c.set_horizon(0);
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        c.set_horizon(1_000_000);
        assert_eq!(
            c.ingest(&lock_frame(1, 3_000_000_000, 0, 0)),
            Err(MsgError::Future)
        );
        assert_eq!(
            c.ingest(&lock_frame(1 << 62, 1_000_000, 0, 0)),
            Err(MsgError::Future)
        );
        for k in 1..20 {
            c.set_horizon(k * 1_000_000);
            let (cmd, _) = tick(&mut c, k, &lock_frame(k, k * 1_000_000, 0, 0));
            assert!(!cmd.safe_stop(), "tick {k}");
        }
        assert_eq!(c.counters.frames_invalid, 2);
        assert_eq!(c.counters.frames_lost, 0);
    }

    #[test]
    fn a_new_epoch_latches_and_a_rearm_adopts_it_bumplessly() {
        let mut c = supervised();
        tick(&mut c, 0, &lock_frame(0, 0, 0, 40));
        tick(&mut c, 1, &lock_frame(1, 1_000_000, 0, 40));
        // The plant restarted: a new epoch, sequence and time from 0, the
        // stage 7 counts away.
        let restarted = |seq: u64| {
            let mut f = lock_frame(seq, seq * 1_000_000, 0, 47);
            f.header.epoch = 2;
            f
        };
        let (cmd, tel) = tick(&mut c, 2, &restarted(0));
        assert!(faulted(&cmd, &tel, fault_codes::NEW_EPOCH));
        // Latched: frames of the new epoch do not drive anything; a re-arm
        // before the stage is known to be at rest (10 ms of frames) is
        // refused.
        c.request_rearm();
        let (cmd, tel) = tick(&mut c, 3, &restarted(1));
        assert!(faulted(&cmd, &tel, fault_codes::NEW_EPOCH));
        assert_eq!(c.counters.rearms_refused, 1);
        for k in 4..14 {
            let (cmd, tel) = tick(&mut c, k, &restarted(k - 2));
            assert!(faulted(&cmd, &tel, fault_codes::NEW_EPOCH));
        }
        // Re-arm: healthy and still, so it is honoured; the law starts at
        // the next frame from where the stage is: zero command.
        c.request_rearm();
        let (cmd, tel) = tick(&mut c, 14, &restarted(12));
        assert_eq!(tel.fault, fault_codes::NONE);
        assert_eq!(tel.rearms, 1);
        assert!(cmd.flags & command_flags::STARTING != 0 || !cmd.safe_stop());
        let (cmd, tel) = tick(&mut c, 15, &restarted(13));
        assert!(!cmd.safe_stop() && cmd.voltage[0].abs() < 1e-12);
        assert_eq!(tel.reference[0], 47.0 * 1e-6);
        assert_eq!(
            c.counters.first_fault.map(|f| f.code),
            Some(fault_codes::NEW_EPOCH)
        );
    }

    #[test]
    fn a_rearm_waits_for_a_stage_at_rest() {
        let mut c = supervised();
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        let mut f = lock_frame(1, 1_000_000, 0, 0);
        f.flags |= frame_flags::FAULT;
        tick(&mut c, 1, &f);
        // Coasting: 5 counts per ms, with the edges to match.
        let mut count = 0i64;
        for k in 2..30u64 {
            let edges: Vec<(u64, i64)> = (1..=5)
                .map(|j| (k * 1_000_000 - 500 + j as u64, count + j))
                .collect();
            count += 5;
            let mut f = frame(k, k * 1_000_000, 5 * (k - 1), &edges, count);
            f.flags = frame_flags::LOCKSTEP;
            c.request_rearm();
            let (_, tel) = tick(&mut c, k, &f);
            assert_eq!(
                tel.fault,
                fault_codes::PLANT_FAULT,
                "re-armed while moving at tick {k}"
            );
        }
        assert!(c.counters.rearms_refused >= 28);
    }

    #[test]
    fn a_stale_input_latches_and_a_rearm_waits_for_the_cause_to_go() {
        let mut c = supervised();
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        let (mut cmd, mut tel) = (ActuatorCommand::default(), Telemetry::default());
        c.step(1, 1_000_000, 1_000_000, true, &mut cmd, &mut tel);
        c.after_publish(1_000_000);
        assert!(faulted(&cmd, &tel, fault_codes::FRAME_TIMEOUT));
        // Asked while frames are still missing: refused, still latched.
        c.request_rearm();
        c.step(2, 2_000_000, 2_000_000, true, &mut cmd, &mut tel);
        c.after_publish(2_000_000);
        assert!(faulted(&cmd, &tel, fault_codes::FRAME_TIMEOUT));
        assert_eq!(c.counters.rearms_refused, 1);
        // Frames again (10 ms of them, at rest), but no request: it stays
        // latched (no auto re-arm).
        for k in 3..15 {
            let (cmd, tel) = tick(&mut c, k, &lock_frame(k, k * 1_000_000, 0, 0));
            assert!(faulted(&cmd, &tel, fault_codes::FRAME_TIMEOUT));
        }
        c.request_rearm();
        let (_, tel) = tick(&mut c, 15, &lock_frame(15, 15_000_000, 0, 0));
        assert_eq!(tel.fault, fault_codes::NONE);
    }

    #[test]
    fn auto_rearm_after_its_hold_off() {
        let mut c = supervised();
        c.sup.auto_rearm_ticks = 3;
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        let mut f = lock_frame(1, 1_000_000, 0, 0);
        f.flags |= frame_flags::FAULT;
        let (cmd, tel) = tick(&mut c, 1, &f);
        assert!(faulted(&cmd, &tel, fault_codes::PLANT_FAULT));
        let mut first_clear = None;
        for k in 2..30 {
            let (_, tel) = tick(&mut c, k, &lock_frame(k, k * 1_000_000, 0, 0));
            if tel.fault == 0 && first_clear.is_none() {
                first_clear = Some(k);
            }
        }
        // At rest known at 10 ms (the first full window), then three
        // healthy ticks.
        assert_eq!(first_clear, Some(12));
        assert_eq!(c.counters.rearms, 1);
    }

    #[test]
    fn other_clock_mode_following_error_and_deadlines_latch() {
        let mut c = supervised();
        let (cmd, tel) = tick(&mut c, 0, &frame(0, 0, 0, &[], 0));
        assert!(faulted(&cmd, &tel, fault_codes::MODE_MISMATCH));

        // The Hold governor holds the start; a stage 60 um away (60 counts
        // of 1 um, moved with its edges) is beyond the 50 um limit.
        let mut c = supervised();
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        let edges: Vec<(u64, i64)> = (1..=60).map(|k| (k as u64 * 1_000, k)).collect();
        let mut f = frame(1, 1_000_000, 60, &edges, 60);
        f.flags = frame_flags::LOCKSTEP;
        let (cmd, tel) = tick(&mut c, 1, &f);
        assert!(faulted(&cmd, &tel, fault_codes::FOLLOWING_ERROR));

        let mut c = supervised();
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        // 6 deadlines missed in one go (the budget is 5).
        let (cmd, tel) = tick(&mut c, 7, &lock_frame(1, 7_000_000, 0, 0));
        assert!(faulted(&cmd, &tel, fault_codes::DEADLINES));

        // Every other deadline missed for a second: share 0.5 is not more
        // than 0.5; two in three is.
        let mut c = supervised();
        let mut k = 0;
        let mut seq = 0;
        while k < 300 && c.fault().is_none() {
            tick(&mut c, k, &lock_frame(seq, k * 1_000_000, 0, 0));
            k += 3;
            seq += 1;
        }
        assert_eq!(c.fault().map(|f| f.code), Some(fault_codes::DEADLINES));
    }

    /// A governor that breaks on purpose from tick `at`: a non-finite
    /// feedforward (`nan`), or no plan left (`exhausted`, as the contour MPC
    /// reports when its QP failed for longer than its last plan reaches).
    struct Breaks {
        at: u64,
        nan: bool,
    }

    impl Governor for Breaks {
        fn name(&self) -> &'static str {
            "breaks"
        }

        fn reset(&mut self, _t_ns: u64, _estimate: &Estimate) {}

        fn step(&mut self, tick: u64, _t_ns: u64, estimate: &Estimate, out: &mut Setpoint) {
            *out = Setpoint {
                position: estimate.position,
                ..Setpoint::default()
            };
            if tick >= self.at {
                if self.nan {
                    out.feedforward[0] = f64::NAN;
                } else {
                    out.exhausted = true;
                }
            }
        }
    }

    #[test]
    fn a_non_finite_command_or_an_exhausted_plan_latches_with_zero_output() {
        for (nan, code) in [
            (true, fault_codes::NON_FINITE),
            (false, fault_codes::QP_EXHAUSTED),
        ] {
            let mut c = ControlCore::new(
                1,
                1_000_000,
                &[1e-6],
                &[0.5],
                Box::new(Quantized::new(&[1e-6])),
                Box::new(Breaks { at: 3, nan }),
                Pid::new(&[PidGains::default()], 1e-3),
            );
            c.supervise(supervised().sup);
            for k in 0..3 {
                let (cmd, tel) = tick(&mut c, k, &lock_frame(k, k * 1_000_000, 0, 0));
                assert!(!cmd.safe_stop() && tel.fault == 0, "tick {k}");
            }
            let (cmd, tel) = tick(&mut c, 3, &lock_frame(3, 3_000_000, 0, 0));
            assert!(faulted(&cmd, &tel, code), "{:?}", c.fault());
            assert!(cmd.voltage.iter().all(|v| *v == 0.0));
            // Latched: the next ticks stay at zero with the same reason.
            let (cmd, tel) = tick(&mut c, 4, &lock_frame(4, 4_000_000, 0, 0));
            assert!(faulted(&cmd, &tel, code));
        }
    }

    #[test]
    fn a_move_faster_than_the_plant_files_max_velocity_is_refused() {
        let mut c = supervised();
        // 1 mm/s: 1 um (one count) per ms, plus two counts of slack.
        c.sup.max_velocity[0] = 1e-3;
        tick(&mut c, 0, &lock_frame(0, 0, 0, 0));
        let edges = |n: i64| (1..=n).map(|k| (k as u64 * 10_000, k)).collect::<Vec<_>>();
        // 10 counts in 1 ms, every edge present: the edges allow it, the
        // stage cannot do it.
        let mut f = frame(1, 1_000_000, 10, &edges(10), 10);
        f.flags = frame_flags::LOCKSTEP;
        assert_eq!(c.ingest(&f), Err(MsgError::Motion));
        let mut f = frame(1, 1_000_000, 2, &edges(2), 2);
        f.flags = frame_flags::LOCKSTEP;
        assert!(c.ingest(&f).is_ok());
    }
}
