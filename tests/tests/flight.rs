//! Flight recorder end to end with the real binaries: a real-time launch
//! recorded (`tools launch --flight`), replayed by `tools replay` through
//! the controller's own loop code: the same commands bit for bit; a
//! what-if with another estimator gives other commands and says by how
//! much; a recording with an injected fault holds it and its replay latches
//! it at the same tick, and so does its fault trace (the trace buffer
//! written when the fault latched); `tools dump` writes a running
//! controller's trace; damaged recordings are refused with a reason.

use std::path::{Path, PathBuf};

use motion_tests::{TestDomain, bins, launch, tools, tools_command};

/// The tests of this file run one at a time: each starts real-time
/// processes pinned to the same two CPUs (SCHED_FIFO), and two runs at
/// once made each other miss deadlines (a 53 ms wake-up, seen in CI).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motion-flight-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `tools replay FILE extra... --json R`: exit code, report, stderr.
fn replay(file: &Path, extra: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let r = file.with_extension("replay.json");
    let _ = std::fs::remove_file(&r);
    let mut args = vec![
        "replay",
        file.to_str().unwrap(),
        "--quiet",
        "--json",
        r.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = tools(&args);
    let text = std::fs::read_to_string(&r).unwrap_or_default();
    (
        out.status.code(),
        serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_realtime_run_replays_bit_exactly_and_a_what_if_says_how_it_differs() {
    let _serial = one_at_a_time();
    let d = TestDomain::new("flight");
    let out = dir("rt");
    let flight = out.join("run.flight");
    let l = launch(
        &d,
        "realtime",
        3.0,
        &[
            "--plant",
            "config/pilm.toml",
            "--flight",
            flight.to_str().unwrap(),
        ],
    );
    assert_eq!(l.code, Some(0), "{}\n{}", l.stdout, l.stderr);
    let fj = &l.report["controller"]["flight"];
    assert_eq!(fj["lost"], 0, "{fj}");
    let ticks = l.report["ticks"].as_u64().unwrap();
    assert!(ticks > 2000, "{ticks} ticks in 3 s");

    // Identical commands: digest equal to the recorded one (and the one the
    // controller's writer computed while recording).
    let (code, r, err) = replay(&flight, &[]);
    assert_eq!(code, Some(0), "{err}\n{r:#}");
    assert_eq!(r["identical"], true, "{r:#}");
    assert_eq!(r["commands_digest"], r["recorded_commands_digest"]);
    assert_eq!(r["recorded_commands_digest"], fj["commands_digest"]);
    assert!(r["first_difference_tick"].is_null());
    assert_eq!(r["ticks"].as_u64(), Some(ticks));
    assert_eq!(r["complete"], true);
    assert_eq!(r["mode"], "realtime");

    // What-if: chapter 2's sub-count estimator on the same frames.
    let (code, w, err) = replay(
        &flight,
        &["--controller", "config/controller-pilm-subcount.toml"],
    );
    assert_eq!(code, Some(0), "{err}");
    let wi = &w["what_if"];
    assert_eq!(w["estimator"], "quantized");
    assert_ne!(wi["estimator"], "quantized", "{wi:#}");
    assert!(wi["first_difference_tick"].is_u64(), "{wi:#}");
    assert_ne!(wi["commands_digest"], w["recorded_commands_digest"]);
    let du = wi["difference"]["command"]["max"][0].as_f64().unwrap();
    let dx = wi["difference"]["position"]["rms"][0].as_f64().unwrap();
    assert!(du > 0.0 && dx > 0.0, "{wi:#}");
    assert!(wi["difference"]["tracking"]["ticks"].as_u64().unwrap() > 2000);

    // CSV export: one line per record, with the header.
    let csv = out.join("run.csv");
    let (code, _, err) = replay(&flight, &["--csv", csv.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("index,kind,kind_name,aux,tick,t_ns,v0"));
    let bytes = std::fs::metadata(&flight).unwrap().len();
    let records = fj["records"].as_u64().unwrap();
    assert_eq!(text.lines().count() as u64, records + 1);
    assert_eq!(bytes, fj["bytes"].as_u64().unwrap());
    assert!(text.lines().any(|l| l.contains(",tick,")) && text.contains(",frame,"));

    damaged_recordings_are_refused_with_a_reason(&flight, &out);
    let _ = std::fs::remove_dir_all(&out);
}

/// Cut, corrupt, other-version and not-a-recording files.
fn damaged_recordings_are_refused_with_a_reason(flight: &Path, out: &Path) {
    let good = std::fs::read(flight).unwrap();
    let write = |name: &str, b: &[u8]| {
        let p = out.join(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    // Cut mid-record (a run killed hard): the whole records replay, the
    // report says it is incomplete.
    let cut = write("cut.flight", &good[..good.len() - 1000]);
    let (code, r, err) = replay(&cut, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(r["complete"], false);
    assert!(r["trailing_bytes"].as_u64().unwrap() > 0);
    assert!(r["ticks"].as_u64().unwrap() > 2000);

    let mut v = good.clone();
    v[8] = 9;
    let (code, _, err) = replay(&write("version.flight", &v), &[]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("version 9") && err.contains("version 1 only"),
        "{err}"
    );

    let hb = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mut v = good.clone();
    v[hb + 128 * 5] = 0xee;
    let (code, _, err) = replay(&write("corrupt.flight", &v), &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("record 5") && err.contains("corrupt"), "{err}");

    let (code, _, err) = replay(&write("text.flight", b"tick,t_ns\n1,2\n"), &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("not a flight recording"), "{err}");

    let (code, _, err) = replay(&out.join("missing.flight"), &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("missing.flight"), "{err}");
}

#[test]
fn a_recording_with_a_fault_holds_it_and_the_replay_latches_it_at_the_same_tick() {
    let _serial = one_at_a_time();
    let d = TestDomain::new("flightfault");
    let out = dir("fault");
    let flight = out.join("fault.flight");
    let traces = out.join("traces");
    let bridge = format!(
        "{} --no-rt --fault count-jump=1000@1.5",
        bins().sim_plant.display()
    );
    let l = launch(
        &d,
        "realtime",
        3.0,
        &[
            "--plant",
            "config/pilm.toml",
            "--bridge",
            &bridge,
            "--flight",
            flight.to_str().unwrap(),
            "--trace-seconds",
            "5",
            "--trace-dir",
            traces.to_str().unwrap(),
        ],
    );
    // The fault latches: the run is a failure, the recording is complete.
    assert_eq!(l.code, Some(1), "{}\n{}", l.stdout, l.stderr);
    let cf = &l.report["controller"]["fault"];
    let tick = cf["tick"].as_u64().expect("a fault latched");
    let (code, r, err) = replay(&flight, &[]);
    assert_eq!(code, Some(0), "{err}\n{r:#}");
    assert_eq!(r["identical"], true, "{r:#}");
    assert_eq!(r["recorded_fault"]["tick"].as_u64(), Some(tick), "{r:#}");
    assert_eq!(r["fault"]["tick"].as_u64(), Some(tick), "{r:#}");
    assert_eq!(r["fault"]["name"], cf["name"]);
    // The trace around it: frames and ticks before and after the fault.
    assert!(
        tick > 100 && r["ticks"].as_u64().unwrap() > tick + 500,
        "{r:#}"
    );
    // The fault trace: written when the fault latched (with its tail), in
    // the trace directory, named in the report and on the summary; the run
    // is shorter than the window, so it holds the run from its start and
    // its replay latches the fault at the same tick.
    let written = l.report["controller"]["trace"]["written"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert_eq!(written.len(), 1, "{:#}", l.report["controller"]["trace"]);
    let w = &written[0];
    assert_eq!(
        w["reason"],
        format!("fault:{}", cf["name"].as_str().unwrap())
    );
    let tp = std::path::PathBuf::from(w["path"].as_str().unwrap());
    assert!(tp.starts_with(&traces) && tp.exists(), "{w:#}");
    assert!(l.stdout.contains("trace (fault:"), "{}", l.stdout);
    assert!(
        w["to_tick"].as_u64().unwrap() > tick,
        "the tail after the fault: {w:#}"
    );
    let (code, r, err) = replay(&tp, &[]);
    assert_eq!(code, Some(0), "{err}\n{r:#}");
    assert_eq!(r["identical"], true, "{r:#}");
    assert_eq!(r["fault"]["tick"].as_u64(), Some(tick), "{r:#}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn tools_dump_writes_the_running_controllers_trace_and_names_what_is_wrong() {
    let _serial = one_at_a_time();
    let d = TestDomain::new("flightdump");
    let out = dir("dump");
    let file = out.join("now.flight");
    let f = file.to_str().unwrap();
    // Nobody in the domain yet: exit 3, and it says so.
    let o = tools(&["dump", "--domain", d.name(), "--out", f]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("no controller with a trace buffer"), "{err}");
    let o = tools(&["dump", "--domain", d.name(), "--timeout", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = tools(&[
        "dump",
        "--domain",
        d.name(),
        "--out",
        "/no/such/dir/x.flight",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--out") && err.contains("/no/such/dir"),
        "{err}"
    );

    let report = out.join("launch.json");
    let run = tools_command(&[
        "launch",
        "--domain",
        d.name(),
        "--duration",
        "4",
        // The default stage and controller (the maps contour MPC), with a
        // 1 s window: the files stay small.
        "--trace-seconds",
        "1",
        "--json",
        report.to_str().unwrap(),
    ])
    .stdout(std::process::Stdio::piped())
    .stderr(std::process::Stdio::piped())
    .spawn()
    .expect("start tools launch");
    // Ask until the controller is up (it starts within a few seconds),
    // then once more a second later.
    let start = std::time::Instant::now();
    let out1 = loop {
        let o = tools(&["dump", "--domain", d.name(), "--out", f]);
        match o.status.code() {
            Some(0) => break o,
            Some(3) if start.elapsed().as_secs_f64() < 30.0 => {
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            c => panic!("tools dump: {c:?}: {}", String::from_utf8_lossy(&o.stderr)),
        }
    };
    let said = String::from_utf8_lossy(&out1.stdout);
    assert!(
        said.contains("trace written to") && said.contains("now.flight"),
        "{said}"
    );
    let first = controller::daemon::flight::file::read(&file).expect("the trace reads back");
    assert_eq!(first.meta["trace"]["reason"], "dump");
    assert_eq!(first.meta["domain"], d.name());
    assert!(first.end().is_some(), "a complete file");
    let o = tools(&["dump", "--domain", d.name(), "--out", f]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "an existing file is not overwritten"
    );
    std::thread::sleep(std::time::Duration::from_millis(1000));
    let later = out.join("later.flight");
    let o = tools(&[
        "dump",
        "--domain",
        d.name(),
        "--out",
        later.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let second = controller::daemon::flight::file::read(&later).unwrap();
    let ticks = |f: &controller::daemon::flight::file::FlightFile| {
        use controller::daemon::flight::record::kind;
        f.records.iter().filter(|r| r.kind == kind::TICK).count()
    };
    // The run keeps going while it is dumped: the later trace holds more.
    assert!(
        ticks(&second) > ticks(&first) + 500,
        "{} then {}",
        ticks(&first),
        ticks(&second)
    );
    // The run was not disturbed: no fault, no loop allocation, exit 0.
    let done = run.wait_with_output().unwrap();
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap_or_default())
            .unwrap_or_default();
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&done.stdout),
        String::from_utf8_lossy(&done.stderr)
    );
    assert_eq!(r["loop_allocations"], 0, "{said}");
    assert!(r["controller"]["fault"].is_null(), "{said}");
    assert!(done.status.success(), "{said}");
    let _ = std::fs::remove_dir_all(&out);
}
