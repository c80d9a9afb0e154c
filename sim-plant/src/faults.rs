//! Fault injection: a plant that breaks the bus contract on purpose, so that
//! every row of the controller's fault matrix, and a bridge conformance
//! checker, can be tested with the real binaries.
//!
//! A fault is given on the `sim-plant` command line as
//! `--fault KIND[=VALUE][@T]` (repeatable). `T` is plant time in seconds
//! since the start of the run (lockstep: simulated time from 0; real time:
//! wall time since the frame loop started), default 0. A fault at `T` acts
//! on the first frame latched at a time `>= T` (and, for the kinds that
//! concern commands, on every command applied from that frame on; in
//! lockstep from the command that produces that frame).
//!
//! | kind | value | effect |
//! |---|---|---|
//! | `drop=N` | frames, >= 1 | the next N frames are not published; their sequence numbers are used up and their edges lost (`edge_total` keeps counting them) |
//! | `duplicate` | | one frame is published twice (same sequence number) |
//! | `reorder` | | one frame is held back and published after the next one |
//! | `seq-jump=K` | u64 | K is added to the frame sequence numbers from T on |
//! | `time-jump=S` | seconds (may be negative) | ONE frame is stamped `t_ns + S`; the next ones are normal |
//! | `count-jump=K` | counts (i64) | from T on axis 0 reports K counts more (the count and its edges' counts), with no edge for the step |
//! | `stall=S` | seconds >= 0 | nothing (frames, command reads, heartbeats) for S wall seconds, then resume |
//! | `die` | | `_exit(137)` as a crash would: no clean-up, no report |
//! | `ignore-commands` | | commands are no longer applied: the last one stays held |
//! | `new-epoch` | | a restarted plant without a restart: new epoch, sequence and `edge_total` from 0 |
//! | `wrong-mode` | | frames carry the other clock mode's `LOCKSTEP` bit |
//! | `no-watchdog` | | the command watchdog never trips (real time) |
//! | `ignore-safe-stop` | | `SAFE_STOP` commands are applied like any other (voltages on, no `SAFE_STOP` frame flag) |
//! | `no-limits` | | commands are applied beyond the plant file's input limits |
//! | `no-echo` | | frames' `command_seq` stays `u64::MAX` |
//! | `plant-fault` | | frames carry `frame_flags::FAULT` |
//!
//! Choices where the brief left room, and why:
//!
//! * `ignore-commands`, real time: the command register is not read at all;
//!   the watchdog keeps running on the commands *applied*, so after
//!   `sim.watchdog-ms` the drive drops to zero and frames carry `WATCHDOG`,
//!   as a real drive that stopped listening would (add `no-watchdog` for a
//!   plant that keeps the last command forever). Lockstep: a new command
//!   still clocks the plant (its `next_t_ns`: there is no other clock), but
//!   nothing else of it is used and frames keep echoing the last applied
//!   command's sequence number.
//! * `new-epoch`: what a restarted bridge does: a fresh epoch, sequence
//!   numbers from 0, `edge_total` from 0 with the count read fresh (the
//!   counter is absolute), no edges in its first frame (a fresh process has
//!   no previous reading) and `command_seq` `u64::MAX` in it (no command
//!   applied yet; the latched one is not applied twice, so lockstep keeps one
//!   frame per command). Plant time continues.
//! * `stall`, real time: after the stall the plant propagates the whole
//!   elapsed time exactly, as after an overrun (the stall shows in the
//!   `overruns` and `missed_frames` counters). Lockstep: the plant sleeps
//!   before answering the command.
//! * The truth stream (`plant/truth`) is not faulted: it is published for
//!   every frame the plant latches, dropped or not, with the frame's header
//!   (real time stamp) and the really applied command, so tests can see what
//!   actually happened.
//!
//! [`Faults`] is the schedule and state machine the frame loop consults:
//! fixed size ([`MAX_FAULTS`] entries), built at start-up, and
//! allocation-free afterwards ([`Faults::poll`] and the `take_*` calls).

use core::fmt;
use core::str::FromStr;
use std::string::String;

/// Most `--fault` flags one run takes.
pub const MAX_FAULTS: usize = 16;

/// The fault kinds, one per `--fault` keyword.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// `drop=N`: skip publishing N frames.
    Drop,
    /// `duplicate`: publish one frame twice.
    Duplicate,
    /// `reorder`: swap one frame with the next.
    Reorder,
    /// `seq-jump=K`: add K to the sequence numbers.
    SeqJump,
    /// `time-jump=S`: one frame stamped S seconds off.
    TimeJump,
    /// `count-jump=K`: axis 0 count offset without edges.
    CountJump,
    /// `stall=S`: stop everything for S wall seconds.
    Stall,
    /// `die`: crash.
    Die,
    /// `ignore-commands`: stop applying commands.
    IgnoreCommands,
    /// `new-epoch`: behave like a restarted plant.
    NewEpoch,
    /// `wrong-mode`: flip the `LOCKSTEP` frame flag.
    WrongMode,
    /// `no-watchdog`: the command watchdog never trips.
    NoWatchdog,
    /// `ignore-safe-stop`: `SAFE_STOP` is not honoured.
    IgnoreSafeStop,
    /// `no-limits`: commands applied unclamped.
    NoLimits,
    /// `no-echo`: `command_seq` stays `u64::MAX`.
    NoEcho,
    /// `plant-fault`: frames carry `frame_flags::FAULT`.
    PlantFault,
}

/// What value a kind takes after `=`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ValueKind {
    None,
    /// An integer >= 1.
    Frames,
    /// Any u64.
    U64,
    /// Any i64.
    I64,
    /// Finite seconds, any sign.
    SignedSeconds,
    /// Finite seconds >= 0.
    Seconds,
}

impl ValueKind {
    const fn what(self) -> &'static str {
        match self {
            ValueKind::None => "no value",
            ValueKind::Frames => "a number of frames >= 1",
            ValueKind::U64 => "an integer from 0 to 18446744073709551615",
            ValueKind::I64 => "an integer (counts, may be negative)",
            ValueKind::SignedSeconds => "a finite number of seconds (may be negative)",
            ValueKind::Seconds => "a finite number of seconds >= 0",
        }
    }

    const fn example(self) -> &'static str {
        match self {
            ValueKind::None => "",
            ValueKind::Frames => "3",
            ValueKind::U64 => "4611686018427387904",
            ValueKind::I64 => "1000000",
            ValueKind::SignedSeconds | ValueKind::Seconds => "0.5",
        }
    }
}

impl FaultKind {
    /// Every kind, in the order of the docs and the stats JSON.
    pub const ALL: [FaultKind; 16] = [
        FaultKind::Drop,
        FaultKind::Duplicate,
        FaultKind::Reorder,
        FaultKind::SeqJump,
        FaultKind::TimeJump,
        FaultKind::CountJump,
        FaultKind::Stall,
        FaultKind::Die,
        FaultKind::IgnoreCommands,
        FaultKind::NewEpoch,
        FaultKind::WrongMode,
        FaultKind::NoWatchdog,
        FaultKind::IgnoreSafeStop,
        FaultKind::NoLimits,
        FaultKind::NoEcho,
        FaultKind::PlantFault,
    ];

    /// Position in [`FaultKind::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The command-line keyword (also the stats JSON key).
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::Drop => "drop",
            FaultKind::Duplicate => "duplicate",
            FaultKind::Reorder => "reorder",
            FaultKind::SeqJump => "seq-jump",
            FaultKind::TimeJump => "time-jump",
            FaultKind::CountJump => "count-jump",
            FaultKind::Stall => "stall",
            FaultKind::Die => "die",
            FaultKind::IgnoreCommands => "ignore-commands",
            FaultKind::NewEpoch => "new-epoch",
            FaultKind::WrongMode => "wrong-mode",
            FaultKind::NoWatchdog => "no-watchdog",
            FaultKind::IgnoreSafeStop => "ignore-safe-stop",
            FaultKind::NoLimits => "no-limits",
            FaultKind::NoEcho => "no-echo",
            FaultKind::PlantFault => "plant-fault",
        }
    }

    /// The keyword with its value placeholder, as `--help` shows it.
    pub const fn usage(self) -> &'static str {
        match self {
            FaultKind::Drop => "drop=N",
            FaultKind::SeqJump => "seq-jump=K",
            FaultKind::TimeJump => "time-jump=S",
            FaultKind::CountJump => "count-jump=K",
            FaultKind::Stall => "stall=S",
            k => k.name(),
        }
    }

    /// One line for `--help`.
    pub const fn help(self) -> &'static str {
        match self {
            FaultKind::Drop => {
                "do not publish the next N frames (a sequence gap; their edges are lost, edge_total counts them)"
            }
            FaultKind::Duplicate => "publish one frame twice (same sequence number)",
            FaultKind::Reorder => "hold one frame back and publish it after the next one",
            FaultKind::SeqJump => "add K to the frame sequence numbers from T on",
            FaultKind::TimeJump => {
                "stamp ONE frame S seconds in the future (negative: the past); the next are normal"
            }
            FaultKind::CountJump => {
                "from T on axis 0 reports K counts more, with no edge for the step"
            }
            FaultKind::Stall => {
                "no frames, command reads or heartbeats for S wall seconds, then resume"
            }
            FaultKind::Die => "crash: _exit(137), no clean-up, no report",
            FaultKind::IgnoreCommands => {
                "stop applying commands: the last one stays held (the watchdog still runs)"
            }
            FaultKind::NewEpoch => {
                "act like a restarted plant: new epoch, sequence and edge_total from 0"
            }
            FaultKind::WrongMode => {
                "flip the LOCKSTEP frame flag (a plant of the other clock mode)"
            }
            FaultKind::NoWatchdog => "the command watchdog never trips",
            FaultKind::IgnoreSafeStop => {
                "SAFE_STOP commands are applied as given; frames do not show SAFE_STOP"
            }
            FaultKind::NoLimits => "apply commands beyond the plant file's input limits",
            FaultKind::NoEcho => "frames' command_seq stays u64::MAX",
            FaultKind::PlantFault => "set the FAULT flag in the frames",
        }
    }

    const fn value_kind(self) -> ValueKind {
        match self {
            FaultKind::Drop => ValueKind::Frames,
            FaultKind::SeqJump => ValueKind::U64,
            FaultKind::CountJump => ValueKind::I64,
            FaultKind::TimeJump => ValueKind::SignedSeconds,
            FaultKind::Stall => ValueKind::Seconds,
            _ => ValueKind::None,
        }
    }

    fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The value of a [`FaultSpec`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultValue {
    /// The kind takes none.
    None,
    /// An unsigned integer (`drop`, `seq-jump`).
    Unsigned(u64),
    /// A signed integer (`count-jump`).
    Signed(i64),
    /// Seconds (`time-jump`, `stall`).
    Seconds(f64),
}

impl fmt::Display for FaultValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultValue::None => Ok(()),
            FaultValue::Unsigned(v) => write!(f, "={v}"),
            FaultValue::Signed(v) => write!(f, "={v}"),
            FaultValue::Seconds(v) => write!(f, "={v}"),
        }
    }
}

/// One parsed `--fault KIND[=VALUE][@T]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultSpec {
    /// What.
    pub kind: FaultKind,
    /// Its value.
    pub value: FaultValue,
    /// When: plant time since the start of the run, ns.
    pub at_ns: u64,
}

impl fmt::Display for FaultSpec {
    /// `KIND[=VALUE]` (without the time).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.kind, self.value)
    }
}

/// The kinds as `--fault` accepts them, comma-separated.
pub fn allowed_kinds() -> String {
    let mut s = String::new();
    for (i, k) in FaultKind::ALL.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(k.usage());
    }
    s
}

/// The `--help` text of `--fault`: syntax and one line per kind.
pub fn help_text() -> String {
    let mut s = String::from(
        "Fault injection: --fault KIND[=VALUE][@T], repeatable; T = plant time in seconds \
         since the start (lockstep: simulated, realtime: wall), default 0.\nKinds:\n",
    );
    for k in FaultKind::ALL {
        s.push_str(&format!("  {:<18} {}\n", k.usage(), k.help()));
    }
    s.push_str("Example: --fault drop=3@0.5 --fault count-jump=1000000@1");
    s
}

/// Why a `--fault` argument was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FaultParseError {
    /// The keyword is not a kind.
    #[error(
        "--fault {spec:?}: unknown kind {kind:?}; allowed: {}",
        allowed_kinds()
    )]
    UnknownKind {
        /// The whole argument.
        spec: String,
        /// The keyword given.
        kind: String,
    },
    /// The kind needs a value and has none.
    #[error("--fault {spec:?}: `{kind}` needs a value, {what} (e.g. {kind}={example})")]
    MissingValue {
        /// The whole argument.
        spec: String,
        /// The kind.
        kind: &'static str,
        /// What the value must be.
        what: &'static str,
        /// An example value.
        example: &'static str,
    },
    /// The kind takes no value and has one.
    #[error("--fault {spec:?}: `{kind}` takes no value (write just {kind}[@T])")]
    UnexpectedValue {
        /// The whole argument.
        spec: String,
        /// The kind.
        kind: &'static str,
    },
    /// The value does not parse or is out of range.
    #[error("--fault {spec:?}: value {value:?} of `{kind}` is not {what}")]
    BadValue {
        /// The whole argument.
        spec: String,
        /// The kind.
        kind: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        what: &'static str,
    },
    /// The time after `@` does not parse or is negative.
    #[error(
        "--fault {spec:?}: time {time:?} after `@` is not a finite number of seconds >= 0 \
         (plant time since the start)"
    )]
    BadTime {
        /// The whole argument.
        spec: String,
        /// The time given.
        time: String,
    },
    /// More than [`MAX_FAULTS`] flags.
    #[error("{n} --fault flags: at most {MAX_FAULTS} are supported")]
    TooMany {
        /// Flags given.
        n: usize,
    },
}

/// Seconds to ns, for finite `s >= 0` (saturating at `u64::MAX`).
fn seconds_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

impl FromStr for FaultSpec {
    type Err = FaultParseError;

    fn from_str(spec: &str) -> Result<Self, FaultParseError> {
        let (body, time) = match spec.split_once('@') {
            Some((b, t)) => (b, Some(t)),
            None => (spec, None),
        };
        let (name, value) = match body.split_once('=') {
            Some((n, v)) => (n, Some(v)),
            None => (body, None),
        };
        let kind = FaultKind::from_name(name).ok_or_else(|| FaultParseError::UnknownKind {
            spec: spec.into(),
            kind: name.into(),
        })?;
        let vk = kind.value_kind();
        let value = match (vk, value) {
            (ValueKind::None, None) => FaultValue::None,
            (ValueKind::None, Some(_)) => {
                return Err(FaultParseError::UnexpectedValue {
                    spec: spec.into(),
                    kind: kind.name(),
                });
            }
            (_, None) | (_, Some("")) => {
                return Err(FaultParseError::MissingValue {
                    spec: spec.into(),
                    kind: kind.name(),
                    what: vk.what(),
                    example: vk.example(),
                });
            }
            (vk, Some(v)) => {
                let bad = || FaultParseError::BadValue {
                    spec: spec.into(),
                    kind: kind.name(),
                    value: v.into(),
                    what: vk.what(),
                };
                match vk {
                    ValueKind::Frames => match v.parse::<u64>() {
                        Ok(n) if n >= 1 => FaultValue::Unsigned(n),
                        _ => return Err(bad()),
                    },
                    ValueKind::U64 => FaultValue::Unsigned(v.parse().map_err(|_| bad())?),
                    ValueKind::I64 => FaultValue::Signed(v.parse().map_err(|_| bad())?),
                    ValueKind::SignedSeconds | ValueKind::Seconds => match v.parse::<f64>() {
                        // Beyond 1e9 s (30 years) the ns do not fit an i64.
                        Ok(s) if s.is_finite() && s.abs() <= 1e9 => {
                            if vk == ValueKind::Seconds && s < 0.0 {
                                return Err(bad());
                            }
                            FaultValue::Seconds(s)
                        }
                        _ => return Err(bad()),
                    },
                    ValueKind::None => unreachable!("handled above"),
                }
            }
        };
        let at_ns = match time {
            None => 0,
            Some(t) => match t.parse::<f64>() {
                Ok(s) if s.is_finite() && s >= 0.0 => seconds_ns(s),
                _ => {
                    return Err(FaultParseError::BadTime {
                        spec: spec.into(),
                        time: t.into(),
                    });
                }
            },
        };
        Ok(FaultSpec { kind, value, at_ns })
    }
}

/// The effects that last from their `T` on (see the module docs), read by
/// the frame loop every frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Persistent {
    /// `ignore-commands`.
    pub ignore_commands: bool,
    /// `no-watchdog`.
    pub no_watchdog: bool,
    /// `ignore-safe-stop`.
    pub ignore_safe_stop: bool,
    /// `no-limits`.
    pub no_limits: bool,
    /// `no-echo`.
    pub no_echo: bool,
    /// `plant-fault`.
    pub plant_fault: bool,
    /// `wrong-mode`.
    pub wrong_mode: bool,
    /// Sum of the fired `count-jump`s, counts on axis 0.
    pub count_offset: i64,
}

/// What to do with the frame being published.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameAction {
    /// Publish it once.
    Publish,
    /// Do not publish it (its sequence number is used up).
    Drop,
    /// Publish it twice.
    Duplicate,
    /// Keep it and publish it after the next published frame.
    HoldBack,
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    spec: FaultSpec,
    /// Plant time it fired at, ns.
    fired_at_ns: Option<u64>,
}

/// The schedule of a run and the state of its fired faults.
#[derive(Clone, Debug)]
pub struct Faults {
    entries: [Option<Entry>; MAX_FAULTS],
    /// Earliest time of an entry not fired yet (`u64::MAX`: none).
    next_at_ns: u64,
    injected: [u64; FaultKind::ALL.len()],
    persistent: Persistent,
    drop_left: u64,
    duplicates: u32,
    reorders: u32,
    time_jump_ns: Option<i64>,
    seq_jump: u64,
    new_epoch: bool,
    stall_ns: u64,
    die: bool,
}

impl Default for Faults {
    fn default() -> Self {
        Self::none()
    }
}

impl Faults {
    /// No faults.
    pub fn none() -> Self {
        Self {
            entries: [None; MAX_FAULTS],
            next_at_ns: u64::MAX,
            injected: [0; FaultKind::ALL.len()],
            persistent: Persistent::default(),
            drop_left: 0,
            duplicates: 0,
            reorders: 0,
            time_jump_ns: None,
            seq_jump: 0,
            new_epoch: false,
            stall_ns: 0,
            die: false,
        }
    }

    /// The schedule of `specs`.
    pub fn new(specs: &[FaultSpec]) -> Result<Self, FaultParseError> {
        if specs.len() > MAX_FAULTS {
            return Err(FaultParseError::TooMany { n: specs.len() });
        }
        let mut f = Self::none();
        for (slot, s) in f.entries.iter_mut().zip(specs) {
            *slot = Some(Entry {
                spec: *s,
                fired_at_ns: None,
            });
            f.next_at_ns = f.next_at_ns.min(s.at_ns);
        }
        Ok(f)
    }

    /// Parse every `--fault` argument and build the schedule.
    pub fn parse<S: AsRef<str>>(args: &[S]) -> Result<Self, FaultParseError> {
        let specs = args
            .iter()
            .map(|a| a.as_ref().parse())
            .collect::<Result<std::vec::Vec<FaultSpec>, _>>()?;
        Self::new(&specs)
    }

    /// True if no fault is scheduled.
    pub fn is_empty(&self) -> bool {
        self.entries.iter().all(Option::is_none)
    }

    /// Fire every fault due at plant time `t_ns` (since the start of the
    /// run). Cheap when nothing is due; allocation-free.
    pub fn poll(&mut self, t_ns: u64) {
        if t_ns < self.next_at_ns {
            return;
        }
        let mut next = u64::MAX;
        for e in self.entries.iter_mut().flatten() {
            if e.fired_at_ns.is_some() {
                continue;
            }
            if e.spec.at_ns > t_ns {
                next = next.min(e.spec.at_ns);
                continue;
            }
            e.fired_at_ns = Some(t_ns);
            self.injected[e.spec.kind.index()] += 1;
            let p = &mut self.persistent;
            match (e.spec.kind, e.spec.value) {
                (FaultKind::Drop, FaultValue::Unsigned(n)) => {
                    self.drop_left = self.drop_left.saturating_add(n);
                }
                (FaultKind::Duplicate, _) => self.duplicates += 1,
                (FaultKind::Reorder, _) => self.reorders += 1,
                (FaultKind::SeqJump, FaultValue::Unsigned(k)) => {
                    self.seq_jump = self.seq_jump.wrapping_add(k);
                }
                (FaultKind::TimeJump, FaultValue::Seconds(s)) => {
                    self.time_jump_ns = Some((s * 1e9).round() as i64);
                }
                (FaultKind::CountJump, FaultValue::Signed(k)) => {
                    p.count_offset = p.count_offset.wrapping_add(k);
                }
                (FaultKind::Stall, FaultValue::Seconds(s)) => {
                    self.stall_ns = self.stall_ns.saturating_add(seconds_ns(s));
                }
                (FaultKind::Die, _) => self.die = true,
                (FaultKind::IgnoreCommands, _) => p.ignore_commands = true,
                (FaultKind::NewEpoch, _) => self.new_epoch = true,
                (FaultKind::WrongMode, _) => p.wrong_mode = true,
                (FaultKind::NoWatchdog, _) => p.no_watchdog = true,
                (FaultKind::IgnoreSafeStop, _) => p.ignore_safe_stop = true,
                (FaultKind::NoLimits, _) => p.no_limits = true,
                (FaultKind::NoEcho, _) => p.no_echo = true,
                (FaultKind::PlantFault, _) => p.plant_fault = true,
                // The parser pairs every kind with its value type.
                _ => {}
            }
        }
        self.next_at_ns = next;
    }

    /// The lasting effects fired so far.
    pub fn persistent(&self) -> &Persistent {
        &self.persistent
    }

    /// A `die` fired.
    pub fn take_die(&mut self) -> bool {
        core::mem::take(&mut self.die)
    }

    /// Wall ns to stall now (0: none).
    pub fn take_stall_ns(&mut self) -> u64 {
        core::mem::take(&mut self.stall_ns)
    }

    /// A `new-epoch` fired.
    pub fn take_new_epoch(&mut self) -> bool {
        core::mem::take(&mut self.new_epoch)
    }

    /// Amount to add to the frame sequence counter now.
    pub fn take_seq_jump(&mut self) -> u64 {
        core::mem::take(&mut self.seq_jump)
    }

    /// Offset of this frame's time stamp, ns (0: none).
    pub fn take_time_jump_ns(&mut self) -> i64 {
        self.time_jump_ns.take().unwrap_or(0)
    }

    /// What to do with the frame being published (one pending one-shot at
    /// a time: a drop first, then a hold-back, then a duplicate).
    pub fn frame_action(&mut self) -> FrameAction {
        if self.drop_left > 0 {
            self.drop_left -= 1;
            FrameAction::Drop
        } else if self.reorders > 0 {
            self.reorders -= 1;
            FrameAction::HoldBack
        } else if self.duplicates > 0 {
            self.duplicates -= 1;
            FrameAction::Duplicate
        } else {
            FrameAction::Publish
        }
    }

    /// Injections fired per kind, in the order of [`FaultKind::ALL`].
    pub fn injected(&self) -> &[u64; FaultKind::ALL.len()] {
        &self.injected
    }

    /// `{"drop":0,"duplicate":1,...}`: every kind, fired injections.
    pub fn injected_json(&self) -> String {
        let mut s = String::from("{");
        for (i, k) in FaultKind::ALL.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            s.push_str(&format!("\"{}\":{}", k.name(), self.injected[i]));
        }
        s.push('}');
        s
    }

    /// One line per fired fault, in schedule order:
    /// `sim-plant: fault injected at 1.000 s: count-jump=1000000`.
    pub fn report(&self, out: &mut impl std::io::Write) -> std::io::Result<()> {
        for e in self.entries.iter().flatten() {
            if let Some(t) = e.fired_at_ns {
                writeln!(
                    out,
                    "sim-plant: fault injected at {:.3} s: {}",
                    t as f64 * 1e-9,
                    e.spec
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_values_and_times() {
        let s: FaultSpec = "drop=3@0.5".parse().unwrap();
        assert_eq!(s.kind, FaultKind::Drop);
        assert_eq!(s.value, FaultValue::Unsigned(3));
        assert_eq!(s.at_ns, 500_000_000);
        let s: FaultSpec = "seq-jump=4611686018427387904".parse().unwrap();
        assert_eq!(s.value, FaultValue::Unsigned(1 << 62));
        assert_eq!(s.at_ns, 0);
        let s: FaultSpec = "count-jump=-5@1".parse().unwrap();
        assert_eq!(s.value, FaultValue::Signed(-5));
        assert_eq!(s.to_string(), "count-jump=-5");
        let s: FaultSpec = "time-jump=-0.25".parse().unwrap();
        assert_eq!(s.value, FaultValue::Seconds(-0.25));
        assert_eq!("die@2".parse::<FaultSpec>().unwrap().kind, FaultKind::Die);
        for k in FaultKind::ALL {
            let text = match k.value_kind() {
                ValueKind::None => k.name().to_string(),
                vk => format!("{}={}", k.name(), vk.example()),
            };
            assert_eq!(text.parse::<FaultSpec>().unwrap().kind, k, "{text}");
        }
    }

    #[test]
    fn bad_specs_are_named() {
        let e = "explode".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(
            e.contains("unknown kind \"explode\"") && e.contains("drop=N"),
            "{e}"
        );
        assert!(e.contains("plant-fault"), "{e}");
        let e = "drop".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(e.contains("needs a value") && e.contains("drop=3"), "{e}");
        let e = "drop=0".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(e.contains(">= 1"), "{e}");
        let e = "stall=-1".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(e.contains("seconds >= 0"), "{e}");
        let e = "die=1".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(e.contains("takes no value"), "{e}");
        let e = "die@-1".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(e.contains("\"-1\"") && e.contains(">= 0"), "{e}");
        let e = "die@nan".parse::<FaultSpec>().unwrap_err().to_string();
        assert!(e.contains("\"nan\""), "{e}");
        let many = vec!["die"; MAX_FAULTS + 1];
        assert_eq!(
            Faults::parse(&many).unwrap_err(),
            FaultParseError::TooMany { n: MAX_FAULTS + 1 }
        );
    }

    #[test]
    fn the_schedule_fires_at_its_time_once_and_counts() {
        let mut f =
            Faults::parse(&["drop=2@1", "duplicate@1", "count-jump=7@2", "no-echo@2"]).unwrap();
        f.poll(999_999_999);
        assert_eq!(f.frame_action(), FrameAction::Publish);
        f.poll(1_000_000_000);
        assert_eq!(f.frame_action(), FrameAction::Drop);
        assert_eq!(f.frame_action(), FrameAction::Drop);
        assert_eq!(f.frame_action(), FrameAction::Duplicate);
        assert_eq!(f.frame_action(), FrameAction::Publish);
        assert_eq!(*f.persistent(), Persistent::default());
        f.poll(3_000_000_000);
        f.poll(4_000_000_000);
        assert_eq!(f.persistent().count_offset, 7);
        assert!(f.persistent().no_echo);
        assert_eq!(f.injected()[FaultKind::Drop.index()], 1);
        assert_eq!(f.injected()[FaultKind::CountJump.index()], 1);
        let j = f.injected_json();
        assert!(
            j.starts_with("{\"drop\":1,\"duplicate\":1,\"reorder\":0"),
            "{j}"
        );
        let mut out = Vec::new();
        f.report(&mut out).unwrap();
        let out = String::from_utf8(out).unwrap();
        assert!(
            out.contains("sim-plant: fault injected at 3.000 s: count-jump=7"),
            "{out}"
        );
    }

    #[test]
    fn help_lists_every_kind() {
        let h = help_text();
        for k in FaultKind::ALL {
            assert!(h.contains(k.usage()) && h.contains(k.help()), "{k}");
        }
    }
}
