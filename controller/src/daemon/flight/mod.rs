//! The flight recorder: what the loop saw on a run, kept so the same loop
//! code can replay it bit-exactly ([`crate::daemon::replay::Replay`], a [`Clock`] next to
//! real time and lockstep).
//!
//! # What is recorded, and why that is enough
//!
//! Everything the control core takes from outside enters through a few of
//! its methods, and the recorder sits there ([`tap::Tap`]): every encoder
//! frame as received (all its fields, with the controller's receive time),
//! the clock readings the core takes itself (the real-time frame horizon),
//! the horizons the clock sets (lockstep), re-arm requests, every tick as
//! the clock delivered it (index, time, estimate time, wake-up, latency,
//! staleness), the time each latched command holds from (real time: when it
//! was published), and the faults that latched. The loop also records each
//! command it latched (the command writer is a blackboard: it reports
//! nothing back, so the record is the command itself and the tick's QP
//! status). Replaying these, in order, into a core built from the recorded
//! configuration gives the same commands bit for bit. One thing is not an
//! input of this kind: a QP solve stopped by its real-time deadline
//! (`deadline-us`) depends on how fast the machine was; the replay solves
//! without deadlines and reports how many recorded ticks hit theirs.
//!
//! # Threads
//!
//! The loop pushes fixed-size records onto a lock-free SPSC ring allocated
//! at start ([`ring`]); it never allocates, locks, or does I/O for it, and a
//! full ring drops the records (whole frames), counts them and leaves a GAP
//! record. The writer thread ([`writer::drain`]) drains the ring into the
//! file, flushes every 200 ms and at once after a fault record, and on the
//! way out (the tick limit, SIGINT/SIGTERM, an error) appends the END record
//! and syncs the file.
//!
//! # The trace buffer
//!
//! With or without a recording, the writer thread keeps the last seconds of
//! the same records in memory ([`trace`], `controller --trace-seconds`,
//! default 5) and writes them out as a recording of their own when a fault
//! latches and on `tools dump`.
//!
//! # File format, version 1
//!
//! All integers little-endian.
//!
//! | bytes | content |
//! |---|---|
//! | 0..8 | magic `MFLIGHT\0` |
//! | 8..12 | format version, `u32` (1) |
//! | 12..16 | header bytes `H`, `u32`: offset of the first record, a multiple of 128 |
//! | 16..20 | record bytes, `u32` (128) |
//! | 20..24 | JSON bytes `J`, `u32` |
//! | 24..24+J | JSON metadata (UTF-8), zero padding up to `H` |
//! | H.. | records, 128 bytes each |
//!
//! The JSON has `format`, `format_version`, `build_id`, `mode`, `domain`,
//! `period_ns`, `n_axes`, `epoch` (the controller's command epoch),
//! `estimator`, `governor`, `start_utc`, and `controller` and `plant`, each
//! with the file's `path`, `fnv1a64` and full `text` (what the replay
//! builds the controller from).
//!
//! A record is `kind: u32, aux: u32, tick: u64, t_ns: u64, v: [u64; 13]`;
//! `tick` is, for TICK and COMMAND records, the tick itself, otherwise the
//! number of TICK records before it. Floats are stored as their IEEE bits in
//! `v`, signed integers as two's complement.
//!
//! | kind | name | aux | t_ns | v |
//! |---|---|---|---|---|
//! | 1 | frame | n_axes | frame time | 0 receive time, 1 version \| source << 32, 2 epoch, 3 seq, 4 flags, 5 command_seq, 6..10 drive (f64 bits), 10 records that follow for it |
//! | 2 | axis | axis | frame time | 0 count (i64), 1 edge_total, 2 n_edges, 3 overflow |
//! | 3 | edges | axis | first edge time | up to 6 pairs (edge time, count as i64) in 0..12, 12 how many |
//! | 4 | clock | 1: set the real-time horizon | the reading | 0 window ns (aux 1) |
//! | 5 | horizon | 0 | the horizon | - |
//! | 6 | arm | 0 | when | - |
//! | 7 | tick | 1 stale, 2 has latency | tick time | 0 estimate time, 1 wake-up, 2 latency |
//! | 8 | input_time | 0 | the time the command holds from | - |
//! | 9 | command | flags | command time | 0 seq, 1 frame_seq, 2 next_t_ns, 3 n_axes, 4..8 voltage (f64 bits), 8 epoch, 9 QP status |
//! | 10 | fault | fault code | when | - |
//! | 11 | gap | 0 | when | 0 records lost before this one |
//! | 12 | end | 0 | when | 0 records, 1 lost, 2 commands digest, 3 commands |
//!
//! A frame is one FRAME record, then per axis an AXIS record followed by
//! `ceil(n_edges / 6)` EDGES records. Python:
//!
//! ```python
//! import json, numpy as np
//! REC = np.dtype([("kind", "<u4"), ("aux", "<u4"), ("tick", "<u8"),
//!                 ("t_ns", "<u8"), ("v", "<u8", (13,))])
//! head = open("run.flight", "rb").read(24)
//! hbytes, jbytes = (int.from_bytes(head[o:o + 4], "little") for o in (12, 20))
//! meta = json.loads(open("run.flight", "rb").read(24 + jbytes)[24:])
//! rec = np.fromfile("run.flight", dtype=REC, offset=hbytes)
//! cmd = rec[rec["kind"] == 9]
//! volts = cmd["v"][:, 4:8].view("<f8")
//! ```
//!
//! The commands digest is FNV-1a over, per command in order, `seq, tick,
//! t_ns, frame_seq, next_t_ns, flags` (u64 each) and the voltages of its
//! axes (f64 bits), all little-endian ([`record::digest_command`]).
//!
//! [`Clock`]: super::clock::Clock

pub mod file;
pub mod record;
pub mod ring;
pub mod tap;
pub mod trace;
pub mod writer;

/// Ring capacity, records: at the presets' 10 kHz frames with full edge
/// lists (the worst case, ~20 records per frame) about a quarter of a
/// second of slack for the writer thread; 16 MiB.
pub const RING_RECORDS: usize = 1 << 17;
