//! The periodic tick and its overrun policy.
//!
//! Policy (the one ros2_control and LinuxCNC users expect): deadlines are
//! `origin + k * period`, fixed at start. A tick that starts a full period or
//! more after its deadline is an **overrun**: it is counted, the deadlines
//! that passed meanwhile are **skipped** (counted as missed ticks, never run
//! late one after another to "catch up"), and the tick runs for the newest
//! passed deadline, so the **phase** is kept. A tick that is late by less
//! than a period is only latency. Nothing here ever fails: on a virtual machine
//! host pre-emptions of 1-10 ms are normal events.

use super::clock::{now_ns, sleep_until_ns};

/// What one wake-up found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Wake {
    /// Tick number this wake-up runs (skipped ticks included in the count).
    pub tick: u64,
    /// The deadline this tick runs for (after skipping), ns.
    pub deadline_ns: u64,
    /// Wake-up time, ns.
    pub woke_ns: u64,
    /// Wake time minus the deadline slept for (before skipping), ns.
    pub latency_ns: u64,
    /// Deadlines skipped by this wake-up (0 unless an overrun).
    pub skipped: u64,
}

/// Absolute-deadline ticker with the overrun policy above.
#[derive(Clone, Copy, Debug)]
pub struct Ticker {
    period_ns: u64,
    next_deadline_ns: u64,
    next_tick: u64,
    /// Overrun wake-ups so far.
    pub overruns: u64,
    /// Deadlines skipped so far.
    pub missed_ticks: u64,
    /// Sleep calls that failed (errno other than EINTR); the tick still
    /// runs, late.
    pub sleep_errors: u64,
}

impl Ticker {
    /// Ticks every `period_ns`, the first at `first_deadline_ns`.
    ///
    /// # Panics
    /// If `period_ns` is zero.
    pub fn new(period_ns: u64, first_deadline_ns: u64) -> Self {
        assert!(period_ns > 0, "the period must be positive");
        Self {
            period_ns,
            next_deadline_ns: first_deadline_ns,
            next_tick: 0,
            overruns: 0,
            missed_ticks: 0,
            sleep_errors: 0,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline the next [`Ticker::wait`] sleeps to.
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_deadline_ns
    }

    /// Sleep to the next deadline and apply the overrun policy.
    #[inline]
    pub fn wait(&mut self) -> Wake {
        if sleep_until_ns(self.next_deadline_ns).is_err() {
            self.sleep_errors += 1;
        }
        self.account(now_ns())
    }

    /// The policy alone, for a wake-up at `woke_ns` (tests drive it with
    /// made-up times).
    #[inline]
    pub fn account(&mut self, woke_ns: u64) -> Wake {
        let latency = woke_ns.saturating_sub(self.next_deadline_ns);
        let skipped = latency / self.period_ns;
        if skipped > 0 {
            self.overruns += 1;
            self.missed_ticks += skipped;
        }
        let deadline = self.next_deadline_ns + skipped * self.period_ns;
        let tick = self.next_tick + skipped;
        self.next_deadline_ns = deadline + self.period_ns;
        self.next_tick = tick + 1;
        Wake {
            tick,
            deadline_ns: deadline,
            woke_ns,
            latency_ns: latency,
            skipped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_ticks_are_counted_skipped_and_keep_the_phase() {
        let mut t = Ticker::new(1000, 10_000);
        let w = t.account(10_100);
        assert_eq!(
            (w.tick, w.deadline_ns, w.latency_ns, w.skipped),
            (0, 10_000, 100, 0)
        );
        // Tick 1 (deadline 11_000) woken 3.5 periods late: ticks 1..3 are
        // skipped, tick 4 runs for deadline 14_000.
        let w = t.account(14_500);
        assert_eq!(
            (w.tick, w.deadline_ns, w.latency_ns, w.skipped),
            (4, 14_000, 3_500, 3)
        );
        assert_eq!((t.overruns, t.missed_ticks), (1, 3));
        // Phase kept: the next deadline is on the original grid.
        assert_eq!(t.next_deadline_ns(), 15_000);
        let w = t.account(15_000);
        assert_eq!((w.tick, w.latency_ns, w.skipped), (5, 0, 0));
        assert_eq!(t.overruns, 1);
    }

    #[test]
    fn real_sleep_keeps_the_grid() {
        let start = now_ns() + 1_000_000;
        let mut t = Ticker::new(500_000, start);
        for _ in 0..5 {
            let w = t.wait();
            assert!(w.woke_ns >= w.deadline_ns);
            assert_eq!((w.deadline_ns - start) % 500_000, 0);
        }
    }
}
