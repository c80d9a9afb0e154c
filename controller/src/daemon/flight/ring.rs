//! A lock-free single-producer single-consumer ring of [`Record`]s,
//! allocated once: the loop pushes (wait-free, allocation-free, never
//! blocks: a full ring drops the record and counts it), the writer thread
//! pops. Head and tail are free-running counters; slot `i % capacity`.

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::record::Record;

struct Shared {
    slots: Box<[UnsafeCell<Record>]>,
    /// Next slot to write (only the producer stores it).
    head: AtomicU64,
    /// Next slot to read (only the consumer stores it).
    tail: AtomicU64,
    /// Records dropped because the ring was full.
    lost: AtomicU64,
}

// SAFETY: a slot is written only by the one producer while it is outside
// [tail, head) and read only by the one consumer while it is inside; the
// Release store of `head` after the write and the Acquire load before the
// read (and the same for `tail` the other way) order the accesses.
unsafe impl Sync for Shared {}
// SAFETY: see above; the records are plain data.
unsafe impl Send for Shared {}

/// The loop's end.
pub struct Producer {
    shared: Arc<Shared>,
    head: u64,
}

/// The writer thread's end.
pub struct Consumer {
    shared: Arc<Shared>,
    tail: u64,
}

impl std::fmt::Debug for Producer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("flight::Producer")
            .field("capacity", &self.shared.slots.len())
            .field("lost", &self.lost())
            .finish()
    }
}

impl std::fmt::Debug for Consumer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("flight::Consumer")
            .field("capacity", &self.shared.slots.len())
            .finish()
    }
}

/// A ring of `capacity` records (at least 2).
pub fn ring(capacity: usize) -> (Producer, Consumer) {
    let capacity = capacity.max(2);
    let slots: Box<[UnsafeCell<Record>]> = (0..capacity)
        .map(|_| UnsafeCell::new(Record::default()))
        .collect();
    let shared = Arc::new(Shared {
        slots,
        head: AtomicU64::new(0),
        tail: AtomicU64::new(0),
        lost: AtomicU64::new(0),
    });
    (
        Producer {
            shared: shared.clone(),
            head: 0,
        },
        Consumer { shared, tail: 0 },
    )
}

impl Producer {
    /// Push `r`; `false` (and counted in [`Producer::lost`]) if full.
    #[inline]
    pub fn push(&mut self, r: &Record) -> bool {
        let s = &*self.shared;
        let cap = s.slots.len() as u64;
        let tail = s.tail.load(Ordering::Acquire);
        if self.head - tail >= cap {
            s.lost.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: slot `head` is outside [tail, head): the consumer does
        // not touch it until the store of `head` below.
        unsafe { *s.slots[(self.head % cap) as usize].get() = *r };
        self.head += 1;
        s.head.store(self.head, Ordering::Release);
        true
    }

    /// Free slots now.
    #[inline]
    pub fn free(&self) -> usize {
        let s = &*self.shared;
        let tail = s.tail.load(Ordering::Acquire);
        s.slots.len() - (self.head - tail) as usize
    }

    /// Records dropped so far.
    pub fn lost(&self) -> u64 {
        self.shared.lost.load(Ordering::Relaxed)
    }

    /// Count `n` records dropped without trying (no room for all of them).
    #[inline]
    pub fn count_lost(&self, n: u64) {
        self.shared.lost.fetch_add(n, Ordering::Relaxed);
    }
}

impl Consumer {
    /// Pop the oldest record.
    #[inline]
    pub fn pop(&mut self) -> Option<Record> {
        let s = &*self.shared;
        let head = s.head.load(Ordering::Acquire);
        if self.tail == head {
            return None;
        }
        let cap = s.slots.len() as u64;
        // SAFETY: slot `tail` is inside [tail, head): the producer wrote it
        // before its Release store of `head`, and does not write it again
        // until the store of `tail` below.
        let r = unsafe { *s.slots[(self.tail % cap) as usize].get() };
        self.tail += 1;
        s.tail.store(self.tail, Ordering::Release);
        Some(r)
    }

    /// Records dropped so far (the ring was full).
    pub fn lost(&self) -> u64 {
        self.shared.lost.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_drops_and_counts_and_order_is_kept_across_threads() {
        let (mut p, mut c) = ring(4);
        for k in 0..6 {
            p.push(&Record::new(1, 0, k, 0));
        }
        assert_eq!(p.lost(), 2);
        let got: Vec<u64> = std::iter::from_fn(|| c.pop()).map(|r| r.tick).collect();
        assert_eq!(got, [0, 1, 2, 3]);
        let (mut p, mut c) = ring(64);
        let n = 200_000u64;
        let t = std::thread::spawn(move || {
            let mut k = 0;
            while k < n {
                if p.push(&Record::new(1, 0, k, 0)) {
                    k += 1;
                } else {
                    // The test wants every record: retry (the loop never does).
                    p.shared.lost.fetch_sub(1, Ordering::Relaxed);
                    std::hint::spin_loop();
                }
            }
        });
        let mut next = 0;
        while next < n {
            if let Some(r) = c.pop() {
                assert_eq!(r.tick, next);
                next += 1;
            }
        }
        t.join().unwrap();
    }
}
