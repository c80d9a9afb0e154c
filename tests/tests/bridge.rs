//! The bridge contract with the real binaries: `tools check-bridge` passes
//! on sim-plant in real time, fails exactly the broken clause when
//! sim-plant breaks the contract on purpose (`--fault`), and `tools launch`
//! runs the controller against a bridge it starts (`--bridge CMD`) or one
//! already running (`--no-plant`) with zero loop allocations.

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use motion_tests::{TestDomain, bins, launch, tools_command};

fn plant(d: &TestDomain, faults: &[&str]) -> Child {
    let mut c = Command::new(&bins().sim_plant);
    c.current_dir(&bins().root)
        .args([
            "--plant",
            "config/maps.toml",
            "--mode",
            "realtime",
            "--no-rt",
        ])
        .args(["--domain", d.name()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    for f in faults {
        c.args(["--fault", f]);
    }
    c.spawn().expect("start sim-plant")
}

fn stop(mut c: Child) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(c.id() as i32, libc::SIGTERM);
    }
    let _ = c.wait();
}

/// The template bridge (`shared-msgs/examples/bridge_template.rs`), which
/// `cargo test` builds with the other targets.
fn template() -> std::path::PathBuf {
    let t = bins()
        .controller
        .parent()
        .unwrap()
        .join("examples")
        .join("bridge_template");
    assert!(
        t.is_file(),
        "the template bridge is not built: {}",
        t.display()
    );
    t
}

fn template_bridge(d: &TestDomain) -> Child {
    Command::new(template())
        .current_dir(&bins().root)
        .args([
            "--plant",
            "config/template-stage.toml",
            "--domain",
            d.name(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the template bridge")
}

/// Clauses whose limits are times: on a shared, pre-empted machine they can
/// fail for the machine's sake, so a run that fails only those (besides
/// the expected clause) is repeated.
const TIMING: [&str; 6] = [
    "frames.jitter",
    "frames.gap",
    "command.echo",
    "watchdog",
    "watchdog.recovery",
    "safe_stop",
];

/// One check of a fresh sim-plant with `faults`: the checker starts first
/// (it waits for the first frame), so plant time 0 is about the start of
/// its observation. Returns the failed clauses, the exit code and the table.
fn check(tag: &str, faults: &[&str]) -> (Vec<String>, Option<i32>, String) {
    check_on(tag, "config/maps.toml", |d| plant(d, faults))
}

fn check_on(
    tag: &str,
    plant_file: &str,
    start: impl FnOnce(&TestDomain) -> Child,
) -> (Vec<String>, Option<i32>, String) {
    let d = TestDomain::new(tag);
    let json = std::env::temp_dir().join(format!("motion-bridge-{}.json", d.name()));
    let checker = tools_command(&[
        "check-bridge",
        "--domain",
        d.name(),
        "--plant",
        plant_file,
        "--duration",
        "1.2",
        "--over-limit",
        "--timeout",
        "60",
        "--json",
        json.to_str().unwrap(),
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let p = start(&d);
    let out = checker.wait_with_output().unwrap();
    stop(p);
    let table =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&json).unwrap_or_else(|e| panic!("no JSON ({e}): {table}")),
    )
    .unwrap();
    let _ = std::fs::remove_file(&json);
    assert_eq!(v["clauses"].as_array().unwrap().len(), 18, "{v}");
    let failed = v["failed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect();
    (failed, out.status.code(), table)
}

/// `faults` must fail `want` (empty: nothing) and nothing else, up to three
/// tries when only timing clauses are extra.
fn expect(tag: &str, faults: &[&str], want: &[&str]) -> String {
    expect_on(faults, want, || check(tag, faults))
}

fn expect_on(
    faults: &[&str],
    want: &[&str],
    run: impl Fn() -> (Vec<String>, Option<i32>, String),
) -> String {
    for attempt in 0..3 {
        let (failed, code, table) = run();
        for w in want {
            assert!(
                failed.iter().any(|f| f == w),
                "{faults:?}: {w} did not fail\n{table}"
            );
        }
        let extra: Vec<&String> = failed
            .iter()
            .filter(|f| !want.contains(&f.as_str()))
            .collect();
        if extra.is_empty() {
            assert_eq!(code, Some(if want.is_empty() { 0 } else { 1 }), "{table}");
            return table;
        }
        assert!(
            extra.iter().all(|f| TIMING.contains(&f.as_str())),
            "{faults:?}: also failed {extra:?}\n{table}"
        );
        eprintln!("attempt {attempt}: timing clauses {extra:?} failed on a busy machine; again");
    }
    panic!("{faults:?}: timing clauses failed three times");
}

#[test]
fn check_bridge_passes_on_sim_plant_in_real_time() {
    let table = expect("cb-pass", &[], &[]);
    eprintln!("{table}");
    assert!(table.contains("the bridge keeps the contract"), "{table}");
}

#[test]
fn each_broken_contract_fails_its_clause_and_only_that_one() {
    for (fault, clause) in [
        ("seq-jump=100@0.6", "frames.sequence"),
        ("time-jump=3@0.6", "frames.clock"),
        ("count-jump=1000@0.6", "edges.count"),
        ("wrong-mode", "frames.mode"),
        ("no-echo", "command.echo"),
        ("no-limits", "limits"),
        ("no-watchdog", "watchdog"),
        ("ignore-safe-stop", "safe_stop"),
    ] {
        let table = expect("cb-fault", &[fault], &[clause]);
        eprintln!("--fault {fault}:\n{table}");
    }
}

#[test]
fn no_bridge_in_the_domain_is_a_clear_error() {
    let d = TestDomain::new("cb-none");
    let out = tools_command(&["check-bridge", "--domain", d.name(), "--timeout", "0.3"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no frame from a bridge") && err.contains(d.name()),
        "{err}"
    );
    let out = tools_command(&["check-bridge", "--amplitude", "2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--amplitude") && err.contains("at most 0.5"),
        "{err}"
    );
}

#[test]
fn launch_runs_the_controller_against_a_started_or_a_running_bridge() {
    // `--bridge CMD`: any program that takes sim-plant's arguments; here
    // sim-plant itself with an argument of its own.
    let d = TestDomain::new("lb-bridge");
    let cmd = format!("{} --no-rt", bins().sim_plant.display());
    let l = launch(&d, "realtime", 2.0, &["--bridge", &cmd]);
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    assert_eq!(l.report["plant_process"], format!("bridge: {cmd}"));
    assert_eq!(l.report["loop_allocations"], 0, "{}", l.report);
    assert!(l.report["ticks"].as_u64().unwrap() > 1000, "{}", l.report);

    // `--no-plant`: a bridge already running, which goes on after the run.
    let d = TestDomain::new("lb-running");
    let l = launch(&d, "realtime", 1.0, &["--no-plant"]);
    assert_ne!(l.code, Some(0));
    assert!(l.stderr.contains("start the bridge first"), "{}", l.stderr);
    let mut p = plant(&d, &[]);
    std::thread::sleep(Duration::from_millis(300));
    let l = launch(&d, "realtime", 2.0, &["--no-plant"]);
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    assert_eq!(l.report["plant_process"], "none (--no-plant)");
    assert_eq!(l.report["loop_allocations"], 0, "{}", l.report);
    assert!(l.report["ticks"].as_u64().unwrap() > 1000, "{}", l.report);
    assert!(p.try_wait().unwrap().is_none(), "the bridge was stopped");
    stop(p);
}

#[test]
fn the_template_bridge_keeps_the_contract_and_runs_the_controller() {
    // The runner library with the template's fake device: the checker
    // passes, and `tools launch --bridge` runs the controller against it.
    let table = expect_on(&[], &[], || {
        check_on("cb-template", "config/template-stage.toml", template_bridge)
    });
    eprintln!("template bridge:\n{table}");
    let d = TestDomain::new("lb-template");
    let t = template().display().to_string();
    let l = launch(
        &d,
        "realtime",
        2.0,
        &["--plant", "config/template-stage.toml", "--bridge", &t],
    );
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    assert_eq!(l.report["loop_allocations"], 0, "{}", l.report);
    assert!(l.report["ticks"].as_u64().unwrap() > 1000, "{}", l.report);
    assert!(
        l.report["sim_plant"]["frames"]
            .as_u64()
            .is_some_and(|f| f > 10_000),
        "the bridge's own report: {}",
        l.report
    );
}
