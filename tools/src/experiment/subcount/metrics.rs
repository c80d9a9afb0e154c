//! Section 2.7's metrics of a run against the exact truth: RMS errors
//! (eqs. 2.10, 2.12), correlations (eqs. 2.11, 2.13), the tracking RMS of
//! the closed loop, the ratios to the baselines and the targets. Every
//! metric leaves out the first [`WARMUP_TICKS`] ticks.

use std::collections::BTreeMap;

use controller::estimator::EstimatorKind;

use super::report::{ClosedLoop, Metrics, Ratio, Targets};
use super::sim::Trace;
use super::{BASELINES, WARMUP_TICKS};
use crate::experiment::common::rms;

/// One of the speed sweep's metrics of an estimator, per speed.
pub type Metric = fn(&Metrics) -> &Vec<f64>;

/// Pearson correlation (eqs. 2.11, 2.13).
pub fn corr(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()) as f64;
    if n < 2.0 {
        return 0.0;
    }
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Truth and estimate of estimator `j`, flattened over the `p` axes:
/// position (um) and velocity (um/ms): `[y, y_hat, v, v_hat]`.
pub fn flat(tr: &Trace, j: usize, p: usize) -> [Vec<f64>; 4] {
    let mut out: [Vec<f64>; 4] = Default::default();
    for (k, e) in tr.est[j].iter().enumerate().skip(WARMUP_TICKS) {
        for i in 0..p {
            out[0].push(tr.y[k][i] * 1e6);
            out[1].push(e.position[i] * 1e6);
            out[2].push(tr.v[k][i] * 1e3);
            out[3].push(e.velocity[i] * 1e3);
        }
    }
    out
}

/// RMS of the difference of two series.
pub fn rms_diff(a: &[f64], b: &[f64]) -> f64 {
    rms(a.iter().zip(b).map(|(a, b)| a - b))
}

/// Velocity RMS error of estimator `j`, um/ms (eq. 2.12).
pub fn vel_rms(tr: &Trace, j: usize, p: usize) -> f64 {
    let [_, _, v, vh] = flat(tr, j, p);
    rms_diff(&v, &vh)
}

/// RMS of the true tracking error over the `p` axes, um.
pub fn tracking_rms(tr: &Trace, p: usize) -> f64 {
    rms(tr
        .y
        .iter()
        .zip(&tr.r)
        .skip(WARMUP_TICKS)
        .flat_map(|(y, r)| (0..p).map(move |i| (r - y[i]) * 1e6)))
}

/// Append estimator `j`'s figures of one speed's run to `m`.
pub fn push_speed(m: &mut Metrics, tr: &Trace, j: usize, p: usize) {
    let [y, yh, v, vh] = flat(tr, j, p);
    m.pos_rms.push(rms_diff(&y, &yh));
    m.pos_corr.push(corr(&y, &yh));
    m.vel_rms.push(rms_diff(&v, &vh));
    m.vel_corr.push(corr(&v, &vh));
    m.divergences.push(tr.divergences[j]);
    m.fallbacks.push(tr.fallbacks[j]);
}

/// The targets on the speed sweep at `speeds` and the closed loop.
pub fn targets(
    estimators: &BTreeMap<String, Metrics>,
    speeds: &[f64],
    closed_loop: &ClosedLoop,
) -> Targets {
    let m = |k: EstimatorKind| &estimators[k.name()];
    let cpv = m(EstimatorKind::ContinuityPosVel);
    let quant = m(EstimatorKind::Quantized);
    let cf3 = m(EstimatorKind::CurveFitR3);
    let pos_ratio: Vec<f64> = cpv
        .pos_rms
        .iter()
        .zip(&quant.pos_rms)
        .map(|(a, b)| a / b)
        .collect();
    let vel_below = |bases: &[EstimatorKind]| {
        (0..speeds.len()).all(|s| bases.iter().all(|b| cpv.vel_rms[s] < m(*b).vel_rms[s]))
    };
    let fixed_rate_and_curve_fit: Vec<EstimatorKind> = BASELINES
        .into_iter()
        .filter(|b| *b != EstimatorKind::EventBased)
        .collect();
    Targets {
        pos_ratio_ok: pos_ratio.iter().all(|r| *r <= 0.5),
        vel_below_baselines: vel_below(&BASELINES),
        vel_below_fixed_rate_and_curve_fit: vel_below(&fixed_rate_and_curve_fit),
        beats_curve_fit_r3_fast: (0..speeds.len())
            .filter(|s| speeds[*s] >= 16.0)
            .all(|s| cpv.pos_rms[s] < cf3.pos_rms[s]),
        closed_loop_ok: closed_loop.ratio <= 0.55,
        pos_ratio,
    }
}

/// `ratios[estimator][baseline]`: every estimator's RMS errors over each
/// of the [`BASELINES`], per speed.
pub fn ratios(estimators: &BTreeMap<String, Metrics>) -> BTreeMap<String, BTreeMap<String, Ratio>> {
    let div = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x / y).collect();
    estimators
        .iter()
        .map(|(name, e)| {
            let per_base = BASELINES
                .iter()
                .map(|b| {
                    let base = &estimators[b.name()];
                    let ratio = Ratio {
                        pos: div(&e.pos_rms, &base.pos_rms),
                        vel: div(&e.vel_rms, &base.vel_rms),
                    };
                    (b.name().to_string(), ratio)
                })
                .collect();
            (name.clone(), per_base)
        })
        .collect()
}
