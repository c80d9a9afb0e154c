//! The record of a flight recording: one fixed-size, 128-byte `#[repr(C)]`
//! struct for every kind of input, and the conversions between encoder
//! frames and records. The layout is the file format (see [`super`]).

use shared_msgs::{ActuatorCommand, Edge, EncoderFrame, MAX_AXES, MAX_EDGES};

/// Words of payload in a record.
pub const WORDS: usize = 13;

/// Bytes of one record in the file.
pub const RECORD_BYTES: usize = core::mem::size_of::<Record>();

const _: () = assert!(RECORD_BYTES == 128);

/// Edges carried by one [`kind::EDGES`] record.
pub const EDGES_PER_RECORD: usize = 6;

/// Record kinds ([`Record::kind`]); the meaning of `aux`, `tick`, `t_ns`
/// and the words `v` of each is in the module docs of [`super`].
pub mod kind {
    /// An encoder frame as received (its axes and edges follow).
    pub const FRAME: u32 = 1;
    /// One axis of the frame before it.
    pub const AXIS: u32 = 2;
    /// Up to six edges of the axis before it.
    pub const EDGES: u32 = 3;
    /// The clock's reading the core took (frame horizon in real time).
    pub const CLOCK: u32 = 4;
    /// The clock set the frame horizon (lockstep).
    pub const HORIZON: u32 = 5;
    /// A re-arm request reached the core.
    pub const ARM: u32 = 6;
    /// A tick as the clock delivered it.
    pub const TICK: u32 = 7;
    /// The time the latched command holds from (after the publish).
    pub const INPUT_TIME: u32 = 8;
    /// A command the loop latched.
    pub const COMMAND: u32 = 9;
    /// A fault latched in the core.
    pub const FAULT: u32 = 10;
    /// Records lost: the ring was full.
    pub const GAP: u32 = 11;
    /// The end of the recording (written by the writer thread).
    pub const END: u32 = 12;

    /// The kind's name (CSV export, errors).
    pub const fn name(k: u32) -> &'static str {
        match k {
            FRAME => "frame",
            AXIS => "axis",
            EDGES => "edges",
            CLOCK => "clock",
            HORIZON => "horizon",
            ARM => "arm",
            TICK => "tick",
            INPUT_TIME => "input_time",
            COMMAND => "command",
            FAULT => "fault",
            GAP => "gap",
            END => "end",
            _ => "unknown",
        }
    }

    /// Largest kind code of this format version.
    pub const MAX: u32 = END;
}

/// `aux` bits of a [`kind::CLOCK`] record.
pub mod clock_aux {
    /// The reading set the real-time horizon (`set_clock_horizon`); `v[0]`
    /// is the window, ns. Otherwise it was re-read during a frame check.
    pub const SET_WINDOW: u32 = 1;
}

/// `aux` bits of a [`kind::TICK`] record.
pub mod tick_aux {
    /// The input was stale.
    pub const STALE: u32 = 1;
    /// `v[2]` holds a wake latency (real time).
    pub const HAS_LATENCY: u32 = 2;
}

/// One record: 128 bytes, little-endian on the supported targets.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Record {
    /// [`kind`].
    pub kind: u32,
    /// Kind-specific small field (axis index, flags, fault code).
    pub aux: u32,
    /// The loop tick the record belongs to (ticks executed before it).
    pub tick: u64,
    /// The record's main time, ns.
    pub t_ns: u64,
    /// Kind-specific words (f64 stored as their bits, i64 as two's
    /// complement).
    pub v: [u64; WORDS],
}

impl Record {
    /// A record of `kind`.
    pub const fn new(kind: u32, aux: u32, tick: u64, t_ns: u64) -> Self {
        Self {
            kind,
            aux,
            tick,
            t_ns,
            v: [0; WORDS],
        }
    }

    /// The record's bytes as in the file.
    pub fn to_bytes(&self) -> [u8; RECORD_BYTES] {
        let mut b = [0u8; RECORD_BYTES];
        b[0..4].copy_from_slice(&self.kind.to_le_bytes());
        b[4..8].copy_from_slice(&self.aux.to_le_bytes());
        b[8..16].copy_from_slice(&self.tick.to_le_bytes());
        b[16..24].copy_from_slice(&self.t_ns.to_le_bytes());
        for (i, w) in self.v.iter().enumerate() {
            b[24 + 8 * i..32 + 8 * i].copy_from_slice(&w.to_le_bytes());
        }
        b
    }

    /// A record from its bytes.
    pub fn from_bytes(b: &[u8; RECORD_BYTES]) -> Self {
        let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
        let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
        let mut v = [0u64; WORDS];
        for (i, w) in v.iter_mut().enumerate() {
            *w = u64_at(24 + 8 * i);
        }
        Self {
            kind: u32_at(0),
            aux: u32_at(4),
            tick: u64_at(8),
            t_ns: u64_at(16),
            v,
        }
    }
}

/// Records one frame takes: the frame, one per axis, the edge records.
pub fn frame_records(f: &EncoderFrame) -> usize {
    1 + f
        .axes()
        .iter()
        .map(|a| 1 + a.edges().len().div_ceil(EDGES_PER_RECORD))
        .sum::<usize>()
}

/// Write frame `f` (received at `recv_ns`, before tick `tick`) as records,
/// handing each to `push`. Allocation-free.
#[inline]
pub fn encode_frame(f: &EncoderFrame, tick: u64, recv_ns: u64, mut push: impl FnMut(&Record)) {
    let mut r = Record::new(kind::FRAME, f.n_axes, tick, f.header.t_ns);
    r.v[0] = recv_ns;
    r.v[1] = f.header.version as u64 | (f.header.source as u64) << 32;
    r.v[2] = f.header.epoch;
    r.v[3] = f.header.seq;
    r.v[4] = f.flags as u64;
    r.v[5] = f.command_seq;
    for i in 0..MAX_AXES {
        r.v[6 + i] = f.drive[i].to_bits();
    }
    r.v[10] = frame_records(f) as u64 - 1;
    push(&r);
    for (i, a) in f.axes().iter().enumerate() {
        let mut r = Record::new(kind::AXIS, i as u32, tick, f.header.t_ns);
        r.v[0] = a.count as u64;
        r.v[1] = a.edge_total;
        r.v[2] = a.n_edges as u64;
        r.v[3] = a.overflow as u64;
        push(&r);
        for chunk in a.edges().chunks(EDGES_PER_RECORD) {
            let mut r = Record::new(kind::EDGES, i as u32, tick, chunk[0].t_ns);
            for (j, e) in chunk.iter().enumerate() {
                r.v[2 * j] = e.t_ns;
                r.v[2 * j + 1] = e.count as u64;
            }
            r.v[12] = chunk.len() as u64;
            push(&r);
        }
    }
}

/// Why records do not make a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameDecodeError {
    /// The frame's records end early.
    #[error("the frame's records end after {0} of them")]
    Short(usize),
    /// A record of another kind where an axis or edge record belongs.
    #[error("a {found} record where the frame's {expected} record belongs")]
    Kind {
        /// What was there.
        found: &'static str,
        /// What belongs there.
        expected: &'static str,
    },
}

/// The frame whose records start at `recs[0]` (a [`kind::FRAME`]); the
/// frame, the receive time and the number of records it took.
pub fn decode_frame(recs: &[Record]) -> Result<(EncoderFrame, u64, usize), FrameDecodeError> {
    let r = &recs[0];
    let mut f = EncoderFrame::default();
    f.header.t_ns = r.t_ns;
    f.n_axes = r.aux;
    f.header.version = r.v[1] as u32;
    f.header.source = (r.v[1] >> 32) as u32;
    f.header.epoch = r.v[2];
    f.header.seq = r.v[3];
    f.flags = r.v[4] as u32;
    f.command_seq = r.v[5];
    for i in 0..MAX_AXES {
        f.drive[i] = f64::from_bits(r.v[6 + i]);
    }
    let mut k = 1;
    let n = (f.n_axes as usize).min(MAX_AXES);
    let take = |k: usize, want: u32| -> Result<&Record, FrameDecodeError> {
        let r = recs.get(k).ok_or(FrameDecodeError::Short(k))?;
        if r.kind != want {
            return Err(FrameDecodeError::Kind {
                found: kind::name(r.kind),
                expected: kind::name(want),
            });
        }
        Ok(r)
    };
    for i in 0..n {
        let a = take(k, kind::AXIS)?;
        k += 1;
        let ax = &mut f.axes[i];
        ax.count = a.v[0] as i64;
        ax.edge_total = a.v[1];
        ax.n_edges = a.v[2] as u32;
        ax.overflow = a.v[3] as u32;
        let stored = (ax.n_edges as usize).min(MAX_EDGES);
        let mut j = 0;
        while j < stored {
            let e = take(k, kind::EDGES)?;
            k += 1;
            let m = (e.v[12] as usize).min(EDGES_PER_RECORD).min(stored - j);
            for q in 0..m {
                ax.edges[j + q] = Edge {
                    t_ns: e.v[2 * q],
                    count: e.v[2 * q + 1] as i64,
                };
            }
            j += m.max(1);
        }
    }
    Ok((f, r.v[0], k))
}

/// Write command `c` as a record: `aux` flags, `v` = seq, frame_seq,
/// next_t_ns, n_axes, voltage bits x4, epoch, QP status of the tick.
pub fn encode_command(c: &ActuatorCommand, qp_status: u32) -> Record {
    let mut r = Record::new(kind::COMMAND, c.flags, c.tick, c.header.t_ns);
    r.v[0] = c.header.seq;
    r.v[1] = c.frame_seq;
    r.v[2] = c.next_t_ns;
    r.v[3] = c.n_axes as u64;
    for i in 0..MAX_AXES {
        r.v[4 + i] = c.voltage[i].to_bits();
    }
    r.v[8] = c.header.epoch;
    r.v[9] = qp_status as u64;
    r
}

const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;
/// FNV-1a offset basis: the digest of no command.
pub const DIGEST_START: u64 = 0xcbf2_9ce4_8422_2325;

fn fnv(mut h: u64, w: u64) -> u64 {
    for b in w.to_le_bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(FNV_PRIME);
    }
    h
}

/// The commands digest chained over one command record: FNV-1a over
/// seq, tick, time, frame_seq, next_t_ns, flags and the voltages of the
/// command's axes (bits), little-endian. The epoch is left out: it is new
/// in every run and the replay adopts the recorded one anyway.
pub fn digest_command(mut h: u64, r: &Record) -> u64 {
    let n = (r.v[3] as usize).min(MAX_AXES);
    for w in [r.v[0], r.tick, r.t_ns, r.v[1], r.v[2], r.aux as u64] {
        h = fnv(h, w);
    }
    for i in 0..n {
        h = fnv(h, r.v[4 + i]);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_with_many_edges_round_trips_bit_exactly() {
        let mut f = EncoderFrame {
            n_axes: 2,
            flags: 3,
            command_seq: 77,
            ..Default::default()
        };
        f.header = shared_msgs::Header::new(shared_msgs::Source::SimPlant, 9, 5, 1_000_000);
        f.drive = [0.5, -1.25, 0.0, f64::MIN_POSITIVE];
        for k in 0..13 {
            f.axes[0].push_edge(Edge {
                t_ns: 100 + k,
                count: k as i64,
            });
        }
        f.axes[1].count = -42;
        f.axes[1].edge_total = 7;
        let mut recs = Vec::new();
        encode_frame(&f, 3, 123, |r| recs.push(*r));
        assert_eq!(recs.len(), frame_records(&f));
        assert_eq!(recs.len(), 1 + 1 + 3 + 1);
        let bytes: Vec<Record> = recs
            .iter()
            .map(|r| Record::from_bytes(&r.to_bytes()))
            .collect();
        let (g, recv, used) = decode_frame(&bytes).unwrap();
        assert_eq!((recv, used), (123, recs.len()));
        assert_eq!(g, f);
        assert!(matches!(
            decode_frame(&bytes[..3]),
            Err(FrameDecodeError::Short(3))
        ));
    }
}
