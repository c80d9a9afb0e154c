//! The sim-plant process: the [`sim_plant::Plant`] on the bus, as a device
//! of the bridge runner (`shared_msgs::bridge::Runner`): everything on the
//! bus (frames, sequence, epoch, command intake and clamp, watchdog,
//! `SAFE_STOP`) is the code a hardware bridge runs; this module adds the
//! truth stream and the `--fault` switches (a `Tamper`).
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
//! Both modes consult one [`Faults`] schedule (`--fault`, see
//! `sim_plant::faults`) through the runner's `Tamper` hooks: `poll` at the
//! frame time about to be latched (`die`, `stall`), the lasting `Breaks` for
//! the command faults, `restart`, `seq_jump` and `wire` for the frame faults.
//! Fired faults are counted in the stats (`faults_injected`) and listed on
//! stderr at exit, never printed from the frame loop.

use std::io::Write;
use std::sync::atomic::AtomicBool;

use iceoryx2::port::publisher::Publisher;
use shared_msgs::bridge::{
    Breaks, BridgeStats, Delivery, Device, DeviceError, Options, Runner, Tamper,
};
use shared_msgs::ipc::{Bus, Ipc, IpcError};
use shared_msgs::plant::PlantDescription;
use shared_msgs::rt::ClockMode;
use shared_msgs::rt::setup::{self, RtReport, RtRequest};
use shared_msgs::{AxisFrame, Domain, EncoderFrame, MAX_AXES, PlantTruth, Source, frame_flags};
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

/// The plant as a bridge device, with its truth publisher.
struct SimDevice {
    plant: Plant,
    truth_port: Publisher<Ipc, PlantTruth, ()>,
    truth: PlantTruth,
    truth_errors: u64,
}

impl Device for SimDevice {
    fn start(&mut self, t0_ns: u64) {
        self.plant.set_time_origin(t0_ns);
    }

    fn read(&mut self, t_ns: u64, axes: &mut [AxisFrame]) -> Result<(), DeviceError> {
        self.plant.advance_axes(t_ns, axes);
        Ok(())
    }

    fn write(&mut self, u: &[f64]) -> Result<(), DeviceError> {
        // The runner clamped already (or, under `no-limits`, on purpose not).
        self.plant.set_input_with(u, false);
        Ok(())
    }

    fn safe(&mut self) {
        self.plant.set_input(&[0.0; MAX_AXES]);
    }

    /// The truth is not faulted: every latched frame, the applied command.
    fn latched(&mut self, frame: &EncoderFrame) {
        self.plant.truth(&mut self.truth);
        self.truth.header = frame.header;
        self.truth.command_seq = frame.command_seq;
        if self.truth_port.send_copy(self.truth).is_err() {
            self.truth_errors += 1;
        }
    }
}

/// The `--fault` schedule as the runner's [`Tamper`].
struct Injected(Faults);

impl Tamper for Injected {
    fn poll(&mut self, t_ns: u64) -> u64 {
        self.0.poll(t_ns);
        if self.0.take_die() {
            let _ = writeln!(
                std::io::stderr(),
                "sim-plant: fault injected at {:.3} s: die",
                t_ns as f64 * 1e-9
            );
            // SAFETY: `_exit` ends the process at once, as a crash would: no
            // destructors, no atexit handlers, no flush; that is the point.
            // Nothing after it runs, so no Rust invariant can be observed
            // broken.
            unsafe { libc::_exit(137) };
        }
        self.0.take_stall_ns()
    }

    fn breaks(&self) -> Breaks {
        let p = self.0.persistent();
        Breaks {
            ignore_commands: p.ignore_commands,
            no_watchdog: p.no_watchdog,
            ignore_safe_stop: p.ignore_safe_stop,
            no_limits: p.no_limits,
        }
    }

    fn restart(&mut self) -> bool {
        self.0.take_new_epoch()
    }

    fn seq_jump(&mut self) -> u64 {
        self.0.take_seq_jump()
    }

    fn wire(&mut self, out: &mut EncoderFrame) -> Delivery {
        let fx = *self.0.persistent();
        if fx.no_echo {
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
        out.header.t_ns = out
            .header
            .t_ns
            .saturating_add_signed(self.0.take_time_jump_ns());
        match self.0.frame_action() {
            FrameAction::Drop => Delivery::Drop,
            FrameAction::HoldBack => Delivery::HoldBack,
            FrameAction::Duplicate => Delivery::Twice,
            FrameAction::Publish => Delivery::Once,
        }
    }
}

/// A process run.
pub struct Process {
    runner: Runner,
    device: SimDevice,
    faults: Injected,
    /// Real-time set-up, if asked for.
    rt: Option<RtReport>,
    /// Keeps the node (and so every port) alive.
    bus: Bus,
}

impl core::fmt::Debug for Process {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Process")
            .field("domain", self.bus.domain())
            .field("runner", &self.runner)
            .finish_non_exhaustive()
    }
}

impl Process {
    /// Build the plant and its ports.
    pub fn new(
        desc: &PlantDescription,
        domain: &Domain,
        mode: ClockMode,
        faults: Faults,
    ) -> Result<Self, ProcessError> {
        let plant = Plant::new(desc)?;
        let bus = Bus::new(domain, "sim-plant")?;
        let device = SimDevice {
            plant,
            truth_port: bus.truth_publisher()?,
            truth: PlantTruth::default(),
            truth_errors: 0,
        };
        let opts = Options {
            source: Source::SimPlant,
            mode,
        };
        Ok(Self {
            runner: Runner::new(desc, &bus, opts)?,
            device,
            faults: Injected(faults),
            rt: None,
            bus,
        })
    }

    /// Run until `stop`, in the mode given to [`Process::new`].
    pub fn run(&mut self, stop: &AtomicBool) {
        self.runner.run(&mut self.device, &mut self.faults, stop);
    }

    /// The counters as one JSON line: the runner's (with the truth's
    /// publish errors), the plant time at exit, the real-time set-up and
    /// the faults fired.
    pub fn stats_json(&self, mode: ClockMode) -> String {
        let mut s: BridgeStats = self.runner.stats.clone();
        s.publish_errors += self.device.truth_errors;
        let rt = match &self.rt {
            None => "null".to_string(),
            Some(r) => format!(
                "{{\"mlockall\":\"{}\",\"sched_fifo\":\"{}\",\"affinity\":\"{}\"}}",
                r.lock_memory, r.sched_fifo, r.affinity
            ),
        };
        format!(
            "{{\"process\":\"sim-plant\",\"mode\":\"{}\",{},\"t_end_ns\":{},\"rt\":{},\
             \"faults_injected\":{}}}",
            mode.as_str(),
            s.json_members(),
            self.device.plant.time_ns(),
            rt,
            self.faults.0.injected_json()
        )
    }

    /// One stderr line per fired fault (at exit, not from the frame loop).
    pub fn report_faults(&self, out: &mut impl Write) -> std::io::Result<()> {
        self.faults.0.report(out)
    }

    /// Apply real-time settings to the calling thread (real-time mode).
    pub fn apply_rt(&mut self, req: &RtRequest) -> Result<(), ProcessError> {
        let r = setup::apply(req)?;
        eprintln!("sim-plant: real-time set-up: {r}");
        self.rt = Some(r);
        Ok(())
    }
}
