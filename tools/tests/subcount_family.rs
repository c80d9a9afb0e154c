//! The generated stages of `tools experiment subcount --family` as a
//! property test (issue 16): on a few stages of one seed, two speeds, a
//! short run each, every estimate is finite and none is worse than the
//! quantized count beyond a stated margin; a divergence is contained.

use tools::experiment::subcount::robustness::run_family;

/// Stages, seed: a 1-, 2- and 3-axis stage among them (checked below).
const STAGES: usize = 4;
const SEED: u64 = 16;

/// Containment margins, ratio of RMS error to the quantized count's.
/// Position: the model-based estimators stay inside the measured band
/// (coarse observer, fallback), so at most the count's own error; the
/// curve fits extrapolate between edges and may overshoot a reversal by a
/// fraction of a count. Velocity: what the PID's D term would see, never
/// worse than differencing the count.
const POS_MARGIN: f64 = 1.0;
const CURVE_FIT_POS_MARGIN: f64 = 1.5;
const VEL_MARGIN: f64 = 1.0;

#[test]
fn generated_stages_contain_every_estimator() {
    let pb = indicatif::ProgressBar::hidden();
    let rep = run_family(SEED, STAGES, true, &pb).unwrap();
    let f = &rep.family;
    assert_eq!(f.stage_list.len(), STAGES);
    let mut axes: Vec<usize> = f.stage_list.iter().map(|s| s.axes).collect();
    axes.sort();
    axes.dedup();
    assert_eq!(axes, vec![1, 2, 3], "{:?}", f.stage_list);
    assert!(f.skipped.is_empty(), "{:?}", f.skipped);
    assert_eq!(f.cases, STAGES * 2);
    for (name, r) in &f.estimators {
        let pos_margin = if name.starts_with("curve_fit") {
            CURVE_FIT_POS_MARGIN
        } else {
            POS_MARGIN
        };
        assert!(
            r.pos_ratio_worst.is_finite() && r.pos_ratio_worst <= pos_margin,
            "{name}: {r:?}"
        );
        assert!(r.pos_ratio_median.is_finite() && r.vel_ratio_median.is_finite());
        if name != "quantized" && name != "kalman" && !name.starts_with("curve_fit") {
            assert!(r.vel_ratio_worst <= VEL_MARGIN, "{name}: {r:?}");
        }
    }
    let v = serde_json::to_value(&rep).unwrap();
    for key in [
        "pos_ratio_worst",
        "pos_ratio_median",
        "vel_ratio_worst",
        "vel_ratio_median",
        "best_share",
        "divergences",
        "fallbacks",
    ] {
        assert!(
            v["family"]["estimators"]["continuity_pos_vel"][key].is_number(),
            "{key}"
        );
    }
}
