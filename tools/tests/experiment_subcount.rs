//! The chapter 2 experiment in its short form (two speeds), as CI runs it:
//! the continuity-constrained estimate beats the quantized count in position
//! RMS at both speeds, table 2.3's order 3 is flagged diverged, and the JSON
//! and plots are written with their stable keys.

use tools::experiment::common::OutputArgs;
use tools::experiment::subcount::{SubcountArgs, run};

#[test]
fn short_subcount_experiment_meets_the_ci_checks_and_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("subcount-test-{}", std::process::id()));
    let json = dir.join("subcount.json");
    let plots = dir.join("plots");
    let args = SubcountArgs {
        quiet: true,
        output: OutputArgs {
            json: Some(json.clone()),
            plots: Some(plots.clone()),
            quick: true,
        },
        ..Default::default()
    };
    let rep = run(&args).unwrap();
    assert_eq!(rep.speeds_um_per_ms, vec![2.0, 32.0]);
    let cpv = &rep.estimators["continuity_pos_vel"];
    let q = &rep.estimators["quantized"];
    for s in 0..2 {
        assert!(
            cpv.pos_rms[s] < q.pos_rms[s],
            "speed {}: continuity_pos_vel {} um >= quantized {} um",
            rep.speeds_um_per_ms[s],
            cpv.pos_rms[s],
            q.pos_rms[s]
        );
    }
    let o3 = rep.continuity_order.iter().find(|r| r.order == 3).unwrap();
    assert!(o3.diverged, "order 3 not flagged: {o3:?}");
    assert!(o3.pos_rms_counts.is_finite());
    // Order 1 stays bounded even with R = 0 (order 2 does not on this
    // stage: see docs/experiments/subcount.md).
    let o1 = &rep.continuity_order[0];
    assert!(o1.order == 1 && !o1.diverged, "{o1:?}");
    // With eq. 2.8's covariance R no order diverges.
    let cov = rep
        .continuity_order_variants
        .iter()
        .find(|v| v.r == "covariance" && v.plant == rep.continuity_order_variants[0].plant)
        .unwrap();
    assert!(cov.rows.iter().all(|r| !r.diverged), "{cov:?}");

    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["speeds_um_per_ms"].as_array().unwrap().len(), 2);
    for name in [
        "quantized",
        "kalman",
        "curve_fit_r1",
        "curve_fit_r3",
        "event_based",
        "continuity_pos",
        "continuity_pos_vel",
        "continuity_pos_vel_r3",
    ] {
        for key in ["pos_rms", "pos_corr", "vel_rms", "vel_corr"] {
            assert_eq!(
                v["estimators"][name][key].as_array().map(Vec::len),
                Some(2),
                "{name}.{key}"
            );
        }
    }
    for key in ["quantized_rms", "estimated_rms", "unit"] {
        assert!(!v["closed_loop"][key].is_null(), "closed_loop.{key}");
    }
    assert_eq!(v["continuity_order"].as_array().unwrap().len(), 3);
    assert!(v["continuity_order"][2]["diverged"].as_bool().unwrap());
    assert!(
        v["quantization_sweep"]["resolution_um"]
            .as_array()
            .is_some()
    );
    for stem in [
        "fig2_11_position_vs_speed",
        "fig2_12_velocity_vs_speed",
        "fig2_8_9_time_domain",
        "fig2_13_14_closed_loop",
        "fig2_15_16_quantization",
    ] {
        for ext in ["png", "svg"] {
            let f = plots.join(format!("{stem}.{ext}"));
            assert!(
                std::fs::metadata(&f)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                f.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
