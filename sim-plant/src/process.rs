//! The sim-plant process: the [`sim_plant::Plant`] on the bus.
//!
//! * **real time**: a loop on `CLOCK_MONOTONIC` absolute deadlines at
//!   `sim.frame-rate-hz`. Each frame: propagate to the deadline with the
//!   held input, latch and publish the encoder frame and the truth, then
//!   read the latched command (a new sequence number = a new command) and
//!   hold it from the deadline on, so a command takes effect at the next
//!   frame boundary, as an amplifier updating at the sensor rate would. Late
//!   frames are counted, the missed deadlines skipped and the phase kept
//!   (the plant still propagates the whole elapsed time exactly). The
//!   command watchdog zeroes the drive when no new valid command came for
//!   `sim.watchdog-ms` and flags the frames until one comes. `plant/heartbeat`
//!   is notified every 100 ms (liveness).
//! * **lockstep**: simulated time from 0. On `controller/wake` (or on its own
//!   10 ms poll) the plant reads the latched command; a new valid one is held
//!   and the plant advances exactly to its `next_t_ns`, publishes the frame
//!   and the truth at that time and notifies `plant/heartbeat` ("frame
//!   ready"). Deterministic, and as fast as both processes can go.
//!
//! A command is refused (counted, never applied) if it fails
//! `ActuatorCommand::validate` or, in lockstep, asks to go back in time.
//! `SAFE_STOP` drives zero and flags the frames. Voltages beyond the plant
//! file's `input[j].limit` are clamped to it (an amplifier's saturation) and
//! counted (`commands_clamped`).
//!
//! Both loops consult one [`Faults`] schedule (`--fault`, see
//! `sim_plant::faults`) on one code path: `poll` at the frame time about to
//! be latched, then `die`/`stall`, the command faults in `hold`, the frame
//! faults in `publish`. Fired faults are counted in the stats
//! (`faults_injected`) and listed on stderr at exit, never printed from the
//! frame loop.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shared_msgs::ipc::{Bus, CommandReader, Ipc, IpcError};
use shared_msgs::plant::PlantDescription;
use shared_msgs::rt::ClockMode;
use shared_msgs::rt::clock::{now_ns, sleep_until_ns};
use shared_msgs::rt::setup::{self, RtReport, RtRequest};
use shared_msgs::{
    ActuatorCommand, Domain, EncoderFrame, Header, MAX_AXES, PlantTruth, ServiceKind, Source,
    frame_flags,
};
use sim_plant::faults::{Faults, FrameAction};
use sim_plant::{Plant, PlantSimError};

/// Why the process could not run.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// The model cannot be emulated.
    #[error(transparent)]
    Plant(#[from] PlantSimError),
    /// iceoryx2 set-up failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A refused real-time step with `--rt-fatal`.
    #[error(transparent)]
    Rt(#[from] setup::RtError),
}

/// Counters of a run, printed as one JSON line at exit.
#[derive(Clone, Debug, Default)]
pub struct Stats {
    /// Frames published (sent successfully; a `duplicate` counts twice,
    /// a `drop`ped frame not at all).
    pub frames: u64,
    /// Commands applied.
    pub commands: u64,
    /// Commands refused.
    pub commands_invalid: u64,
    /// Commands with a voltage beyond its input limit (clamped to it, or
    /// under `no-limits` applied as it is).
    pub commands_clamped: u64,
    /// Lockstep under `ignore-commands`: commands that only clocked the
    /// plant.
    pub commands_ignored: u64,
    /// Real time: commands overwritten before the plant saw them (sequence
    /// gaps; harmless for a latched register, shown for diagnosis).
    pub commands_skipped: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Real time: late frames, and deadlines skipped by them.
    pub overruns: u64,
    /// See `overruns`.
    pub missed_frames: u64,
    /// Publish or notify calls that failed.
    pub publish_errors: u64,
    /// Simulated time at exit, ns.
    pub t_end_ns: u64,
    /// Real-time set-up.
    pub rt: Option<RtReport>,
    /// Fired injections per kind, in the order of `FaultKind::ALL`.
    pub faults_injected: [u64; sim_plant::faults::FaultKind::ALL.len()],
}

struct Ports {
    bus: Bus,
    frames: iceoryx2::port::publisher::Publisher<Ipc, EncoderFrame, ()>,
    truth: iceoryx2::port::publisher::Publisher<Ipc, PlantTruth, ()>,
    command: CommandReader,
    heartbeat: iceoryx2::port::notifier::Notifier<Ipc>,
    wake: iceoryx2::port::listener::Listener<Ipc>,
}

/// A process run.
pub struct Process {
    plant: Plant,
    n_inputs: usize,
    frame_period_ns: u64,
    watchdog_ns: u64,
    ports: Ports,
    frame: EncoderFrame,
    truth: PlantTruth,
    last_seq: Option<u64>,
    /// Sequence of the newest command applied (echoed in the frames; a
    /// refused command is seen, never applied, never echoed).
    applied_seq: Option<u64>,
    last_cmd: ActuatorCommand,
    safe_stop: bool,
    frame_seq: u64,
    /// This run's source epoch (`Header::epoch`).
    epoch: u64,
    /// The `--fault` schedule.
    faults: Faults,
    /// Plant edge totals at the last `new-epoch` (reported totals start
    /// from them).
    edge_base: [u64; MAX_AXES],
    /// The frame on the wire (the latched one with the frame faults).
    out: EncoderFrame,
    /// `reorder`: the frame held back, if any.
    held: Option<EncoderFrame>,
    /// Counters.
    pub stats: Stats,
}

impl core::fmt::Debug for Process {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Process")
            .field("domain", self.ports.bus.domain())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// What the latest look at the command register found.
enum Latest {
    /// Nothing new.
    Same,
    /// A new valid command.
    New(ActuatorCommand),
    /// A new but refused command.
    Refused,
}

impl Process {
    /// Build the plant and its ports.
    pub fn new(
        desc: &PlantDescription,
        domain: &Domain,
        faults: Faults,
    ) -> Result<Self, ProcessError> {
        let plant = Plant::new(desc)?;
        let bus = Bus::new(domain, "sim-plant")?;
        let ports = Ports {
            frames: bus.encoder_publisher()?,
            truth: bus.truth_publisher()?,
            command: bus.command_reader()?,
            heartbeat: bus.notifier(ServiceKind::Heartbeat)?,
            wake: bus.listener(ServiceKind::CommandReady)?,
            bus,
        };
        Ok(Self {
            n_inputs: desc.inputs.len(),
            frame_period_ns: (1e9 / desc.sim.frame_rate_hz).round() as u64,
            watchdog_ns: (desc.sim.watchdog_ms * 1e6) as u64,
            plant,
            ports,
            frame: EncoderFrame::default(),
            truth: PlantTruth::default(),
            last_seq: None,
            applied_seq: None,
            last_cmd: ActuatorCommand::default(),
            safe_stop: false,
            frame_seq: 0,
            epoch: shared_msgs::rt::new_epoch(),
            faults,
            edge_base: [0; MAX_AXES],
            out: EncoderFrame::default(),
            held: None,
            stats: Stats::default(),
        })
    }

    fn look(&mut self) -> Latest {
        let c = self.ports.command.read();
        if c.header.version == 0 || Some(c.header.seq) == self.last_seq {
            // Never written, or already seen.
            return Latest::Same;
        }
        if let Some(prev) = self.last_seq
            && c.header.seq > prev + 1
        {
            self.stats.commands_skipped += c.header.seq - prev - 1;
        }
        self.last_seq = Some(c.header.seq);
        match c.validate(self.n_inputs) {
            Ok(()) => Latest::New(c),
            Err(_) => {
                self.stats.commands_invalid += 1;
                Latest::Refused
            }
        }
    }

    fn hold(&mut self, c: &ActuatorCommand) {
        let fx = *self.faults.persistent();
        self.safe_stop = c.safe_stop() && !fx.ignore_safe_stop;
        if self.safe_stop {
            self.plant.set_input(&[0.0; MAX_AXES]);
        } else if self.plant.set_input_with(c.voltage(), !fx.no_limits) > 0 {
            self.stats.commands_clamped += 1;
        }
        self.last_cmd = *c;
        self.applied_seq = Some(c.header.seq);
        self.stats.commands += 1;
    }

    /// Fire the faults due at `t_rel_ns` (plant time since the start) and
    /// act on the process-level ones. Returns true after a stall.
    fn process_faults(&mut self, t_rel_ns: u64) -> bool {
        self.faults.poll(t_rel_ns);
        if self.faults.take_die() {
            let _ = writeln!(
                std::io::stderr(),
                "sim-plant: fault injected at {:.3} s: die",
                t_rel_ns as f64 * 1e-9
            );
            // SAFETY: `_exit` ends the process at once, as a crash would: no
            // destructors, no atexit handlers, no flush; that is the point.
            // Nothing after it runs, so no Rust invariant can be observed
            // broken.
            unsafe { libc::_exit(137) };
        }
        let stall = self.faults.take_stall_ns();
        if stall > 0 {
            std::thread::sleep(Duration::from_nanos(stall));
            return true;
        }
        false
    }

    fn send(&mut self, frame: &EncoderFrame) {
        if self.ports.frames.send_copy(*frame).is_err() {
            self.stats.publish_errors += 1;
        } else {
            self.stats.frames += 1;
        }
    }

    fn publish(&mut self, flags: u32) {
        let t = self.plant.time_ns();
        let restarted = self.faults.take_new_epoch();
        if restarted {
            // A restarted bridge: fresh epoch, sequence and edge totals, no
            // history (no edges, no applied command yet in its first frame;
            // the latched command is not applied twice, which keeps one
            // frame per lockstep command).
            let old = self.epoch;
            while self.epoch == old {
                self.epoch = shared_msgs::rt::new_epoch();
            }
            self.frame_seq = 0;
            self.edge_base = self.plant.edge_totals();
            self.clear_edges();
        }
        self.frame_seq = self.frame_seq.wrapping_add(self.faults.take_seq_jump());
        let fx = *self.faults.persistent();
        let applied = self.applied_seq.unwrap_or(u64::MAX);
        self.frame.header = Header::new(Source::SimPlant, self.epoch, self.frame_seq, t);
        self.frame.flags = flags
            | if self.safe_stop {
                frame_flags::SAFE_STOP
            } else {
                0
            };
        self.frame.command_seq = applied;
        // The drive held over the interval that ends here (a new command is
        // held only after this frame is out).
        self.frame.drive = [0.0; MAX_AXES];
        self.frame.drive[..self.n_inputs].copy_from_slice(&self.plant.input()[..self.n_inputs]);
        for (a, base) in self.frame.axes.iter_mut().zip(self.edge_base) {
            a.edge_total = a.edge_total.wrapping_sub(base);
        }
        // The frame on the wire: the latched one with the frame faults.
        self.out = self.frame;
        let out = &mut self.out;
        if fx.no_echo || restarted {
            out.command_seq = u64::MAX;
        }
        if fx.wrong_mode {
            out.flags ^= frame_flags::LOCKSTEP;
        }
        if fx.plant_fault {
            out.flags |= frame_flags::FAULT;
        }
        if fx.count_offset != 0 {
            let a = &mut out.axes[0];
            a.count = a.count.wrapping_add(fx.count_offset);
            let n = a.edges().len();
            for e in &mut a.edges[..n] {
                e.count = e.count.wrapping_add(fx.count_offset);
            }
        }
        out.header.t_ns = t.saturating_add_signed(self.faults.take_time_jump_ns());
        let out = self.out;
        match self.faults.frame_action() {
            FrameAction::Drop => {}
            FrameAction::HoldBack => self.held = Some(out),
            a @ (FrameAction::Publish | FrameAction::Duplicate) => {
                self.send(&out);
                if a == FrameAction::Duplicate {
                    self.send(&out);
                }
                if let Some(h) = self.held.take() {
                    self.send(&h);
                }
            }
        }
        // The truth is not faulted: every latched frame, the applied command.
        self.plant.truth(&mut self.truth);
        self.truth.header = Header::new(Source::SimPlant, self.epoch, self.frame_seq, t);
        self.truth.command_seq = applied;
        if self.ports.truth.send_copy(self.truth).is_err() {
            self.stats.publish_errors += 1;
        }
        self.frame_seq = self.frame_seq.wrapping_add(1);
    }

    fn clear_edges(&mut self) {
        for a in &mut self.frame.axes {
            a.clear_edges();
        }
    }

    /// Lockstep until `stop`.
    pub fn run_lockstep(&mut self, stop: &AtomicBool) {
        self.plant.set_time_origin(0);
        while !stop.load(Ordering::Relaxed) {
            match self.look() {
                Latest::Same => {
                    let _ = self
                        .ports
                        .wake
                        .timed_wait(|_| {}, Duration::from_millis(10));
                    continue;
                }
                Latest::Refused => continue,
                Latest::New(c) => {
                    if c.next_t_ns < self.plant.time_ns() && !c.safe_stop() {
                        // Asks to go back in time: refused.
                        self.stats.commands_invalid += 1;
                        continue;
                    }
                    let target = c.next_t_ns;
                    // The fault time is the time of the frame this command
                    // produces; a stall delays the answer.
                    self.process_faults(target);
                    if self.faults.persistent().ignore_commands {
                        // It only clocks the plant; frames keep echoing the
                        // last applied command (`applied_seq` stays).
                        self.stats.commands_ignored += 1;
                    } else {
                        self.hold(&c);
                    }
                    self.clear_edges();
                    self.plant.advance_to(target, &mut self.frame);
                    self.publish(frame_flags::LOCKSTEP);
                    if self.ports.heartbeat.notify().is_err() {
                        self.stats.publish_errors += 1;
                    }
                }
            }
        }
        self.stats.t_end_ns = self.plant.time_ns();
        self.stats.faults_injected = *self.faults.injected();
    }

    /// Real time until `stop`.
    pub fn run_realtime(&mut self, stop: &AtomicBool) {
        let period = self.frame_period_ns;
        let t0 = now_ns();
        self.plant.set_time_origin(t0);
        let mut deadline = t0 + period;
        let mut last_cmd_ns = t0;
        let mut tripped = false;
        let mut last_beat = t0;
        while !stop.load(Ordering::Relaxed) {
            let _ = sleep_until_ns(deadline);
            let now = now_ns();
            let late = now.saturating_sub(deadline);
            if late >= period {
                // Skip the missed frames, keep the phase; the propagation
                // below still covers the whole elapsed time.
                let skipped = late / period;
                self.stats.overruns += 1;
                self.stats.missed_frames += skipped;
                deadline += skipped * period;
            }
            if self.process_faults(deadline - t0) {
                // Stalled: the next pass is late and propagates the whole
                // elapsed time, as after an overrun.
                continue;
            }
            self.clear_edges();
            self.plant.advance_to(deadline, &mut self.frame);
            let flags = if tripped { frame_flags::WATCHDOG } else { 0 };
            self.publish(flags);
            let fx = *self.faults.persistent();
            // The command for the next interval (`ignore-commands`: none;
            // the echo stays at the last applied one).
            if !fx.ignore_commands
                && let Latest::New(c) = self.look()
            {
                self.hold(&c);
                last_cmd_ns = now;
                tripped = false;
            }
            if !tripped && !fx.no_watchdog && now - last_cmd_ns > self.watchdog_ns {
                tripped = true;
                self.stats.watchdog_trips += 1;
                self.plant.set_input(&[0.0; MAX_AXES]);
            }
            if now - last_beat > 100_000_000 {
                let _ = self.ports.heartbeat.notify();
                last_beat = now;
            }
            deadline += period;
        }
        self.stats.t_end_ns = self.plant.time_ns();
        self.stats.faults_injected = *self.faults.injected();
    }

    /// The counters as JSON.
    pub fn stats_json(&self, mode: ClockMode) -> String {
        let s = &self.stats;
        let rt = match &s.rt {
            None => "null".to_string(),
            Some(r) => format!(
                "{{\"mlockall\":\"{}\",\"sched_fifo\":\"{}\",\"affinity\":\"{}\"}}",
                r.lock_memory, r.sched_fifo, r.affinity
            ),
        };
        format!(
            "{{\"process\":\"sim-plant\",\"mode\":\"{}\",\"frames\":{},\"commands\":{},\
             \"commands_invalid\":{},\"commands_clamped\":{},\"commands_ignored\":{},\
             \"commands_skipped\":{},\"watchdog_trips\":{},\
             \"overruns\":{},\"missed_frames\":{},\"publish_errors\":{},\"t_end_ns\":{},\"rt\":{},\
             \"faults_injected\":{}}}",
            mode.as_str(),
            s.frames,
            s.commands,
            s.commands_invalid,
            s.commands_clamped,
            s.commands_ignored,
            s.commands_skipped,
            s.watchdog_trips,
            s.overruns,
            s.missed_frames,
            s.publish_errors,
            s.t_end_ns,
            rt,
            self.faults.injected_json()
        )
    }

    /// One stderr line per fired fault (at exit, not from the frame loop).
    pub fn report_faults(&self, out: &mut impl Write) -> std::io::Result<()> {
        self.faults.report(out)
    }

    /// Apply real-time settings to the calling thread (real-time mode).
    pub fn apply_rt(&mut self, req: &RtRequest) -> Result<(), ProcessError> {
        let r = setup::apply(req)?;
        eprintln!("sim-plant: real-time set-up: {r}");
        self.stats.rt = Some(r);
        Ok(())
    }
}
