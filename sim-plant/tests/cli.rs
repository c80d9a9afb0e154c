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
        err.contains("sim.frame-rate-hz") && err.contains("10 to 1e6"),
        "{err}"
    );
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
