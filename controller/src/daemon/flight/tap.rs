//! The loop's end of the recorder: turns what enters the loop into records
//! and pushes them onto the ring. Allocation-free, lock-free, no I/O; a
//! full ring drops (whole frames at once, so a reader never sees half a
//! frame) and the next record that fits is preceded by a [`kind::GAP`].

use shared_msgs::{ActuatorCommand, EncoderFrame};

use super::record::{self, Record, kind};
use super::ring::Producer;
use crate::rt::clock::now_ns;

/// What the loop records through.
#[derive(Debug)]
pub struct Tap {
    ring: Producer,
    /// TICK records pushed so far: the `tick` field of the records between
    /// two ticks.
    ticks: u64,
    /// Records dropped since the last GAP record.
    pending_lost: u64,
}

impl Tap {
    /// Record onto `ring`.
    pub fn new(ring: Producer) -> Self {
        Self {
            ring,
            ticks: 0,
            pending_lost: 0,
        }
    }

    /// Room for `n` records (and the GAP record owed); if not, the `n` are
    /// counted as lost.
    #[inline]
    fn reserve(&mut self, n: usize) -> bool {
        let gap = usize::from(self.pending_lost > 0);
        if self.ring.free() < n + gap {
            self.pending_lost += n as u64;
            self.ring.count_lost(n as u64);
            return false;
        }
        if gap == 1 {
            let mut g = Record::new(kind::GAP, 0, self.ticks, now_ns());
            g.v[0] = self.pending_lost;
            self.ring.push(&g);
            self.pending_lost = 0;
        }
        true
    }

    #[inline]
    fn push(&mut self, r: &Record) {
        if self.reserve(1) {
            self.ring.push(r);
        }
    }

    /// An encoder frame as received, stamped with the receive time.
    #[inline]
    pub fn frame(&mut self, f: &EncoderFrame) {
        let recv = now_ns();
        if self.reserve(record::frame_records(f)) {
            let ticks = self.ticks;
            let ring = &mut self.ring;
            record::encode_frame(f, ticks, recv, |r| {
                ring.push(r);
            });
        }
    }

    /// A clock reading the core took; `window_ns` when it set the real-time
    /// horizon.
    #[inline]
    pub fn clock(&mut self, t_ns: u64, window_ns: Option<u64>) {
        let aux = if window_ns.is_some() {
            record::clock_aux::SET_WINDOW
        } else {
            0
        };
        let mut r = Record::new(kind::CLOCK, aux, self.ticks, t_ns);
        r.v[0] = window_ns.unwrap_or(0);
        self.push(&r);
    }

    /// The clock set the frame horizon to `t_ns`.
    #[inline]
    pub fn horizon(&mut self, t_ns: u64) {
        self.push(&Record::new(kind::HORIZON, 0, self.ticks, t_ns));
    }

    /// A re-arm request.
    #[inline]
    pub fn arm(&mut self) {
        self.push(&Record::new(kind::ARM, 0, self.ticks, now_ns()));
    }

    /// A fault latched.
    #[inline]
    pub fn fault(&mut self, code: u32, tick: u64, t_ns: u64) {
        self.push(&Record::new(kind::FAULT, code, tick, t_ns));
    }

    /// A tick as the clock delivered it (the fields of
    /// `daemon::clock::Tick`, given one by one: the recorder sits below the
    /// clocks, which use it).
    #[inline]
    pub fn tick(
        &mut self,
        tick: u64,
        t_ns: u64,
        t_est_ns: u64,
        woke_ns: u64,
        latency_ns: Option<u64>,
        stale: bool,
    ) {
        let mut aux = 0;
        if stale {
            aux |= record::tick_aux::STALE;
        }
        if latency_ns.is_some() {
            aux |= record::tick_aux::HAS_LATENCY;
        }
        let mut r = Record::new(kind::TICK, aux, tick, t_ns);
        r.v[0] = t_est_ns;
        r.v[1] = woke_ns;
        r.v[2] = latency_ns.unwrap_or(0);
        self.push(&r);
        self.ticks += 1;
    }

    /// The time the latched command holds from.
    #[inline]
    pub fn input_time(&mut self, t_ns: u64) {
        self.push(&Record::new(kind::INPUT_TIME, 0, self.ticks, t_ns));
    }

    /// A command the loop latched (and the tick's QP status).
    #[inline]
    pub fn command(&mut self, c: &ActuatorCommand, qp_status: u32) {
        self.push(&record::encode_command(c, qp_status));
    }

    /// Records dropped so far.
    pub fn lost(&self) -> u64 {
        self.ring.lost()
    }
}
