//! The feedback baseline of figure 3.1: a master-slave dual-stage loop in
//! which the slow (linear motor) loop's tracking error is the fast (piezo)
//! loop's reference, each loop a robust linear feedback law with an optional
//! repetitive (periodic) compensator.
//!
//! How it runs in the daemon: the robust law of each loop is the daemon's
//! own per-axis PID ([`crate::feedback::Pid`], `[[feedback.axis]]`), and the
//! FTS governor ([`super::governor`]) wires the cascade. It gives the
//! slow loop the profile `r` as its reference and the fast loop the slow
//! loop's measured tracking error `r - y1` (so the fast loop's error is the
//! tool-tip error `r - y1 - y2`, exactly the wiring of figure 3.1), and adds
//! each stage's repetitive output to that stage's reference (plug-in
//! repetitive control: the law sees its error plus the compensator's
//! output, and the compensator learns from the error).
//! [`StageLaw`] is one loop's PID as the discrete state space the FF-MPC's
//! whole-system model needs (eq. 3.2).
//!
//! Relation to TPRRC (two-parameter robust repetitive control, section 3.1):
//! TPRRC uses the same structure per loop, a robust compensator `K_i2` in
//! parallel with a positive-feedback repetitive loop, and designs both by
//! mu-synthesis. Here the robust compensator is a PID with a filtered
//! derivative (the preset's PI-lead motor law and integral piezo law are of
//! that form, with the margins stated in the preset) and the repetitive
//! part is the plug-in compensator of [`Repetitive`] with a zero-phase
//! low-pass `Q` filter. What TPRRC adds beyond this is the joint synthesis
//! of the two parameters against an uncertainty model, which is not
//! reproduced.
//!
//! Everything is allocated in the constructors; `step`-like methods only
//! write into preallocated buffers.

use nalgebra::{DMatrix, DVector};

use crate::feedback::{Pid, PidGains};

/// One loop's robust law as a discrete SISO state space,
/// `x+ = A x + B e`, `u = C x + D e`: the daemon's PID exactly
/// ([`Pid::state_space`]) while its integrator clamp is inactive.
#[derive(Clone, Debug, PartialEq)]
pub struct StageLaw {
    /// State matrix.
    pub a: DMatrix<f64>,
    /// Input vector.
    pub b: DVector<f64>,
    /// Output vector.
    pub c: DVector<f64>,
    /// Feedthrough.
    pub d: f64,
}

impl StageLaw {
    /// The PID with `gains` at period `dt`, as the loop runs it.
    pub fn pid(gains: &PidGains, dt: f64) -> Self {
        let (a, b, c, d) = Pid::new(std::slice::from_ref(gains), dt).state_space();
        Self {
            b: b.column(0).into_owned(),
            c: c.row(0).transpose(),
            d: d[(0, 0)],
            a,
        }
    }

    /// States.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// Frequency response at `f` Hz for sampling period `dt`.
    pub fn response(&self, f: f64, dt: f64) -> nalgebra::Complex<f64> {
        use nalgebra::Complex;
        let n = self.order();
        let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * dt);
        let m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
            let eye = if i == j { z } else { Complex::new(0.0, 0.0) };
            eye - Complex::new(self.a[(i, j)], 0.0)
        });
        let b = DVector::<Complex<f64>>::from_fn(n, |i, _| Complex::new(self.b[i], 0.0));
        let x = m.lu().solve(&b).unwrap_or(b);
        let mut s = Complex::new(self.d, 0.0);
        for i in 0..n {
            s += Complex::new(self.c[i], 0.0) * x[i];
        }
        s
    }
}

/// Plug-in repetitive compensator (positive feedback through one period),
/// added to the robust law's input (its error, in length units):
///
/// ```text
/// v(k) = sum_i q_i [ v(k - N + i) + kr e(k - N + l + i) ],  i = -L..L
/// ```
///
/// with `N` samples per period (one spindle revolution), the zero-phase FIR
/// `q` (odd length `2L+1`, unit DC gain: the robustness filter), learning
/// gain `kr` and phase lead `l` samples. Needs `N >= l + L + 1` to be causal.
/// Over any horizon shorter than `N - l - L` its future output depends only
/// on stored history, which is how the FF-MPC predicts it (an exogenous input
/// of eq. 3.2, see [`Repetitive::predict`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Repetitive {
    period: usize,
    lead: usize,
    gain: f64,
    q: Vec<f64>,
    v: Box<[f64]>,
    e: Box<[f64]>,
    k: usize,
}

/// Repetitive compensator settings that cannot work.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RepetitiveError {
    /// `q` must have odd length and sum to one.
    #[error("repetitive q filter {0:?}: needs an odd number of taps summing to 1")]
    BadFilter(Vec<f64>),
    /// Too short a period for the lead, filter and prediction horizon.
    #[error(
        "repetitive period {period} samples: must be >= lead + filter half-length + horizon + 1 = {needed}"
    )]
    PeriodTooShort {
        /// Given period.
        period: usize,
        /// Smallest allowed.
        needed: usize,
    },
    /// The gain must be finite, in (0, 2).
    #[error("repetitive gain {0}: allowed 0 < gain < 2")]
    BadGain(f64),
}

impl Repetitive {
    /// A compensator at rest whose output can be predicted `horizon` samples
    /// ahead.
    pub fn new(
        period: usize,
        lead: usize,
        gain: f64,
        q: &[f64],
        horizon: usize,
    ) -> Result<Self, RepetitiveError> {
        let sum: f64 = q.iter().sum();
        if q.len().is_multiple_of(2) || (sum - 1.0).abs() > 1e-9 || q.iter().any(|v| !v.is_finite())
        {
            return Err(RepetitiveError::BadFilter(q.to_vec()));
        }
        if !(gain.is_finite() && gain > 0.0 && gain < 2.0) {
            return Err(RepetitiveError::BadGain(gain));
        }
        let half = q.len() / 2;
        let needed = lead + half + horizon + 1;
        if period < needed {
            return Err(RepetitiveError::PeriodTooShort { period, needed });
        }
        let cap = period + half + 1;
        Ok(Self {
            period,
            lead,
            gain,
            q: q.to_vec(),
            v: vec![0.0; cap].into_boxed_slice(),
            e: vec![0.0; cap].into_boxed_slice(),
            k: 0,
        })
    }

    /// Back to rest (empty memory).
    pub fn reset(&mut self) {
        self.v.fill(0.0);
        self.e.fill(0.0);
        self.k = 0;
    }

    fn past(buf: &[f64], k: usize, lag: usize) -> f64 {
        // Samples before the start are zero (the compensator starts at rest).
        if lag > k || lag == 0 || lag > buf.len() {
            return 0.0;
        }
        buf[(k - lag) % buf.len()]
    }

    /// The output `j` samples after the current one (`j = 0`: this sample),
    /// from stored history only.
    pub fn predict(&self, j: usize) -> f64 {
        let half = self.q.len() / 2;
        let mut s = 0.0;
        for (idx, qi) in self.q.iter().enumerate() {
            // v(k + j - N + i), e(k + j - N + l + i), i = idx - half.
            let lag_v = (self.period + half) as isize - (j + idx) as isize;
            let lag_e = lag_v - self.lead as isize;
            let v = if lag_v >= 1 {
                Self::past(&self.v, self.k, lag_v as usize)
            } else {
                0.0
            };
            let e = if lag_e >= 1 {
                Self::past(&self.e, self.k, lag_e as usize)
            } else {
                0.0
            };
            s += qi * (v + self.gain * e);
        }
        s
    }

    /// Record this sample's output `v` (normally `predict(0)`) and error `e`,
    /// then move to the next sample.
    pub fn push(&mut self, v: f64, e: f64) {
        let cap = self.v.len();
        self.v[self.k % cap] = v;
        self.e[self.k % cap] = e;
        self.k += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_law_reproduces_the_daemon_pid() {
        let g = PidGains {
            kp: 1.2e4,
            ki: 1.4e6,
            kd: 26.0,
            derivative_filter_s: 2.8e-4,
            ..Default::default()
        };
        let dt = 1e-4;
        let law = StageLaw::pid(&g, dt);
        let mut pid = Pid::new(&[g], dt);
        let mut x = DVector::zeros(law.order());
        let mut u = [0.0];
        for k in 0..300 {
            let e = 1e-5 * (k as f64 * 0.05).sin() + if k > 100 { 2e-6 } else { 0.0 };
            pid.step(&[e], &mut u);
            let u_ss = law.c.dot(&x) + law.d * e;
            assert!(
                (u[0] - u_ss).abs() <= 1e-12 * (1.0 + u[0].abs()),
                "tick {k}"
            );
            x = &law.a * &x + &law.b * e;
        }
        // At 1 Hz the law is kp + ki / (j w) (the derivative is negligible).
        let w = 2.0 * std::f64::consts::PI;
        let want = (g.kp * g.kp + (g.ki / w).powi(2)).sqrt();
        assert!((law.response(1.0, dt).norm() / want - 1.0).abs() < 1e-3);
    }

    #[test]
    fn repetitive_prediction_equals_what_it_later_outputs() {
        let mut rc = Repetitive::new(50, 3, 0.5, &[0.25, 0.5, 0.25], 20).unwrap();
        let mut predicted = vec![];
        for k in 0..400 {
            let e = (k as f64 * 0.37).sin() + 0.1 * (k as f64 * 0.05).cos();
            if k == 300 {
                predicted = (0..=20).map(|j| rc.predict(j)).collect();
            }
            let v = rc.predict(0);
            if (300..=320).contains(&k) {
                assert!((v - predicted[k - 300]).abs() < 1e-12, "sample {k}");
            }
            rc.push(v, e);
        }
        assert!(Repetitive::new(20, 3, 0.5, &[0.25, 0.5, 0.25], 20).is_err());
        assert!(Repetitive::new(50, 3, 0.5, &[0.5, 0.5], 20).is_err());
    }
}
