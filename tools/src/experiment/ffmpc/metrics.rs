//! Chapter 3's measures of a run: every constrained quantity against its
//! limit (figures 3.9-3.13), the run's summary, and the order statistics
//! of a solver's per-solve times.

use controller::mpc::backend::SolveReport;
use controller::mpc::fts::{FtsConfig, Quantity};

use super::report::{RunSummary, SolveStats, Violation};
use super::sim::Trajectory;
use crate::experiment::common::quantile;

/// One constrained quantity of a run against its limit.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// Stage name.
    pub stage: String,
    /// Quantity.
    pub quantity: Quantity,
    /// Limit.
    pub limit: f64,
    /// Samples with `|value| > limit` (drive: `>= limit`, saturated).
    pub count: usize,
    /// Largest `|value| - limit` (0 when never exceeded).
    pub worst_excess: f64,
    /// Largest `|value|`.
    pub peak: f64,
    /// The quantity per sample.
    pub series: Vec<f64>,
}

/// Every limited quantity of the stages of `cfg` (stage `i` produced
/// `tr.y[i]`), from the true positions and the demanded drives.
pub fn check_limits(cfg: &FtsConfig, tr: &Trajectory) -> Vec<Check> {
    let mut out = Vec::new();
    for (i, st) in cfg.stages.iter().enumerate() {
        for limit in cfg.limits(i) {
            let series = quantity(cfg, tr, i, limit.quantity);
            // The drive counts as violated at the saturation itself: an
            // integral law with anti-windup demands exactly the limit while
            // the amplifier saturates.
            let tol = limit.value * 1e-9;
            let bound = if limit.quantity == Quantity::Drive {
                limit.value - tol
            } else {
                limit.value + tol
            };
            let count = series.iter().filter(|v| v.abs() >= bound).count();
            let peak = series.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            out.push(Check {
                stage: st.name.clone(),
                quantity: limit.quantity,
                limit: limit.value,
                count,
                worst_excess: (peak - limit.value).max(0.0),
                peak,
                series,
            });
        }
    }
    out
}

/// Quantity `q` of stage `i` per sample: the true position or the
/// demanded drive, or their backward differences (zero before the start).
fn quantity(cfg: &FtsConfig, tr: &Trajectory, i: usize, q: Quantity) -> Vec<f64> {
    let (dt, m) = (cfg.dt, cfg.mean_window);
    let (y, u) = (&tr.y[i], &tr.u[i]);
    let at = |v: &Vec<f64>, k: isize| if k < 0 { 0.0 } else { v[k as usize] };
    (0..y.len() as isize)
        .map(|k| match q {
            Quantity::Stroke => at(y, k),
            Quantity::Velocity => (at(y, k) - at(y, k - 1)) / dt,
            Quantity::Acceleration => (at(y, k) - 2.0 * at(y, k - 1) + at(y, k - 2)) / (dt * dt),
            Quantity::Mean => (0..m as isize).map(|j| at(y, k - j)).sum::<f64>() / m as f64,
            Quantity::Drive => at(u, k),
            Quantity::DriveRate => (at(u, k) - at(u, k - 1)) / dt,
        })
        .collect()
}

/// The error figures and limit checks of one run.
pub fn summary(tr: &Trajectory, checks: &[Check]) -> RunSummary {
    RunSummary {
        error_2norm: tr.error_2norm(),
        error_max: tr.error_max(),
        violations: checks
            .iter()
            .map(|c| {
                let v = Violation {
                    count: c.count,
                    worst_excess: c.worst_excess,
                    peak: c.peak,
                    limit: c.limit,
                };
                (format!("{}.{}", c.stage, c.quantity.key()), v)
            })
            .collect(),
        unsolved_qps: tr.unsolved(),
    }
}

/// Order statistics of `solves` (`None` if there are none).
pub fn stats(solves: &[SolveReport]) -> Option<SolveStats> {
    let mut t: Vec<u64> = solves.iter().map(|s| s.solve_ns).collect();
    t.sort_unstable();
    let mut it: Vec<u32> = solves.iter().map(|s| s.iterations).collect();
    it.sort_unstable();
    Some(SolveStats {
        count: t.len(),
        median: quantile(&t, 0.5)?,
        p99: quantile(&t, 0.99)?,
        max: quantile(&t, 1.0)?,
        failed: solves.iter().filter(|s| !s.solved).count(),
        iterations_median: quantile(&it, 0.5)?,
        iterations_max: quantile(&it, 1.0)?,
        iterations_mean: it.iter().map(|&i| f64::from(i)).sum::<f64>() / it.len() as f64,
    })
}
