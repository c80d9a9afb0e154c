//! The `sim-plant` binary: bad files and flags are named; SIGTERM stops it
//! cleanly with its counters on stdout.

use std::process::{Command, Stdio};

fn plant() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim-plant"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c
}

#[test]
fn bad_files_and_flags_are_named() {
    let p = std::env::temp_dir().join(format!("sim-plant-cli-{}.toml", std::process::id()));
    let maps = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/maps.toml"))
        .unwrap();
    std::fs::write(
        &p,
        maps.replace("frame-rate-hz = 10000.0", "frame-rate-hz = 5.0"),
    )
    .unwrap();
    let out = plant()
        .args(["--plant", p.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("sim.frame-rate-hz") && err.contains("10 to 1e5"),
        "{err}"
    );
    // A 1e8 rad/s mode: steps of 4 ns, about 1 s of CPU per simulated
    // millisecond. Refused in real time (lockstep keeps no clock).
    std::fs::write(
        &p,
        r#"
        name = "too-fast"
        [model]
        a = [[0.0, 1.0], [-1.0e16, -2.0e7]]
        b = [[0.0], [1.0e16]]
        c = [[1.0, 0.0]]
        [[input]]
        name = "u"
        limit = 1.0
        [[output]]
        name = "x"
        resolution = 1e-6
        "#,
    )
    .unwrap();
    let out = plant()
        .args([
            "--plant",
            p.to_str().unwrap(),
            "--mode",
            "realtime",
            "--no-rt",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cannot keep real time") && err.contains("--mode lockstep"),
        "{err}"
    );
    let _ = std::fs::remove_file(&p);
    let out = plant()
        .args(["--plant", "config/maps.toml", "--cpu", "first"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(err.contains("--cpu") && err.contains("none"), "{err}");
    let out = plant()
        .args(["--plant", "config/maps.toml", "--priority", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn sigterm_stops_it_with_its_counters() {
    let domain = format!("plant-cli-{}", std::process::id());
    let child = plant()
        .args([
            "--plant",
            "config/maps.toml",
            "--mode",
            "lockstep",
            "--domain",
            &domain,
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(
        line.contains("\"process\":\"sim-plant\"") && line.contains("\"frames\":0"),
        "{line}"
    );
    shared_msgs::ipc::remove_domain_files(&shared_msgs::Domain::new(&domain).unwrap()).unwrap();
}

#[test]
fn bad_fault_specs_are_usage_errors_that_name_the_problem() {
    let run = |spec: &str| {
        let out = plant()
            .args(["--plant", "config/maps.toml", "--fault", spec])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{spec}");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let err = run("explode@1");
    assert!(
        err.contains("unknown kind \"explode\"")
            && err.contains("allowed: drop=N, duplicate, reorder, seq-jump=K")
            && err.contains("plant-fault"),
        "{err}"
    );
    let err = run("drop");
    assert!(
        err.contains("`drop` needs a value") && err.contains(">= 1"),
        "{err}"
    );
    let err = run("seq-jump=lots");
    assert!(
        err.contains("value \"lots\" of `seq-jump`") && err.contains("integer"),
        "{err}"
    );
    let err = run("stall=0.5@-1");
    assert!(
        err.contains("time \"-1\" after `@`") && err.contains(">= 0"),
        "{err}"
    );
    let err = run("die=now");
    assert!(err.contains("`die` takes no value"), "{err}");
}

#[test]
fn help_lists_the_fault_kinds() {
    let out = plant().arg("--help").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let help = String::from_utf8_lossy(&out.stdout);
    for kind in sim_plant::faults::FaultKind::ALL {
        assert!(
            help.contains(kind.usage()) && help.contains(kind.help()),
            "{kind} missing from --help:\n{help}"
        );
    }
    assert!(help.contains("--fault <SPEC>"), "{help}");
}

#[test]
fn a_closed_stdout_is_no_panic() {
    let domain = format!("plant-cli-epipe-{}", std::process::id());
    let mut child = plant()
        .args([
            "--plant",
            "config/maps.toml",
            "--mode",
            "lockstep",
            "--domain",
            &domain,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the report is written.
    drop(child.stdout.take());
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("cannot write the report to stdout")
            && err.contains("\"process\":\"sim-plant\""),
        "{err}"
    );
    shared_msgs::ipc::remove_domain_files(&shared_msgs::Domain::new(&domain).unwrap()).unwrap();
}
