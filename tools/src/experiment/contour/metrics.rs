//! The figures of one chapter 4 run against Table 4.2's bounds: cycle
//! time, exact contour error, axis velocity over a tick (eq. 4.7's
//! `D_p y`), drive, feed, violations and the QP solver's figures.

use std::collections::BTreeMap;

use controller::mpc::contour::ContourMpcConfig;

use super::report::{QpSummary, Summary, Violations};
use super::sim::{TickRecord, Trace};
use crate::experiment::common::{quantile, quantiles};

/// Summarise a run (ticks up to the cycle end, or all when unfinished).
pub fn summarise(trace: &Trace, mpc: &ContourMpcConfig, drive_bound: f64) -> Summary {
    let end = trace
        .cycle_time_s
        .map(|t| trace.ticks.iter().take_while(|r| r.t <= t).count())
        .unwrap_or(trace.ticks.len());
    let ticks = &trace.ticks[..end.max(1).min(trace.ticks.len())];
    // Strictly above the bound (the relative 1e-9 only absorbs round-off).
    let tol = 1.0 + 1e-9;
    let mut v = Violations::default();
    let (mut emax, mut vmax, mut vimax, mut umax, mut fmax, mut fsum) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0);
    for r in ticks {
        emax = emax.max(r.contour_error.abs());
        let va = r.vel_avg[0].abs().max(r.vel_avg[1].abs());
        vmax = vmax.max(va);
        vimax = vimax.max(r.vel[0].abs().max(r.vel[1].abs()));
        let u = r.drive.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        umax = umax.max(u);
        let f = feed(r);
        fmax = fmax.max(f);
        fsum += f;
        v.contour += (r.contour_error.abs() > mpc.contour_bound * tol) as usize;
        v.velocity += (va > mpc.velocity_bound * tol) as usize;
        v.drive += r.saturated as usize;
    }
    Summary {
        cycle_time_s: trace.cycle_time_s,
        max_contour_error: emax,
        contour_bound: mpc.contour_bound,
        max_axis_velocity: vmax,
        max_axis_velocity_instantaneous: vimax,
        velocity_bound: mpc.velocity_bound,
        max_drive: umax,
        drive_bound,
        violations: v,
        qp: qp_summary(ticks),
        step_ns: quantiles(ticks.iter().map(|r| r.step_ns as f64).collect()),
        feed_max: fmax,
        feed_mean: fsum / ticks.len().max(1) as f64,
    }
}

/// Path speed of the true position, length unit / s.
pub fn feed(r: &TickRecord) -> f64 {
    (r.vel[0] * r.vel[0] + r.vel[1] * r.vel[1]).sqrt()
}

/// The QP figures of the ticks that solved one.
fn qp_summary(ticks: &[TickRecord]) -> QpSummary {
    let solved: Vec<&TickRecord> = ticks.iter().filter(|r| r.qp_status != 0).collect();
    let mut it: Vec<f64> = solved.iter().map(|r| r.qp_iterations as f64).collect();
    it.sort_by(f64::total_cmp);
    let mut ns: Vec<f64> = solved.iter().map(|r| r.qp_ns as f64).collect();
    ns.sort_by(f64::total_cmp);
    let mut status = BTreeMap::new();
    for r in &solved {
        let name = controller::qp::Status::from_code(r.qp_status).map_or("other", |s| s.name());
        *status.entry(name.to_string()).or_insert(0) += 1;
    }
    QpSummary {
        iterations_median: quantile(&it, 0.5).unwrap_or(f64::NAN),
        iterations_max: solved.iter().map(|r| r.qp_iterations).max().unwrap_or(0),
        solve_ns_median: quantile(&ns, 0.5).unwrap_or(f64::NAN),
        solve_ns_max: solved.iter().map(|r| r.qp_ns).max().unwrap_or(0),
        failures: ticks.iter().filter(|r| r.fallback).count(),
        status,
    }
}
