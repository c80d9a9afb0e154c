//! Wire payloads: plain `#[repr(C)]` data with fixed arrays only.
//!
//! Every message starts with a [`Header`] (protocol version, sequence number,
//! timestamp). Receivers check it with [`SequenceTracker`] and the payload's
//! own `validate()`; an invalid message is counted and never trusted.
//!
//! Timestamps are nanoseconds on `CLOCK_MONOTONIC` in real-time mode and
//! simulated nanoseconds since the start of the run in lockstep mode; the two
//! processes of one run always use the same clock.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Version of this protocol. A receiver refuses messages of another version.
/// Bump it on any change of layout or meaning.
pub const PROTOCOL_VERSION: u32 = 3;

/// Largest number of encoder axes (plant outputs) and actuator channels
/// (plant inputs) a message can carry.
pub const MAX_AXES: usize = 4;

/// Largest plant state dimension carried in [`PlantTruth`].
pub const MAX_STATES: usize = 16;

/// Edges one axis can report in one [`EncoderFrame`]. More edges between two
/// frames set [`AxisFrame::overflow`]; the count stays exact, only the oldest
/// timestamps of that frame are lost. At the default 10 kHz frame rate this
/// is 640 kcounts/s per axis before overflow.
pub const MAX_EDGES: usize = 64;

/// Who produced a message.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The `sim-plant` process.
    SimPlant = 1,
    /// A hardware bridge in front of a real amplifier and encoder counter.
    Hardware = 2,
    /// The controller daemon.
    Controller = 3,
    /// A tool (`tools dump`, ...).
    Tool = 4,
}

/// Common first field of every message.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("motion::Header")]
pub struct Header {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// [`Source`] as `u32`.
    pub source: u32,
    /// Run identity of the sender: a non-zero number drawn once when the
    /// process starts (`shared_msgs::rt::new_epoch`). A restarted plant or
    /// bridge is a new source: its sequence numbers and times start again,
    /// and the receiver sees a new epoch instead of a jump backwards.
    pub epoch: u64,
    /// Per-sender, per-service sequence number, starting at 0 and
    /// incrementing by one per message.
    pub seq: u64,
    /// Time the message's content refers to, in ns (see the module docs).
    pub t_ns: u64,
}

impl Header {
    /// A header of the current protocol version.
    pub const fn new(source: Source, epoch: u64, seq: u64, t_ns: u64) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            source: source as u32,
            epoch,
            seq,
            t_ns,
        }
    }
}

/// One quadrature edge: the exact time the position crossed a count
/// boundary, and the count after the crossing.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("motion::Edge")]
pub struct Edge {
    /// Crossing time in ns.
    pub t_ns: u64,
    /// Count after the edge (the count before it is `count -/+ 1`).
    pub count: i64,
}

/// One axis of an [`EncoderFrame`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("motion::AxisFrame")]
pub struct AxisFrame {
    /// Count at the frame time `header.t_ns`.
    pub count: i64,
    /// Edges seen on this axis since the start of the run, including the ones
    /// in this frame. A receiver that sees it jump by more than `n_edges`
    /// has lost frames.
    pub edge_total: u64,
    /// Valid entries at the start of `edges`, oldest first.
    pub n_edges: u32,
    /// 1 if more than [`MAX_EDGES`] edges occurred since the previous frame:
    /// the newest `MAX_EDGES` are kept, `count` is still exact.
    pub overflow: u32,
    /// Edges since the previous frame, oldest first.
    pub edges: [Edge; MAX_EDGES],
}

impl Default for AxisFrame {
    fn default() -> Self {
        Self {
            count: 0,
            edge_total: 0,
            n_edges: 0,
            overflow: 0,
            edges: [Edge::default(); MAX_EDGES],
        }
    }
}

impl AxisFrame {
    /// The valid edges, oldest first.
    pub fn edges(&self) -> &[Edge] {
        &self.edges[..(self.n_edges as usize).min(MAX_EDGES)]
    }

    /// Append an edge; when full, drop the oldest and set `overflow`.
    /// `edge_total` and `count` are updated either way.
    pub fn push_edge(&mut self, edge: Edge) {
        let n = self.n_edges as usize;
        if n < MAX_EDGES {
            self.edges[n] = edge;
            self.n_edges += 1;
        } else {
            self.edges.copy_within(1.., 0);
            self.edges[MAX_EDGES - 1] = edge;
            self.overflow = 1;
        }
        self.edge_total += 1;
        self.count = edge.count;
    }

    /// Forget the edges (start of a new frame), keep `count` and `edge_total`.
    pub fn clear_edges(&mut self) {
        self.n_edges = 0;
        self.overflow = 0;
    }
}

/// Flags in [`EncoderFrame::flags`].
pub mod frame_flags {
    /// The plant's command watchdog has tripped: the output is held at zero
    /// until a valid command arrives.
    pub const WATCHDOG: u32 = 1 << 0;
    /// The frame was produced in lockstep (simulated time).
    pub const LOCKSTEP: u32 = 1 << 1;
    /// The plant is applying a safe stop it was asked for.
    pub const SAFE_STOP: u32 = 1 << 2;
    /// The plant (or bridge) reports a fault of its own; see the bridge docs.
    pub const FAULT: u32 = 1 << 3;
    /// Every flag this protocol version defines.
    pub const ALL: u32 = WATCHDOG | LOCKSTEP | SAFE_STOP | FAULT;
}

/// Plant -> controller, once per sensor frame (`<domain>/plant/encoder`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("motion::EncoderFrame")]
pub struct EncoderFrame {
    /// `t_ns` is the frame (latch) time.
    pub header: Header,
    /// Valid entries of `axes`.
    pub n_axes: u32,
    /// [`frame_flags`].
    pub flags: u32,
    /// Sequence number of the newest command the plant had applied when the
    /// frame was latched (`u64::MAX` before the first one).
    pub command_seq: u64,
    /// Per input, in the order of the plant description's inputs: the drive
    /// the plant or bridge held over the interval that ends at this frame,
    /// after its own limits, watchdog and `SAFE_STOP` (what it wrote to the
    /// DAC or drive, in the input unit). The read-back that lets the
    /// controller and `tools check-bridge` see that limits, the watchdog and
    /// `SAFE_STOP` act on the stage. Finite; entries past the inputs are 0.
    pub drive: [f64; MAX_AXES],
    /// Per axis, in the order of the plant description's outputs.
    pub axes: [AxisFrame; MAX_AXES],
}

impl Default for EncoderFrame {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_axes: 0,
            flags: 0,
            command_seq: u64::MAX,
            drive: [0.0; MAX_AXES],
            axes: [AxisFrame::default(); MAX_AXES],
        }
    }
}

/// Why a message was refused. Small and `Copy` so the hot path can count it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum MsgError {
    /// The header's version is not [`PROTOCOL_VERSION`].
    Version,
    /// `n_axes` is zero, above [`MAX_AXES`], or not what the receiver expects.
    AxisCount,
    /// An edge list is longer than [`MAX_EDGES`].
    EdgeCount,
    /// Edge timestamps go backwards or lie after the frame time.
    EdgeTime,
    /// Consecutive counts differ by other than one, or the axis count does
    /// not match its newest edge.
    CountJump,
    /// A NaN or infinite number.
    NonFinite,
    /// The sequence number did not advance (duplicate or reordered message).
    Sequence,
    /// The timestamp went backwards.
    TimeBackwards,
    /// A value outside its allowed range (e.g. a flag this version does not
    /// define).
    Range,
    /// The count moved by more than the edges reported since the previous
    /// frame allow (each edge moves it by one), or by more than the stage
    /// can travel in the time between the frames.
    Motion,
    /// The frame time lies ahead of the receiver's clock by more than the
    /// allowed window, or the sequence number jumps further than the time
    /// since the previous frame allows.
    Future,
    /// The frame was produced in the other clock mode.
    Mode,
    /// Epoch zero, or a new epoch (a restarted source) where the receiver
    /// expects the one it runs with.
    Epoch,
}

impl MsgError {
    /// Every variant, in a fixed order (index = position, for counters).
    pub const ALL: [MsgError; 13] = [
        MsgError::Version,
        MsgError::AxisCount,
        MsgError::EdgeCount,
        MsgError::EdgeTime,
        MsgError::CountJump,
        MsgError::NonFinite,
        MsgError::Sequence,
        MsgError::TimeBackwards,
        MsgError::Range,
        MsgError::Motion,
        MsgError::Future,
        MsgError::Mode,
        MsgError::Epoch,
    ];

    /// Position in [`MsgError::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Stable snake-case name (reports, telemetry tools).
    pub const fn name(self) -> &'static str {
        match self {
            MsgError::Version => "version",
            MsgError::AxisCount => "axis_count",
            MsgError::EdgeCount => "edge_count",
            MsgError::EdgeTime => "edge_time",
            MsgError::CountJump => "count_jump",
            MsgError::NonFinite => "non_finite",
            MsgError::Sequence => "sequence",
            MsgError::TimeBackwards => "time_backwards",
            MsgError::Range => "range",
            MsgError::Motion => "motion",
            MsgError::Future => "future",
            MsgError::Mode => "mode",
            MsgError::Epoch => "epoch",
        }
    }
}

impl EncoderFrame {
    /// The valid axes.
    pub fn axes(&self) -> &[AxisFrame] {
        &self.axes[..(self.n_axes as usize).min(MAX_AXES)]
    }

    /// Structural checks that need no history: version, axis count, a
    /// finite drive read-back, edge lists ordered in time and not after the
    /// frame, counts moving by one per edge and ending at the axis count.
    pub fn validate(&self, expected_axes: usize) -> Result<(), MsgError> {
        if self.header.version != PROTOCOL_VERSION {
            return Err(MsgError::Version);
        }
        if self.header.epoch == 0 {
            return Err(MsgError::Epoch);
        }
        if self.n_axes as usize != expected_axes || expected_axes == 0 || expected_axes > MAX_AXES {
            return Err(MsgError::AxisCount);
        }
        if self.flags & !frame_flags::ALL != 0 || self.axes().iter().any(|a| a.overflow > 1) {
            return Err(MsgError::Range);
        }
        if self.drive.iter().any(|v| !v.is_finite()) {
            return Err(MsgError::NonFinite);
        }
        for axis in self.axes() {
            if axis.n_edges as usize > MAX_EDGES {
                return Err(MsgError::EdgeCount);
            }
            let edges = axis.edges();
            let mut prev_t = 0u64;
            for (i, e) in edges.iter().enumerate() {
                if e.t_ns < prev_t || e.t_ns > self.header.t_ns {
                    return Err(MsgError::EdgeTime);
                }
                prev_t = e.t_ns;
                if i > 0 && (e.count - edges[i - 1].count).abs() != 1 {
                    return Err(MsgError::CountJump);
                }
            }
            if let Some(last) = edges.last()
                && last.count != axis.count
            {
                return Err(MsgError::CountJump);
            }
        }
        Ok(())
    }
}

/// Flags in [`ActuatorCommand::flags`].
pub mod command_flags {
    /// Drive every output to zero and hold it there (controller stopping,
    /// fault). The plant or bridge must honour it within one frame.
    pub const SAFE_STOP: u32 = 1 << 0;
    /// The controller is in its start-up phase (outputs are zero).
    pub const STARTING: u32 = 1 << 1;
    /// The controller is holding its last command after a fault upstream.
    pub const HOLD: u32 = 1 << 2;
    /// Every flag this protocol version defines.
    pub const ALL: u32 = SAFE_STOP | STARTING | HOLD;
}

/// Controller -> plant, once per tick (`<domain>/controller/command`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[type_name("motion::ActuatorCommand")]
pub struct ActuatorCommand {
    /// `seq` increments per tick; `t_ns` is the tick time (the deadline the
    /// controller woke for, or the lockstep frame time).
    pub header: Header,
    /// Controller tick number (counts skipped ticks too, so `tick` can jump
    /// where `seq` does not).
    pub tick: u64,
    /// Sequence number of the newest encoder frame used for this command
    /// (`u64::MAX` if none yet).
    pub frame_seq: u64,
    /// Time of the controller's next tick. The command holds until then; in
    /// lockstep the plant advances its simulated time exactly to it.
    pub next_t_ns: u64,
    /// Valid entries of `voltage`.
    pub n_axes: u32,
    /// [`command_flags`].
    pub flags: u32,
    /// Drive signal per plant input, in the plant description's input unit
    /// (volts for the shipped presets), already clamped to the input limits.
    pub voltage: [f64; MAX_AXES],
}

impl ActuatorCommand {
    /// The valid drive values.
    pub fn voltage(&self) -> &[f64] {
        &self.voltage[..(self.n_axes as usize).min(MAX_AXES)]
    }

    /// True if the controller asks for a safe stop.
    pub fn safe_stop(&self) -> bool {
        self.flags & command_flags::SAFE_STOP != 0
    }

    /// Version, axis count, finite voltages, known flags.
    pub fn validate(&self, expected_axes: usize) -> Result<(), MsgError> {
        if self.header.version != PROTOCOL_VERSION {
            return Err(MsgError::Version);
        }
        if self.n_axes as usize != expected_axes || expected_axes == 0 || expected_axes > MAX_AXES {
            return Err(MsgError::AxisCount);
        }
        if self.voltage().iter().any(|v| !v.is_finite()) {
            return Err(MsgError::NonFinite);
        }
        if self.flags & !command_flags::ALL != 0 {
            return Err(MsgError::Range);
        }
        Ok(())
    }
}

/// Sim-plant -> tools and tests (`<domain>/plant/truth`): the true state, for
/// evaluation only. A hardware bridge may publish a reference sensor here.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("motion::PlantTruth")]
pub struct PlantTruth {
    /// `t_ns` is the time of the state.
    pub header: Header,
    /// Valid entries of `x`.
    pub n_states: u32,
    /// Valid entries of `y`, `v` (outputs) and `u` (inputs).
    pub n_axes: u32,
    /// Sequence number of the command being applied (`u64::MAX` if none).
    pub command_seq: u64,
    /// True continuous state.
    pub x: [f64; MAX_STATES],
    /// True (unquantised, noise-free) outputs `C x + D u`.
    pub y: [f64; MAX_AXES],
    /// Their time derivatives `C (A x + B u)`.
    pub v: [f64; MAX_AXES],
    /// Input being applied (after the plant's own limits and watchdog).
    pub u: [f64; MAX_AXES],
}

impl Default for PlantTruth {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_states: 0,
            n_axes: 0,
            command_seq: u64::MAX,
            x: [0.0; MAX_STATES],
            y: [0.0; MAX_AXES],
            v: [0.0; MAX_AXES],
            u: [0.0; MAX_AXES],
        }
    }
}

/// Bits in [`Telemetry::status`].
pub mod status_bits {
    /// This tick started after its deadline had passed by more than a period
    /// (ticks were skipped, see `missed_ticks`).
    pub const OVERRUN: u32 = 1 << 0;
    /// A safe stop is being commanded.
    pub const SAFE_STOP: u32 = 1 << 1;
    /// No valid encoder frame arrived within the controller's timeout.
    pub const NO_FRAMES: u32 = 1 << 2;
    /// At least one invalid message was refused this tick.
    pub const INVALID_INPUT: u32 = 1 << 3;
    /// The plant reports its watchdog tripped.
    pub const PLANT_WATCHDOG: u32 = 1 << 4;
    /// Frames or edges were lost (sequence gap or edge overflow) this tick.
    pub const LOST_INPUT: u32 = 1 << 5;
    /// The estimator reported a fault (divergence, non-finite state) and was
    /// reset.
    pub const ESTIMATOR_FAULT: u32 = 1 << 6;
    /// The reference governor's QP failed; the last feasible plan, shifted,
    /// is being followed.
    pub const QP_FALLBACK: u32 = 1 << 7;
    /// The command was clamped to the input limits on at least one axis.
    pub const SATURATED: u32 = 1 << 8;
    /// The trajectory or contour has finished.
    pub const DONE: u32 = 1 << 9;
    /// The loop is in its latched fault state (`Telemetry::fault` says why):
    /// zero output with `SAFE_STOP` until re-armed.
    pub const FAULT: u32 = 1 << 10;

    /// Every bit as `(value, name, meaning)`, lowest first: what tools print
    /// and what a recording's sidecar file documents.
    pub const ALL: [(u32, &str, &str); 11] = [
        (
            OVERRUN,
            "OVERRUN",
            "tick started more than a period after its deadline",
        ),
        (
            SAFE_STOP,
            "SAFE_STOP",
            "a safe stop (zero output) is commanded",
        ),
        (
            NO_FRAMES,
            "NO_FRAMES",
            "no valid encoder frame within the frame timeout",
        ),
        (
            INVALID_INPUT,
            "INVALID_INPUT",
            "an invalid message was refused this tick",
        ),
        (
            PLANT_WATCHDOG,
            "PLANT_WATCHDOG",
            "the plant reports its command watchdog tripped",
        ),
        (
            LOST_INPUT,
            "LOST_INPUT",
            "frames or edges were lost this tick",
        ),
        (
            ESTIMATOR_FAULT,
            "ESTIMATOR_FAULT",
            "the estimator faulted and was reset",
        ),
        (
            QP_FALLBACK,
            "QP_FALLBACK",
            "the governor's QP failed; the last plan, shifted, is followed",
        ),
        (
            SATURATED,
            "SATURATED",
            "the command was clamped to the input limits",
        ),
        (DONE, "DONE", "the trajectory or contour has finished"),
        (
            FAULT,
            "FAULT",
            "latched fault: zero output with SAFE_STOP until re-armed (see fault)",
        ),
    ];

    /// Names of the bits set in `word`, lowest first.
    pub fn names(word: u32) -> impl Iterator<Item = &'static str> {
        ALL.into_iter()
            .filter(move |(bit, _, _)| word & bit != 0)
            .map(|(_, name, _)| name)
    }
}

/// Codes of [`Telemetry::fault`]: why the loop latched its fault state.
pub mod fault_codes {
    /// No fault.
    pub const NONE: u32 = 0;
    /// No valid encoder frame within `loop.frame-timeout-ms`.
    pub const FRAME_TIMEOUT: u32 = 1;
    /// `loop.max-invalid-frames` refused frames in a row.
    pub const INVALID_FRAMES: u32 = 2;
    /// Frames from a new plant epoch (the plant or bridge restarted).
    pub const NEW_EPOCH: u32 = 3;
    /// Frames of the other clock mode (lockstep against real time).
    pub const MODE_MISMATCH: u32 = 4;
    /// A non-finite estimate or command.
    pub const NON_FINITE: u32 = 5;
    /// The governor's QP failed and no fallback plan was left.
    pub const QP_EXHAUSTED: u32 = 6;
    /// Reference minus estimate beyond `loop.following-error` on an axis.
    pub const FOLLOWING_ERROR: u32 = 7;
    /// Missed deadlines beyond `loop.max-missed-consecutive` or
    /// `loop.max-missed-share` per second: the loop cannot keep its period.
    pub const DEADLINES: u32 = 8;
    /// The plant or bridge reports a fault of its own (frame flag `FAULT`).
    pub const PLANT_FAULT: u32 = 9;

    /// Every code as `(value, name, meaning)`.
    pub const ALL: [(u32, &str, &str); 10] = [
        (NONE, "none", "no fault"),
        (
            FRAME_TIMEOUT,
            "frame_timeout",
            "no valid encoder frame within loop.frame-timeout-ms",
        ),
        (
            INVALID_FRAMES,
            "invalid_frames",
            "loop.max-invalid-frames refused frames in a row",
        ),
        (
            NEW_EPOCH,
            "new_epoch",
            "frames from a new plant epoch: the plant or bridge restarted",
        ),
        (
            MODE_MISMATCH,
            "mode_mismatch",
            "frames of the other clock mode (lockstep vs realtime)",
        ),
        (NON_FINITE, "non_finite", "a non-finite estimate or command"),
        (
            QP_EXHAUSTED,
            "qp_exhausted",
            "the governor's QP failed and its fallback plan ran out",
        ),
        (
            FOLLOWING_ERROR,
            "following_error",
            "reference minus estimate beyond loop.following-error",
        ),
        (
            DEADLINES,
            "deadlines",
            "missed deadlines beyond the loop's budget: it cannot keep its period",
        ),
        (
            PLANT_FAULT,
            "plant_fault",
            "the plant or bridge reports a fault of its own",
        ),
    ];

    /// Name of `code` (`"unknown"` for a code this version does not define).
    pub fn name(code: u32) -> &'static str {
        match ALL.iter().find(|(c, _, _)| *c == code) {
            Some((_, n, _)) => n,
            None => "unknown",
        }
    }
}

/// Longest path a [`DumpRequest`] carries, bytes (UTF-8).
pub const MAX_DUMP_PATH: usize = 480;

/// Tools -> controller (`<domain>/controller/dump`): write the trace buffer
/// (the last seconds of the loop's inputs, a flight recording of its own)
/// to `path`. The controller writes `path` + `.partial` and renames it to
/// `path` when complete, so the asker waits for `path` to appear.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("motion::DumpRequest")]
pub struct DumpRequest {
    /// Sender ([`Source::Tool`]), `t_ns` when asked.
    pub header: Header,
    /// Valid bytes of `path`.
    pub len: u32,
    /// Zero.
    pub reserved: u32,
    /// The absolute path to write, UTF-8.
    pub path: [u8; MAX_DUMP_PATH],
}

impl DumpRequest {
    /// A request for `path`; `None` if it is empty or longer than
    /// [`MAX_DUMP_PATH`] bytes.
    pub fn new(header: Header, path: &str) -> Option<Self> {
        let b = path.as_bytes();
        if b.len() > MAX_DUMP_PATH || b.is_empty() {
            return None;
        }
        let mut buf = [0u8; MAX_DUMP_PATH];
        buf[..b.len()].copy_from_slice(b);
        Some(Self {
            header,
            len: b.len() as u32,
            reserved: 0,
            path: buf,
        })
    }

    /// The path, if the request is of this protocol version and its path is
    /// valid UTF-8 of a valid length.
    pub fn path(&self) -> Result<&str, MsgError> {
        if self.header.version != PROTOCOL_VERSION {
            return Err(MsgError::Version);
        }
        let n = self.len as usize;
        if n == 0 || n > MAX_DUMP_PATH {
            return Err(MsgError::Range);
        }
        core::str::from_utf8(&self.path[..n]).map_err(|_| MsgError::Range)
    }
}

/// Controller -> tools, once per tick (`<domain>/controller/telemetry`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("motion::Telemetry")]
pub struct Telemetry {
    /// `seq` per message, `t_ns` the tick time.
    pub header: Header,
    /// Tick number.
    pub tick: u64,
    /// Wake-up time minus deadline, ns (negative would be an early wake).
    pub wake_latency_ns: i64,
    /// Work time of this tick, from wake-up to command published, ns.
    pub compute_ns: u64,
    /// Newest edge timestamp (or frame time when no edge) to command
    /// published, ns; 0 when unknown.
    pub e2e_latency_ns: u64,
    /// Ticks late by more than one period since start.
    pub overruns: u64,
    /// Ticks skipped since start (a late tick skips the missed deadlines and
    /// keeps the phase).
    pub missed_ticks: u64,
    /// Heap allocations made by the real-time thread since the loop started.
    pub loop_allocations: u64,
    /// Encoder frames received, lost (sequence gaps) and refused since start.
    pub frames_received: u64,
    /// See `frames_received`.
    pub frames_lost: u64,
    /// See `frames_received`.
    pub frames_invalid: u64,
    /// Valid entries of the per-axis arrays.
    pub n_axes: u32,
    /// [`status_bits`].
    pub status: u32,
    /// Latched fault reason ([`fault_codes`], 0 = none).
    pub fault: u32,
    /// Re-arms since start.
    pub rearms: u32,
    /// Time the fault latched, ns (0 = none).
    pub fault_t_ns: u64,
    /// Quantised measurement, count times resolution, per output.
    pub measured: [f64; MAX_AXES],
    /// Estimated position per output (the feedback source).
    pub position: [f64; MAX_AXES],
    /// Estimated velocity per output.
    pub velocity: [f64; MAX_AXES],
    /// Reference position per output.
    pub reference: [f64; MAX_AXES],
    /// Command sent per input.
    pub command: [f64; MAX_AXES],
    /// Estimator-specific status word (0 = nominal).
    pub estimator_status: u32,
    /// Reference-governor QP status code (0 = none, see the controller's
    /// `qp::Status`).
    pub qp_status: u32,
    /// QP iterations this tick.
    pub qp_iterations: u32,
    /// Active inequality constraints at the QP solution.
    pub qp_active: u32,
    /// QP solve time, ns.
    pub qp_solve_ns: u64,
    /// Contour path parameter `tau` (chapter 4), or the trajectory time.
    pub path_param: f64,
    /// Predicted or measured contour error (chapter 4), 0 when unused.
    pub contour_error: f64,
}

impl Default for Telemetry {
    fn default() -> Self {
        Self {
            header: Header::default(),
            tick: 0,
            wake_latency_ns: 0,
            compute_ns: 0,
            e2e_latency_ns: 0,
            overruns: 0,
            missed_ticks: 0,
            loop_allocations: 0,
            frames_received: 0,
            frames_lost: 0,
            frames_invalid: 0,
            n_axes: 0,
            status: 0,
            fault: 0,
            rearms: 0,
            fault_t_ns: 0,
            measured: [0.0; MAX_AXES],
            position: [0.0; MAX_AXES],
            velocity: [0.0; MAX_AXES],
            reference: [0.0; MAX_AXES],
            command: [0.0; MAX_AXES],
            estimator_status: 0,
            qp_status: 0,
            qp_iterations: 0,
            qp_active: 0,
            qp_solve_ns: 0,
            path_param: 0.0,
            contour_error: 0.0,
        }
    }
}

/// Per-stream receiver state: counts gaps and refuses duplicates and time
/// going backwards.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SequenceTracker {
    last_seq: Option<u64>,
    last_t_ns: u64,
    /// Messages missing between accepted ones.
    pub lost: u64,
}

impl SequenceTracker {
    /// Check `header` against the previous accepted one. On success it
    /// becomes the previous one and the number of messages skipped before it
    /// is returned (and added to `lost`).
    pub fn accept(&mut self, header: &Header) -> Result<u64, MsgError> {
        let gap = match self.last_seq {
            None => 0,
            Some(prev) if header.seq <= prev => return Err(MsgError::Sequence),
            Some(prev) => header.seq - prev - 1,
        };
        if self.last_seq.is_some() && header.t_ns < self.last_t_ns {
            return Err(MsgError::TimeBackwards);
        }
        self.last_seq = Some(header.seq);
        self.last_t_ns = header.t_ns;
        self.lost += gap;
        Ok(gap)
    }

    /// Sequence number of the newest accepted message.
    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_with_edges(counts: &[(u64, i64)], t: u64) -> EncoderFrame {
        let mut f = EncoderFrame {
            header: Header::new(Source::SimPlant, 1, 0, t),
            n_axes: 1,
            ..Default::default()
        };
        for &(t_ns, count) in counts {
            f.axes[0].push_edge(Edge { t_ns, count });
        }
        f
    }

    #[test]
    fn status_bit_table_lists_each_bit_once_and_decodes_words() {
        let mut seen = 0u32;
        for (bit, name, meaning) in status_bits::ALL {
            assert_eq!(bit.count_ones(), 1, "{name}");
            assert_eq!(seen & bit, 0, "{name} twice");
            assert!(!meaning.is_empty());
            seen |= bit;
        }
        assert_eq!(seen, (status_bits::FAULT << 1) - 1, "a bit is missing");
        let w = status_bits::SAFE_STOP | status_bits::DONE;
        assert!(status_bits::names(w).eq(["SAFE_STOP", "DONE"]));
        assert_eq!(status_bits::names(0).count(), 0);
    }

    #[test]
    fn valid_frame_passes_and_bad_ones_are_named() {
        assert_eq!(
            frame_with_edges(&[(10, 1), (20, 2), (30, 1)], 40).validate(1),
            Ok(())
        );
        assert_eq!(
            frame_with_edges(&[(10, 1)], 40).validate(2),
            Err(MsgError::AxisCount)
        );
        assert_eq!(
            frame_with_edges(&[(20, 1), (10, 2)], 40).validate(1),
            Err(MsgError::EdgeTime)
        );
        assert_eq!(
            frame_with_edges(&[(10, 1)], 5).validate(1),
            Err(MsgError::EdgeTime)
        );
        assert_eq!(
            frame_with_edges(&[(10, 1), (20, 3)], 40).validate(1),
            Err(MsgError::CountJump)
        );
        let mut f = frame_with_edges(&[(10, 1)], 40);
        f.axes[0].count = 7;
        assert_eq!(f.validate(1), Err(MsgError::CountJump));
        f.header.version = 99;
        assert_eq!(f.validate(1), Err(MsgError::Version));
    }

    #[test]
    fn overflow_keeps_newest_edges_and_exact_count() {
        let mut a = AxisFrame::default();
        for i in 0..(MAX_EDGES as i64 + 5) {
            a.push_edge(Edge {
                t_ns: i as u64,
                count: i + 1,
            });
        }
        assert_eq!(a.overflow, 1);
        assert_eq!(a.n_edges as usize, MAX_EDGES);
        assert_eq!(a.edges()[0].count, 6);
        assert_eq!(a.count, MAX_EDGES as i64 + 5);
        assert_eq!(a.edge_total, MAX_EDGES as u64 + 5);
    }

    #[test]
    fn command_validation() {
        let mut c = ActuatorCommand {
            header: Header::new(Source::Controller, 1, 0, 0),
            n_axes: 2,
            ..Default::default()
        };
        assert_eq!(c.validate(2), Ok(()));
        c.voltage[1] = f64::NAN;
        assert_eq!(c.validate(2), Err(MsgError::NonFinite));
        c.voltage[1] = 0.0;
        c.flags = 1 << 20;
        assert_eq!(c.validate(2), Err(MsgError::Range));
    }

    #[test]
    fn sequence_tracker_counts_gaps_and_refuses_replays() {
        let mut s = SequenceTracker::default();
        assert_eq!(s.accept(&Header::new(Source::SimPlant, 1, 5, 100)), Ok(0));
        assert_eq!(s.accept(&Header::new(Source::SimPlant, 1, 8, 200)), Ok(2));
        assert_eq!(
            s.accept(&Header::new(Source::SimPlant, 1, 8, 300)),
            Err(MsgError::Sequence)
        );
        assert_eq!(
            s.accept(&Header::new(Source::SimPlant, 1, 9, 150)),
            Err(MsgError::TimeBackwards)
        );
        assert_eq!(s.lost, 2);
    }

    #[test]
    fn type_names_are_explicit() {
        use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
        // SAFETY: type_name only returns the attribute string.
        unsafe {
            assert_eq!(EncoderFrame::type_name(), "motion::EncoderFrame");
            assert_eq!(ActuatorCommand::type_name(), "motion::ActuatorCommand");
            assert_eq!(PlantTruth::type_name(), "motion::PlantTruth");
            assert_eq!(Telemetry::type_name(), "motion::Telemetry");
        }
    }
}
