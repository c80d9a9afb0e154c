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
//! bridge_template -- --plant FILE --domain D`), and sim-plant's real-time
//! loop (`sim-plant/src/process.rs`) is the reference the checker is tested
//! on.
//!
//! Publishing copies the frame (`send_copy`), which allocates 48 B per
//! sample inside iceoryx2: fine for a bridge process, which is not the
//! controller's loop.

use core::sync::atomic::{AtomicBool, Ordering};
use std::string::String;
use std::vec::Vec;

use crate::ipc::{Bus, IpcError};
use crate::msgs::{
    ActuatorCommand, AxisFrame, EncoderFrame, Header, MAX_AXES, Source, frame_flags,
};
use crate::names::{Domain, ServiceKind};
use crate::plant::PlantDescription;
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
    /// Latch the encoders at `t_ns` (`CLOCK_MONOTONIC` ns, the frame time):
    /// per output, in the plant file's order, set `count`, and push every
    /// edge since the previous read with its latched time
    /// ([`AxisFrame::push_edge`] keeps `edge_total` and `count`; edge times
    /// within the previous frame time and `t_ns`, oldest first). The
    /// runner clears the edges of the previous frame before the call.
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
}

/// Counters of a bridge run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Frames published.
    pub frames: u64,
    /// Commands applied.
    pub commands: u64,
    /// Commands refused (not valid).
    pub commands_invalid: u64,
    /// Commands with a value beyond an input limit (clamped).
    pub commands_clamped: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Late frames, and the deadlines they skipped.
    pub overruns: u64,
    /// See `overruns`.
    pub missed_frames: u64,
    /// Device read or write errors.
    pub device_errors: u64,
    /// Failed publishes.
    pub publish_errors: u64,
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
    let (_, m, p) = desc.dims();
    let bus = Bus::new(domain, name)?;
    let frames = bus.encoder_publisher()?;
    let commands = bus.command_reader()?;
    let heartbeat = bus.notifier(ServiceKind::Heartbeat)?;
    let mut limit = [0.0; MAX_AXES];
    for (l, i) in limit.iter_mut().zip(&desc.inputs) {
        *l = i.limit;
    }
    let period = ((1e9 / desc.sim.frame_rate_hz).round() as u64).max(1);
    let watchdog = (desc.sim.watchdog_ms * 1e6) as u64;
    let epoch = crate::rt::new_epoch();
    let mut s = BridgeStats::default();
    let mut frame = EncoderFrame {
        n_axes: p as u32,
        ..EncoderFrame::default()
    };
    let mut held = [0.0; MAX_AXES];
    let (mut last_seen, mut applied) = (None::<u64>, u64::MAX);
    let (mut safe_stop, mut tripped, mut failed) = (false, false, false);
    device.safe();
    let t0 = now_ns();
    let (mut deadline, mut last_cmd, mut last_beat) = (t0 + period, t0, t0);
    let mut seq = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let _ = sleep_until_ns(deadline);
        let now = now_ns();
        let late = now.saturating_sub(deadline);
        if late >= period {
            s.overruns += 1;
            s.missed_frames += late / period;
            deadline += late / period * period;
        }
        for a in &mut frame.axes[..p] {
            a.clear_edges();
        }
        if device.read(deadline, &mut frame.axes[..p]).is_err() {
            s.device_errors += 1;
            if !failed {
                device.safe();
            }
            failed = true;
        }
        if failed || tripped || safe_stop {
            held = [0.0; MAX_AXES];
        }
        frame.header = Header::new(Source::Hardware, epoch, seq, deadline);
        frame.flags = if tripped { frame_flags::WATCHDOG } else { 0 }
            | if safe_stop { frame_flags::SAFE_STOP } else { 0 }
            | if failed || device.fault() {
                frame_flags::FAULT
            } else {
                0
            };
        frame.command_seq = applied;
        frame.drive = held;
        if frames.send_copy(frame).is_err() {
            s.publish_errors += 1;
        } else {
            s.frames += 1;
        }
        seq += 1;
        // The command for the next interval.
        let c = commands.read();
        if c.header.version != 0 && Some(c.header.seq) != last_seen {
            last_seen = Some(c.header.seq);
            if c.validate(m).is_err() {
                s.commands_invalid += 1;
            } else if failed {
                // A failed device stays at zero drive until the bridge is
                // restarted; nothing is applied, nothing echoed.
            } else {
                apply(&c, &limit[..m], device, &mut held, &mut s, &mut failed);
                safe_stop = c.safe_stop();
                applied = c.header.seq;
                last_cmd = now;
                tripped = false;
            }
        }
        if !tripped && now - last_cmd > watchdog {
            tripped = true;
            s.watchdog_trips += 1;
            device.safe();
            held = [0.0; MAX_AXES];
        }
        if now - last_beat > 100_000_000 {
            let _ = heartbeat.notify();
            last_beat = now;
        }
        deadline += period;
    }
    device.safe();
    Ok(s)
}

/// Drive a valid command: `SAFE_STOP` is zero drive, anything else is
/// clamped to the limits.
fn apply<D: Device>(
    c: &ActuatorCommand,
    limit: &[f64],
    device: &mut D,
    held: &mut [f64; MAX_AXES],
    s: &mut BridgeStats,
    failed: &mut bool,
) {
    s.commands += 1;
    if c.safe_stop() {
        device.safe();
        *held = [0.0; MAX_AXES];
        return;
    }
    let mut u = [0.0; MAX_AXES];
    let mut clamped = false;
    for (j, l) in limit.iter().enumerate() {
        let v = c.voltage[j];
        clamped |= v.abs() > *l;
        u[j] = v.clamp(-l, *l);
    }
    s.commands_clamped += u64::from(clamped);
    if device.write(&u[..limit.len()]).is_err() {
        s.device_errors += 1;
        *failed = true;
        device.safe();
        *held = [0.0; MAX_AXES];
    } else {
        *held = u;
    }
}

/// The stats as one JSON line (no serde in this crate).
impl BridgeStats {
    /// `{"frames": ..., ...}`.
    pub fn to_json(&self) -> String {
        let fields: Vec<String> = [
            ("frames", self.frames),
            ("commands", self.commands),
            ("commands_invalid", self.commands_invalid),
            ("commands_clamped", self.commands_clamped),
            ("watchdog_trips", self.watchdog_trips),
            ("overruns", self.overruns),
            ("missed_frames", self.missed_frames),
            ("device_errors", self.device_errors),
            ("publish_errors", self.publish_errors),
        ]
        .iter()
        .map(|(k, v)| std::format!("\"{k}\":{v}"))
        .collect();
        std::format!("{{{}}}", fields.join(","))
    }
}
