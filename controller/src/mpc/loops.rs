//! The feedback baseline of figure 3.1: a master-slave dual-stage loop in
//! which the slow (linear motor) loop's tracking error is the fast (piezo)
//! loop's reference, each loop a robust linear feedback law with an optional
//! repetitive (periodic) compensator.
//!
//! Relation to TPRRC (two-parameter robust repetitive control, section 3.1):
//! TPRRC uses the same structure per loop, a robust compensator `K_i2` in
//! parallel with a positive-feedback repetitive loop, and designs both by
//! mu-synthesis. Here the robust compensator is any continuous-time transfer
//! function the user gives (the preset ships loop-shaped PI-lead and integral
//! laws with stated margins; a mu-synthesis controller can be pasted in as
//! its numerator and denominator) discretised by Tustin, and the repetitive
//! part is the plug-in compensator of [`Repetitive`] with a zero-phase
//! low-pass `Q` filter. What TPRRC adds beyond this is the joint synthesis of
//! the two parameters against an uncertainty model, which is not reproduced.
//!
//! Everything is allocated in the constructors; `step` methods only write
//! into preallocated buffers.

use nalgebra::{DMatrix, DVector};

/// Discrete SISO state-space law `x+ = A x + B e`, `u = C x + D e`.
#[derive(Clone, Debug, PartialEq)]
pub struct Siso {
    /// State matrix.
    pub a: DMatrix<f64>,
    /// Input vector.
    pub b: DVector<f64>,
    /// Output vector.
    pub c: DVector<f64>,
    /// Feedthrough.
    pub d: f64,
    x: DVector<f64>,
    scratch: DVector<f64>,
}

/// A continuous transfer function cannot be discretised.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TransferFunctionError {
    /// The denominator is empty or its leading coefficient is zero.
    #[error("denominator {0:?}: needs at least one coefficient and a non-zero leading one")]
    BadDenominator(Vec<f64>),
    /// More zeros than poles.
    #[error("numerator {num:?} has higher degree than denominator {den:?} (improper law)")]
    Improper {
        /// Numerator, descending powers of s.
        num: Vec<f64>,
        /// Denominator, descending powers of s.
        den: Vec<f64>,
    },
    /// A coefficient is not finite.
    #[error("coefficient {0} is not finite")]
    NotFinite(f64),
}

impl Siso {
    /// Tustin (bilinear) discretisation over `dt` of `num(s) / den(s)`,
    /// coefficients in descending powers of `s`. Uses the controllable
    /// canonical realisation and `Ad = M (I + A dt/2)`, `Bd = M B dt`,
    /// `Cd = C M`, `Dd = D + C M B dt/2` with `M = (I - A dt/2)^-1`.
    pub fn tustin(num: &[f64], den: &[f64], dt: f64) -> Result<Self, TransferFunctionError> {
        if let Some(v) = num.iter().chain(den).find(|v| !v.is_finite()) {
            return Err(TransferFunctionError::NotFinite(*v));
        }
        let first = den.iter().position(|v| *v != 0.0);
        let Some(first) = first else {
            return Err(TransferFunctionError::BadDenominator(den.to_vec()));
        };
        let den = &den[first..];
        let num_first = num.iter().position(|v| *v != 0.0).unwrap_or(num.len());
        let num = &num[num_first..];
        let order = den.len() - 1;
        if num.len() > den.len() {
            return Err(TransferFunctionError::Improper {
                num: num.to_vec(),
                den: den.to_vec(),
            });
        }
        let a0 = den[0];
        let a: Vec<f64> = den.iter().map(|v| v / a0).collect();
        let mut bnum = vec![0.0; order + 1];
        for (i, v) in num.iter().enumerate() {
            bnum[order + 1 - num.len() + i] = v / a0;
        }
        let d = bnum[0];
        if order == 0 {
            return Ok(Self::new(
                DMatrix::zeros(0, 0),
                DVector::zeros(0),
                DVector::zeros(0),
                d,
            ));
        }
        let mut ac = DMatrix::zeros(order, order);
        for j in 0..order {
            ac[(0, j)] = -a[j + 1];
        }
        for i in 1..order {
            ac[(i, i - 1)] = 1.0;
        }
        let mut bc = DVector::zeros(order);
        bc[0] = 1.0;
        let cc = DVector::from_fn(order, |i, _| bnum[i + 1] - d * a[i + 1]);
        let eye = DMatrix::<f64>::identity(order, order);
        let m = (&eye - &ac * (dt / 2.0))
            .try_inverse()
            .ok_or(TransferFunctionError::BadDenominator(den.to_vec()))?;
        let ad = &m * (&eye + &ac * (dt / 2.0));
        let bd = &m * &bc * dt;
        let cd = (cc.transpose() * &m).transpose();
        let dd = d + cc.dot(&(&m * &bc)) * dt / 2.0;
        Ok(Self::new(ad, bd, cd, dd))
    }

    /// A law from its discrete matrices, at rest.
    pub fn new(a: DMatrix<f64>, b: DVector<f64>, c: DVector<f64>, d: f64) -> Self {
        let n = a.nrows();
        Self {
            a,
            b,
            c,
            d,
            x: DVector::zeros(n),
            scratch: DVector::zeros(n),
        }
    }

    /// States.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }

    /// One sample: the output for error `e`, then the state update.
    pub fn step(&mut self, e: f64) -> f64 {
        let u = self.c.dot(&self.x) + self.d * e;
        self.scratch.gemv(1.0, &self.a, &self.x, 0.0);
        self.scratch.axpy(e, &self.b, 1.0);
        std::mem::swap(&mut self.x, &mut self.scratch);
        u
    }

    /// Frequency response at `f` Hz for sampling period `dt`.
    pub fn response(&self, f: f64, dt: f64) -> nalgebra::Complex<f64> {
        use nalgebra::Complex;
        let n = self.order();
        let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * dt);
        if n == 0 {
            return Complex::new(self.d, 0.0);
        }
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
/// added to the robust law's output:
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
        if q.len() % 2 == 0 || (sum - 1.0).abs() > 1e-9 || q.iter().any(|v| !v.is_finite()) {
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

/// One loop of the cascade.
#[derive(Clone, Debug)]
pub struct Stage {
    /// Plant input this loop drives.
    pub input: usize,
    /// Plant output this loop measures.
    pub output: usize,
    /// Robust feedback law on the loop's error.
    pub law: Siso,
    /// Optional repetitive compensator, added to the law's output.
    pub repetitive: Option<Repetitive>,
}

/// The master-slave cascade of figure 3.1 (one stage: single-stage loop).
///
/// Stage 0 tracks `e0 = r - y0`; stage `s` tracks `e_s = e_(s-1) - y_s`, so
/// the last stage's error is the tool-tip error `r - sum y`. Each drive is
/// `u_s = K_s(e_s) + rep_s + ff_s` before the plant's clamp.
#[derive(Clone, Debug)]
pub struct Cascade {
    /// The loops, slowest first.
    pub stages: Vec<Stage>,
}

impl Cascade {
    /// Back to rest.
    pub fn reset(&mut self) {
        for s in &mut self.stages {
            s.law.reset();
            if let Some(r) = &mut s.repetitive {
                r.reset();
            }
        }
    }

    /// One sample: reference `r`, measured outputs `y` (indexed by plant
    /// output), feedforward per stage `ff`, drives per plant input written
    /// into `u` (inputs no stage drives are left unchanged).
    pub fn step(&mut self, r: f64, y: &[f64], ff: &[f64], u: &mut [f64]) {
        let mut e = r;
        for (s, st) in self.stages.iter_mut().enumerate() {
            e -= y[st.output];
            let rep = st.repetitive.as_ref().map_or(0.0, |rc| rc.predict(0));
            if let Some(rc) = &mut st.repetitive {
                rc.push(rep, e);
            }
            u[st.input] = st.law.step(e) + rep + ff.get(s).copied().unwrap_or(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tustin_matches_the_bilinear_map_of_a_lag() {
        // 1 / (s + a): Tustin gives T (z + 1) / (2 (z - 1) + a T (z + 1)).
        let (a, dt) = (300.0, 1e-4);
        let law = Siso::tustin(&[1.0], &[1.0, a], dt).unwrap();
        for f in [1.0, 100.0, 2000.0] {
            let z = nalgebra::Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * dt);
            let expect = (z + 1.0) * dt / ((z - 1.0) * 2.0 + (z + 1.0) * a * dt);
            assert!((law.response(f, dt) - expect).norm() < 1e-12 * expect.norm());
        }
        // Step response of the discrete law converges to the DC gain 1/a.
        let mut law = law;
        let mut u = 0.0;
        for _ in 0..20000 {
            u = law.step(1.0);
        }
        assert!((u - 1.0 / a).abs() < 1e-9);
        assert!(Siso::tustin(&[1.0, 0.0, 0.0], &[1.0, 1.0], dt).is_err());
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
