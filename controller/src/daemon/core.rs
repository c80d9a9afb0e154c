//! One tick of the control law, apart from transport and waiting: frame
//! intake with validation, estimate, governor, feedback, clamp, command and
//! telemetry records. Everything is preallocated; no method allocates.

use shared_msgs::{
    ActuatorCommand, EncoderFrame, Header, MAX_AXES, MsgError, SequenceTracker, Source, Telemetry,
    command_flags, frame_flags, status_bits,
};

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
}

/// Where the control law is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// No valid frame since start (or since frames stopped): zero output.
    Waiting,
    /// Estimator, governor and feedback run from the measured start.
    Running,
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
    tracker: SequenceTracker,
    edge_total: [u64; MAX_AXES],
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
            tracker: SequenceTracker::default(),
            edge_total: [0; MAX_AXES],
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
            counters: Counters::default(),
        }
    }

    /// Names of the estimator and the governor.
    pub fn part_names(&self) -> (&'static str, &'static str) {
        (self.estimator.name(), self.governor.name())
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

    /// Validate `f` and take its edges into the tick's batch. A refused
    /// frame changes nothing but the counters.
    #[inline]
    pub fn ingest(&mut self, f: &EncoderFrame) -> Result<(), MsgError> {
        let r = self.check(f);
        if let Err(e) = r {
            self.counters.frames_invalid += 1;
            self.counters.invalid_by_reason[e.index()] += 1;
            self.status |= status_bits::INVALID_INPUT;
            return r;
        }
        let gap = self.tracker.accept(&f.header).unwrap_or(0);
        if gap > 0 {
            self.counters.frames_lost += gap;
            self.status |= status_bits::LOST_INPUT;
        }
        let first = !self.have_frame;
        for (i, ax) in f.axes().iter().enumerate() {
            if !first {
                let expected = self.edge_total[i] + ax.n_edges as u64;
                if ax.edge_total > expected {
                    self.counters.edges_lost += ax.edge_total - expected;
                    self.batch.overflow[i] = true;
                    self.status |= status_bits::LOST_INPUT;
                }
            }
            self.edge_total[i] = ax.edge_total;
            for e in ax.edges() {
                self.batch.push(i, *e);
                self.newest_edge_ns = self.newest_edge_ns.max(e.t_ns);
            }
            self.batch.counts[i] = ax.count;
        }
        if f.axes().iter().all(|a| a.n_edges == 0) {
            self.newest_edge_ns = self.newest_edge_ns.max(f.header.t_ns);
        }
        self.batch.frame_t_ns = f.header.t_ns;
        self.plant_flags = f.flags;
        self.have_frame = true;
        self.fresh_frames += 1;
        self.counters.frames_received += 1;
        Ok(())
    }

    fn check(&self, f: &EncoderFrame) -> Result<(), MsgError> {
        f.validate(self.n)?;
        // Sequence and time against a copy: only an accepted frame moves the
        // tracker.
        let mut t = self.tracker;
        t.accept(&f.header)?;
        if self.have_frame {
            for (i, ax) in f.axes().iter().enumerate() {
                // The running edge count never decreases (a plant restart
                // must use a new domain or restart the controller).
                if ax.edge_total < self.edge_total[i] + ax.n_edges as u64 {
                    return Err(MsgError::CountJump);
                }
            }
        }
        Ok(())
    }

    /// Where the control law is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Forget the frames seen, so the next valid frame restarts estimator
    /// and governor (real time: frames stopped for longer than the timeout).
    pub fn restart(&mut self) {
        self.phase = Phase::Waiting;
        self.have_frame = false;
        self.batch.clear();
    }

    /// Start the control law at tick time `t_ns` from the measured position
    /// (the counts of the newest frame), at rest: estimator, governor and
    /// feedback reset; the edges seen so far are consumed.
    pub fn start(&mut self, t_ns: u64) {
        let n = self.n;
        let counts = self.batch.counts;
        self.estimator.reset(self.batch.frame_t_ns, &counts[..n]);
        self.batch.clear();
        for i in 0..n {
            self.estimate.position[i] = counts[i] as f64 * self.resolution[i];
            self.estimate.velocity[i] = 0.0;
        }
        self.governor.reset(t_ns, &self.estimate);
        self.pid.reset();
        self.phase = Phase::Running;
    }

    /// Tick `tick` at tick time `t_ns`, the estimate taken at `t_est_ns`
    /// (>= every edge of the batch): with `stale` input (frames stopped for
    /// longer than the timeout) zero output with `SAFE_STOP` and back to
    /// waiting; waiting without a frame, zero output with `STARTING`; at the
    /// first frame the law starts ([`ControlCore::start`]); then the
    /// command. Writes `cmd` and the per-tick part of `tel`.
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
        if stale {
            self.restart();
            self.idle(
                tick,
                t_ns,
                command_flags::SAFE_STOP,
                status_bits::NO_FRAMES,
                cmd,
                tel,
            );
            return;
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
        }
        let mut u = [0.0; MAX_AXES];
        self.pid.step(&e[..n], &mut u[..n]);
        for i in 0..n {
            let raw = u[i] + self.setpoint.feedforward[i];
            self.demanded[i] = raw;
            let l = self.limit[i];
            // A non-finite command (a diverged estimator) becomes zero.
            let v = if raw.is_finite() {
                raw.clamp(-l, l)
            } else {
                0.0
            };
            if v != raw {
                self.status |= status_bits::SATURATED;
            }
            u[i] = v;
        }
        self.u = u;
        if self.setpoint.fallback {
            self.status |= status_bits::QP_FALLBACK;
        }
        if self.setpoint.done {
            self.status |= status_bits::DONE;
        }
        self.fill_command(tick, t_ns, 0, cmd);
        self.fill_telemetry(tick, t_ns, tel);
    }

    /// A tick without control: zero output with `flags` (STARTING before the
    /// first frame, SAFE_STOP when frames stopped or on shutdown).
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
            frame_seq: self.tracker.last_seq().unwrap_or(u64::MAX),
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
        if self.phase == Phase::Running {
            self.estimator.apply_input(t_ns, &self.u[..self.n]);
        }
        self.batch.clear();
        self.fresh_frames = 0;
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
}
