//! The chapter 3 experiment in its short form (40 ms profile), as CI runs
//! it: the daemon's tick on the sim-plant library in lockstep. The FF-MPC
//! meets every limit and beats feedback only, feedback only breaks the
//! piezo stroke, a tick allocates nothing, and the JSON has its stable keys.

use std::path::{Path, PathBuf};

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::config::ControllerConfig;
use controller::factory::fts_config;
use controller::mpc::fts::{ProfileSource, Quantity};
use shared_msgs::plant::PlantDescription;
use tools::experiment::common::{ConfigArgs, OutputArgs};
use tools::experiment::ffmpc::sim::{self, Lockstep, Variant, configure};
use tools::experiment::ffmpc::{Args, case, check_limits, run};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn short_preset() -> (ControllerConfig, PlantDescription) {
    let mut c = ControllerConfig::from_file(&root().join("config/controller-fts.toml")).unwrap();
    c.governor.fts.profile = ProfileSource::Short;
    let p = PlantDescription::from_file(&root().join("config/fts.toml")).unwrap();
    (c, p)
}

#[test]
fn short_profile_ffmpc_meets_every_limit_and_beats_feedback_only() {
    let (c, p) = short_preset();
    let cs = case(&c, &p, &[0, 1], 400).unwrap();
    assert_eq!(cs.ff.unsolved(), 0, "every QP solved within the cap");
    assert!(cs.ff.qp.iter().all(|q| q.0 == 1));
    for ch in &cs.ff_checks {
        assert_eq!(
            ch.count, 0,
            "FF-MPC {} {:?}: peak {} limit {}",
            ch.stage, ch.quantity, ch.peak, ch.limit
        );
    }
    let broken = |q| cs.fb_checks.iter().any(|c| c.quantity == q && c.count > 0);
    assert!(broken(Quantity::Stroke), "feedback only breaks the stroke");
    assert!(
        cs.ratio() < 0.05,
        "FF-MPC {} vs feedback only {}",
        cs.ff.error_2norm(),
        cs.fb.error_2norm()
    );
    // Feedback only is the same loop without the feedforward.
    assert!(cs.fb.qp.iter().all(|q| q.0 == 0));
    assert!(cs.fb.ff.iter().flatten().all(|v| *v == 0.0));
}

#[test]
fn single_stage_runs_with_the_piezo_at_rest() {
    let (c, p) = short_preset();
    let cfg = configure(&c, Variant::FeedbackOnly, &[0]);
    assert_eq!(cfg.feedback.axis[1].ki, 0.0);
    let tr = sim::run(&cfg, &p, 100, None, None).unwrap();
    assert_eq!(tr.y.len(), 1);
    let fts = fts_config(&cfg, &p).unwrap();
    let checks = check_limits(&fts, &tr);
    assert_eq!(checks.len(), 3, "motor: acceleration, velocity, drive");
    assert!(tr.error_2norm() > 0.0 && tr.error_2norm().is_finite());
}

#[test]
fn a_lockstep_tick_with_the_ffmpc_allocates_nothing() {
    let (c, p) = short_preset();
    let mut ls = Lockstep::new(&c, &p, None).unwrap();
    for _ in 0..20 {
        ls.controller_tick();
    }
    let (n, _) = count_allocations(|| {
        for _ in 0..200 {
            ls.controller_tick();
        }
    });
    assert_eq!(n, 0);
    assert_eq!(ls.telemetry().qp_status, 1);
    assert_eq!(ls.core().counters.frames_invalid, 0);
}

#[test]
fn short_experiment_writes_its_json_with_the_stable_keys() {
    let dir = std::env::temp_dir().join(format!("ffmpc-test-{}", std::process::id()));
    let json = dir.join("ffmpc.json");
    let args = Args {
        profile: None,
        inputs: ConfigArgs {
            controller: Some(root().join("config/controller-fts.toml")),
            plant: Some(root().join("config/fts.toml")),
        },
        output: OutputArgs {
            json: Some(json.clone()),
            plots: None,
            quick: true,
        },
    };
    run(&args).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in ["feedback_only", "ffmpc"] {
        assert!(v[key]["error_2norm"].as_f64().unwrap() > 0.0, "{key}");
        assert!(v[key]["error_max"].as_f64().is_some(), "{key}");
        let stroke = &v[key]["violations"]["piezo.stroke"];
        assert!(stroke["count"].is_u64() && stroke["worst_excess"].is_f64());
    }
    assert!(v["ratio_error_2norm"].as_f64().unwrap() < 0.05);
    let sweep = v["nd_sweep"].as_array().unwrap();
    assert_eq!(sweep.len(), 5);
    assert_eq!(sweep[1]["converged"], false);
    assert_eq!(sweep[2]["converged"], true);
    for solver in [
        "ours",
        "ours_unshifted",
        "ours_cold",
        "active_set",
        "active_set_cold",
        "clarabel",
    ] {
        let s = &v["solve_ns"][solver];
        assert!(
            s["median"].as_u64().unwrap() > 0 && s["max"].is_u64(),
            "{solver}"
        );
        assert_eq!(s["failed"], 0, "{solver}");
    }
    // The receding horizon: the shifted working set needs at most a third
    // of the cold solves' working-set changes.
    let changes = |k: &str| v["solve_ns"][k]["iterations_mean"].as_f64().unwrap();
    assert!(
        3.0 * changes("active_set") <= changes("active_set_cold"),
        "warm {} vs cold {}",
        changes("active_set"),
        changes("active_set_cold")
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A profile from a file drives both the reference and the FF-MPC's
/// preview: the short piston profile written as samples (one value per
/// line, shortest round-trip digits) gives the same run as the built-in.
#[test]
fn a_profile_file_runs_the_same_as_the_built_in_profile() {
    let (c, p) = short_preset();
    let dt = 1.0 / c.loop_.rate_hz;
    let samples = controller::mpc::fts::profile::PistonProfile::short().sample(dt);
    let file = std::env::temp_dir().join(format!("ffmpc-profile-{}.txt", std::process::id()));
    let text: String = samples.iter().map(|v| format!("{v:e}\n")).collect();
    std::fs::write(&file, text).unwrap();
    let mut from_file = c.clone();
    from_file.governor.fts.profile = ProfileSource::File(file.clone());
    let a = sim::run(&c, &p, 300, None, None).unwrap();
    let b = sim::run(&from_file, &p, 300, None, None).unwrap();
    std::fs::remove_file(&file).ok();
    assert_eq!(a.r, b.r, "the reference");
    assert!(b.ff.iter().flatten().any(|v| *v != 0.0), "FF-MPC is on");
    assert_eq!(a.ff, b.ff, "the feedforward (the FF-MPC's preview)");
    assert_eq!(a.error, b.error);
}
