//! The tables of `tools experiment subcount` on stdout: the speed sweep's
//! metrics and ratios (figures 2.11-2.12), table 2.3, the closed loop
//! (figures 2.13-2.14), the quantization sweep (figures 2.15-2.16) and the
//! targets.

use super::metrics::Metric;
use super::report::SubcountReport;
use super::{BASELINES, ORDER_SPEED_UM_PER_MS};

/// Print the tables and the targets.
pub fn print_summary(rep: &SubcountReport) {
    header(rep);
    metrics(rep);
    ratios(rep);
    continuity_order(rep);
    closed_loop(rep);
    quantization(rep);
    targets(rep);
}

fn header(rep: &SubcountReport) {
    let st = &rep.stage;
    let stage = if st.identical_model {
        " (= the model)"
    } else {
        " (differs from the model)"
    };
    let form = if rep.short { ", short form" } else { "" };
    println!(
        "subcount: model {} (resolution {:?} m), stage {}{stage}, input disturbance {} (correlation {} s), seed {}{form}",
        rep.plant,
        rep.resolution_m,
        st.name,
        st.input_disturbance,
        st.input_disturbance_correlation_s,
        rep.seed,
    );
}

fn metrics(rep: &SubcountReport) {
    let tables: [(&str, Metric); 4] = [
        ("position RMS error [um] (eq. 2.10)", |m| &m.pos_rms),
        ("velocity RMS error [um/ms] (eq. 2.12)", |m| &m.vel_rms),
        ("position correlation (eq. 2.11)", |m| &m.pos_corr),
        ("velocity correlation (eq. 2.13)", |m| &m.vel_corr),
    ];
    for (title, get) in tables {
        println!("\n{title}");
        rows(
            rep,
            rep.estimators
                .iter()
                .map(|(name, m)| (name.as_str(), get(m))),
        );
    }
}

fn ratios(rep: &SubcountReport) {
    for base in BASELINES {
        let b = base.name();
        for (label, pos) in [("position", true), ("velocity", false)] {
            println!("\n{label} RMS ratio to {b}");
            rows(
                rep,
                rep.ratios
                    .iter()
                    .filter(|(name, _)| name.as_str() != b)
                    .map(|(name, r)| {
                        let r = &r[b];
                        (name.as_str(), if pos { &r.pos } else { &r.vel })
                    }),
            );
        }
    }
}

fn continuity_order(rep: &SubcountReport) {
    println!(
        "\ncontinuity order (table 2.3) at {ORDER_SPEED_UM_PER_MS} um/ms, RMS in counts; \
         R zero: every row exact (eq. 2.7 as printed), R covariance: eq. 2.8 as the presets use it"
    );
    for v in &rep.continuity_order_variants {
        println!(
            "  {} plant, {} estimator states ({} disturbance states per input), R {}",
            v.plant, v.states, v.disturbance_order, v.r
        );
        for r in &v.rows {
            println!(
                "    order {}: RMS {:.4} counts, diverged: {} ({} restarts, {} singular)",
                r.order, r.pos_rms_counts, r.diverged, r.divergences, r.singular
            );
        }
    }
}

fn closed_loop(rep: &SubcountReport) {
    let c = &rep.closed_loop;
    println!(
        "\nclosed loop at {} um/ms: quantized feedback {:.3} {}, continuity_pos_vel feedback {:.3} {}, ratio {:.3} (dissertation 2.904 / 1.484 um, 0.51); 5 nm encoder feedback {:.3} {}",
        c.speed_um_per_ms,
        c.quantized_rms,
        c.unit,
        c.estimated_rms,
        c.unit,
        c.ratio,
        c.fine_rms,
        c.unit
    );
}

fn quantization(rep: &SubcountReport) {
    let q = &rep.quantization_sweep;
    println!("\nquantization sweep at {} um/ms", q.speed_um_per_ms);
    println!("  resolution [um]  tracking q / est [um]  velocity err q / est [um/ms]");
    for i in 0..q.resolution_um.len() {
        println!(
            "  {:>15} {:>10.3} {:>10.3} {:>14.3} {:>10.3}",
            q.resolution_um[i],
            q.quantized_rms[i],
            q.estimated_rms[i],
            q.quantized_vel_rms[i],
            q.estimated_vel_rms[i]
        );
    }
}

fn targets(rep: &SubcountReport) {
    let t = &rep.targets;
    let ok = |b: bool| if b { "PASS" } else { "FAIL" };
    println!("\ntargets");
    println!(
        "  {} position RMS continuity_pos_vel <= 50% of quantized at every speed (ratios {:?})",
        ok(t.pos_ratio_ok),
        t.pos_ratio
            .iter()
            .map(|r| (r * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    println!(
        "  {} velocity RMS below every baseline (quantized, kalman, curve_fit_r1, curve_fit_r3, event_based) at every speed",
        ok(t.vel_below_baselines)
    );
    println!(
        "  {} velocity RMS below quantized, kalman, curve_fit_r1, curve_fit_r3 at every speed",
        ok(t.vel_below_fixed_rate_and_curve_fit)
    );
    println!(
        "  {} position RMS below curve_fit_r3 at >= 16 um/ms",
        ok(t.beats_curve_fit_r3_fast)
    );
    println!(
        "  {} closed-loop ratio {:.3} <= 0.55",
        ok(t.closed_loop_ok),
        rep.closed_loop.ratio
    );
}

/// A table with one column per speed and one row per `(name, values)`.
fn rows<'a>(rep: &SubcountReport, rows: impl Iterator<Item = (&'a str, &'a Vec<f64>)>) {
    print!("{:>24}", "speed [um/ms]");
    for s in &rep.speeds_um_per_ms {
        print!("{s:>9}");
    }
    println!();
    for (name, values) in rows {
        print!("{name:>24}");
        for v in values {
            if v.abs() >= 1e4 || (v.abs() < 1e-2 && *v != 0.0) {
                print!("{v:>9.1e}");
            } else {
                print!("{v:>9.4}");
            }
        }
        println!();
    }
}
