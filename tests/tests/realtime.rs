//! A real-time launch of the real binaries: it runs, reports, and the loop
//! allocates nothing. Timing is printed, never asserted (virtual
//! machines see millisecond host pre-emptions).

use motion_tests::{TestDomain, launch};

#[test]
fn two_real_seconds_run_report_and_do_not_allocate_in_the_loop() {
    let d = TestDomain::new("rt");
    let l = launch(&d, "realtime", 2.0, &[]);
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    let r = &l.report;
    assert_eq!(r["mode"], "realtime");
    assert!(r["ticks"].as_u64().unwrap() > 0);
    assert_eq!(r["loop_allocations"], 0, "the loop thread allocated");
    assert_eq!(r["messages"]["invalid"], 0);
    assert_eq!(r["exit_codes"]["controller"], 0);
    assert_eq!(r["exit_codes"]["sim_plant"], 0);
    assert_eq!(r["controller"]["exit"], "stopped by signal");
    for k in ["wake_latency_ns", "compute_ns", "e2e_latency_ns"] {
        for q in ["p50", "p99", "p999", "max"] {
            assert!(r[k][q].is_u64(), "{k}.{q} missing: {r}");
        }
    }
    assert!(r["tracking_rms"].as_array().unwrap().len() == 2);
    // Printed for the log, not asserted.
    eprintln!("{}", l.stderr.lines().last().unwrap_or(""));
}
