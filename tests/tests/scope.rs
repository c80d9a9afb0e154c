//! `tools scope --snapshot` against a real lockstep launch in its own
//! domain: the scope (its own process, started first) waits for the run,
//! attaches mid-run, summarises the samples it took, and the controller's
//! loop stays allocation-free with it attached.

use std::process::Stdio;

use motion_tests::{TestDomain, launch, tools_command};

#[test]
fn a_scope_snapshot_of_a_running_launch_summarises_it_and_the_loop_does_not_allocate() {
    let d = TestDomain::new("scope");
    let json = std::env::temp_dir().join(format!("motion-scope-{}.json", std::process::id()));
    let json_s = json.display().to_string();
    let n = 500;
    let scope = tools_command(&[
        "scope",
        "--domain",
        d.name(),
        "--snapshot",
        &n.to_string(),
        "--json",
        &json_s,
        "--timeout",
        "300",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let started = std::time::Instant::now();
    let l = launch(&d, "lockstep", 6.0, &[]);
    let out = scope.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!(
        "launch and scope: {:.1} s wall\n{text}",
        started.elapsed().as_secs_f64()
    );
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    assert_eq!(l.report["ticks"], 6000);
    assert_eq!(
        l.report["loop_allocations"], 0,
        "the loop allocated with a scope attached"
    );
    assert_eq!(l.report["controller"]["telemetry"]["dropped"], 0);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_file(&json);
    assert_eq!(s["domain"], d.name());
    assert_eq!(s["samples"], n);
    let (first, last) = (
        s["first_tick"].as_u64().unwrap(),
        s["last_tick"].as_u64().unwrap(),
    );
    assert!(last > first && last <= 6000, "{first}..{last}");
    assert_eq!(s["counts"]["loop_allocations"], 0);
    assert_eq!(s["counts"]["frames_lost"], 0);
    assert!(s["counts"]["telemetry_received"].as_u64().unwrap() >= n);
    assert!(
        s["state"].as_str().unwrap().starts_with("running"),
        "{}",
        s["state"]
    );
    assert_eq!(s["input_limits_known"], true);
    let sig = |name: &str| {
        s["signals"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["name"] == name)
            .unwrap_or_else(|| panic!("no {name} in {}", s["signals"]))
            .clone()
    };
    // The contour MPC runs: its QP iterates, its error stays in the bound,
    // its commands within the drive limits.
    assert!(sig("qp_iterations")["max"].as_f64().unwrap() > 0.0);
    let ce = sig("contour_error");
    assert_eq!(ce["limit"], 1e-8);
    let worst = ce["max"]
        .as_f64()
        .unwrap()
        .max(-ce["min"].as_f64().unwrap());
    assert!(worst > 0.0 && worst < 1e-8, "{ce}");
    let c0 = sig("command_0");
    let lim = c0["limit"].as_f64().unwrap();
    assert!(c0["max"].as_f64().unwrap() <= lim && c0["min"].as_f64().unwrap() >= -lim);
    for k in ["min", "max", "mean", "last"] {
        assert!(sig("tracking_error_1")[k].is_number(), "{k}");
    }
    assert!(
        text.contains("state: running") && text.contains("tracking_error_0"),
        "{text}"
    );
}

#[test]
fn a_scope_snapshot_without_a_run_says_so() {
    let d = TestDomain::new("scope-none");
    let out = tools_command(&[
        "scope",
        "--domain",
        d.name(),
        "--snapshot",
        "5",
        "--timeout",
        "0.5",
    ])
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no telemetry") && err.contains(d.name()),
        "{err}"
    );
}
