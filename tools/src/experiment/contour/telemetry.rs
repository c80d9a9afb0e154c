//! Summary of a contour-MPC run recorded by `tools launch --record`: did
//! the daemon finish the contour in real time, how long did it take, did
//! it fall back, and how long did its ticks take against a budget of 20 %
//! of the period (section 4.7's "every tick solved within the tick", with
//! room left for the rest of the tick).

use std::path::Path;

use controller::daemon::telemetry::column_name;
use serde::Serialize;
use shared_msgs::status_bits;

use super::error::{ExperimentError, input_err};
use crate::experiment::common::{Quantiles, quantiles};

/// Figures of a recorded run.
#[derive(Clone, Debug, Serialize)]
pub struct Recording {
    /// Telemetry samples (ticks).
    pub ticks: usize,
    /// Ticks with a QP solved (the contour is running).
    pub mpc_ticks: usize,
    /// First tick flagged done minus the first tick, s (null: unfinished).
    pub cycle_time_s: Option<f64>,
    /// Ticks that followed the last plan (`QP_FALLBACK`).
    pub fallbacks: usize,
    /// Ticks whose command was clamped (`SATURATED`).
    pub saturated: usize,
    /// Largest contour error the governor reported (from the estimate),
    /// length unit.
    pub max_contour_error_estimate: f64,
    /// QP iterations (median, max) over the MPC ticks.
    pub iterations_median: f64,
    /// Largest.
    pub iterations_max: f64,
    /// QP solve time over the MPC ticks, ns.
    pub solve_ns: Quantiles,
    /// Tick compute (wake-up to command latched) over the MPC ticks, ns.
    pub compute_ns: Quantiles,
    /// The target: 20 % of the period, ns.
    pub compute_target_ns: f64,
    /// MPC ticks whose compute exceeded the target.
    pub over_target: usize,
    /// MPC ticks whose compute exceeded the period.
    pub over_period: usize,
}

/// Read `path` (the CSV of `tools launch --record`) for a loop of period
/// `period_ns`.
pub fn summarise(path: &Path, period_ns: u64) -> Result<Recording, ExperimentError> {
    let text = std::fs::read_to_string(path).map_err(|e| input_err(path, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| input_err(path, "empty file, expected a telemetry CSV header"))?
        .split(',')
        .collect();
    let [t_ns, status, qp_status, iters, solve, compute, ce] = columns(path, &header)?;
    let mut ticks = 0;
    let (mut t0, mut done_at) = (None, None);
    let (mut fallbacks, mut saturated, mut ce_max) = (0, 0, 0.0f64);
    let (mut it, mut sv, mut cm) = (Vec::new(), Vec::new(), Vec::new());
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let num = |c: usize| -> Result<f64, ExperimentError> {
            f.get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .ok_or_else(|| {
                    input_err(
                        path,
                        format!("line {}: column `{}` is not a number", i + 2, header[c]),
                    )
                })
        };
        ticks += 1;
        let t = num(t_ns)?;
        let st = num(status)? as u32;
        let t_first = *t0.get_or_insert(t);
        if st & status_bits::DONE != 0 && done_at.is_none() {
            done_at = Some((t - t_first) * 1e-9);
        }
        fallbacks += (st & status_bits::QP_FALLBACK != 0) as usize;
        saturated += (st & status_bits::SATURATED != 0) as usize;
        ce_max = ce_max.max(num(ce)?.abs());
        if num(qp_status)? != 0.0 {
            it.push(num(iters)?);
            sv.push(num(solve)?);
            cm.push(num(compute)?);
        }
    }
    let target = 0.2 * period_ns as f64;
    let over = |lim: f64| cm.iter().filter(|&&c| c > lim).count();
    let (over_target, over_period) = (over(target), over(period_ns as f64));
    let mpc_ticks = it.len();
    let iq = quantiles(it);
    Ok(Recording {
        ticks,
        mpc_ticks,
        cycle_time_s: done_at,
        fallbacks,
        saturated,
        max_contour_error_estimate: ce_max,
        iterations_median: iq.p50,
        iterations_max: iq.max,
        solve_ns: quantiles(sv),
        compute_ns: quantiles(cm),
        compute_target_ns: target,
        over_target,
        over_period,
    })
}

/// The indices of the columns [`summarise`] reads, in its order.
fn columns(path: &Path, header: &[&str]) -> Result<[usize; 7], ExperimentError> {
    let col = |name: &str| {
        header
            .iter()
            .position(|h| column_name(h) == name)
            .ok_or_else(|| {
                input_err(
                    path,
                    format!("no `{name}` column: not a `tools launch --record` file"),
                )
            })
    };
    let [t_ns, status, qp_status, iters, solve, compute, ce] = [
        "t_ns",
        "status",
        "qp_status",
        "qp_iterations",
        "qp_solve_ns",
        "compute_ns",
        "contour_error",
    ]
    .map(col);
    Ok([t_ns?, status?, qp_status?, iters?, solve?, compute?, ce?])
}

/// Print `r`'s headline.
pub fn print(r: &Recording) {
    let cycle = r
        .cycle_time_s
        .map_or("unfinished".to_string(), |t| format!("{t:.3} s"));
    println!(
        "recorded run: {} ticks, {} with the MPC; cycle {cycle}; fallbacks {}; saturated {}; max contour error (estimate) {:.2} nm",
        r.ticks,
        r.mpc_ticks,
        r.fallbacks,
        r.saturated,
        r.max_contour_error_estimate * 1e9
    );
    println!(
        "MPC ticks: QP iterations median {} max {}; solve p50 {:.1} us p99.9 {:.1} us max {:.1} us; compute p50 {:.1} us p99 {:.1} us p99.9 {:.1} us max {:.1} us (target p99.9 < {:.0} us: {}); ticks over the target {}, over the period {}",
        r.iterations_median,
        r.iterations_max,
        r.solve_ns.p50 * 1e-3,
        r.solve_ns.p999 * 1e-3,
        r.solve_ns.max * 1e-3,
        r.compute_ns.p50 * 1e-3,
        r.compute_ns.p99 * 1e-3,
        r.compute_ns.p999 * 1e-3,
        r.compute_ns.max * 1e-3,
        r.compute_target_ns * 1e-3,
        if r.compute_ns.p999 < r.compute_target_ns {
            "met"
        } else {
            "missed"
        },
        r.over_target,
        r.over_period
    );
}
