//! The chapter 2 estimator as the daemon's feedback source, end to end: the
//! real binaries in lockstep on the PILM stage with the 5 um encoder
//! (config/pilm-coarse.toml), the controller selecting its estimator by
//! `[estimator] kind` (config/controller-pilm-subcount.toml), the estimate
//! and the estimator status in the telemetry, and the selection changing
//! what the stage does.

use motion_tests::{TestDomain, bins, column_name, launch};

/// A lockstep run of `seconds` with the controller config `controller`;
/// returns the report and the telemetry recording.
fn run(tag: &str, controller: &str, seconds: f64) -> (serde_json::Value, String) {
    let d = TestDomain::new(tag);
    let csv = d.work().join("telemetry.csv");
    let csv_s = csv.display().to_string();
    let l = launch(
        &d,
        "lockstep",
        seconds,
        &[
            "--plant",
            "config/pilm-coarse.toml",
            "--controller",
            controller,
            "--record",
            csv_s.as_str(),
        ],
    );
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    let r = l.report;
    assert_eq!(r["ticks"], (seconds * 1000.0) as u64);
    assert_eq!(r["loop_allocations"], 0, "the loop thread allocated");
    assert_eq!(r["messages"]["lost"], 0);
    assert_eq!(r["messages"]["invalid"], 0);
    assert_eq!(r["messages"]["edges_lost"], 0);
    let text = std::fs::read_to_string(&csv).unwrap();
    (r, text)
}

/// Column `name` of a telemetry CSV as numbers.
fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| column_name(h) == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn the_daemon_runs_the_selected_estimator_and_it_beats_the_count_as_feedback() {
    let est = "config/controller-pilm-subcount.toml";
    let (r, csv) = run("sc-est", est, 2.0);
    assert_eq!(r["controller"]["estimator"], "continuity_pos_vel");
    // The estimate in the telemetry is sub-count: between the 5 um levels
    // of the measured count, within a count of it.
    let res = 5e-6;
    let (meas, pos) = (column(&csv, "measured_0"), column(&csv, "position_0"));
    let off_grid = pos
        .iter()
        .filter(|p| ((*p / res) - (*p / res).round()).abs() > 1e-3)
        .count();
    assert!(
        off_grid > pos.len() / 2,
        "{off_grid} of {} off the count grid",
        pos.len()
    );
    assert!(
        meas.iter()
            .zip(&pos)
            .all(|(m, p)| (p - m).abs() < 2.0 * res)
    );
    // The estimator status is in the telemetry: the coarse observer acts on
    // some ticks (status::COARSE_OBSERVER), nothing diverges.
    let st = column(&csv, "estimator_status");
    let coarse = controller::estimator::status::COARSE_OBSERVER as u64;
    let diverged = controller::estimator::status::DIVERGED as u64;
    assert!(st.iter().any(|s| *s as u64 & coarse != 0));
    assert!(st.iter().all(|s| *s as u64 & diverged == 0));

    // The same controller with `kind = "quantized"`.
    let text = std::fs::read_to_string(bins().root.join(est)).unwrap();
    let line = "kind = \"continuity_pos_vel\"";
    assert!(text.contains(line));
    let dir = motion_tests::WorkDir::new("subcount-q");
    let q = dir.file(
        "controller.toml",
        &text.replace(line, "kind = \"quantized\""),
    );
    let (rq, csv_q) = run("sc-q", &q.display().to_string(), 2.0);
    assert_eq!(rq["controller"]["estimator"], "quantized");
    let pos_q = column(&csv_q, "position_0");
    assert!(
        pos_q
            .iter()
            .all(|p| ((p / res) - (p / res).round()).abs() < 1e-6)
    );
    // Closed on the estimate, the true tracking error is well below the
    // one closed on the count (figures 2.13-2.14), on both encoders.
    for axis in 0..2 {
        let e = r["tracking_rms"][axis].as_f64().unwrap();
        let eq = rq["tracking_rms"][axis].as_f64().unwrap();
        assert!(e < 0.6 * eq, "axis {axis}: estimate {e} m, count {eq} m");
    }
}
