//! Band-limited position noise of the encoders.
//!
//! Per axis an Ornstein-Uhlenbeck process with standard deviation `sigma`
//! (`sim.position-noise`) and correlation time `tau_c`
//! (`sim.noise-correlation-s`), sampled exactly on a grid of step
//! `h = max(tau_c / 8, 1 us)` aligned to the plant's time origin,
//! `n_(g+1) = rho n_g + sigma sqrt(1 - rho^2) xi`, `rho = e^(-h / tau_c)`,
//! and linearly interpolated between grid points. The interpolation makes
//! the noise continuous and piecewise linear, so the measured position stays
//! smooth inside each grid interval and its level crossings can be
//! root-found like the noise-free ones; the 1 us floor bounds the work for
//! very short correlation times (the noise is then white up to ~1/(2 h)).
//! Between grid points the variance dips slightly (to `sigma^2 (1 + rho)/2`
//! at mid-interval, 0.94 sigma^2 for `h = tau_c / 8`). Grid values are drawn
//! in grid order from one stream, so the noise is a function of time alone,
//! not of how the run is cut into steps.
//!
//! The same process, held piecewise constant instead of interpolated
//! ([`Noise::held`]), is the plant's input disturbance
//! (`sim.input-disturbance`): constant over each grid interval, so the
//! plant's zero-order-hold propagation stays exact if it cuts its steps at
//! the grid points.

use crate::rng::Rng;
use shared_msgs::MAX_AXES;

/// Smallest grid step, ns.
const MIN_GRID_NS: u64 = 1_000;

/// Per-axis OU noise on a time grid.
#[derive(Clone, Debug)]
pub(crate) struct Noise {
    rng: Rng,
    p: usize,
    /// Grid step, ns.
    pub h_ns: u64,
    rho: f64,
    innovation: f64,
    /// Grid point at or before the plant time, and the next one.
    pub prev_t: u64,
    /// See `prev_t`.
    pub next_t: u64,
    prev: [f64; MAX_AXES],
    next: [f64; MAX_AXES],
}

impl Noise {
    /// Stationary start at time 0; values in length units.
    pub fn new(seed: u64, p: usize, sigma: f64, tau_c: f64) -> Self {
        Self::with_stream(seed, 0, p, sigma, tau_c)
    }

    /// As [`Noise::new`], drawing from random stream `stream` of the seed
    /// (each noise source of the plant has its own stream).
    pub fn with_stream(seed: u64, stream: u64, p: usize, sigma: f64, tau_c: f64) -> Self {
        let h_ns = ((tau_c * 1e9 / 8.0).round() as u64).max(MIN_GRID_NS);
        let rho = (-(h_ns as f64) * 1e-9 / tau_c).exp();
        let mut n = Self {
            rng: Rng::new(seed, stream),
            p,
            h_ns,
            rho,
            innovation: sigma * (1.0 - rho * rho).sqrt(),
            prev_t: 0,
            next_t: h_ns,
            prev: [0.0; MAX_AXES],
            next: [0.0; MAX_AXES],
        };
        for i in 0..p {
            n.prev[i] = sigma * n.rng.normal();
        }
        n.draw_next();
        n
    }

    fn draw_next(&mut self) {
        for i in 0..self.p {
            self.next[i] = self.rho * self.prev[i] + self.innovation * self.rng.normal();
        }
    }

    /// Move the grid so that its current interval starts at `t_ns` (values
    /// kept): the real-time time origin.
    pub fn rebase(&mut self, t_ns: u64) {
        self.prev_t = t_ns;
        self.next_t = t_ns.saturating_add(self.h_ns);
    }

    /// Step to the next grid interval (call when the plant reaches `next_t`).
    pub fn advance(&mut self) {
        self.prev = self.next;
        self.prev_t = self.next_t;
        self.next_t = self.next_t.saturating_add(self.h_ns);
        self.draw_next();
    }

    /// The value of channel `i` held over the current grid interval
    /// `[prev_t, next_t)` (the piecewise-constant form).
    #[inline]
    pub fn held(&self, i: usize) -> f64 {
        self.prev[i]
    }

    /// Noise of axis `i` at `t_ns` in `[prev_t, next_t]`. Exact grid values
    /// at both ends, so the value at a grid point is the same before and
    /// after [`Noise::advance`].
    #[inline]
    pub fn at(&self, i: usize, t_ns: u64) -> f64 {
        if t_ns <= self.prev_t {
            self.prev[i]
        } else if t_ns >= self.next_t {
            self.next[i]
        } else {
            let w = (t_ns - self.prev_t) as f64 / self.h_ns as f64;
            self.prev[i] + (self.next[i] - self.prev[i]) * w
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_values_have_the_configured_std_and_correlation_time() {
        let (sigma, tau_c) = (2.0e-9, 1.0e-4);
        let mut n = Noise::new(9, 2, sigma, tau_c);
        assert_eq!(n.h_ns, 12_500); // tau_c / 8
        let lag = 8; // grid steps in one correlation time
        let len = 400_000;
        let mut v = Vec::with_capacity(len);
        for _ in 0..len {
            v.push(n.at(1, n.prev_t));
            n.advance();
        }
        let var = v.iter().map(|x| x * x).sum::<f64>() / len as f64;
        let cov = v.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (len - lag) as f64;
        // 400k samples, 50k correlation times: a few per cent of sampling error.
        assert!(
            (var.sqrt() / sigma - 1.0).abs() < 0.05,
            "std {}",
            var.sqrt()
        );
        let rho = cov / var;
        assert!(
            (rho - (-1.0f64).exp()).abs() < 0.05,
            "correlation at tau_c {rho}"
        );
        // Linear in between, exact at the grid points.
        let mid = n.prev_t + n.h_ns / 2;
        let expected = 0.5 * (n.at(0, n.prev_t) + n.at(0, n.next_t));
        assert!((n.at(0, mid) - expected).abs() < 1e-24);
    }

    #[test]
    fn short_correlation_times_are_floored_at_one_microsecond() {
        let n = Noise::new(1, 1, 1.0, 1.0e-7);
        assert_eq!(n.h_ns, MIN_GRID_NS);
    }
}
