//! The bus side of a hardware bridge: implement [`Device`] for your encoder
//! counter and amplifier, and [`run`] does everything the controller relies
//! on (see the README's "Connecting your stage" and `tools check-bridge`):
//!
//! * frames at `sim.frame-rate-hz` on `CLOCK_MONOTONIC` absolute deadlines,
//!   with consecutive sequence numbers, one epoch per process start, the
//!   echo of the applied command (`command_seq`) and the drive read-back;
//!   missed deadlines skipped and counted, never a burst;
//! * the latched command read once a frame: refused unless
//!   [`ActuatorCommand::validate`] accepts it, clamped to the plant file's
//!   input limits, `SAFE_STOP` honoured (zero drive, flagged in the frames);
//! * the command watchdog (`sim.watchdog-ms`): zero drive and the `WATCHDOG`
//!   flag until a new valid command comes;
//! * the device's fault flag (`FAULT`), a device read error (zero drive,
//!   `FAULT`), and a clean stop on the caller's stop flag (zero drive last).
//!
//! The device only reads and writes hardware; it never sees the bus. A
//! template with a fake device is `shared-msgs/examples/bridge_template.rs`
//! (`cargo run --release -p shared-msgs --features ipc --example
//! bridge_template -- --plant FILE --domain D`).
//!
//! sim-plant is this runner with a simulated device ([`Runner`] with
//! [`Options::source`] `SimPlant`): its lockstep mode (`Options::mode` `Lockstep`,
//! a frame per command at the command's `next_t_ns`, for a device that is a
//! simulation) and its `--fault` switches (a [`Tamper`]: the contract broken
//! on purpose, for testing the controller and the checker) are the only
//! parts a hardware bridge does not use. Every test that runs sim-plant runs
//! this code.
//!
//! Publishing copies the frame (`send_copy`), which allocates 48 B per
//! sample inside iceoryx2: fine for a bridge process, which is not the
//! controller's loop.

use core::sync::atomic::{AtomicBool, Ordering};
use core::time::Duration;
use std::string::String;
use std::vec::Vec;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;

use crate::ipc::{Bus, CommandReader, Ipc, IpcError};
use crate::msgs::{
    ActuatorCommand, AxisFrame, EncoderFrame, Header, MAX_AXES, Source, frame_flags,
};
use crate::names::{Domain, ServiceKind};
use crate::plant::PlantDescription;
use crate::rt::ClockMode;
use crate::rt::clock::{now_ns, sleep_until_ns};

/// What a device reports when it cannot do what was asked.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DeviceError(pub String);

/// Your hardware: an encoder counter with latched edge times and an
/// amplifier (a DAC, or a drive on a fieldbus). Called from one thread, the
/// bridge's frame loop, once a frame each: keep every call short and
/// bounded (no blocking I/O without a timeout).
pub trait Device {
    /// The frame clock starts at `t0_ns` (`CLOCK_MONOTONIC` ns in real
    /// time; 0 for a simulation in lockstep): the first [`Device::read`]
    /// covers the time from it. Called once, before the first read, with
    /// the drive safe.
    fn start(&mut self, _t0_ns: u64) {}

    /// Latch the encoders at `t_ns` (`CLOCK_MONOTONIC` ns, the frame time):
    /// per output, in the plant file's order, set `count`, and push every
    /// edge since the previous read with its latched time
    /// ([`AxisFrame::push_edge`] keeps `edge_total` and `count`; edge times
    /// within the previous frame time and `t_ns`, oldest first). The
    /// runner clears the edges of the previous frame before the call and
    /// keeps everything else of `axes` from one call to the next.
    fn read(&mut self, t_ns: u64, axes: &mut [AxisFrame]) -> Result<(), DeviceError>;

    /// Drive `u` (one value per input, the plant file's order, already
    /// validated and clamped to the limits) from now on.
    fn write(&mut self, u: &[f64]) -> Result<(), DeviceError>;

    /// Zero drive now (watchdog, `SAFE_STOP`, an error, the end). Must not
    /// fail: if the hardware has an enable line, drop it here too.
    fn safe(&mut self);

    /// The hardware reports a fault of its own (amplifier fault, encoder
    /// signal lost): the frames carry `FAULT` and the controller latches.
    fn fault(&self) -> bool {
        false
    }

    /// After every frame latched, published or not, with the frame as
    /// latched (before any [`Tamper`]): a simulation publishes its truth
    /// here. A hardware device has nothing to do.
    fn latched(&mut self, _frame: &EncoderFrame) {}
}

/// Contract breaks the runner makes on purpose when asked (sim-plant's
/// `--fault`, for testing the controller and `tools check-bridge`). A real
/// bridge breaks nothing: [`Honest`].
pub trait Tamper {
    /// A frame is about to be latched at `t_ns` since the start of the run:
    /// returns the wall time to stall now, ns (nothing is read, published
    /// or heard meanwhile; 0: none).
    fn poll(&mut self, _t_ns: u64) -> u64 {
        0
    }
    /// The breaks in force.
    fn breaks(&self) -> Breaks {
        Breaks::default()
    }
    /// From this frame on behave as a restarted bridge: a new epoch,
    /// sequence numbers and `edge_total` from 0, no edges and no echo in
    /// the first frame.
    fn restart(&mut self) -> bool {
        false
    }
    /// Add this to the sequence numbers from now on.
    fn seq_jump(&mut self) -> u64 {
        0
    }
    /// Alter the frame on the wire (the latched one stays as it was) and
    /// say how to deliver it.
    fn wire(&mut self, _out: &mut EncoderFrame) -> Delivery {
        Delivery::Once
    }
}

/// A bridge that keeps the contract.
#[derive(Clone, Copy, Debug, Default)]
pub struct Honest;

impl Tamper for Honest {}

/// Lasting contract breaks of a [`Tamper`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Breaks {
    /// Commands are not applied (real time: not even read; lockstep: they
    /// only clock the device).
    pub ignore_commands: bool,
    /// The command watchdog never trips.
    pub no_watchdog: bool,
    /// `SAFE_STOP` is applied like any other command.
    pub ignore_safe_stop: bool,
    /// Commands are applied beyond the input limits.
    pub no_limits: bool,
}

/// How a frame goes on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Delivery {
    /// Published once.
    Once,
    /// Published twice (same sequence number).
    Twice,
    /// Not published (its sequence number used up).
    Drop,
    /// Held back and published after the next one.
    HoldBack,
}

/// Counters of a bridge run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Frames published (a frame delivered twice counts twice).
    pub frames: u64,
    /// Commands applied.
    pub commands: u64,
    /// Commands refused (not valid; in lockstep also one that asks to go
    /// back in time).
    pub commands_invalid: u64,
    /// Commands with a value beyond an input limit (clamped, or under the
    /// `no_limits` break applied as they are).
    pub commands_clamped: u64,
    /// Lockstep under the `ignore_commands` break: commands that only
    /// clocked the device.
    pub commands_ignored: u64,
    /// Commands overwritten before the runner saw them (sequence gaps;
    /// harmless for a latched register, shown for diagnosis).
    pub commands_skipped: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Late frames, and the deadlines they skipped.
    pub overruns: u64,
    /// See `overruns`.
    pub missed_frames: u64,
    /// Device read or write errors.
    pub device_errors: u64,
    /// Failed publishes and notifications.
    pub publish_errors: u64,
}

/// Who the frames say they come from, and how they are clocked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Options {
    /// `Header::source` of the frames.
    pub source: Source,
    /// Real time (frames on deadlines) or lockstep (a frame per command).
    pub mode: ClockMode,
}

impl Options {
    /// A hardware bridge: real time, `Source::Hardware`.
    pub const HARDWARE: Options = Options {
        source: Source::Hardware,
        mode: ClockMode::Realtime,
    };
}

/// Run the bridge for `desc` in `domain` until `stop` is set: the node is
/// named `name` (`tools launch --no-plant` and the checker see it). Returns
/// the counters; the drive is zero on return.
pub fn run<D: Device>(
    desc: &PlantDescription,
    domain: &Domain,
    name: &str,
    device: &mut D,
    stop: &AtomicBool,
) -> Result<BridgeStats, IpcError> {
    let bus = Bus::new(domain, name)?;
    let mut r = Runner::new(desc, &bus, Options::HARDWARE)?;
    r.run(device, &mut Honest, stop);
    Ok(r.stats)
}

/// The runner: the bus ports and the contract's state (sequence, epoch,
/// the applied command, the watchdog). [`run`] is it for a hardware
/// bridge; sim-plant builds one on its own [`Bus`] (which also carries its
/// truth publisher) and runs it in either clock mode.
pub struct Runner {
    opts: Options,
    frames: Publisher<Ipc, EncoderFrame, ()>,
    commands: CommandReader,
    heartbeat: Notifier<Ipc>,
    /// `controller/wake`: lockstep's "a command is ready".
    wake: Option<Listener<Ipc>>,
    m: usize,
    p: usize,
    limit: [f64; MAX_AXES],
    period_ns: u64,
    watchdog_ns: u64,
    epoch: u64,
    seq: u64,
    /// What the device reads into (kept from frame to frame).
    raw: EncoderFrame,
    /// The frame on the wire.
    out: EncoderFrame,
    /// `Delivery::HoldBack`: the frame held back.
    held_back: Option<EncoderFrame>,
    /// `edge_total` at the last restart.
    edge_base: [u64; MAX_AXES],
    /// The drive applied over the interval being latched.
    drive: [f64; MAX_AXES],
    last_seen: Option<u64>,
    applied: u64,
    safe_stop: bool,
    tripped: bool,
    failed: bool,
    /// Time of the last frame latched (lockstep: the device's time).
    t_ns: u64,
    /// Counters.
    pub stats: BridgeStats,
}

impl core::fmt::Debug for Runner {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Runner")
            .field("opts", &self.opts)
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

impl Runner {
    /// The ports on `bus` for the plant `desc`.
    pub fn new(desc: &PlantDescription, bus: &Bus, opts: Options) -> Result<Self, IpcError> {
        let (_, m, p) = desc.dims();
        let mut limit = [0.0; MAX_AXES];
        for (l, i) in limit.iter_mut().zip(&desc.inputs) {
            *l = i.limit;
        }
        let wake = match opts.mode {
            ClockMode::Lockstep => Some(bus.listener(ServiceKind::CommandReady)?),
            ClockMode::Realtime => None,
        };
        Ok(Self {
            opts,
            frames: bus.encoder_publisher()?,
            commands: bus.command_reader()?,
            heartbeat: bus.notifier(ServiceKind::Heartbeat)?,
            wake,
            m,
            p,
            limit,
            period_ns: ((1e9 / desc.sim.frame_rate_hz).round() as u64).max(1),
            watchdog_ns: (desc.sim.watchdog_ms * 1e6) as u64,
            epoch: crate::rt::new_epoch(),
            seq: 0,
            raw: EncoderFrame {
                n_axes: p as u32,
                ..EncoderFrame::default()
            },
            out: EncoderFrame::default(),
            held_back: None,
            edge_base: [0; MAX_AXES],
            drive: [0.0; MAX_AXES],
            last_seen: None,
            applied: u64::MAX,
            safe_stop: false,
            tripped: false,
            failed: false,
            t_ns: 0,
            stats: BridgeStats::default(),
        })
    }

    /// Time of the last frame latched, ns (the start before the first).
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// Run in the clock mode of [`Options::mode`] until `stop` is set; the
    /// drive is zero on return.
    pub fn run<D: Device, T: Tamper>(&mut self, device: &mut D, tamper: &mut T, stop: &AtomicBool) {
        device.safe();
        match self.opts.mode {
            ClockMode::Realtime => self.realtime(device, tamper, stop),
            ClockMode::Lockstep => self.lockstep(device, tamper, stop),
        }
        device.safe();
    }

    /// Real time: a frame at every deadline, then the command for the next
    /// interval (a command takes effect at the next frame boundary, as an
    /// amplifier updating at the sensor rate would), then the watchdog.
    fn realtime<D: Device, T: Tamper>(
        &mut self,
        device: &mut D,
        tamper: &mut T,
        stop: &AtomicBool,
    ) {
        let period = self.period_ns;
        let t0 = now_ns();
        device.start(t0);
        self.t_ns = t0;
        let (mut deadline, mut last_cmd, mut last_beat) = (t0 + period, t0, t0);
        while !stop.load(Ordering::Relaxed) {
            let _ = sleep_until_ns(deadline);
            let now = now_ns();
            let late = now.saturating_sub(deadline);
            if late >= period {
                // Skip the missed frames, keep the phase; the device's next
                // read still covers the whole elapsed time.
                self.stats.overruns += 1;
                self.stats.missed_frames += late / period;
                deadline += late / period * period;
            }
            let stall = tamper.poll(deadline - t0);
            if stall > 0 {
                // The next pass is late, as after an overrun.
                std::thread::sleep(Duration::from_nanos(stall));
                continue;
            }
            let flags = if self.tripped {
                frame_flags::WATCHDOG
            } else {
                0
            };
            self.frame(device, tamper, deadline, flags);
            let breaks = tamper.breaks();
            // A failed device stays at zero drive until the bridge is
            // restarted: nothing is applied, nothing echoed.
            if !breaks.ignore_commands
                && let Latest::New(c) = self.look()
                && !self.failed
            {
                self.hold(&c, device, breaks);
                last_cmd = now;
                self.tripped = false;
            }
            if !self.tripped && !breaks.no_watchdog && now - last_cmd > self.watchdog_ns {
                self.tripped = true;
                self.stats.watchdog_trips += 1;
                device.safe();
                self.drive = [0.0; MAX_AXES];
            }
            if now - last_beat > 100_000_000 {
                let _ = self.heartbeat.notify();
                last_beat = now;
            }
            deadline += period;
        }
    }

    /// Lockstep (a simulated device): time from 0. On `controller/wake`
    /// (or a 10 ms poll) read the command; a new valid one is held and the
    /// device advances exactly to its `next_t_ns`, the frame is published
    /// at that time and `plant/heartbeat` notified ("frame ready"). A
    /// command that asks to go back in time is refused (a `SAFE_STOP` is
    /// applied and latched at the device's time).
    fn lockstep<D: Device, T: Tamper>(
        &mut self,
        device: &mut D,
        tamper: &mut T,
        stop: &AtomicBool,
    ) {
        device.start(0);
        self.t_ns = 0;
        while !stop.load(Ordering::Relaxed) {
            let c = match self.look() {
                Latest::New(c) => c,
                Latest::Refused => continue,
                Latest::Same => {
                    if let Some(w) = &self.wake {
                        let _ = w.timed_wait(|_| {}, Duration::from_millis(10));
                    }
                    continue;
                }
            };
            if c.next_t_ns < self.t_ns && !c.safe_stop() {
                self.stats.commands_invalid += 1;
                continue;
            }
            let t = c.next_t_ns.max(self.t_ns);
            // The fault time is the time of the frame this command produces;
            // a stall delays the answer.
            let stall = tamper.poll(t);
            if stall > 0 {
                std::thread::sleep(Duration::from_nanos(stall));
            }
            let breaks = tamper.breaks();
            if breaks.ignore_commands {
                // It only clocks the device; frames keep echoing the last
                // applied command.
                self.stats.commands_ignored += 1;
            } else if !self.failed {
                self.hold(&c, device, breaks);
            }
            self.frame(device, tamper, t, frame_flags::LOCKSTEP);
            if self.heartbeat.notify().is_err() {
                self.stats.publish_errors += 1;
            }
        }
    }

    fn look(&mut self) -> Latest {
        let c = self.commands.read();
        if c.header.version == 0 || Some(c.header.seq) == self.last_seen {
            // Never written, or already seen.
            return Latest::Same;
        }
        if let Some(prev) = self.last_seen
            && c.header.seq > prev + 1
        {
            self.stats.commands_skipped += c.header.seq - prev - 1;
        }
        self.last_seen = Some(c.header.seq);
        match c.validate(self.m) {
            Ok(()) => Latest::New(c),
            Err(_) => {
                self.stats.commands_invalid += 1;
                Latest::Refused
            }
        }
    }

    /// Drive a valid command from now on: `SAFE_STOP` is zero drive, anything
    /// else is clamped to the limits.
    fn hold<D: Device>(&mut self, c: &ActuatorCommand, device: &mut D, breaks: Breaks) {
        self.stats.commands += 1;
        self.applied = c.header.seq;
        self.safe_stop = c.safe_stop() && !breaks.ignore_safe_stop;
        if self.safe_stop {
            device.safe();
            self.drive = [0.0; MAX_AXES];
            return;
        }
        let mut u = [0.0; MAX_AXES];
        let mut beyond = false;
        for (j, l) in self.limit[..self.m].iter().enumerate() {
            let v = c.voltage[j];
            beyond |= v.abs() > *l;
            u[j] = if breaks.no_limits { v } else { v.clamp(-l, *l) };
        }
        self.stats.commands_clamped += u64::from(beyond);
        if device.write(&u[..self.m]).is_err() {
            self.stats.device_errors += 1;
            self.failed = true;
            device.safe();
            self.drive = [0.0; MAX_AXES];
        } else {
            self.drive = u;
        }
    }

    /// Latch the frame at `t_ns` from the device and deliver it.
    fn frame<D: Device, T: Tamper>(
        &mut self,
        device: &mut D,
        tamper: &mut T,
        t_ns: u64,
        flags: u32,
    ) {
        for a in &mut self.raw.axes[..self.p] {
            a.clear_edges();
        }
        if device.read(t_ns, &mut self.raw.axes[..self.p]).is_err() {
            self.stats.device_errors += 1;
            if !self.failed {
                device.safe();
            }
            self.failed = true;
        }
        if self.failed {
            self.drive = [0.0; MAX_AXES];
        }
        self.t_ns = t_ns;
        let restarted = tamper.restart();
        if restarted {
            // Fresh epoch, sequence and edge totals, no history.
            let old = self.epoch;
            while self.epoch == old {
                self.epoch = crate::rt::new_epoch();
            }
            self.seq = 0;
            for (b, a) in self.edge_base.iter_mut().zip(&mut self.raw.axes[..self.p]) {
                *b = a.edge_total;
                a.clear_edges();
            }
        }
        self.seq = self.seq.wrapping_add(tamper.seq_jump());
        let fault = self.failed || device.fault();
        let f = &mut self.raw;
        f.n_axes = self.p as u32;
        f.header = Header::new(self.opts.source, self.epoch, self.seq, t_ns);
        f.flags = flags
            | if self.safe_stop {
                frame_flags::SAFE_STOP
            } else {
                0
            }
            | if fault { frame_flags::FAULT } else { 0 };
        f.command_seq = self.applied;
        // The drive held over the interval that ends here (a new command is
        // held only after this frame is out).
        f.drive = self.drive;
        self.out = self.raw;
        for (a, base) in self.out.axes.iter_mut().zip(self.edge_base) {
            a.edge_total = a.edge_total.wrapping_sub(base);
        }
        device.latched(&self.out);
        let mut out = self.out;
        if restarted {
            // No command applied yet as far as the new epoch knows.
            out.command_seq = u64::MAX;
        }
        match tamper.wire(&mut out) {
            Delivery::Drop => {}
            Delivery::HoldBack => self.held_back = Some(out),
            d @ (Delivery::Once | Delivery::Twice) => {
                self.send(&out);
                if d == Delivery::Twice {
                    self.send(&out);
                }
                if let Some(h) = self.held_back.take() {
                    self.send(&h);
                }
            }
        }
        self.seq = self.seq.wrapping_add(1);
    }

    fn send(&mut self, frame: &EncoderFrame) {
        if self.frames.send_copy(*frame).is_err() {
            self.stats.publish_errors += 1;
        } else {
            self.stats.frames += 1;
        }
    }
}

impl BridgeStats {
    /// Every counter with its JSON key, in the order of the fields.
    pub fn fields(&self) -> [(&'static str, u64); 11] {
        [
            ("frames", self.frames),
            ("commands", self.commands),
            ("commands_invalid", self.commands_invalid),
            ("commands_clamped", self.commands_clamped),
            ("commands_ignored", self.commands_ignored),
            ("commands_skipped", self.commands_skipped),
            ("watchdog_trips", self.watchdog_trips),
            ("overruns", self.overruns),
            ("missed_frames", self.missed_frames),
            ("device_errors", self.device_errors),
            ("publish_errors", self.publish_errors),
        ]
    }

    /// The counters as JSON object members, `"frames":1,"commands":2,...`
    /// (no serde in this crate).
    pub fn json_members(&self) -> String {
        let fields: Vec<String> = self
            .fields()
            .iter()
            .map(|(k, v)| std::format!("\"{k}\":{v}"))
            .collect();
        fields.join(",")
    }

    /// `{"frames": ..., ...}`.
    pub fn to_json(&self) -> String {
        std::format!("{{{}}}", self.json_members())
    }
}
