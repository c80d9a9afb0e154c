//! The chapter 3 fast tool servo preset run by the real binaries in
//! lockstep at 10 kHz: the FF-MPC governor in the daemon, solved on line,
//! allocation-free, the tool tip following the piston profile.

use motion_tests::{TestDomain, launch};

#[test]
fn fts_preset_runs_the_ffmpc_at_10_khz_in_lockstep() {
    let d = TestDomain::new("fts");
    let l = launch(
        &d,
        "lockstep",
        0.05,
        &[
            "--plant",
            "config/fts.toml",
            "--controller",
            "config/controller-fts.toml",
        ],
    );
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    let r = &l.report;
    assert_eq!(r["ticks"], 500, "0.05 s at 10 kHz");
    assert_eq!(r["period_ns"], 100_000);
    assert_eq!(r["controller"]["governor"], "ffmpc");
    assert_eq!(r["loop_allocations"], 0, "the loop thread allocated");
    assert_eq!(r["messages"]["lost"], 0);
    assert_eq!(r["messages"]["invalid"], 0);
    assert_eq!(r["exit_codes"]["sim_plant"], 0);
    // Axis 1 (piezo) tracks the motor loop's error, so its tracking error
    // is the tool tip's (plus the motor's quantisation): sub-micrometre
    // while the profile fades in.
    let tip = r["tracking_max"][1].as_f64().unwrap();
    assert!(tip > 0.0 && tip < 1e-6, "tool-tip error max {tip} m");
    eprintln!("{}", l.stderr.lines().last().unwrap_or(""));
}
