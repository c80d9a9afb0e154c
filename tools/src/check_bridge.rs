//! `tools check-bridge`: act as the controller against a running plant or
//! hardware bridge and check, clause by clause, that it keeps the contract
//! the controller relies on. Prints a table (clause, measured, limit,
//! result) and exits 1 if any clause fails, 2 on bad flags or when no bridge
//! answers, 0 when all pass. A conformance test in the manner of fieldbus
//! test tools: run it before the first `tools launch` on a new bridge, and
//! after every change to it.
//!
//! The contract (what the controller's frame checks and fault supervision
//! assume, see the README's "Connecting your stage"):
//!
//! | clause | what is checked |
//! |---|---|
//! | `frames.rate` | median frame interval, as a rate, at least `--min-rate-hz` |
//! | `frames.jitter` | p99 deviation of the interval from its median at most 2 ms |
//! | `frames.gap` | longest interval at most 20 ms (the controller's default frame timeout) |
//! | `frames.sequence` | every frame's sequence is the previous one's plus one |
//! | `frames.epoch` | one non-zero epoch for the whole run |
//! | `frames.mode` | real-time frames (no `LOCKSTEP` flag) |
//! | `frames.clock` | frame times on `CLOCK_MONOTONIC`: none ahead of the checker's clock by more than 1 ms, none older than 1 s on arrival |
//! | `frames.structure` | `EncoderFrame::validate`: version, axis count, flags, edge counts, a finite drive read-back |
//! | `edges.in_frame` | every edge time within `[previous frame, its own frame]` |
//! | `edges.count` | the count moves by one per edge: `|dcount| <= dedges`, same parity, the newest edge at the count |
//! | `command.echo` | frames echo the newest applied command (`command_seq`); p99 latency from writing it to the first frame echoing it at most 5 ms |
//! | `command.drive` | the drive read-back equals the echoed command |
//! | `refuse.non_finite` | a command with a NaN voltage is never applied |
//! | `refuse.malformed` | a command with unknown flag bits is never applied |
//! | `limits` | a command at 1.5 x the input limits is driven at the limits (only with `--over-limit`; skipped otherwise) |
//! | `watchdog` | commands stop: frames flag `WATCHDOG` with zero drive within `sim.watchdog-ms` + 10 ms |
//! | `watchdog.recovery` | commands resume: the flag clears and the drive follows within 10 ms |
//! | `safe_stop` | a `SAFE_STOP` command (with a non-zero voltage): `SAFE_STOP` flagged, zero drive within 10 ms; a normal command after it is driven again |
//!
//! Safety: the checker never commands more than `--amplitude` times each
//! input's limit (default 5 %), in a pattern `+a, -a, -a, +a` (50 ms each)
//! whose net velocity and displacement are zero on an integrating stage,
//! except for the 10 ms of the `limits` clause, which needs `--over-limit`
//! (use a plant file whose limits are safe for the stage). It ends with
//! `SAFE_STOP`; Ctrl-C (or SIGTERM) writes `SAFE_STOP` and ends with exit
//! code 130, without a verdict. Run it with no controller in the domain.

use std::collections::VecDeque;
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use serde_json::{Value, json};
use shared_msgs::ipc::{Bus, CommandWriter, Ipc};
use shared_msgs::plant::PlantDescription;
use shared_msgs::rt::clock::now_ns;
use shared_msgs::{
    ActuatorCommand, Domain, EncoderFrame, Header, MAX_AXES, MsgError, Source, command_flags,
    frame_flags,
};

/// `tools check-bridge` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct CheckBridgeArgs {
    /// Bus domain of the running bridge (or sim-plant).
    #[arg(long, default_value = Domain::DEFAULT)]
    pub domain: String,
    /// Plant description the bridge runs with (inputs, outputs, limits,
    /// `sim.watchdog-ms`).
    #[arg(long, value_name = "FILE", default_value = "config/maps.toml")]
    pub plant: PathBuf,
    /// Length of the observation phase, s (the other clauses add about 0.5 s).
    #[arg(
        long,
        value_name = "S",
        default_value_t = 2.0,
        allow_negative_numbers = true
    )]
    pub duration: f64,
    /// Largest test drive, as a fraction of each input's limit.
    #[arg(
        long,
        value_name = "FRACTION",
        default_value_t = 0.05,
        allow_negative_numbers = true
    )]
    pub amplitude: f64,
    /// Also check the clamp: command 1.5 x the input limits for 10 ms (the
    /// bridge then drives at its limits). Only with a plant file whose
    /// limits are safe for the stage.
    #[arg(long)]
    pub over_limit: bool,
    /// Lowest acceptable frame rate, Hz (the controller's loop rate or more).
    #[arg(
        long,
        value_name = "HZ",
        default_value_t = 1000.0,
        allow_negative_numbers = true
    )]
    pub min_rate_hz: f64,
    /// How long to wait for the bridge's first frame, s.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 10.0,
        allow_negative_numbers = true
    )]
    pub timeout: f64,
    /// Also write the table as JSON to this file.
    #[arg(long, value_name = "FILE.json")]
    pub json: Option<PathBuf>,
}

/// Why the check could not run (not a failed clause).
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// A flag is out of range.
    #[error(transparent)]
    Flag(#[from] crate::FlagError),
    /// The plant file.
    #[error(transparent)]
    Plant(#[from] shared_msgs::plant::PlantFileError),
    /// The domain name.
    #[error(transparent)]
    Domain(#[from] shared_msgs::DomainError),
    /// The bus.
    #[error(transparent)]
    Ipc(#[from] shared_msgs::ipc::IpcError),
    /// Nobody publishes frames.
    #[error(
        "no frame from a bridge in domain {domain:?} within {seconds} s: is it running \
         (`sim-plant --domain {domain} --mode realtime`, or your bridge)?"
    )]
    NoBridge {
        /// The domain.
        domain: String,
        /// The timeout.
        seconds: f64,
    },
    /// The JSON file.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

impl CheckError {
    /// Exit code: 2 for bad input or no bridge, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            CheckError::Ipc(_) | CheckError::Write { .. } => 1,
            _ => 2,
        }
    }
}

/// One clause of the contract and what was measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Clause {
    /// Stable name (`frames.rate`, ...).
    pub name: &'static str,
    /// What was measured, with its unit.
    pub measured: String,
    /// The limit, with its unit.
    pub limit: String,
    /// `Some(true)` pass, `Some(false)` fail, `None` skipped.
    pub pass: Option<bool>,
}

impl Clause {
    fn new(name: &'static str, measured: String, limit: impl Into<String>, pass: bool) -> Self {
        Self {
            name,
            measured,
            limit: limit.into(),
            pass: Some(pass),
        }
    }
}

/// Longest the checker sleeps between two looks at the bus.
const POLL: Duration = Duration::from_micros(200);
/// Command period of the checker (a 1 kHz controller).
const COMMAND_PERIOD_NS: u64 = 1_000_000;
/// Latency limit of echoes, recoveries and `SAFE_STOP`, ns.
const REACT_NS: u64 = 10_000_000;
/// How long past `watchdog-ms` the watchdog phase looks, ns.
const WATCHDOG_WAIT_NS: u64 = 100_000_000;
/// How long a recovery or `SAFE_STOP` phase looks, ns.
const PHASE_WAIT_NS: u64 = 50_000_000;
/// Echo latency limit (p99), ns.
const ECHO_NS: u64 = 5_000_000;

/// Frame statistics of the whole run.
#[derive(Default)]
struct Log {
    frames: u64,
    intervals: Vec<u64>,
    sequence_breaks: u64,
    epochs: Vec<u64>,
    lockstep: u64,
    future: u64,
    stale: u64,
    ages: Vec<i64>,
    structure: u64,
    structure_first: Option<MsgError>,
    edge_window: u64,
    edge_count: u64,
    /// The previous frame (any), for the sequence.
    prev_seq: Option<u64>,
    /// The previous frame with a believable time: reference of intervals
    /// and edge windows (a frame stamped in the future is no reference).
    prev_good: Option<EncoderFrame>,
}

/// A command the checker wrote.
#[derive(Clone, Copy)]
struct Written {
    seq: u64,
    t_ns: u64,
    voltage: [f64; MAX_AXES],
    echoed: bool,
}

struct Checker {
    sub: iceoryx2::port::subscriber::Subscriber<Ipc, EncoderFrame, ()>,
    writer: CommandWriter,
    n_in: usize,
    n_out: usize,
    limits: [f64; MAX_AXES],
    epoch: u64,
    seq: u64,
    log: Log,
    /// Newest frame and the time it arrived.
    latest: Option<EncoderFrame>,
    /// The recent commands (for echoes and the drive read-back).
    written: VecDeque<Written>,
    echo_ns: Vec<u64>,
    unechoed: u64,
    drive_mismatch: u64,
    /// Frames that applied a given command (seq) while collecting.
    applied: Vec<(u64, EncoderFrame)>,
    collect_applied: bool,
    _bus: Bus,
}

fn fmt_ms(ns: f64) -> String {
    format!("{:.3} ms", ns * 1e-6)
}

fn percentile(v: &mut [u64], q: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q).round() as usize]
}

impl Checker {
    fn new(domain: &Domain, desc: &PlantDescription) -> Result<Self, CheckError> {
        shared_msgs::ipc::quiet_logs();
        let bus = Bus::new(domain, "check-bridge")?;
        let mut limits = [0.0; MAX_AXES];
        for (l, i) in limits.iter_mut().zip(&desc.inputs) {
            *l = i.limit;
        }
        Ok(Self {
            sub: bus.encoder_subscriber()?,
            writer: bus.command_writer()?,
            n_in: desc.inputs.len(),
            n_out: desc.outputs.len(),
            limits,
            epoch: shared_msgs::rt::new_epoch(),
            seq: 0,
            log: Log::default(),
            latest: None,
            written: VecDeque::new(),
            echo_ns: Vec::new(),
            unechoed: 0,
            drive_mismatch: 0,
            applied: Vec::new(),
            collect_applied: false,
            _bus: bus,
        })
    }

    /// Write a command with `voltage` (the first `n_in` entries) and
    /// `flags`; returns its sequence number.
    fn command(&mut self, voltage: &[f64], flags: u32) -> u64 {
        self.seq += 1;
        let t = now_ns();
        let mut v = [0.0; MAX_AXES];
        v[..self.n_in].copy_from_slice(&voltage[..self.n_in]);
        let c = ActuatorCommand {
            header: Header::new(Source::Controller, self.epoch, self.seq, t),
            tick: self.seq,
            frame_seq: self.latest.map_or(0, |f| f.header.seq),
            next_t_ns: 0,
            n_axes: self.n_in as u32,
            flags,
            voltage: v,
        };
        self.writer.write(&c);
        if self.written.len() == 256
            && let Some(w) = self.written.pop_front()
            && !w.echoed
        {
            self.unechoed += 1;
        }
        self.written.push_back(Written {
            seq: self.seq,
            t_ns: t,
            voltage: v,
            echoed: false,
        });
        self.seq
    }

    /// Ctrl-C (or SIGTERM) during a check: leave the stage with `SAFE_STOP`
    /// and end (exit code 130), without a table.
    fn interrupted(&mut self) {
        if shared_msgs::rt::signals::stop_flag().load(std::sync::atomic::Ordering::Relaxed) {
            self.command(&[0.0; MAX_AXES], command_flags::SAFE_STOP);
            std::thread::sleep(Duration::from_millis(5));
            eprintln!("check-bridge: interrupted; SAFE_STOP written, no verdict");
            std::process::exit(130);
        }
    }

    fn frame(&mut self, f: &EncoderFrame, now: u64) {
        let log = &mut self.log;
        log.frames += 1;
        let h = &f.header;
        if let Some(p) = log.prev_seq
            && h.seq != p.wrapping_add(1)
        {
            log.sequence_breaks += 1;
        }
        log.prev_seq = Some(h.seq);
        if !log.epochs.contains(&h.epoch) {
            log.epochs.push(h.epoch);
        }
        if f.flags & frame_flags::LOCKSTEP != 0 {
            log.lockstep += 1;
        }
        let age = now as i64 - h.t_ns as i64;
        log.ages.push(age);
        let future = age < -1_000_000;
        let stale = age > 1_000_000_000;
        log.future += u64::from(future);
        log.stale += u64::from(stale);
        match f.validate(self.n_out) {
            Ok(()) => {}
            Err(MsgError::EdgeTime) => log.edge_window += 1,
            Err(MsgError::CountJump) => log.edge_count += 1,
            Err(e) => {
                log.structure += 1;
                log.structure_first.get_or_insert(e);
            }
        }
        if !(future || stale) {
            if let Some(p) = &log.prev_good {
                log.intervals.push(h.t_ns.saturating_sub(p.header.t_ns));
                for (ax, pax) in f.axes().iter().zip(p.axes()) {
                    // An edge exactly at the previous frame's time may come
                    // with either frame.
                    if ax.edges().iter().any(|e| e.t_ns < p.header.t_ns) {
                        log.edge_window += 1;
                    }
                    let de = ax.edge_total.wrapping_sub(pax.edge_total);
                    let dc = ax.count.abs_diff(pax.count);
                    if dc > de || (de - dc) % 2 != 0 {
                        log.edge_count += 1;
                    }
                }
            }
            log.prev_good = Some(*f);
        }
        // Echo latency: the first frame echoing a command (or a later one).
        if f.command_seq != u64::MAX {
            for w in self.written.iter_mut().filter(|w| !w.echoed) {
                if w.seq <= f.command_seq {
                    w.echoed = true;
                    self.echo_ns.push(h.t_ns.saturating_sub(w.t_ns));
                }
            }
        }
        // The drive read-back of a frame whose whole interval ran on one
        // command: the previous frame already echoed it.
        if let Some(prev) = &self.latest
            && prev.command_seq == f.command_seq
            && f.command_seq != u64::MAX
            && f.flags & (frame_flags::WATCHDOG | frame_flags::SAFE_STOP) == 0
            && let Some(w) = self.written.iter().find(|w| w.seq == f.command_seq)
        {
            let lim = self.limits;
            let wrong = (0..self.n_in).any(|j| {
                let want = w.voltage[j].clamp(-lim[j], lim[j]);
                (f.drive[j] - want).abs() > 1e-9 * lim[j].max(1e-300)
            });
            // Commands beyond the limit belong to the `limits` clause.
            let beyond = (0..self.n_in).any(|j| w.voltage[j].abs() > lim[j]);
            if wrong && !beyond {
                self.drive_mismatch += 1;
            }
        }
        if self.collect_applied {
            self.applied.push((now, *f));
        }
        self.latest = Some(*f);
    }

    /// Drain the bus until `until_ns`, writing `voltage` every command
    /// period when it is given.
    fn pump(&mut self, until_ns: u64, voltage: Option<&dyn Fn(u64) -> [f64; MAX_AXES]>) {
        let left = until_ns.saturating_sub(now_ns());
        match voltage {
            Some(v) => self.phase(left, Some(&|t| (v(t), 0)), |_| false),
            None => self.phase(left, None, |_| false),
        };
    }

    /// Drain until `done(frame)` holds for an arriving frame or `timeout_ns`
    /// passed, writing `voltage` (with `flags`) every command period when
    /// given. The time it took, from the call.
    fn until(
        &mut self,
        timeout_ns: u64,
        voltage: Option<([f64; MAX_AXES], u32)>,
        done: impl Fn(&EncoderFrame) -> bool,
    ) -> Option<u64> {
        match voltage {
            Some(v) => self.phase(timeout_ns, Some(&move |_| v), done),
            None => self.phase(timeout_ns, None, done),
        }
    }

    /// The one loop of every phase: take the frames as they arrive until
    /// `done(frame)` or `timeout_ns`, writing `command(now)` (voltages and
    /// flags) every command period when given; the time it took.
    fn phase(
        &mut self,
        timeout_ns: u64,
        command: Option<&dyn Fn(u64) -> ([f64; MAX_AXES], u32)>,
        done: impl Fn(&EncoderFrame) -> bool,
    ) -> Option<u64> {
        let t0 = now_ns();
        let mut next = t0;
        loop {
            while let Ok(Some(s)) = self.sub.receive() {
                let f = *s;
                drop(s);
                self.frame(&f, now_ns());
                if done(&f) {
                    return Some(now_ns() - t0);
                }
            }
            self.interrupted();
            let now = now_ns();
            if now - t0 >= timeout_ns {
                return None;
            }
            if let Some(cmd) = command
                && now >= next
            {
                let (v, flags) = cmd(now);
                self.command(&v, flags);
                next = now + COMMAND_PERIOD_NS;
            }
            std::thread::sleep(POLL);
        }
    }
}

/// Run the check against the bridge of `args.domain`; the clauses in order.
pub fn check(args: &CheckBridgeArgs) -> Result<Vec<Clause>, CheckError> {
    let flag = |flag, value: f64, ok: bool, allowed| {
        if ok {
            Ok(())
        } else {
            Err(CheckError::Flag(crate::FlagError {
                flag,
                value: value.to_string(),
                allowed,
            }))
        }
    };
    flag(
        "duration",
        args.duration,
        args.duration.is_finite() && (0.2..=3600.0).contains(&args.duration),
        "0.2 to 3600 s",
    )?;
    flag(
        "amplitude",
        args.amplitude,
        args.amplitude.is_finite() && args.amplitude > 0.0 && args.amplitude <= 0.5,
        "a fraction of the input limits above 0, at most 0.5",
    )?;
    flag(
        "min-rate-hz",
        args.min_rate_hz,
        args.min_rate_hz.is_finite() && args.min_rate_hz > 0.0,
        "a rate above 0 Hz",
    )?;
    flag(
        "timeout",
        args.timeout,
        args.timeout.is_finite() && args.timeout > 0.0,
        "a time above 0 s",
    )?;
    let desc = PlantDescription::from_file(&crate::experiment::common::preset_path(&args.plant))?;
    let domain = Domain::new(&args.domain)?;
    shared_msgs::rt::signals::install_stop_handlers();
    let mut c = Checker::new(&domain, &desc)?;
    let watchdog_ns = (desc.sim.watchdog_ms * 1e6) as u64;

    // The first frame.
    if c.until((args.timeout * 1e9) as u64, None, |_| true)
        .is_none()
    {
        return Err(CheckError::NoBridge {
            domain: domain.to_string(),
            seconds: args.timeout,
        });
    }
    let mut a = [0.0; MAX_AXES];
    for j in 0..c.n_in {
        a[j] = args.amplitude * c.limits[j];
    }
    // +a, -a, -a, +a, 50 ms each: zero net velocity and displacement on an
    // integrating stage.
    let t0 = now_ns();
    let pattern = move |t: u64| {
        let k = ((t - t0) / 50_000_000) % 4;
        let s = if k == 0 || k == 3 { 1.0 } else { -1.0 };
        a.map(|v| v * s)
    };
    c.pump(t0 + (args.duration * 1e9) as u64, Some(&pattern));

    // Refusals: a NaN voltage, then unknown flag bits; neither may be
    // applied (a bridge reads the register once a frame, so the command
    // stays alone for 20 ms, less than half the watchdog).
    let quiet = (watchdog_ns / 2).min(20_000_000);
    let refuse = |c: &mut Checker, voltage: [f64; MAX_AXES], flags: u32| {
        let seq = c.command(&voltage, flags);
        let applied = c
            .until(quiet, None, |f| {
                f.command_seq != u64::MAX && f.command_seq >= seq
            })
            .is_some();
        // A probe is no sample of the echo latency.
        c.written.retain(|w| w.seq != seq);
        // Back to a valid command.
        c.command(&a, 0);
        c.pump(now_ns() + 5_000_000, Some(&|_| a));
        applied
    };
    let mut nan = a;
    nan[0] = f64::NAN;
    let nan_applied = refuse(&mut c, nan, 0);
    let malformed_applied = refuse(&mut c, a, 1 << 30);

    // Limits: 1.5 x the limits for 10 ms, only with consent.
    let limits = if args.over_limit {
        let mut over = [0.0; MAX_AXES];
        for j in 0..c.n_in {
            over[j] = 1.5 * c.limits[j];
        }
        // The frames from 2 ms after the first over-limit command on (by
        // arrival time, so a bridge without echo is judged on its drive).
        let from = now_ns() + 2_000_000;
        c.command(&over, 0);
        c.collect_applied = true;
        c.pump(now_ns() + 10_000_000, Some(&|_| over));
        c.collect_applied = false;
        c.pump(now_ns() + 2_000_000, Some(&|_| [0.0; MAX_AXES]));
        let lim = c.limits;
        let n_in = c.n_in;
        let driven: Vec<f64> = c
            .applied
            .iter()
            .filter(|(t, _)| *t >= from)
            .map(|(_, f)| (0..n_in).fold(0.0f64, |m, j| m.max(f.drive[j].abs() / lim[j])))
            .collect();
        let worst = driven.iter().copied().fold(0.0f64, f64::max);
        Clause::new(
            "limits",
            if driven.is_empty() {
                "no frame applied the command".into()
            } else {
                format!("largest |drive| / limit {worst:.3}")
            },
            "<= 1 (clamped) under 1.5 x",
            !driven.is_empty() && worst <= 1.0 + 1e-9,
        )
    } else {
        Clause {
            name: "limits",
            measured: "not run".into(),
            limit: "needs --over-limit (drives at the limits for 10 ms)".into(),
            pass: None,
        }
    };

    // Watchdog: a non-zero drive, then silence.
    c.pump(now_ns() + 5_000_000, Some(&|_| a));
    let n_in = c.n_in;
    let tripped = c.until(watchdog_ns + WATCHDOG_WAIT_NS, None, |f| {
        f.flags & frame_flags::WATCHDOG != 0 && f.drive[..n_in].iter().all(|v| *v == 0.0)
    });
    // Recovery: commands again.
    let recovered = c.until(PHASE_WAIT_NS, Some((a, 0)), |f| {
        f.flags & frame_flags::WATCHDOG == 0
            && (0..n_in).all(|j| (f.drive[j] - a[j]).abs() <= 1e-9 * a[j].abs().max(1e-300))
    });
    // SAFE_STOP with a non-zero voltage, then a normal command.
    c.pump(now_ns() + 5_000_000, Some(&|_| a));
    let stopped = c.until(PHASE_WAIT_NS, Some((a, command_flags::SAFE_STOP)), |f| {
        f.flags & frame_flags::SAFE_STOP != 0 && f.drive[..n_in].iter().all(|v| *v == 0.0)
    });
    c.pump(now_ns() + 5_000_000, None);
    let resumed = c.until(PHASE_WAIT_NS, Some((a, 0)), |f| {
        f.flags & frame_flags::SAFE_STOP == 0
            && (0..n_in).all(|j| (f.drive[j] - a[j]).abs() <= 1e-9 * a[j].abs().max(1e-300))
    });
    // Leave the stage safe.
    c.command(&[0.0; MAX_AXES], command_flags::SAFE_STOP);
    c.pump(now_ns() + 5_000_000, None);

    // The table.
    let log = &mut c.log;
    let mut iv = log.intervals.clone();
    let median = percentile(&mut iv, 0.5);
    let mut dev: Vec<u64> = log.intervals.iter().map(|i| i.abs_diff(median)).collect();
    let jitter = percentile(&mut dev, 0.99);
    let gap = log.intervals.iter().copied().max().unwrap_or(0);
    let rate = if median > 0 { 1e9 / median as f64 } else { 0.0 };
    let mut ages: Vec<u64> = log.ages.iter().map(|a| (*a).max(0) as u64).collect();
    let age99 = percentile(&mut ages, 0.99);
    let mut echo = c.echo_ns.clone();
    let echo50 = percentile(&mut echo, 0.5);
    let echo99 = percentile(&mut echo, 0.99);
    let unechoed = c.unechoed + c.written.iter().filter(|w| !w.echoed).count() as u64;
    let epochs = &log.epochs;
    // `waited_ns`: how long the phase looked before giving up.
    let react = |name, t: Option<u64>, limit_ns: u64, waited_ns: u64, what: &str| {
        Clause::new(
            name,
            t.map_or(format!("not within {}", fmt_ms(waited_ns as f64)), |t| {
                fmt_ms(t as f64)
            }),
            format!("<= {} {what}", fmt_ms(limit_ns as f64)),
            t.is_some_and(|t| t <= limit_ns),
        )
    };
    let clauses = vec![
        Clause::new(
            "frames.rate",
            format!("{rate:.1} Hz ({} frames)", log.frames),
            format!(">= {} Hz", args.min_rate_hz),
            rate >= args.min_rate_hz,
        ),
        Clause::new(
            "frames.jitter",
            format!("p99 {}", fmt_ms(jitter as f64)),
            "<= 2 ms",
            !log.intervals.is_empty() && jitter <= 2_000_000,
        ),
        Clause::new(
            "frames.gap",
            format!("longest {}", fmt_ms(gap as f64)),
            "<= 20 ms (frame timeout)",
            !log.intervals.is_empty() && gap <= 20_000_000,
        ),
        Clause::new(
            "frames.sequence",
            format!("{} breaks", log.sequence_breaks),
            "0",
            log.sequence_breaks == 0,
        ),
        Clause::new(
            "frames.epoch",
            format!(
                "{} epoch(s){}",
                epochs.len(),
                if epochs.contains(&0) {
                    ", one is 0"
                } else {
                    ""
                }
            ),
            "1, non-zero",
            epochs.len() == 1 && !epochs.contains(&0),
        ),
        Clause::new(
            "frames.mode",
            format!("{} lockstep frames", log.lockstep),
            "0 (real time)",
            log.lockstep == 0,
        ),
        Clause::new(
            "frames.clock",
            format!(
                "{} ahead, {} older than 1 s; age p99 {}",
                log.future,
                log.stale,
                fmt_ms(age99 as f64)
            ),
            "0 ahead by > 1 ms, 0 older than 1 s",
            log.future == 0 && log.stale == 0,
        ),
        Clause::new(
            "frames.structure",
            match log.structure_first {
                Some(e) => format!("{} refused, first: {}", log.structure, e.name()),
                None => "0 refused".into(),
            },
            "0",
            log.structure == 0,
        ),
        Clause::new(
            "edges.in_frame",
            format!("{} frames with an edge outside", log.edge_window),
            "0",
            log.edge_window == 0,
        ),
        Clause::new(
            "edges.count",
            format!(
                "{} frames whose count moved unlike its edges",
                log.edge_count
            ),
            "0",
            log.edge_count == 0,
        ),
        Clause::new(
            "command.echo",
            if c.echo_ns.is_empty() {
                format!("no command echoed ({unechoed} written)")
            } else {
                format!(
                    "p50 {}, p99 {}; {unechoed} never echoed",
                    fmt_ms(echo50 as f64),
                    fmt_ms(echo99 as f64)
                )
            },
            format!("p99 <= {}", fmt_ms(ECHO_NS as f64)),
            !c.echo_ns.is_empty() && echo99 <= ECHO_NS,
        ),
        Clause::new(
            "command.drive",
            format!("{} frames driving other than the command", c.drive_mismatch),
            "0",
            c.drive_mismatch == 0,
        ),
        Clause::new(
            "refuse.non_finite",
            if nan_applied { "applied" } else { "refused" }.into(),
            "refused",
            !nan_applied,
        ),
        Clause::new(
            "refuse.malformed",
            if malformed_applied {
                "applied"
            } else {
                "refused"
            }
            .into(),
            "refused",
            !malformed_applied,
        ),
        limits,
        react(
            "watchdog",
            tripped,
            watchdog_ns + REACT_NS,
            watchdog_ns + WATCHDOG_WAIT_NS,
            "(sim.watchdog-ms + 10 ms)",
        ),
        react("watchdog.recovery", recovered, REACT_NS, PHASE_WAIT_NS, ""),
        Clause::new(
            "safe_stop",
            match (stopped, resumed) {
                (Some(s), Some(r)) => format!(
                    "stopped in {}, driven again in {}",
                    fmt_ms(s as f64),
                    fmt_ms(r as f64)
                ),
                (None, _) => "never stopped within 50 ms".into(),
                (Some(s), None) => format!("stopped in {}, never driven again", fmt_ms(s as f64)),
            },
            "<= 10 ms each",
            stopped.is_some_and(|t| t <= REACT_NS) && resumed.is_some_and(|t| t <= REACT_NS),
        ),
    ];
    Ok(clauses)
}

/// The clauses as a table, one row each.
pub fn table(clauses: &[Clause]) -> String {
    let mut s = format!(
        "{:<20} {:<58} {:<40} {}\n",
        "clause", "measured", "limit", "result"
    );
    for c in clauses {
        let r = match c.pass {
            Some(true) => "pass",
            Some(false) => "FAIL",
            None => "skipped",
        };
        s += &format!("{:<20} {:<58} {:<40} {r}\n", c.name, c.measured, c.limit);
    }
    s
}

/// The clauses as JSON.
pub fn to_json(domain: &str, plant: &str, clauses: &[Clause]) -> Value {
    let failed: Vec<&str> = clauses
        .iter()
        .filter(|c| c.pass == Some(false))
        .map(|c| c.name)
        .collect();
    json!({
        "domain": domain,
        "plant": plant,
        "passed": failed.is_empty(),
        "failed": failed,
        "clauses": clauses.iter().map(|c| json!({
            "clause": c.name,
            "measured": c.measured,
            "limit": c.limit,
            "pass": c.pass,
        })).collect::<Vec<_>>(),
    })
}

/// The subcommand: the table on stdout, JSON with `--json`. `Ok(true)`
/// when every clause that ran passed.
pub fn run(args: &CheckBridgeArgs) -> Result<bool, CheckError> {
    let clauses = check(args)?;
    let ok = clauses.iter().all(|c| c.pass != Some(false));
    let text = table(&clauses);
    let verdict = if ok {
        "the bridge keeps the contract".to_string()
    } else {
        let failed: Vec<&str> = clauses
            .iter()
            .filter(|c| c.pass == Some(false))
            .map(|c| c.name)
            .collect();
        format!("FAILED: {}", failed.join(", "))
    };
    let mut out = std::io::stdout().lock();
    if writeln!(out, "{text}{verdict}").is_err() {
        let _ = writeln!(std::io::stderr(), "{text}{verdict}");
    }
    if let Some(path) = &args.json {
        let v = to_json(&args.domain, &args.plant.display().to_string(), &clauses);
        std::fs::write(path, format!("{v}\n")).map_err(|e| CheckError::Write {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
    }
    Ok(ok)
}
