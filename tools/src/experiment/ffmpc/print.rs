//! The tables of `tools experiment ffmpc` on stdout: each case's error and
//! limits (figures 3.8-3.13), the section 3.2 convergence check, the
//! baseline variants, the per-solve times and the targets.

use controller::mpc::fts::{FtsConfig, Quantity};

use super::report::{BaselineVariant, FfmpcReport, NdRun, SolveStats, SolverTimes};
use super::run::Case;

/// The run's set-up: `samples` of the profile under `cfg`.
pub fn header(cfg: &FtsConfig, samples: usize) {
    println!(
        "FF-MPC experiment: {} samples at {:.0} Hz, horizon {}, look-ahead {}, on sim-plant in lockstep",
        samples,
        1.0 / cfg.dt,
        cfg.ffmpc.horizon,
        cfg.ffmpc.look_ahead
    );
}

/// Feedback only against FF-MPC: error and every limit.
pub fn case(title: &str, c: &Case) {
    println!("\n{title}");
    println!(
        "  tool-tip error 2-norm: feedback only {:.4e} m, FF-MPC {:.4e} m, ratio {:.2} %",
        c.fb.error_2norm(),
        c.ff.error_2norm(),
        100.0 * c.ratio()
    );
    println!(
        "  tool-tip error max:    feedback only {:.4e} m, FF-MPC {:.4e} m",
        c.fb.error_max(),
        c.ff.error_max()
    );
    println!(
        "  {:<28} {:>11} | {:>6} {:>11} {:>11} | {:>6} {:>11} {:>11}",
        "limit", "value", "fb n", "fb peak", "fb excess", "ff n", "ff peak", "ff excess"
    );
    for (a, b) in c.fb_checks.iter().zip(&c.ff_checks) {
        println!(
            "  {:<28} {:>11.4e} | {:>6} {:>11.4e} {:>11.4e} | {:>6} {:>11.4e} {:>11.4e}",
            format!("{}.{}", a.stage, a.quantity.key()),
            a.limit,
            a.count,
            a.peak,
            a.worst_excess,
            b.count,
            b.peak,
            b.worst_excess
        );
    }
    println!(
        "  FF-MPC QPs not converged within the cap: {} of {}",
        c.ff.unsolved(),
        c.ff.qp.len()
    );
}

/// Section 3.2: one line per look-ahead.
pub fn convergence(sweep: &[NdRun]) {
    println!("\nconvergence check (section 3.2), piezo loop alone, unconstrained:");
    for r in sweep {
        println!(
            "  n_d = {}: feedforward peak (last quarter) {:.3e} V, error peak {:.3e} m -> {}",
            r.nd,
            r.ff_peak_late,
            r.error_max_late,
            if r.converged { "converges" } else { "DIVERGES" }
        );
    }
}

/// One line per baseline variant.
pub fn baselines(variants: &[BaselineVariant]) {
    println!("\nbaseline variants (dual stage):");
    println!(
        "\n  {:<34} | {:>11} {:>6} {:>6} {:>6} | {:>11} {:>7} {:>6}",
        "baseline variant",
        "fb 2-norm",
        "stroke",
        "accel",
        "drive",
        "ff 2-norm",
        "ratio",
        "ff viol"
    );
    for v in variants {
        let fb = &v.feedback_only;
        println!(
            "  {:<34} | {:>11.4e} {:>6} {:>6} {:>6} | {:>11.4e} {:>6.2}% {:>6}",
            v.variant,
            fb.error_2norm,
            fb.count(Quantity::Stroke),
            fb.count(Quantity::Acceleration),
            fb.count(Quantity::Drive),
            v.ffmpc.error_2norm,
            100.0 * v.ratio_error_2norm,
            v.ffmpc.total_count()
        );
    }
}

/// Per-solve times of the three solvers on the same QPs.
pub fn solvers(s: &SolverTimes) {
    println!(
        "\nper-solve time, dual-stage QPs ({} x {}), same QPs, interleaved, tolerance {:.0e}:",
        s.qp_size[0], s.qp_size[1], s.tolerance
    );
    println!(
        "  {:<27} {:>10} {:>10} {:>10} {:>7} {:>7} {:>7}",
        "solver", "median ns", "p99 ns", "max ns", "it mean", "it max", "failed"
    );
    for (name, v) in [
        ("ipm (shifted warm)", &s.ours),
        ("ipm (unshifted warm)", &s.ours_unshifted),
        ("ipm (cold)", &s.ours_cold),
        ("active set (warm)", &s.active_set),
        ("active set (cold)", &s.active_set_cold),
        ("clarabel", &s.clarabel),
    ] {
        match v {
            Some(v) => println!(
                "  {:<27} {:>10} {:>10} {:>10} {:>7.2} {:>7} {:>7}",
                name, v.median, v.p99, v.max, v.iterations_mean, v.iterations_max, v.failed
            ),
            None => println!("  {name:<27} no solves"),
        }
    }
    let mean = |v: &Option<SolveStats>| v.map_or(f64::NAN, |v| v.iterations_mean);
    let median = |v: &Option<SolveStats>| v.map_or(f64::NAN, |v| v.median as f64);
    println!(
        "  warm / cold iterations: ipm {:.2}, active set {:.2} (working-set changes); \
         active set (warm) median {:.2}x the interior point's (shifted warm)",
        mean(&s.ours) / mean(&s.ours_cold),
        mean(&s.active_set) / mean(&s.active_set_cold),
        median(&s.active_set) / median(&s.ours)
    );
    let max = |v: &Option<SolveStats>| v.map_or(f64::NAN, |v| v.max as f64);
    println!(
        "  median speed-up of the configured method ({}) over Clarabel {:.1}x (max {:.1}x); \
         largest |z_ipm - z_clarabel| {:.2e}, of the applied u3(t), u4(t) {:.2e} V",
        s.method,
        s.speedup_median,
        max(&s.clarabel) / max(s.configured()),
        s.agreement.max_disagreement,
        s.agreement.max_disagreement_applied
    );
}

/// The chapter 3 claims on the dual stage.
pub fn targets(rep: &FfmpcReport) {
    let met = |b: bool| if b { "met" } else { "NOT met" };
    let dual = &rep.dual_stage;
    let ratio = dual.ratio_error_2norm;
    let fb_breaks = |q| dual.feedback_only.count(q) > 0;
    let (stroke, accel) = (
        fb_breaks(Quantity::Stroke),
        fb_breaks(Quantity::Acceleration),
    );
    let speedup = rep.solve_ns.speedup_median;
    println!("\ntargets:");
    println!(
        "  FF-MPC error 2-norm <= 5 % of feedback only: {:.2} % -> {}",
        100.0 * ratio,
        met(ratio <= 0.05)
    );
    println!(
        "  FF-MPC zero violations: {}",
        met(dual.ffmpc.total_count() == 0)
    );
    println!(
        "  feedback only violates stroke and acceleration: stroke {stroke}, acceleration {accel} -> {}",
        met(stroke && accel)
    );
    println!(
        "  our solver >= 20x faster than Clarabel (median per solve): {speedup:.1}x -> {}",
        met(speedup >= 20.0)
    );
}
