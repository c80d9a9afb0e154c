//! The tables of `tools experiment contour` on stdout, one function per
//! part: the runs with the baseline (figures 4.7-4.10), the `f_max` sweep
//! (figures 4.11-4.12), the horizon sweep (figure 4.13) and Table 4.1.

use super::report::{FmaxRun, HorizonPoint, OfflineRow, OnlineRow, Runs, Summary, Table41Row};

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("unfinished".into(), |t| format!("{t:.3} s"))
}

/// One line of a run's figures.
fn run(name: &str, s: &Summary) {
    println!(
        "{name:18} cycle {:>10}  max contour error {:6.2} nm (bound {:.0})  max axis velocity {:.3} um/s (bound {:.2})  max drive {:.4} V  violations c/v/u {}/{}/{}  QP iterations median {} max {}  solve median {:.1} us max {:.1} us  fallbacks {}",
        fmt_opt(s.cycle_time_s),
        s.max_contour_error * 1e9,
        s.contour_bound * 1e9,
        s.max_axis_velocity * 1e6,
        s.velocity_bound * 1e6,
        s.max_drive,
        s.violations.contour,
        s.violations.velocity,
        s.violations.drive,
        s.qp.iterations_median,
        s.qp.iterations_max,
        s.qp.solve_ns_median * 1e-3,
        s.qp.solve_ns_max as f64 * 1e-3,
        s.qp.failures,
    );
    println!("{:18} solver status {:?}", "", s.qp.status);
}

/// The runs part: the mismatch taken apart (full form), then the headline.
pub fn runs(r: &Runs) {
    if let Some(p) = &r.mismatch_parts {
        run("model error only", &p.model_error_only);
        run("noise only", &p.noise_only);
        run(
            "constant feed, mismatch + noise",
            &p.constant_feed_mismatch_noise,
        );
    }
    let (nom, base) = (&r.nominal, &r.baseline_constant_feed);
    run("nominal", nom);
    run("mismatch + noise", &r.mismatch);
    run("constant feed", &base.summary);
    let cd = &base.contour_and_drive_only;
    println!(
        "constant feed keeping contour, drive and velocity: {:.4} um/s, cycle {}; keeping contour and drive only: {:.4} um/s, cycle {} (axis velocity {:.3} um/s)",
        base.feed * 1e6,
        fmt_opt(base.summary.cycle_time_s),
        cd.feed * 1e6,
        fmt_opt(cd.cycle_time_s),
        cd.max_axis_velocity * 1e6
    );
    if let (Some(a), Some(b)) = (nom.cycle_time_s, base.summary.cycle_time_s) {
        println!(
            "contour MPC cycle {a:.3} s vs constant feed {b:.3} s: {:.1} % shorter",
            100.0 * (1.0 - a / b)
        );
    }
    let step_us = nom.step_ns.scaled(1e-3);
    println!(
        "governor step (build + solve) nominal: p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        step_us.p50, step_us.p99, step_us.p999, step_us.max
    );
}

/// One line per `f_max`.
pub fn fmax(sweep: &[FmaxRun]) {
    for FmaxRun { f_max, summary: s } in sweep {
        println!(
            "f_max {:.3} um/s: cycle {}, max contour error {:.2} nm, max axis velocity {:.3} um/s, violations c/v/u {}/{}/{}",
            f_max * 1e6,
            fmt_opt(s.cycle_time_s),
            s.max_contour_error * 1e9,
            s.max_axis_velocity * 1e6,
            s.violations.contour,
            s.violations.velocity,
            s.violations.drive
        );
    }
}

/// One line per horizon.
pub fn horizon(sweep: &[HorizonPoint]) {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    for h in sweep {
        let (t, v) = (&h.tightening, &h.violations);
        println!(
            "horizon {:.3} s (alpha {}, tightening c/v/u {:.2}/{:.2}/{:.2}): cycle mean {:.3} s, max contour error mean {:.2} nm, violating ticks c/v/u {}/{}/{} over {} runs (mismatch + noise)",
            h.horizon_s,
            h.downsample,
            t.contour,
            t.velocity,
            t.drive,
            mean(&h.cycle_time_s),
            mean(&h.max_contour_error) * 1e9,
            v.contour,
            v.velocity,
            v.drive,
            h.cycle_time_s.len(),
        );
    }
}

/// Table 4.1 against the dissertation's figures.
pub fn table41(rows: &[Table41Row]) {
    println!(
        "Table 4.1 (solves per second on this machine; dissertation: LabVIEW RT, 2.4 GHz dual core)"
    );
    println!(
        "(hz: 1 / median wall-clock solve; cpu hz: 1 / median thread CPU time, without other processes' time slices)"
    );
    println!(
        "{:52} {:>12} {:>12} {:>12} {:>8} {:>8} {:>10} {:>9}",
        "solver", "hz", "cpu hz", "dissertation", "ratio", "cpu", "iterations", "problems"
    );
    for row in rows {
        match row {
            Table41Row::Offline(r) => offline(r),
            Table41Row::Online(r) => online(r),
        }
    }
}

fn offline(r: &OfflineRow) {
    println!(
        "{:52} {:>12.4} {:>12.4} {:>12} {:>8.1} {:>8.1} {:>10} {:>9}",
        r.solver,
        r.hz,
        r.hz_cpu,
        r.dissertation_hz,
        r.ratio,
        r.ratio_cpu,
        r.timing.iterations_median,
        r.timing.problems
    );
}

fn online(r: &OnlineRow) {
    let (solve_us, step_us) = (r.solve_ns.scaled(1e-3), r.step_ns.scaled(1e-3));
    println!(
        "{:52} {:>12.4} {:>12} {:>12} {:>8} {:>8} {:>10} {:>9}   (in the loop: solve p50 {:.0} us, p99.9 {:.0} us; tick compute p99.9 {:.0} us; fallbacks {}; cycle {})",
        "full 50-step horizon, ws + ai, in the 1 kHz loop",
        r.hz,
        "-",
        "-",
        "-",
        "-",
        r.iterations_median,
        r.ticks,
        solve_us.p50,
        solve_us.p999,
        step_us.p999,
        r.fallbacks,
        fmt_opt(r.cycle_time_s)
    );
}
