//! The coarse observer of section 2.3: keeps a model-based estimate inside
//! the band of positions its encoder count allows.
//!
//! On an open-loop unstable plant the free propagation between edges
//! diverges; the coarse observer propagates freely while the predicted
//! output stays inside the band of the measured count and corrects
//! `x^ = x- + L (y - y^)` as soon as it leaves it. The text leaves `L`
//! open; [`CoarseGain`] offers three:
//!
//! * `position` ([`coarse_observe`]): move the position states only;
//! * `covariance` ([`coarse_project`]): the least-covariance move onto the
//!   band edge, so velocity and disturbance follow through their
//!   correlation with the position;
//! * `truncation` ([`coarse_truncate`], the default): the band as the
//!   measurement it is, every tick: the Gaussian prior of each output
//!   truncated to the band, moments matched. It acts before the prediction
//!   has left the band if the prior is wide enough for the band to say
//!   something, which is what happens between sparse edges on a disturbed
//!   stage; on a disturbance-free signal it costs a few hundredths of a
//!   count where a tick lands on a boundary (its prior expects a
//!   disturbance), which the tests bound. (Measured effects on the PILM
//!   stage: `docs/experiments/subcount.md`.)
//!
//! Every continuity estimator ([`super::continuity`]) can run it
//! (`coarse-observer`); `event_based` is the continuity estimator of order
//! 0 with it on.

use nalgebra::SVector;

use super::model::{FilterState, Model, band};

/// How the coarse observer of section 2.3 corrects an estimate that left
/// the measured band (`coarse-gain` in the config).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CoarseGain {
    /// `L = C'(C C')^-1`: move the position states only ([`coarse_observe`]).
    Position,
    /// `L = M C'(C M C')^-1`: the least-covariance correction that puts the
    /// outputs on the band edges ([`coarse_project`]), so "no edge yet"
    /// corrects velocity and disturbance too.
    Covariance,
    /// Every tick, the measured band as the measurement it is: the
    /// Gaussian prior of each output truncated to its band, moments matched
    /// ([`coarse_truncate`]). Acts as [`CoarseGain::Covariance`] when the
    /// prediction has left the band, and also when it is inside but
    /// uncertain enough for the band to tell something.
    Truncation,
}

/// Mean and variance of a standard normal truncated to `[alpha, beta]`,
/// or `None` when the interval lies so far in a tail (beyond 7 standard
/// deviations) that the moments are not representable.
fn truncated_normal(alpha: f64, beta: f64) -> Option<(f64, f64)> {
    if alpha > 7.0 || beta < -7.0 || beta <= alpha {
        return None;
    }
    let pdf = |z: f64| {
        if z.is_finite() {
            (-0.5 * z * z).exp()
                * core::f64::consts::FRAC_1_SQRT_2
                * 0.5
                * core::f64::consts::FRAC_2_SQRT_PI
        } else {
            0.0
        }
    };
    // Tail probabilities from the side where they are small, for accuracy.
    let z = if alpha > 0.0 {
        upper_tail(alpha) - upper_tail(beta)
    } else if beta < 0.0 {
        upper_tail(-beta) - upper_tail(-alpha)
    } else {
        1.0 - upper_tail(-alpha) - upper_tail(beta)
    };
    if z <= 0.0 {
        return None;
    }
    let (pa, pb) = (pdf(alpha), pdf(beta));
    let apa = if alpha.is_finite() { alpha * pa } else { 0.0 };
    let bpb = if beta.is_finite() { beta * pb } else { 0.0 };
    let mean = (pa - pb) / z;
    let var = 1.0 + (apa - bpb) / z - mean * mean;
    (var.is_finite() && mean.is_finite()).then_some((mean, var.clamp(0.0, 1.0)))
}

/// `P(Z > z)` for a standard normal, by the complementary error function of
/// Numerical Recipes (`erfcc`, Chebyshev fit, relative error below 1.2e-7).
fn upper_tail(z: f64) -> f64 {
    if z == f64::INFINITY {
        return 0.0;
    }
    if z == f64::NEG_INFINITY {
        return 1.0;
    }
    let x = z * core::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * x.abs());
    let poly = -x * x - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    0.5 * if x >= 0.0 { erfc } else { 2.0 - erfc }
}

/// The coarse observer with the truncation gain: for each encoder, the
/// Gaussian prior of its output `N(C_i x, C_i M C_i')` truncated to the band
/// of its count, and the state and covariance moved to the truncated
/// moments (density truncation, the Gaussian approximation of a quantized
/// measurement):
///
/// ```text
/// s^2 = C_i M C_i',  K = M C_i' / s^2
/// x^ = x- + K (mu' - C_i x-),   M^ = M - K C_i M (1 - s'^2 / s^2)
/// ```
///
/// with `mu'`, `s'^2` the mean and variance of the truncated distribution.
/// An output far outside its band (the tail beyond 7 standard deviations)
/// is projected onto the band edge instead ([`coarse_project`]). True if it
/// moved the estimate by more than a millionth of a count.
pub fn coarse_truncate<const N: usize, const M: usize, const P: usize>(
    f: &mut FilterState<N, M, P>,
    counts: &[i64; P],
) -> bool {
    let mut acted = false;
    let mut far = false;
    for i in 0..P {
        let c: nalgebra::SMatrix<f64, 1, N> = f.model.c.row(i).into_owned();
        let mu = (c * f.x)[0];
        let pc = f.p * c.transpose();
        let s2 = (c * pc)[0];
        let res = f.model.resolution[i];
        let (lo, hi) = band(counts[i], res);
        if !(s2.is_finite() && s2 > 0.0) {
            far |= mu < lo || mu > hi;
            continue;
        }
        let s = s2.sqrt();
        let Some((m, v)) = truncated_normal((lo - mu) / s, (hi - mu) / s) else {
            far = true;
            continue;
        };
        let shift = s * m;
        if shift.abs() > 1e-6 * res {
            acted = true;
        }
        f.x.axpy(shift / s2, &pc, 1.0);
        f.p -= pc * pc.transpose() * ((1.0 - v) / s2);
    }
    f.p = (f.p + f.p.transpose()) * 0.5;
    if far {
        acted |= coarse_project(f, counts);
    }
    acted
}

/// The coarse observer with the covariance gain: for the encoders whose
/// predicted output lies outside the band of its count (the active set
/// `a`), the correction of least error covariance that puts them on the
/// nearest band edge,
///
/// ```text
/// x^ = x- + M C_a' (C_a M C_a')^-1 (y_a - C_a x-)
/// ```
///
/// the projection of the estimate onto the measured band in the metric of
/// `M` (the estimate-projection form of a constrained Kalman filter, and
/// eq. 2.7's "minimum covariance subject to the measurement" with the band
/// edge as the measurement). `M` is left as it is: the band says where the
/// output is not, not a new measurement of where it is. Reaching the band
/// edge `dt` after an exact edge moves the velocity by about the excess over
/// `dt`, through the position-velocity correlation `M` has built up since.
/// A final [`coarse_observe`] pass guarantees every output is in its band
/// (the projection of one encoder can push another out). True if it acted.
pub fn coarse_project<const N: usize, const M: usize, const P: usize>(
    f: &mut FilterState<N, M, P>,
    counts: &[i64; P],
) -> bool {
    let y = f.outputs();
    let mut innovation = SVector::<f64, P>::zeros();
    let mut active = [false; P];
    for i in 0..P {
        let (lo, hi) = band(counts[i], f.model.resolution[i]);
        innovation[i] = y[i].clamp(lo, hi) - y[i];
        active[i] = innovation[i] != 0.0;
    }
    if !active.iter().any(|a| *a) {
        return false;
    }
    // Inactive rows of C are zero and their block of S the identity, so they
    // change nothing.
    let mut c = f.model.c;
    for i in 0..P {
        if !active[i] {
            c.row_mut(i).fill(0.0);
        }
    }
    let pc = f.p * c.transpose();
    let mut s = c * pc;
    for i in 0..P {
        if !active[i] {
            s[(i, i)] = 1.0;
        }
    }
    let moved = match s.cholesky() {
        Some(ch) => {
            let lambda = ch.solve(&innovation);
            let dx = pc * lambda;
            if dx.iter().all(|v| v.is_finite()) {
                f.x += dx;
                true
            } else {
                false
            }
        }
        None => false,
    };
    coarse_observe(&f.model, &mut f.x, counts) || moved
}

/// Section 2.3's coarse observer at a tick: for every encoder whose predicted
/// output `C_i x` lies outside the band of its measured count, move it to the
/// nearest point of the band, `x^ = x- + L (y - y^)`. True if it acted.
///
/// The gain is `L = C'(C C')^-1 e_i`, the least-norm change of the state that
/// moves output `i` alone: it changes position states only. A covariance
/// gain would also move velocity and disturbance by the position-velocity
/// correlation, and after an exact edge that correlation over the tiny
/// position variance is large: an estimate that reaches the band edge a
/// little early would have its velocity wiped out. Reaching the band edge
/// early says the position is off, not the velocity. Moving to the band's
/// edge rather than its centre is the smallest correction consistent with the
/// measurement; inside the band the model is trusted (the "free
/// propagation" case of section 2.3).
pub fn coarse_observe<const N: usize, const M: usize, const P: usize>(
    model: &Model<N, M, P>,
    x: &mut SVector<f64, N>,
    counts: &[i64; P],
) -> bool {
    let mut acted = false;
    for i in 0..P {
        let y = (model.c.row(i) * *x)[0];
        let (lo, hi) = band(counts[i], model.resolution[i]);
        let innovation = y.clamp(lo, hi) - y;
        if innovation == 0.0 {
            continue;
        }
        x.axpy(innovation, &model.c_pinv.column(i), 1.0);
        acted = true;
    }
    acted
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SMatrix;
    use shared_msgs::plant::{InputSpec, OutputSpec, PlantDescription, SimSettings, StateSpace};

    /// Mean and variance of the standard normal on `[a, b]` by the
    /// trapezoidal rule (the reference for the closed form).
    fn numeric(a: f64, b: f64) -> (f64, f64) {
        let n = 200_000;
        let (lo, hi) = (a.max(-12.0), b.min(12.0));
        let h = (hi - lo) / n as f64;
        let (mut m0, mut m1, mut m2) = (0.0, 0.0, 0.0);
        for k in 0..=n {
            let z = lo + k as f64 * h;
            let w = if k == 0 || k == n { 0.5 } else { 1.0 } * (-0.5 * z * z).exp();
            m0 += w;
            m1 += w * z;
            m2 += w * z * z;
        }
        let mean = m1 / m0;
        (mean, m2 / m0 - mean * mean)
    }

    #[test]
    fn truncated_normal_moments_match_numerical_integration() {
        for (a, b) in [
            (-1.0, 1.0),
            (0.0, 2.0),
            (-0.3, 0.2),
            (1.5, 4.0),
            (-6.5, -5.0),
            (2.0, f64::INFINITY),
            (f64::NEG_INFINITY, -3.0),
            (-0.01, 0.01),
        ] {
            let (m, v) = truncated_normal(a, b).unwrap();
            let (mr, vr) = numeric(a, b);
            assert!(
                (m - mr).abs() < 2e-5 * (1.0 + mr.abs()),
                "[{a}, {b}]: mean {m} vs {mr}"
            );
            assert!(
                (v - vr).abs() < 5e-5 * (1.0 + vr),
                "[{a}, {b}]: var {v} vs {vr}"
            );
        }
        // The whole line: nothing to learn.
        let (m, v) = truncated_normal(f64::NEG_INFINITY, f64::INFINITY).unwrap();
        assert!(m.abs() < 1e-12 && (v - 1.0).abs() < 1e-9);
        // Too far in a tail to represent: the caller projects instead.
        assert!(truncated_normal(8.0, 9.0).is_none());
        assert!(truncated_normal(-9.0, -7.5).is_none());
    }

    fn mass() -> PlantDescription {
        PlantDescription {
            name: "mass".into(),
            length_unit: "m".into(),
            input_unit: "m/s^2".into(),
            model: StateSpace {
                a: nalgebra::DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
                b: nalgebra::DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
                c: nalgebra::DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
                d: nalgebra::DMatrix::zeros(1, 1),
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

    /// A filter at position `y` um, velocity 1 mm/s, with a position-velocity
    /// correlation (as after propagating from an exact edge).
    fn filter(y_um: f64) -> FilterState<2, 1, 1> {
        let model = Model::<2, 1, 1>::from_description(&mass(), false).unwrap();
        let mut f = FilterState::new(model, 0.0, 0.0, 4, 1e-3);
        f.x = SVector::<f64, 2>::new(y_um * 1e-6, 1e-3);
        // 1 ms after an exact edge with 0.3 mm/s velocity uncertainty.
        let (sv, t) = (3e-4, 1e-3);
        f.p = SMatrix::<f64, 2, 2>::new(sv * sv * t * t, sv * sv * t, sv * sv * t, sv * sv);
        f
    }

    #[test]
    fn projection_puts_the_output_on_the_band_edge_and_slows_the_velocity() {
        // Predicted 0.2 counts past the top of band 3 ([3, 4) um).
        let mut f = filter(4.2);
        assert!(coarse_project(&mut f, &[3]));
        assert!((f.x[0] - 4e-6).abs() < 1e-15, "{}", f.x[0]);
        // Too far in 1 ms: the velocity drops by about the excess over 1 ms.
        let dv = f.x[1] - 1e-3;
        assert!((dv + 0.2e-6 / 1e-3).abs() < 1e-9, "{dv}");
        // Inside the band: nothing.
        let mut f = filter(3.5);
        assert!(!coarse_project(&mut f, &[3]));
        assert_eq!(f.x[0], 3.5e-6);
    }

    #[test]
    fn truncation_moves_towards_the_band_and_shrinks_the_covariance() {
        // Prior std 0.3 um at 3.9 um: a third of it lies above the band.
        let mut f = filter(3.9);
        let p_before = f.p;
        assert!(coarse_truncate(&mut f, &[3]));
        assert!(f.x[0] < 3.9e-6 && f.x[0] > 3.0e-6, "{}", f.x[0]);
        assert!(
            f.x[1] < 1e-3,
            "the velocity follows through the correlation"
        );
        assert!(f.p[(0, 0)] < p_before[(0, 0)] && f.p[(1, 1)] < p_before[(1, 1)]);
        // Predicted far outside (tens of standard deviations): projected.
        let mut f = filter(30.0);
        f.p *= 1e-4;
        assert!(coarse_truncate(&mut f, &[3]));
        assert!((f.x[0] - 4e-6).abs() < 1e-15);
        // Well inside with a small prior: practically nothing changes.
        let mut f = filter(3.5);
        f.p *= 1e-2;
        assert!(!coarse_truncate(&mut f, &[3]));
        assert!((f.x[0] - 3.5e-6).abs() < 1e-12);
    }
}
