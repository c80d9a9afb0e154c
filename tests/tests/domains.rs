//! Domains isolate runs: two launches at once do not see each other, a
//! launch refuses a domain in use, and a run leaves no files behind.

use std::process::{Command, Stdio};

use motion_tests::{TestDomain, bins, launch};

#[test]
fn two_launches_in_different_domains_at_once_do_not_interfere() {
    let (a, b) = (TestDomain::new("par-a"), TestDomain::new("par-b"));
    let (la, lb) = std::thread::scope(|s| {
        let ja = s.spawn(|| launch(&a, "lockstep", 2.0, &[]));
        let jb = s.spawn(|| launch(&b, "lockstep", 2.0, &[]));
        (ja.join().unwrap(), jb.join().unwrap())
    });
    for l in [&la, &lb] {
        assert_eq!(l.code, Some(0), "{}", l.stderr);
        let r = &l.report;
        assert_eq!(r["ticks"], 2000);
        assert_eq!(r["messages"]["lost"], 0);
        assert_eq!(r["messages"]["invalid"], 0);
        assert_eq!(r["sim_plant"]["commands_invalid"], 0);
        // Each plant applied exactly its own controller's commands: the
        // start command, 2000 ticks, the safe stop.
        assert_eq!(r["sim_plant"]["commands"], 2002);
        assert_eq!(r["loop_allocations"], 0);
    }
    // Same configuration and seed: a run that saw the other's messages
    // would differ.
    assert_eq!(la.report["telemetry_digest"], lb.report["telemetry_digest"]);
    for d in [&a, &b] {
        let left = shared_msgs::ipc::domain_files(d.domain()).unwrap();
        assert!(left.is_empty(), "files left behind: {left:?}");
    }
}

#[test]
fn a_launch_refuses_a_domain_in_use() {
    let d = TestDomain::new("busy");
    let bins = bins();
    // An idle lockstep plant holds the domain.
    let mut plant = Command::new(&bins.sim_plant)
        .current_dir(&bins.root)
        .args([
            "--plant",
            "config/maps.toml",
            "--mode",
            "lockstep",
            "--domain",
            d.name(),
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while shared_msgs::ipc::live_nodes(d.domain()).unwrap() == 0 {
        assert!(start.elapsed().as_secs() < 10, "the plant never came up");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let l = launch(&d, "lockstep", 0.5, &[]);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(plant.id() as i32, libc::SIGTERM) };
    assert_eq!(plant.wait().unwrap().code(), Some(0));
    assert_ne!(l.code, Some(0));
    assert!(
        l.stderr.contains("in use") && l.stderr.contains(d.name()),
        "{}",
        l.stderr
    );
}
