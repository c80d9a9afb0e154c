//! The continuous-time model the model-based estimators propagate between
//! encoder edges (sections 2.3-2.4), on fixed-size matrices.
//!
//! * [`Model`]: `x' = A x + B u`, `y = C x`, optionally augmented with one
//!   or two input-disturbance states per input (see below);
//! * [`Model::taylor_step`]: the truncated Taylor series of eq. 2.5 in
//!   Horner form, `O(l n^2)` per step;
//! * [`Model::transition`]: `e^(A h)` by the same series with scaling and
//!   squaring, for the covariance and for the back-propagation rows of
//!   `A_e` in eq. 2.7;
//! * [`InputSchedule`]: the piecewise-constant applied input, so a
//!   propagation that crosses the time a new command took effect splits there;
//! * [`band`] / [`edge_position`]: the encoder's quantization convention.
//!
//! **Why a disturbance state.** A real stage is pushed by forces its model
//! does not predict (ripple, cogging, friction, cables) and its identified
//! gains are off by a few per cent; the correction at an edge should learn
//! that force, or the next inter-edge propagation repeats the error. One
//! integrating disturbance per input, `x' = A x + B (u + d)`, `d' = w`, is
//! that state (`disturbance = true`, the default); a doubly integrating one
//! (`disturbance-order = 2`, `d'' = w`) also carries the disturbance's rate.
//! The gain error enters as a jump of `d`'s variance at every input change
//! ([`FilterState::set_gain_uncertainty`]). On the emulated PILM stage
//! (config/pilm-coarse-stage.toml) `continuity_pos_vel` without it has 1.5
//! times the position RMS at 0.5 um/ms and 2.5 times at 2-4 um/ms.
//!
//! It also matters for eq. 2.7 with `R = 0`: with only position and
//! velocity per axis the order-2 rows (position at the edge, position and
//! velocity at the anchor) are three equations in two unknowns, and
//! `A_e M A_e'` is singular. The dissertation's identified PILM model is of
//! eighth order per axis, which leaves room; `tools experiment subcount`
//! reports table 2.3 for 0, 1 and 2 disturbance states per input.

use nalgebra::{DMatrix, SMatrix, SVector};
use shared_msgs::plant::PlantDescription;

use super::EstimatorError;
use crate::validate::Invalid;

/// Most disturbance states per input.
pub const MAX_DISTURBANCE_ORDER: usize = 2;

/// Highest Taylor order accepted for eq. 2.5.
pub const MAX_TAYLOR_ORDER: usize = 16;

/// Sub-steps one propagation may take before it is refused as a gap.
pub const MAX_SUBSTEPS: usize = 4096;

/// Encoder convention shared with the sim-plant: count `c` means the output
/// lies in `[c, c + 1)` times the resolution (the count is the floor), so an
/// edge into count `c` from below lies at `c` and from above at `c + 1`.
const COUNT_OFFSET: f64 = 0.0;

/// The position band `[lo, hi]` count `count` stands for.
#[inline]
pub fn band(count: i64, resolution: f64) -> (f64, f64) {
    let lo = (count as f64 + COUNT_OFFSET) * resolution;
    (lo, lo + resolution)
}

/// Centre of the band of `count`: the zero-mean quantized measurement
/// (error uniform on +- resolution / 2, variance `q^2 / 12`).
#[inline]
pub fn band_centre(count: i64, resolution: f64) -> f64 {
    (count as f64 + COUNT_OFFSET + 0.5) * resolution
}

/// Exact position of the boundary an edge from `prev` to `count` crossed.
/// When counts were lost (`|count - prev| > 1`) this is the boundary next to
/// `count` on the side the motion came from.
#[inline]
pub fn edge_position(prev: i64, count: i64, resolution: f64) -> f64 {
    let boundary = if count >= prev { count } else { count + 1 };
    (boundary as f64 + COUNT_OFFSET) * resolution
}

/// Continuous-time model with `N` states (plant states plus, optionally, one
/// or two disturbance states per input), `M` inputs and `P` outputs.
#[derive(Clone, Debug)]
pub struct Model<const N: usize, const M: usize, const P: usize> {
    /// State matrix (augmented).
    pub a: SMatrix<f64, N, N>,
    /// Input matrix (augmented with zero rows for the disturbances).
    pub b: SMatrix<f64, N, M>,
    /// Output matrix (zero columns for the disturbances).
    pub c: SMatrix<f64, P, N>,
    /// `C'(C C')^-1`: the least-norm state with given outputs (start-up).
    pub c_pinv: SMatrix<f64, N, P>,
    /// Encoder resolution per output, length units per count.
    pub resolution: SVector<f64, P>,
    /// Plant states; states `n_plant..N` are input disturbances.
    pub n_plant: usize,
    /// Disturbance states per input: 0, 1 (`d' = w`) or 2 (`d'' = w`);
    /// `d_j` is state `n_plant + j`, `d_j'` state `n_plant + M + j`.
    pub disturbance_order: usize,
    /// Infinity norm of `A`, for choosing sub-steps.
    a_norm: f64,
}

impl<const N: usize, const M: usize, const P: usize> Model<N, M, P> {
    /// The model of a plant description, with one disturbance state per input
    /// when `disturbance` is set. `N`, `M`, `P` must match.
    pub fn from_description(
        desc: &PlantDescription,
        disturbance: bool,
    ) -> Result<Self, EstimatorError> {
        Self::with_disturbance_order(desc, usize::from(disturbance))
    }

    /// The model with `order` disturbance states per input: 0 none, 1 an
    /// integrating disturbance (`d' = w`), 2 a doubly integrating one
    /// (`d'' = w`, a disturbance whose rate is a state too).
    pub fn with_disturbance_order(
        desc: &PlantDescription,
        order: usize,
    ) -> Result<Self, EstimatorError> {
        if order > MAX_DISTURBANCE_ORDER {
            return Err(EstimatorError::Setting(Invalid::new(
                "disturbance-order",
                order.to_string(),
                "0, 1 or 2",
            )));
        }
        let (n, m, p) = desc.dims();
        let ne = n + order * m;
        if ne != N || m != M || p != P {
            return Err(EstimatorError::Size {
                states: ne,
                inputs: m,
                outputs: p,
                built: (N, M, P),
            });
        }
        if desc.model.d.iter().any(|v| *v != 0.0) {
            return Err(EstimatorError::Setting(Invalid::new(
                "model.d",
                "non-zero",
                "zero: the encoder measures position, not input",
            )));
        }
        let mut a = SMatrix::<f64, N, N>::zeros();
        let mut b = SMatrix::<f64, N, M>::zeros();
        let mut c = SMatrix::<f64, P, N>::zeros();
        copy(&desc.model.a, &mut a, 0, 0);
        copy(&desc.model.b, &mut b, 0, 0);
        copy(&desc.model.c, &mut c, 0, 0);
        if order >= 1 {
            // x' = A x + B (u + d): the disturbance columns of A are B.
            copy(&desc.model.b, &mut a, 0, n);
        }
        if order == 2 {
            // d' = e (the disturbance rate), e' = w.
            for j in 0..m {
                a[(n + j, n + m + j)] = 1.0;
            }
        }
        let cct = c * c.transpose();
        let cct_inv = cct
            .try_inverse()
            .ok_or(EstimatorError::Setting(Invalid::new(
                "model.c",
                "rank-deficient",
                "linearly independent rows (one encoder per independent output)",
            )))?;
        let c_pinv = c.transpose() * cct_inv;
        let resolution =
            SVector::<f64, P>::from_iterator(desc.outputs.iter().map(|o| o.resolution));
        let a_norm = a
            .row_iter()
            .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
            .fold(0.0, f64::max);
        Ok(Self {
            a,
            b,
            c,
            c_pinv,
            resolution,
            n_plant: n,
            disturbance_order: order,
            a_norm,
        })
    }

    /// One step of eq. 2.5 of order `l` over `h` seconds with the input `u`
    /// held: `x += h (f + h/2 A (f + h/3 A (f + ...)))`, `f = A x + B u`,
    /// which is `sum_{j=0}^{l} A^j x h^j/j! + sum_{j=1}^{l} A^{j-1} B u h^j/j!`.
    #[inline]
    pub fn taylor_step(&self, x: &mut SVector<f64, N>, u: &SVector<f64, M>, h: f64, l: usize) {
        let mut f = self.b * u;
        f.gemv(1.0, &self.a, x, 1.0);
        let mut w = f;
        let mut tmp = SVector::<f64, N>::zeros();
        for j in (2..=l).rev() {
            // w = f + (h / j) A w
            tmp.copy_from(&f);
            tmp.gemv(h / j as f64, &self.a, &w, 1.0);
            w.copy_from(&tmp);
        }
        x.axpy(h, &w, 1.0);
    }

    /// Sub-steps to split `h` into so that each is at most `max_step`.
    /// `None` if that exceeds [`MAX_SUBSTEPS`].
    #[inline]
    pub fn substeps(h: f64, max_step: f64) -> Option<usize> {
        let k = (h.abs() / max_step).ceil();
        if k.is_finite() && k <= MAX_SUBSTEPS as f64 {
            Some((k as usize).max(1))
        } else {
            None
        }
    }

    /// `e^(A h)` (any sign of `h`) by the Taylor series of order `l` on
    /// `A h / 2^s`, squared `s` times, `s` chosen so `|A h| / 2^s <= 1/2`.
    /// With `s = 0` this is exactly the series eq. 2.5 and eq. 2.7's `A_e`
    /// rows use.
    pub fn transition(&self, h: f64, l: usize) -> SMatrix<f64, N, N> {
        let mut s = 0u32;
        let mut scaled = (self.a_norm * h).abs();
        while scaled > 0.5 && s < 40 {
            scaled *= 0.5;
            s += 1;
        }
        // Powers of two are exact.
        let hs = h / 2f64.powi(s as i32);
        let ah = self.a * hs;
        // Horner: I + Ah (I + Ah/2 (I + Ah/3 (...)))
        let eye = SMatrix::<f64, N, N>::identity();
        let mut t = eye;
        for j in (1..=l).rev() {
            t = eye + (ah * t) / j as f64;
        }
        for _ in 0..s {
            t = t * t;
        }
        t
    }

    /// Output velocity `C (A x + B u)`.
    #[inline]
    pub fn output_velocity(&self, x: &SVector<f64, N>, u: &SVector<f64, M>) -> SVector<f64, P> {
        let mut f = self.b * u;
        f.gemv(1.0, &self.a, x, 1.0);
        self.c * f
    }
}

fn copy<const R: usize, const C: usize>(
    src: &DMatrix<f64>,
    dst: &mut SMatrix<f64, R, C>,
    r0: usize,
    c0: usize,
) {
    for i in 0..src.nrows() {
        for j in 0..src.ncols() {
            dst[(r0 + i, c0 + j)] = src[(i, j)];
        }
    }
}

/// Estimate, error covariance and time of a model-based estimator, and the
/// propagation between events they all share (eq. 2.2 approximated by
/// eq. 2.5, and `M = Phi P Phi' + Q h`).
#[derive(Clone, Debug)]
pub struct FilterState<const N: usize, const M: usize, const P: usize> {
    /// The model.
    pub model: Model<N, M, P>,
    /// Estimate at `t_ns`.
    pub x: SVector<f64, N>,
    /// Its error covariance (`M` before a correction, `P` after).
    pub p: SMatrix<f64, N, N>,
    /// Continuous process-noise intensity `Q`.
    pub q_c: SMatrix<f64, N, N>,
    /// Relative uncertainty `eps` of the model's input gain (see
    /// [`FilterState::set_gain_uncertainty`]).
    pub gain_uncertainty: f64,
    /// Covariance at a (re)start.
    pub p0: SMatrix<f64, N, N>,
    /// Time of `x`, ns.
    pub t_ns: u64,
    /// The applied input.
    pub inputs: InputSchedule<M>,
    /// Taylor order `l` of eq. 2.5.
    pub taylor_order: usize,
    /// Longest single Taylor step, s.
    pub max_step_s: f64,
}

impl<const N: usize, const M: usize, const P: usize> FilterState<N, M, P> {
    /// Process noise: a random walk of intensity `disturbance_sigma^2` on each
    /// disturbance state and white input noise `input_noise_sigma^2` through
    /// `B`. Start-up covariance: each encoder's quantization (`q^2/12`) on
    /// the least-norm state, then 10 ms of that process noise through the
    /// model, which spreads it over velocity and disturbance consistently.
    pub fn new(
        model: Model<N, M, P>,
        disturbance_sigma: f64,
        input_noise_sigma: f64,
        taylor_order: usize,
        max_step_s: f64,
    ) -> Self {
        let mut q_c = SMatrix::<f64, N, N>::zeros();
        // The random walk drives the highest disturbance state.
        if model.disturbance_order > 0 {
            let first = model.n_plant + (model.disturbance_order - 1) * M;
            for i in first..(first + M).min(N) {
                q_c[(i, i)] = disturbance_sigma.powi(2);
            }
        }
        q_c += model.b * model.b.transpose() * input_noise_sigma.powi(2);
        let mut r_q = SMatrix::<f64, P, P>::zeros();
        for i in 0..P {
            r_q[(i, i)] = model.resolution[i].powi(2) / 12.0;
        }
        let mut p0 = model.c_pinv * r_q * model.c_pinv.transpose();
        let h = 1e-3;
        let phi = model.transition(h, MAX_TAYLOR_ORDER);
        for _ in 0..10 {
            p0 = phi * p0 * phi.transpose() + q_c * h;
        }
        Self {
            model,
            x: SVector::zeros(),
            p: p0,
            q_c,
            gain_uncertainty: 0.0,
            p0,
            t_ns: 0,
            inputs: InputSchedule::default(),
            taylor_order,
            max_step_s,
        }
    }

    /// A relative uncertainty `eps` of the model's input gain (mass and force
    /// constants are identified to a few per cent). The true drive is then
    /// `(1 + eps) B u`: an input disturbance `d = eps u` that changes
    /// whenever the input does. So at every input change `du` the variance
    /// of disturbance state `j` grows by `(eps du_j)^2`: after the large
    /// input steps of a reversal the edges correct the disturbance quickly
    /// (and the extrapolation through the turning point, where no edge
    /// comes, uses the learned gain), at constant speed nothing changes.
    /// Needs the disturbance states (without them it has no effect).
    pub fn set_gain_uncertainty(&mut self, eps: f64) {
        self.gain_uncertainty = eps;
    }

    /// Announce that `u` holds from `t_ns` on ([`InputSchedule::push`]),
    /// growing the disturbance covariance by the gain uncertainty when it
    /// takes effect at once. A non-finite entry is taken as 0, the drive
    /// the daemon sends for it (a NaN in the input schedule would make every
    /// later state, and every restart, non-finite).
    pub fn push_input(&mut self, t_ns: u64, u: &[f64]) {
        let mut finite = [0.0; shared_msgs::MAX_AXES];
        let n = u.len().min(finite.len());
        for (f, v) in finite[..n].iter_mut().zip(u) {
            *f = if v.is_finite() { *v } else { 0.0 };
        }
        let before = *self.inputs.now();
        self.inputs.push(t_ns, &finite[..n], self.t_ns);
        let after = *self.inputs.now();
        self.input_changed(&before, &after);
    }

    /// Apply the oldest pending input change, with the covariance growth of
    /// [`FilterState::push_input`].
    fn advance_input(&mut self) {
        let before = *self.inputs.now();
        self.inputs.advance();
        let after = *self.inputs.now();
        self.input_changed(&before, &after);
    }

    fn input_changed(&mut self, before: &SVector<f64, M>, after: &SVector<f64, M>) {
        if self.gain_uncertainty == 0.0 || self.model.disturbance_order == 0 {
            return;
        }
        for j in 0..M {
            let k = self.model.n_plant + j;
            self.p[(k, k)] += (self.gain_uncertainty * (after[j] - before[j])).powi(2);
        }
    }

    /// Restart at `t_ns` at rest with the outputs at the centres of the bands
    /// of `counts`.
    pub fn restart(&mut self, t_ns: u64, counts: &[i64; P]) {
        let mut y = SVector::<f64, P>::zeros();
        for i in 0..P {
            y[i] = band_centre(counts[i], self.model.resolution[i]);
        }
        self.x = self.model.c_pinv * y;
        self.p = self.p0;
        self.t_ns = t_ns;
    }

    /// Propagate by `h` seconds with the input in force; `also` propagates
    /// caller-held states over the same sub-steps. False if `h` is too long.
    fn propagate(
        &mut self,
        h: f64,
        also: &mut impl FnMut(&Model<N, M, P>, &SVector<f64, M>, f64, usize),
    ) -> bool {
        let Some(k) = Model::<N, M, P>::substeps(h, self.max_step_s) else {
            return false;
        };
        let hs = h / k as f64;
        let l = self.taylor_order;
        let phi = self.model.transition(hs, l);
        let u = *self.inputs.now();
        for _ in 0..k {
            self.model.taylor_step(&mut self.x, &u, hs, l);
            also(&self.model, &u, hs, l);
            self.p = phi * self.p * phi.transpose() + self.q_c * hs;
        }
        true
    }

    /// Advance to `t_ns`, splitting where the input changed; `also` as in
    /// `propagate`. False on a gap too long to propagate (the time still
    /// moves to `t_ns`).
    pub fn advance(
        &mut self,
        t_ns: u64,
        mut also: impl FnMut(&Model<N, M, P>, &SVector<f64, M>, f64, usize),
    ) -> bool {
        if t_ns <= self.t_ns {
            return true;
        }
        loop {
            match self.inputs.next_change_before(t_ns) {
                Some(tc) => {
                    if tc > self.t_ns {
                        if !self.propagate((tc - self.t_ns) as f64 * 1e-9, &mut also) {
                            self.t_ns = t_ns;
                            return false;
                        }
                        self.t_ns = tc;
                    }
                    self.advance_input();
                }
                None => {
                    let ok = self.propagate((t_ns - self.t_ns) as f64 * 1e-9, &mut also);
                    self.t_ns = t_ns;
                    return ok;
                }
            }
        }
    }

    /// `x += K resid` with `K = M A_e' (A_e M A_e' + R)^-1` (eq. 2.7 with
    /// eq. 2.8's `R`) and the Joseph-form covariance update. `R = 0` rows
    /// make `A_e M A_e' + R` semi-definite: Cholesky first, LU if that
    /// fails. False (nothing changed) if it is singular.
    pub fn correct<const K: usize>(
        &mut self,
        ae: &SMatrix<f64, K, N>,
        resid: &SVector<f64, K>,
        r: &SVector<f64, K>,
    ) -> bool
    where
        nalgebra::Const<K>: nalgebra::DimMin<nalgebra::Const<K>, Output = nalgebra::Const<K>>,
    {
        self.correct_constrained(ae, resid, r, 0..0)
    }

    /// [`FilterState::correct`] where rows `constraints` are constraints on
    /// the gain, not measurements: they shape `K` (eq. 2.7) but, having no
    /// information of their own (what they fix is already in `M`), they do
    /// not shrink the covariance. `P` is the Joseph form of the update
    /// actually made through the measured rows, so it stays the covariance
    /// of the estimate's error instead of collapsing by a re-use of the
    /// prior at every edge.
    pub fn correct_constrained<const K: usize>(
        &mut self,
        ae: &SMatrix<f64, K, N>,
        resid: &SVector<f64, K>,
        r: &SVector<f64, K>,
        constraints: core::ops::Range<usize>,
    ) -> bool
    where
        nalgebra::Const<K>: nalgebra::DimMin<nalgebra::Const<K>, Output = nalgebra::Const<K>>,
    {
        let pa = self.p * ae.transpose();
        let mut s = ae * pa;
        for i in 0..K {
            s[(i, i)] += r[i];
        }
        // K' = S^-1 (M A_e')'
        let mut kt = pa.transpose();
        let solved = match nalgebra::Cholesky::new(s) {
            Some(ch) => {
                ch.solve_mut(&mut kt);
                true
            }
            None => s.lu().solve_mut(&mut kt),
        };
        if !solved || kt.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let mut gain = kt.transpose();
        self.x += gain * resid;
        for i in constraints {
            if i < K {
                gain.column_mut(i).fill(0.0);
            }
        }
        let ika = SMatrix::<f64, N, N>::identity() - gain * ae;
        let mut kr = gain;
        for i in 0..K {
            kr.column_mut(i).scale_mut(r[i]);
        }
        self.p = ika * self.p * ika.transpose() + kr * gain.transpose();
        self.p = (self.p + self.p.transpose()) * 0.5;
        true
    }

    /// Outputs `C x`.
    pub fn outputs(&self) -> SVector<f64, P> {
        self.model.c * self.x
    }

    /// Output velocities `C (A x + B u)` with the input in force.
    pub fn output_velocities(&self) -> SVector<f64, P> {
        self.model.output_velocity(&self.x, self.inputs.now())
    }

    /// Non-finite, or an output further than `limit_counts` from the band of
    /// its count.
    pub fn diverged(&self, counts: &[i64; P], limit_counts: f64) -> bool {
        if self.x.iter().any(|v| !v.is_finite()) || self.p.iter().any(|v| !v.is_finite()) {
            return true;
        }
        let y = self.outputs();
        (0..P).any(|i| {
            let res = self.model.resolution[i];
            let (lo, hi) = band(counts[i], res);
            let lim = limit_counts * res;
            y[i] < lo - lim || y[i] > hi + lim
        })
    }

    /// Estimate and covariance are finite.
    pub fn is_finite(&self) -> bool {
        self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())
    }

    /// Non-finite, or an output further than `limit_counts` outside the
    /// union of the bands of counts `lo[i]..=hi[i]`.
    pub fn diverged_span(&self, lo: &[i64; P], hi: &[i64; P], limit_counts: f64) -> bool {
        if !self.is_finite() {
            return true;
        }
        let y = self.outputs();
        (0..P).any(|i| {
            let res = self.model.resolution[i];
            let lim = limit_counts * res;
            y[i] < band(lo[i], res).0 - lim || y[i] > band(hi[i], res).1 + lim
        })
    }

    /// Move the outputs to the nearest point of the union of the bands of
    /// `lo[i]..=hi[i]` by the least-norm state change `C'(C C')^-1 dy`;
    /// the other directions (velocity, disturbance) are kept.
    pub fn clamp_to_span(&mut self, lo: &[i64; P], hi: &[i64; P]) {
        let y = self.outputs();
        let mut dy = SVector::<f64, P>::zeros();
        for i in 0..P {
            let res = self.model.resolution[i];
            let (a, b) = (band(lo[i], res).0, band(hi[i], res).1);
            dy[i] = y[i].clamp(a, b) - y[i];
        }
        self.x += self.model.c_pinv * dy;
    }

    /// Write outputs and output velocities into an estimate.
    pub fn write(&self, out: &mut super::Estimate) {
        let y = self.outputs();
        let v = self.output_velocities();
        for i in 0..P {
            out.position[i] = y[i];
            out.velocity[i] = v[i];
        }
    }
}

/// Commands still to take effect after the estimator's current time.
const PENDING: usize = 4;

/// The piecewise-constant input the plant applies: the value in force at the
/// estimator's time and the changes announced for later times.
#[derive(Clone, Debug)]
pub struct InputSchedule<const M: usize> {
    now: SVector<f64, M>,
    pending: heapless::Deque<(u64, SVector<f64, M>), PENDING>,
}

impl<const M: usize> Default for InputSchedule<M> {
    fn default() -> Self {
        Self {
            now: SVector::zeros(),
            pending: heapless::Deque::new(),
        }
    }
}

impl<const M: usize> InputSchedule<M> {
    /// The input in force at the estimator's time.
    #[inline]
    pub fn now(&self) -> &SVector<f64, M> {
        &self.now
    }

    /// Forget every change; the input is zero.
    pub fn clear(&mut self) {
        self.now = SVector::zeros();
        self.pending.clear();
    }

    /// `u` holds from `t_ns` on. A change at or before `t_state` (the
    /// estimator's time) takes effect at once: the past cannot be redone.
    pub fn push(&mut self, t_ns: u64, u: &[f64], t_state: u64) {
        let mut v = SVector::<f64, M>::zeros();
        for (i, x) in u.iter().take(M).enumerate() {
            v[i] = *x;
        }
        // Later announcements replace ones for the same or a later time.
        while self.pending.back().is_some_and(|(t, _)| *t >= t_ns) {
            self.pending.pop_back();
        }
        if t_ns <= t_state {
            self.pending.clear();
            self.now = v;
        } else if let Err(item) = self.pending.push_back((t_ns, v)) {
            // Full: the oldest pending change is as good as applied.
            if let Some((_, u0)) = self.pending.pop_front() {
                self.now = u0;
            }
            let _ = self.pending.push_back(item);
        }
    }

    /// The next change at or before `t_ns`, if any (not yet applied).
    #[inline]
    pub fn next_change_before(&self, t_ns: u64) -> Option<u64> {
        self.pending.front().map(|(t, _)| *t).filter(|t| *t <= t_ns)
    }

    /// Apply the oldest pending change.
    #[inline]
    pub fn advance(&mut self) {
        if let Some((_, u)) = self.pending.pop_front() {
            self.now = u;
        }
    }
}

/// Visit every edge of `batch` in time order across axes (ties: lower axis
/// first), as `(axis, edge)`.
pub fn for_each_edge(
    batch: &super::EdgeBatch,
    n_axes: usize,
    mut f: impl FnMut(usize, &shared_msgs::Edge),
) {
    let n_axes = n_axes.min(shared_msgs::MAX_AXES);
    let mut idx = [0usize; shared_msgs::MAX_AXES];
    loop {
        let mut best: Option<(usize, u64)> = None;
        for axis in 0..n_axes {
            if let Some(e) = batch.edges[axis].get(idx[axis])
                && best.is_none_or(|(_, t)| e.t_ns < t)
            {
                best = Some((axis, e.t_ns));
            }
        }
        let Some((axis, _)) = best else { break };
        f(axis, &batch.edges[axis][idx[axis]]);
        idx[axis] += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_msgs::plant::{InputSpec, OutputSpec, SimSettings, StateSpace};

    pub(crate) fn oscillator() -> PlantDescription {
        // A lightly damped mass on a spring: x'' = -k x - c x' + g u.
        PlantDescription {
            name: "osc".into(),
            length_unit: "m".into(),
            input_unit: "V".into(),
            model: StateSpace {
                a: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -400.0, -4.0]),
                b: DMatrix::from_row_slice(2, 1, &[0.0, 2.0]),
                c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
                d: DMatrix::zeros(1, 1),
            },
            inputs: vec![InputSpec {
                name: "u".into(),
                limit: 1.0,
            }],
            outputs: vec![OutputSpec {
                name: "x".into(),
                resolution: 1e-6,
                max_velocity: None,
            }],
            sim: SimSettings::default(),
        }
    }

    #[test]
    fn taylor_step_converges_to_the_exact_zoh_with_the_order() {
        let desc = oscillator();
        let m = Model::<2, 1, 1>::from_description(&desc, false).unwrap();
        let h = 1e-3;
        let zoh = desc.model.zoh(h);
        let x0 = SVector::<f64, 2>::new(1e-3, -0.02);
        let u = SVector::<f64, 1>::new(0.3);
        let exact = &zoh.ad * nalgebra::DVector::from_column_slice(x0.as_slice())
            + &zoh.bd * nalgebra::DVector::from_column_slice(u.as_slice());
        let mut prev = f64::INFINITY;
        for l in 1..=8 {
            let mut x = x0;
            m.taylor_step(&mut x, &u, h, l);
            let err = (x[0] - exact[0]).abs() + (x[1] - exact[1]).abs() * h;
            assert!(err < prev || err < 1e-17, "order {l}: {err} !< {prev}");
            prev = err;
        }
        assert!(prev < 1e-15, "order 8 error {prev}");
    }

    #[test]
    fn transition_matches_the_matrix_exponential_forward_and_backward() {
        let desc = oscillator();
        let m = Model::<2, 1, 1>::from_description(&desc, false).unwrap();
        for h in [1e-4, 1e-3, 3e-2, -2e-2] {
            let t = m.transition(h, 10);
            let e = (&desc.model.a * h).exp();
            for i in 0..2 {
                for j in 0..2 {
                    assert!(
                        (t[(i, j)] - e[(i, j)]).abs() < 1e-10 * (1.0 + e[(i, j)].abs()),
                        "h {h}"
                    );
                }
            }
        }
        let fwd = m.transition(5e-3, 10);
        let back = m.transition(-5e-3, 10);
        assert!(((fwd * back) - SMatrix::<f64, 2, 2>::identity()).norm() < 1e-12);
    }

    #[test]
    fn disturbance_augmentation_adds_b_columns_and_checks_sizes() {
        let desc = oscillator();
        let m = Model::<3, 1, 1>::from_description(&desc, true).unwrap();
        assert_eq!(m.a[(1, 2)], 2.0);
        assert_eq!(m.n_plant, 2);
        assert_eq!((m.c * m.c_pinv)[(0, 0)], 1.0);
        let e = Model::<2, 1, 1>::from_description(&desc, true).unwrap_err();
        assert!(format!("{e}").contains("3 states"), "{e}");
    }

    #[test]
    fn second_order_disturbance_integrates_its_rate() {
        let desc = oscillator();
        let m = Model::<4, 1, 1>::with_disturbance_order(&desc, 2).unwrap();
        assert_eq!((m.n_plant, m.disturbance_order), (2, 2));
        // x' = A x + B (u + d), d' = e, e' = w.
        assert_eq!(m.a[(1, 2)], 2.0);
        assert_eq!(m.a[(2, 3)], 1.0);
        assert_eq!(m.a[(3, 3)], 0.0);
        // The random walk drives the rate only.
        let f = FilterState::new(m, 0.5, 0.0, 4, 1e-3);
        assert_eq!((f.q_c[(2, 2)], f.q_c[(3, 3)]), (0.0, 0.25));
        assert!(Model::<4, 1, 1>::with_disturbance_order(&desc, 3).is_err());
    }

    #[test]
    fn gain_uncertainty_grows_the_disturbance_variance_with_the_input_step() {
        let desc = oscillator();
        let m = Model::<3, 1, 1>::from_description(&desc, true).unwrap();
        let mut f = FilterState::new(m, 0.0, 0.0, 4, 1e-3);
        f.set_gain_uncertainty(0.05);
        let p0 = f.p[(2, 2)];
        // Takes effect at once (at the filter's time): (0.05 * 2)^2.
        f.push_input(0, &[2.0]);
        assert!((f.p[(2, 2)] - p0 - 0.01).abs() < 1e-15);
        // A later change grows it when the propagation reaches it.
        f.push_input(1_000_000, &[-1.0]);
        assert!((f.p[(2, 2)] - p0 - 0.01).abs() < 1e-15);
        assert!(f.advance(2_000_000, |_, _, _, _| {}));
        assert!(f.p[(2, 2)] >= p0 + 0.01 + 0.0225 - 1e-12, "{}", f.p[(2, 2)]);
        // Without disturbance states it has nothing to act on.
        let m = Model::<2, 1, 1>::from_description(&desc, false).unwrap();
        let mut f = FilterState::new(m, 0.0, 0.0, 4, 1e-3);
        f.set_gain_uncertainty(0.05);
        let p = f.p;
        f.push_input(0, &[2.0]);
        assert_eq!(f.p, p);
    }

    #[test]
    fn quantization_convention_is_floor_with_edges_on_boundaries() {
        assert_eq!(band(3, 0.5), (1.5, 2.0));
        assert_eq!(edge_position(2, 3, 0.5), 1.5);
        assert_eq!(edge_position(4, 3, 0.5), 2.0);
        assert_eq!(band_centre(-1, 2.0), -1.0);
    }

    #[test]
    fn input_schedule_applies_changes_in_time_order() {
        let mut s = InputSchedule::<1>::default();
        s.push(10, &[1.0], 5);
        s.push(20, &[2.0], 5);
        assert_eq!(s.now()[0], 0.0);
        assert_eq!(s.next_change_before(15), Some(10));
        s.advance();
        assert_eq!(s.now()[0], 1.0);
        assert_eq!(s.next_change_before(15), None);
        s.push(3, &[7.0], 25);
        assert_eq!((s.now()[0], s.next_change_before(100)), (7.0, None));
    }
}
