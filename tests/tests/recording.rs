//! A recording of a real lockstep launch: units in the header, the sidecar
//! beside it, `tools plot` draws it, `experiment contour --telemetry` reads
//! it; and the launch's summary on stdout with its new report keys.

use motion_tests::{TestDomain, launch, tools};

#[test]
fn a_recording_has_units_and_a_sidecar_and_plots_and_the_summary_says_what_ran() {
    let d = TestDomain::new("rec");
    let dir = std::env::temp_dir().join(format!("motion-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("run.csv");
    let csv_s = csv.display().to_string();
    let l = launch(&d, "lockstep", 1.0, &["--record", &csv_s]);
    assert_eq!(l.code, Some(0), "{}", l.stderr);

    // The summary is text for people, the report has the governor's figures.
    assert!(l.stdout.starts_with("launch: lockstep"), "{}", l.stdout);
    assert!(l.stdout.contains("governor contour-mpc") && l.stdout.contains("contour: cycle"));
    assert!(serde_json::from_str::<serde_json::Value>(&l.stdout).is_err());
    let r = &l.report;
    assert_eq!(r["governor"], "contour-mpc");
    assert_eq!(r["contour_bound"], 1e-8);
    assert_eq!(r["interrupted"], false);
    assert!(r["qp_ticks"].as_u64().unwrap() > 900, "{}", r["qp_ticks"]);
    assert_eq!(r["qp_fallbacks"], 0);
    let ce = r["max_contour_error_estimate"].as_f64().unwrap();
    assert!(ce > 0.0 && ce < 1e-8, "{ce}");
    assert!(r["cycle_time_s"].is_null(), "the diamond takes about 4.5 s");

    // Header: units in brackets, the names before them unchanged.
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    for c in [
        "seq",
        "t_ns[ns]",
        "wake_latency_ns[ns]",
        "status[bits]",
        "position_0[m]",
        "velocity_1[m/s]",
        "command_1[V]",
        "qp_status[code]",
        "qp_iterations",
        "contour_error[m]",
    ] {
        assert!(header.contains(&c), "{c} in {header:?}");
    }
    let plain: Vec<&str> = header
        .iter()
        .map(|h| motion_tests::column_name(h))
        .collect();
    assert_eq!(
        plain.join(","),
        controller::daemon::telemetry::csv_header(2)
    );
    assert_eq!(text.lines().count(), 1001);

    // Sidecar.
    let side = dir.join("run.csv.meta.json");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    assert_eq!(m["plant"]["name"], "maps");
    assert!(m["plant"]["text"].as_str().unwrap().contains("length-unit"));
    assert!(
        m["plant"]["path"]
            .as_str()
            .unwrap()
            .ends_with("config/maps.toml")
    );
    assert_eq!(m["plant"]["fnv1a64"].as_str().unwrap().len(), 16);
    assert_eq!(m["controller"]["governor"], "contour-mpc");
    assert_eq!(m["controller"]["contour_bound"], 1e-8);
    assert!(
        m["controller"]["text"]
            .as_str()
            .unwrap()
            .contains("[governor]")
    );
    assert_eq!(
        (m["rate_hz"].as_f64(), m["period_ns"].as_u64()),
        (Some(1000.0), Some(1_000_000))
    );
    assert_eq!(
        (m["mode"].as_str(), m["length_unit"].as_str()),
        (Some("lockstep"), Some("m"))
    );
    let bits = m["status_bits"].as_array().unwrap();
    assert_eq!(bits.len(), shared_msgs::status_bits::ALL.len());
    assert!(bits.iter().any(|b| b["name"] == "FAULT"));
    let faults = m["fault_codes"].as_array().unwrap();
    assert!(
        faults
            .iter()
            .any(|f| f["name"] == "frame_timeout" && f["code"] == 1)
    );
    assert!(
        bits.iter()
            .any(|b| b["name"] == "SAFE_STOP" && b["value"] == 2 && b["bit"] == 1)
    );
    assert_eq!(m["qp_status"]["1"], "solved");
    assert_eq!(m["qp_status"]["2"], "max_iterations");
    assert!(m["versions"]["controller"].is_string());
    assert!(m["start_utc"].as_str().unwrap().ends_with('Z'));
    assert_eq!(m["columns"].as_array().unwrap().len(), header.len());

    // `tools plot` draws it.
    let plots = dir.join("plots");
    let out = tools(&["plot", &csv_s, "--out", plots.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for stem in ["errors", "commands", "xy", "timing"] {
        let png = std::fs::read(plots.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png");
        assert!(png.len() > 10_000, "{stem}.png is {} bytes", png.len());
        let svg = std::fs::read_to_string(plots.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.len() > 1000, "{stem}.svg");
    }
    let commands = std::fs::read_to_string(plots.join("commands.svg")).unwrap();
    assert!(commands.contains("limit") && !commands.contains("no limits known"));
    eprintln!("{}", String::from_utf8_lossy(&out.stderr).trim());

    // The contour experiment reads the recording with units.
    let out = tools(&["experiment", "contour", "--telemetry", &csv_s]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("recorded run: 1000 ticks"), "{stdout}");

    // A file that is not a recording is named with what was expected.
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "x,y\n1,2\n").unwrap();
    let out = tools(&["plot", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("no `t_ns` column"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
