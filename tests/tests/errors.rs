//! Bad configuration and bad flags stop a launch with an error that names
//! what is wrong and what is allowed.

use motion_tests::{TestDomain, WorkDir, bins, launch};

#[test]
fn a_bad_controller_key_is_named_with_value_and_range() {
    let d = TestDomain::new("badkey");
    let w = WorkDir::new("err-badkey");
    let base = std::fs::read_to_string(bins().root.join("config/controller-maps.toml")).unwrap();
    let bad = w.file(
        "rate.toml",
        &base.replace("rate-hz = 1000.0", "rate-hz = 0.0"),
    );
    let l = launch(
        &d,
        "lockstep",
        0.5,
        &["--controller", bad.to_str().unwrap()],
    );
    assert_ne!(l.code, Some(0));
    assert!(
        l.stderr.contains("loop.rate-hz") && l.stderr.contains("1 to 100000"),
        "{}",
        l.stderr
    );
    let unknown = w.file(
        "unknown.toml",
        &format!("{base}\n[governor.demo-path.extra]\nx = 1\n"),
    );
    let l = launch(
        &d,
        "lockstep",
        0.5,
        &["--controller", unknown.to_str().unwrap()],
    );
    assert_ne!(l.code, Some(0));
    assert!(l.stderr.contains("extra"), "{}", l.stderr);
}

#[test]
fn a_controller_that_does_not_fit_the_plant_fails_in_the_controller_and_the_launch() {
    // One PID table for the two-output MAPS plant: only the controller can
    // tell (the launcher checks the file alone), so its exit code and message
    // must come through.
    let d = TestDomain::new("fit");
    let w = WorkDir::new("err-fit");
    let one_axis = w.file("one-axis.toml", "[[feedback.axis]]\nkp = 1.0\n");
    let l = launch(
        &d,
        "lockstep",
        0.5,
        &["--controller", one_axis.to_str().unwrap()],
    );
    assert_ne!(l.code, Some(0));
    assert!(
        l.stderr.contains("feedback.axis") && l.stderr.contains("1 tables"),
        "{}",
        l.stderr
    );
    assert!(
        l.stderr.contains("controller exited with code 2"),
        "{}",
        l.stderr
    );
    assert_eq!(l.report["exit_codes"]["controller"], 2);
}

#[test]
fn bad_flags_name_the_flag_and_what_is_allowed() {
    let d = TestDomain::new("flags");
    let w = WorkDir::new("err-flags");
    let l = launch(&d, "lockstep", -2.0, &[]);
    assert_ne!(l.code, Some(0));
    assert!(
        l.stderr.contains("--duration") && l.stderr.contains("greater than 0"),
        "{}",
        l.stderr
    );
    let l = launch(&d, "sometimes", 1.0, &[]);
    assert_ne!(l.code, Some(0));
    assert!(
        l.stderr.contains("sometimes")
            && l.stderr.contains("realtime")
            && l.stderr.contains("lockstep"),
        "{}",
        l.stderr
    );
    let bad_plant = w.file("plant.toml", "name = \"x\"\n");
    let l = launch(
        &d,
        "lockstep",
        1.0,
        &["--plant", bad_plant.to_str().unwrap()],
    );
    assert_ne!(l.code, Some(0));
    assert!(l.stderr.contains("model"), "{}", l.stderr);
}
