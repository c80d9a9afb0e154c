//! The fault matrix with the real binaries: a `controller` and a
//! `sim-plant` process on one bus domain, the plant breaking the contract on
//! purpose (`sim-plant --fault`), the controller's JSON report and its
//! telemetry recording read afterwards. Each test fails if the behaviour of
//! its row breaks. Timings (kill to zero output) are printed, never
//! asserted.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use motion_tests::{TestDomain, WorkDir, bins, column_name};
use shared_msgs::ipc::Bus;
use shared_msgs::{fault_codes, status_bits};

/// A controller config: the preset `name` with `extra` keys added to its
/// `[loop]` table, written into `dir`.
fn controller_config(name: &str, dir: &WorkDir, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(bins().root.join("config").join(name)).unwrap();
    assert!(text.contains("[loop]\n"), "{name} has a [loop] table");
    let text = text.replacen("[loop]\n", &format!("[loop]\n{extra}\n"), 1);
    dir.file("controller.toml", &text)
}

fn plant_file(name: &str) -> PathBuf {
    bins().root.join("config").join(name)
}

fn controller(
    d: &TestDomain,
    mode: &str,
    cfg: &Path,
    plant: &Path,
    ticks: Option<u64>,
    csv: &Path,
) -> Child {
    let mut c = Command::new(&bins().controller);
    c.args(["--mode", mode, "--domain", d.name()])
        .arg("--config")
        .arg(cfg)
        .arg("--plant")
        .arg(plant)
        .arg("--telemetry-out")
        .arg(csv)
        .arg("--trace-dir")
        .arg(d.trace_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(n) = ticks {
        c.args(["--ticks", &n.to_string()]);
    }
    c.spawn().expect("start the controller")
}

fn plant(d: &TestDomain, mode: &str, plant: &Path, faults: &[&str]) -> Child {
    let mut c = Command::new(&bins().sim_plant);
    c.args(["--mode", mode, "--domain", d.name(), "--no-rt"])
        .arg("--plant")
        .arg(plant)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for f in faults {
        c.args(["--fault", f]);
    }
    c.spawn().expect("start sim-plant")
}

/// Exit code, stdout, stderr.
fn finish(mut c: Child) -> (Option<i32>, String, String) {
    let status = c.wait().unwrap();
    let (mut out, mut err) = (String::new(), String::new());
    c.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status.code(), out, err)
}

fn stop(c: &Child) {
    // SAFETY: kill on a child's pid.
    unsafe {
        libc::kill(c.id() as i32, libc::SIGTERM);
    }
}

fn kill(c: &Child) {
    // SAFETY: as above.
    unsafe {
        libc::kill(c.id() as i32, libc::SIGKILL);
    }
}

/// The controller's JSON report (its last stdout line).
fn report(out: &str, err: &str) -> serde_json::Value {
    let line = out
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no report; stderr:\n{err}"));
    serde_json::from_str(line).unwrap()
}

/// The recording as rows of named columns.
struct Csv {
    names: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Csv {
    fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let names = lines
            .next()
            .unwrap()
            .split(',')
            .map(|h| column_name(h).to_string())
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
            .collect();
        Self { names, rows }
    }

    fn col(&self, name: &str) -> usize {
        self.names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    }

    fn get(&self, row: usize, name: &str) -> f64 {
        self.rows[row][self.col(name)]
    }

    /// Largest |command| over the rows `range` and every input.
    fn max_command(&self, range: std::ops::Range<usize>) -> f64 {
        let cols: Vec<usize> = (0..4)
            .filter_map(|i| self.names.iter().position(|n| *n == format!("command_{i}")))
            .collect();
        self.rows[range]
            .iter()
            .flat_map(|r| cols.iter().map(move |c| r[*c].abs()))
            .fold(0.0, f64::max)
    }

    /// First row with the fault latched.
    fn first_fault_row(&self) -> Option<usize> {
        let c = self.col("fault");
        self.rows.iter().position(|r| r[c] != 0.0)
    }
}

/// The telemetry recording, in the test's directory (removed with it).
fn csv_path(d: &TestDomain) -> PathBuf {
    d.work().join("telemetry.csv")
}

/// Lockstep run of `ticks` on the `preset` (`pilm`, `maps`) with the
/// plant's `faults`.
fn lockstep(
    preset: &str,
    tag: &str,
    faults: &[&str],
    extra: &str,
    ticks: u64,
) -> (Option<i32>, serde_json::Value, Csv) {
    let d = TestDomain::new(tag);
    let cfg = controller_config(&format!("controller-{preset}.toml"), d.work(), extra);
    let csv = csv_path(&d);
    let plant_toml = plant_file(&format!("{preset}.toml"));
    let c = controller(&d, "lockstep", &cfg, &plant_toml, Some(ticks), &csv);
    let p = plant(&d, "lockstep", &plant_toml, faults);
    let (code, out, err) = finish(c);
    stop(&p);
    let _ = finish(p);
    let r = report(&out, &err);
    eprintln!(
        "{tag}: exit {code:?}, fault {}, {}",
        r["fault"],
        err.lines().last().unwrap_or("")
    );
    (code, r, Csv::read(&csv))
}

/// Every row from `from` on has the fault latched, zero output and
/// `SAFE_STOP`.
fn latched_from(csv: &Csv, from: usize, code: u32) {
    let safe = status_bits::SAFE_STOP as u64 | status_bits::FAULT as u64;
    for r in from..csv.rows.len() {
        assert_eq!(csv.get(r, "fault") as u32, code, "row {r}");
        assert_eq!(csv.get(r, "status") as u64 & safe, safe, "row {r}");
    }
    assert_eq!(csv.max_command(from..csv.rows.len()), 0.0);
}

#[test]
fn a_count_jump_without_edges_drives_nothing_and_latches() {
    // Finding 1: 10^6 counts with no edge was accepted and drove full scale
    // for 300 ticks. Now the frames are refused (`motion`) and three in a row
    // latch the fault (or the following error first: the estimate is frozen
    // while the reference moves on).
    let (code, r, csv) = lockstep("pilm", "cjump", &["count-jump=1000000@0.3"], "", 600);
    let name = r["fault"]["name"].as_str().unwrap_or("none");
    assert!(["invalid_frames", "following_error"].contains(&name), "{r}");
    assert!(
        r["messages"]["invalid_by_reason"]["motion"]
            .as_u64()
            .unwrap()
            >= 3
    );
    assert_ne!(code, Some(0), "a run that faulted exits non-zero");
    let row = csv.first_fault_row().unwrap();
    assert!((300..=305).contains(&row), "latched at row {row}");
    // Before the fault the law ran on a frozen estimate for a few ticks:
    // far from the 5 V limit (finding 1 was full scale).
    assert!(csv.max_command(0..row) < 0.5, "{}", csv.max_command(0..row));
    latched_from(&csv, row, csv.get(row, "fault") as u32);
}

#[test]
fn one_frame_in_the_future_is_refused_and_blocks_nothing() {
    // Finding 2: one frame 3 s ahead made the next 3 s of frames be refused.
    let (code, r, csv) = lockstep("pilm", "future", &["time-jump=3@0.2"], "", 500);
    assert_eq!(r["fault"], serde_json::Value::Null, "{r}");
    assert_eq!(r["messages"]["invalid"], 1);
    assert_eq!(r["messages"]["invalid_by_reason"]["future"], 1);
    assert_eq!(r["ticks"], 500);
    assert_eq!(code, Some(0));
    assert_eq!(csv.first_fault_row(), None);
}

#[test]
fn a_sequence_jump_is_a_loss_of_sync_that_a_rearm_recovers() {
    // Finding 2: sequence 2^62 made every later frame be refused for good.
    // Here it latches (the stream is no longer the one the law ran on), and
    // the auto re-arm takes the new sequence: control resumes.
    // On maps: its stage comes to rest under zero output (a re-arm waits for
    // rest; pilm's negative stiffness never does).
    let (_, r, csv) = lockstep(
        "maps",
        "seqjump",
        &["seq-jump=4611686018427387904@0.2"],
        "auto-rearm-ms = 20.0",
        4000,
    );
    assert_eq!(r["fault"]["name"], "invalid_frames", "{r}");
    assert_eq!(r["rearms"], 1, "{r}");
    let last = csv.rows.len() - 1;
    assert_eq!(csv.get(last, "fault"), 0.0);
    assert!(
        csv.max_command(last - 50..last + 1) > 0.0,
        "control resumed"
    );
}

#[test]
fn a_new_plant_epoch_latches_and_a_rearm_resumes_bumplessly() {
    // Finding 5: a restarted plant was refused, then control silently resumed.
    // On the contour MPC: it resumes from the contour point nearest the stage.
    let (_, r, csv) = lockstep(
        "maps",
        "epoch",
        &["new-epoch@0.3"],
        "auto-rearm-ms = 20.0",
        1500,
    );
    assert_eq!(r["fault"]["name"], "new_epoch", "{r}");
    assert_eq!(r["rearms"], 1);
    let row = csv.first_fault_row().unwrap();
    let rearmed = (row..csv.rows.len())
        .find(|&i| csv.get(i, "fault") == 0.0)
        .unwrap();
    // Bumpless: the first commands after the re-arm are as small as at a
    // normal start (printed both): the contour is abandoned, the reference
    // holds where the stage stopped.
    let start = csv.max_command(0..5);
    let restart = csv.max_command(rearmed..rearmed + 5);
    eprintln!("first commands: start {start:.3e}, after the re-arm {restart:.3e}");
    assert!(
        restart <= 0.01_f64.max(2.0 * start),
        "first commands after the re-arm {restart} V"
    );
}

#[test]
fn a_plant_in_the_other_clock_mode_is_a_fault_not_a_run() {
    // Finding 11: a lockstep controller against a realtime plant "ran".
    let d = TestDomain::new("mode");
    let csv = csv_path(&d);
    let cfg = plant_file("controller-pilm.toml");
    let c = controller(
        &d,
        "lockstep",
        &cfg,
        &plant_file("pilm.toml"),
        Some(300),
        &csv,
    );
    let p = plant(&d, "realtime", &plant_file("pilm.toml"), &[]);
    let (code, out, err) = finish(c);
    stop(&p);
    let _ = finish(p);
    let r = report(&out, &err);
    assert_eq!(r["fault"]["name"], "mode_mismatch", "{r}");
    assert_ne!(code, Some(0));
    let csv = Csv::read(&csv);
    assert_eq!(csv.max_command(0..csv.rows.len()), 0.0);
}

/// Poll the command register of `d` until `done(cmd)`, up to `timeout`;
/// the time it took.
fn watch_command(
    bus: &Bus,
    reader: &shared_msgs::ipc::CommandReader,
    timeout: Duration,
    done: impl Fn(&shared_msgs::ActuatorCommand) -> bool,
) -> Option<Duration> {
    let _ = bus;
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if done(&reader.read()) {
            return Some(t0.elapsed());
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    None
}

/// Wait until the realtime controller drives (a non-zero command).
fn wait_driving(reader: &shared_msgs::ipc::CommandReader) {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20) {
        let c = reader.read();
        if !c.safe_stop() && c.voltage().iter().any(|v| *v != 0.0) {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("the controller never drove");
}

#[test]
fn a_killed_plant_gives_zero_output_within_the_frame_timeout_and_stays_latched() {
    // Finding 3: ~50 ticks of stale driving, no SAFE_STOP, nothing reported.
    let mut times = Vec::new();
    let mut attempts = 0;
    while times.len() < trials() {
        let d = TestDomain::new("pkill");
        let csv = csv_path(&d);
        let cfg = plant_file("controller-maps.toml");
        let c = controller(&d, "realtime", &cfg, &plant_file("maps.toml"), None, &csv);
        let p = plant(&d, "realtime", &plant_file("maps.toml"), &[]);
        let bus = Bus::new(d.domain(), "test-watch").unwrap();
        let reader = bus.command_reader().unwrap();
        wait_driving(&reader);
        std::thread::sleep(Duration::from_millis(300));
        attempts += 1;
        if reader.read().safe_stop() {
            // The premise, driving when the plant dies, does not hold: a
            // fault latched before the kill (seen once in CI: a 2 s host
            // stall latched `deadlines`). Say so and run the trial again.
            kill(&p);
            let _ = finish(p);
            stop(&c);
            let (_, out, err) = finish(c);
            let r = report(&out, &err);
            assert!(attempts < trials() + 3, "latched before every kill: {r}");
            eprintln!(
                "latched before the kill ({}): trial run again",
                r["fault"]["name"]
            );
            continue;
        }
        kill(&p);
        let zero = watch_command(&bus, &reader, Duration::from_secs(2), |c| {
            c.safe_stop() && c.voltage().iter().all(|v| *v == 0.0)
        });
        let _ = finish(p);
        std::thread::sleep(Duration::from_millis(200));
        // Still latched: nothing but SAFE_STOP after the plant is gone.
        assert!(reader.read().safe_stop());
        stop(&c);
        let (code, out, err) = finish(c);
        let r = report(&out, &err);
        let zero = zero.expect("zero output with SAFE_STOP after the plant was killed");
        times.push(zero.as_secs_f64() * 1e3);
        assert_eq!(r["fault"]["name"], "frame_timeout", "{r}");
        assert_ne!(code, Some(0));
        drop(Csv::read(&csv));
    }
    let (p50, max) = p50_max(times.clone());
    eprintln!(
        "plant kill -> zero output with SAFE_STOP: p50 {p50:.1} ms, max {max:.1} ms over {} trials",
        times.len()
    );
}

#[test]
fn a_stalled_plant_latches_and_only_an_explicit_rearm_restarts_bumplessly() {
    // Finding 4: after a 200 ms stop the controller resumed on its own.
    // On the contour MPC, whose stage (air bearings, passive damping) comes
    // to rest while the output is zero.
    let d = TestDomain::new("stall");
    let csv = csv_path(&d);
    let cfg = plant_file("controller-maps.toml");
    let c = controller(&d, "realtime", &cfg, &plant_file("maps.toml"), None, &csv);
    let p = plant(&d, "realtime", &plant_file("maps.toml"), &["stall=0.2@1.0"]);
    let bus = Bus::new(d.domain(), "test-watch").unwrap();
    let reader = bus.command_reader().unwrap();
    wait_driving(&reader);
    let faulted = watch_command(&bus, &reader, Duration::from_secs(5), |c| c.safe_stop());
    assert!(faulted.is_some(), "the stall latched no fault");
    // The plant is back after 200 ms; the loop stays latched.
    std::thread::sleep(Duration::from_millis(600));
    assert!(reader.read().safe_stop(), "resumed without a re-arm");
    let arm = motion_tests::tools(&["arm", "--domain", d.name()]);
    let said =
        String::from_utf8_lossy(&arm.stdout).into_owned() + &String::from_utf8_lossy(&arm.stderr);
    assert!(arm.status.success(), "tools arm: {said}");
    std::thread::sleep(Duration::from_millis(300));
    assert!(!reader.read().safe_stop(), "not driving after the re-arm");
    stop(&c);
    let (_, out, err) = finish(c);
    stop(&p);
    let _ = finish(p);
    let r = report(&out, &err);
    assert_eq!(r["fault"]["name"], "frame_timeout", "{r}");
    assert_eq!(r["rearms"], 1, "{r}");
    let csv = Csv::read(&csv);
    let row = csv.first_fault_row().unwrap();
    let rearmed = (row..csv.rows.len())
        .find(|&i| csv.get(i, "fault") == 0.0)
        .unwrap();
    let restart = csv.max_command(rearmed..rearmed + 3);
    eprintln!("{said}first commands after the re-arm: {restart:.3e} V");
    assert!(
        restart <= 0.01_f64.max(2.0 * csv.max_command(0..5)),
        "first commands after the re-arm {restart} V"
    );
}

/// Trials of the kill tests: `MOTION_FAULT_TRIALS` (default 1; the closing
/// note's figures are from 20).
fn trials() -> usize {
    std::env::var("MOTION_FAULT_TRIALS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

fn p50_max(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() - 1])
}

#[test]
fn a_killed_controller_leaves_the_plant_at_zero_by_its_watchdog() {
    // What is measured here is the plant's watchdog, so the controller must
    // still be driving when it is killed: on a loaded machine (CI measured
    // 718 missed frames in 3 s) its own supervision may latch first and
    // leave a zero command behind, which would make the plant's input zero
    // without any watchdog. The controller's budgets are widened for this
    // test, and a trial whose controller stopped driving before the kill is
    // run again (at most three times).
    let dir = WorkDir::new("faults-ckill");
    let cfg = controller_config(
        "controller-pilm.toml",
        &dir,
        "frame-timeout-ms = 500.0\nmax-missed-share = 1.0\nmax-missed-consecutive = 1000000",
    );
    let mut times = Vec::new();
    let mut retries = 0;
    let mut trial = 0;
    while trial < trials() {
        let d = TestDomain::new("ckill");
        let csv = csv_path(&d);
        let c = controller(&d, "realtime", &cfg, &plant_file("pilm.toml"), None, &csv);
        let p = plant(&d, "realtime", &plant_file("pilm.toml"), &[]);
        let bus = Bus::new(d.domain(), "test-watch").unwrap();
        let reader = bus.command_reader().unwrap();
        let truth = bus.truth_subscriber().unwrap();
        wait_driving(&reader);
        std::thread::sleep(Duration::from_millis(300));
        while let Ok(Some(_)) = truth.receive() {}
        let before = reader.read();
        if before.safe_stop() || before.voltage().iter().all(|v| *v == 0.0) {
            kill(&c);
            let _ = finish(c);
            stop(&p);
            let _ = finish(p);
            retries += 1;
            assert!(
                retries <= 3,
                "the controller stopped driving before every kill"
            );
            eprintln!("trial {trial}: the controller stopped driving before the kill; again");
            continue;
        }
        kill(&c);
        let t0 = Instant::now();
        let mut zero = None;
        while t0.elapsed() < Duration::from_secs(2) && zero.is_none() {
            while let Ok(Some(s)) = truth.receive() {
                if s.u[..s.n_axes as usize].iter().all(|u| *u == 0.0) {
                    zero = Some(t0.elapsed());
                    break;
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        let _ = finish(c);
        // The plant's statistics are read once its watchdog (50 ms) has
        // certainly had the time to trip.
        std::thread::sleep(Duration::from_millis(200));
        stop(&p);
        let (_, out, _) = finish(p);
        let stats: serde_json::Value =
            serde_json::from_str(out.lines().last().unwrap_or("{}")).unwrap_or_default();
        let zero = zero.unwrap_or_else(|| {
            panic!("trial {trial}: the plant still drives 2 s after the controller died")
        });
        trial += 1;
        assert!(
            stats["watchdog_trips"].as_u64().unwrap_or(0) >= 1,
            "{stats}"
        );
        times.push(zero.as_secs_f64() * 1e3);
    }
    let (p50, max) = p50_max(times.clone());
    eprintln!(
        "controller kill -> plant input zero (watchdog): p50 {p50:.1} ms, max {max:.1} ms over {} trials",
        times.len()
    );
}

#[test]
fn a_loop_that_cannot_keep_its_period_faults_and_stops_driving() {
    // Finding 12: the fts preset in realtime ran 1326 of 10000 ticks and
    // kept driving (tool-tip tracking RMS 1.16 mm on a +-10 um servo). Its
    // FF-MPC QP on the interior point (`method = "ipm"`; the preset's
    // `auto` runs the active set, which keeps the period) takes longer
    // than the 100 us period: more than half of the deadlines are
    // missed, which latches `deadlines`. (The frame timeout is
    // raised to 2 s and the following-error limit to 1 m here so that only
    // the deadline budget can trip: with 50 ms, a plant starved by a busy
    // machine latched `frame_timeout` first. The consecutive budget stays
    // at 50 ms of ticks.)
    let d = TestDomain::new("slow");
    let csv = csv_path(&d);
    let text = std::fs::read_to_string(plant_file("controller-fts.toml")).unwrap();
    assert!(text.contains("frame-timeout-ms = 5.0") && text.contains("\nmethod = \"auto\""));
    let text = text.replacen("\nmethod = \"auto\"", "\nmethod = \"ipm\"", 1);
    let text = text.replacen(
        "frame-timeout-ms = 5.0",
        "frame-timeout-ms = 2000.0\nmax-missed-consecutive = 500\nfollowing-error = 1.0",
        1,
    );
    let cfg = d.work().file("controller.toml", &text);
    let c = controller(&d, "realtime", &cfg, &plant_file("fts.toml"), None, &csv);
    let p = plant(&d, "realtime", &plant_file("fts.toml"), &[]);
    let bus = Bus::new(d.domain(), "test-watch").unwrap();
    let reader = bus.command_reader().unwrap();
    let t0 = Instant::now();
    while reader.read().header.version == 0 && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let latched = watch_command(&bus, &reader, Duration::from_secs(10), |c| c.safe_stop());
    std::thread::sleep(Duration::from_millis(100));
    stop(&c);
    let (code, out, err) = finish(c);
    stop(&p);
    let _ = finish(p);
    let r = report(&out, &err);
    assert!(latched.is_some(), "never stopped driving: {r}");
    eprintln!(
        "fts at 10 kHz: fault {} after {:.0} ms of commands; {} ticks run, {} missed",
        r["fault"]["name"],
        latched.unwrap().as_secs_f64() * 1e3,
        r["ticks"],
        r["missed_ticks"]
    );
    assert_eq!(r["fault"]["name"], "deadlines", "{r}");
    assert_ne!(code, Some(0));
    let csv = Csv::read(&csv);
    let row = csv.first_fault_row().unwrap();
    latched_from(&csv, row, fault_codes::DEADLINES);
}

#[test]
fn a_soak_with_a_cpu_hog_on_each_core_loses_nothing_and_ends_on_its_own() {
    // Short form (10 s; the probe ran 60 s): two busy threads at normal
    // priority compete with both processes for the two cores.
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            });
        }
        let d = TestDomain::new("soak");
        let l = motion_tests::launch(&d, "realtime", 10.0, &[]);
        stop.store(true, Ordering::Relaxed);
        let r = &l.report;
        eprintln!(
            "soak: exit {:?}, {} ticks, {} overruns, {} missed, lost {}, allocations {}, fault {}",
            l.code,
            r["ticks"],
            r["overruns"],
            r["missed_ticks"],
            r["messages"]["lost"],
            r["loop_allocations"],
            r["controller"]["fault"]
        );
        assert_eq!(l.code, Some(0), "{}", l.stderr);
        assert_eq!(r["messages"]["lost"], 0);
        assert_eq!(r["loop_allocations"], 0);
        assert_eq!(r["controller"]["fault"], serde_json::Value::Null);
        assert!(r["ticks"].as_u64().unwrap() > 5_000);
    });
}
