//! Fixed-size timing statistics: a histogram of 1 us bins plus an overflow
//! bin, with exact min, max and mean.
//!
//! Recording is a few integer operations on preallocated memory, so the
//! real-time thread records every tick. Percentiles are read from the bins:
//! a percentile is reported as the upper edge of the bin that holds it
//! (never optimistic by more than the 1 us bin width), clamped to the exact
//! maximum; a percentile that falls into the overflow bin is the maximum.

/// Bin width, ns.
pub const BIN_NS: u64 = 1_000;

/// Bins of the standard histogram: 0 to 20 ms in 1 us steps. Longer samples
/// (host pre-emptions on virtual machines reach 10 ms) land in the overflow bin.
pub const STANDARD_BINS: usize = 20_000;

/// A histogram of `BINS` 1 us bins and an overflow bin.
#[derive(Clone, Debug)]
pub struct Histogram<const BINS: usize> {
    bins: [u64; BINS],
    overflow: u64,
    count: u64,
    sum: u128,
    min: u64,
    max: u64,
}

impl<const BINS: usize> Default for Histogram<BINS> {
    fn default() -> Self {
        Self::new()
    }
}

/// Summary of a [`Histogram`], ns.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// Samples.
    pub count: u64,
    /// Exact minimum.
    pub min: u64,
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Exact maximum.
    pub max: u64,
    /// Exact mean.
    pub mean: f64,
    /// Samples in the overflow bin.
    pub overflow: u64,
}

impl Summary {
    /// `{"count","min","p50","p99","p999","max","mean","overflow"}`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "count": self.count,
            "min": self.min,
            "p50": self.p50,
            "p99": self.p99,
            "p999": self.p999,
            "max": self.max,
            "mean": self.mean,
            "overflow": self.overflow,
        })
    }
}

/// The standard latency histogram (boxed: 160 KB).
pub type LatencyHistogram = Histogram<STANDARD_BINS>;

impl<const BINS: usize> Histogram<BINS> {
    /// Empty.
    pub const fn new() -> Self {
        Self {
            bins: [0; BINS],
            overflow: 0,
            count: 0,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }

    /// An empty histogram on the heap (for set-up code: the standard one is
    /// too large for a comfortable stack frame).
    pub fn boxed() -> Box<Self> {
        // Built in place on the heap: a `Box::new(Self::new())` would pass
        // through the stack.
        let layout = std::alloc::Layout::new::<Self>();
        // SAFETY: every field of `Self` is an integer for which all-zero is a
        // valid value; `min` is set right after. The layout is non-zero-sized.
        unsafe {
            let p = std::alloc::alloc_zeroed(layout) as *mut Self;
            if p.is_null() {
                std::alloc::handle_alloc_error(layout);
            }
            (*p).min = u64::MAX;
            Box::from_raw(p)
        }
    }

    /// Record one sample, ns.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let bin = (ns / BIN_NS) as usize;
        if bin < BINS {
            self.bins[bin] += 1;
        } else {
            self.overflow += 1;
        }
        self.count += 1;
        self.sum += ns as u128;
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    /// Forget every sample.
    pub fn clear(&mut self) {
        self.bins.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.sum = 0;
        self.min = u64::MAX;
        self.max = 0;
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Smallest value with at least `q` (0..=1) of the samples at or below
    /// it, as described in the module docs; 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return ((i as u64 + 1) * BIN_NS).min(self.max).max(self.min);
            }
        }
        self.max
    }

    /// min, p50, p99, p99.9, max, mean.
    pub fn summary(&self) -> Summary {
        Summary {
            count: self.count,
            min: if self.count == 0 { 0 } else { self.min },
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            p999: self.quantile(0.999),
            max: self.max,
            mean: if self.count == 0 {
                0.0
            } else {
                self.sum as f64 / self.count as f64
            },
            overflow: self.overflow,
        }
    }

    /// Non-empty bins as `(lower edge in us, count)`, then the overflow
    /// count; for text histograms and reports.
    pub fn nonzero_bins(&self) -> (Vec<(u64, u64)>, u64) {
        let bins = self
            .bins
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(i, n)| (i as u64 * BIN_NS / 1000, *n))
            .collect();
        (bins, self.overflow)
    }

    /// Add another histogram's samples.
    pub fn merge(&mut self, other: &Self) {
        for (a, b) in self.bins.iter_mut().zip(other.bins.iter()) {
            *a += b;
        }
        self.overflow += other.overflow;
        self.count += other.count;
        self.sum += other.sum;
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_come_from_1us_bins_and_extremes_are_exact() {
        let mut h = Histogram::<100>::new();
        // 1000 samples from 0.05 us to 99.95 us, ten per 1 us bin.
        for i in 0..1000u64 {
            h.record(i * 100 + 50);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(s.min, 50);
        assert_eq!(s.max, 99_950);
        // The 500th sample is 49_950 ns, in bin 49: reported as its upper edge.
        assert_eq!(s.p50, 50_000);
        // The 990th sample is 98_950 ns -> bin 98 -> 99_000.
        assert_eq!(s.p99, 99_000);
        // The 999th sample is 99_850 ns -> bin 99 -> 100_000 clamped to the max.
        assert_eq!(s.p999, 99_950);
        assert!((s.mean - 50_000.0).abs() < 1e-9);
        assert_eq!(s.overflow, 0);
    }

    #[test]
    fn overflow_bin_holds_long_samples_and_percentiles_in_it_are_the_max() {
        let mut h = Histogram::<10>::new();
        for _ in 0..98 {
            h.record(1_500);
        }
        h.record(50_000);
        h.record(7_000_000);
        let s = h.summary();
        assert_eq!(s.overflow, 2);
        assert_eq!(s.p50, 2_000);
        assert_eq!(s.p999, 7_000_000);
        assert_eq!(s.max, 7_000_000);
        let (bins, over) = h.nonzero_bins();
        assert_eq!(bins, vec![(1, 98)]);
        assert_eq!(over, 2);
        let mut b = LatencyHistogram::boxed();
        assert_eq!(b.summary(), Summary::default());
        b.record(3);
        assert_eq!((b.summary().min, b.summary().p50), (3, 3));
    }
}
