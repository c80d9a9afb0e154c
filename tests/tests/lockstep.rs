//! Lockstep launches of the real binaries: exact, allocation-free, lossless,
//! tracking, deterministic.

use motion_tests::{TestDomain, bins, deterministic_columns, launch};

fn assert_clean_lockstep(r: &serde_json::Value, ticks: u64) {
    assert_eq!(r["mode"], "lockstep");
    assert_eq!(r["ticks"], ticks, "exactly duration x rate ticks");
    assert_eq!(r["loop_allocations"], 0, "the loop thread allocated");
    assert_eq!(r["messages"]["lost"], 0);
    assert_eq!(r["messages"]["invalid"], 0);
    assert_eq!(r["messages"]["edges_lost"], 0);
    assert_eq!(r["exit_codes"]["controller"], 0);
    assert_eq!(r["exit_codes"]["sim_plant"], 0);
    assert_eq!(r["sim_plant"]["commands_invalid"], 0);
    assert_eq!(r["controller"]["telemetry"]["dropped"], 0);
}

#[test]
fn two_simulated_seconds_are_exact_allocation_free_lossless_and_track_the_path() {
    let d = TestDomain::new("ls");
    let l = launch(&d, "lockstep", 2.0, &[]);
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    let r = &l.report;
    assert_clean_lockstep(r, 2000);
    // The plant ends exactly 2 s of simulated time on.
    assert_eq!(r["sim_plant"]["t_end_ns"], 2_000_000_000u64);
    // True tracking error of the 0.5 um circle on MAPS (0.31 nm counts,
    // 0.3 nm noise): bounded by a few counts.
    assert_eq!(r["tracking_samples"], 2000);
    for (axis, (rms, max)) in r["tracking_rms"]
        .as_array()
        .unwrap()
        .iter()
        .zip(r["tracking_max"].as_array().unwrap())
        .enumerate()
    {
        let (rms, max) = (rms.as_f64().unwrap(), max.as_f64().unwrap());
        assert!(rms > 0.0 && rms < 3e-9, "axis {axis}: rms {rms} m");
        assert!(max < 10e-9, "axis {axis}: max {max} m");
    }
    eprintln!("{}", l.stderr.lines().last().unwrap_or(""));
}

#[test]
fn two_runs_with_one_seed_give_identical_telemetry_and_another_seed_does_not() {
    let b = bins();
    let dir = std::env::temp_dir().join(format!("motion-det-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |tag: &str, plant: Option<&std::path::Path>| {
        let d = TestDomain::new(tag);
        let csv = dir.join(format!("{tag}.csv"));
        let csv_s = csv.display().to_string();
        let mut extra = vec!["--record", csv_s.as_str()];
        let p;
        if let Some(plant) = plant {
            p = plant.display().to_string();
            extra.extend([
                "--plant",
                p.as_str(),
                "--controller",
                "config/controller-maps.toml",
            ]);
        }
        let l = launch(&d, "lockstep", 1.0, &extra);
        assert_eq!(l.code, Some(0), "{}", l.stderr);
        assert_clean_lockstep(&l.report, 1000);
        let text = std::fs::read_to_string(&csv).unwrap();
        (
            l.report["telemetry_digest"].clone(),
            deterministic_columns(&text),
        )
    };
    let (d1, t1) = run("det-a", None);
    let (d2, t2) = run("det-b", None);
    assert_eq!(t1.len(), 1001, "header and one row per tick");
    assert_eq!(t1, t2, "same seed, same telemetry");
    assert_eq!(d1, d2);
    // The comparison can fail: another noise seed changes the telemetry.
    let maps = std::fs::read_to_string(b.root.join("config/maps.toml")).unwrap();
    assert!(maps.contains("seed = 1"));
    let other = dir.join("maps-seed7.toml");
    std::fs::write(&other, maps.replace("seed = 1", "seed = 7")).unwrap();
    let (d3, t3) = run("det-c", Some(&other));
    assert_ne!(t1, t3);
    assert_ne!(d1, d3);
    let _ = std::fs::remove_dir_all(&dir);
}
