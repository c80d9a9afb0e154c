//! The product's boundary with other users, other launches, signals and
//! bad input, each with the real binaries as processes:
//!
//! 1. shared memory is per user: two users run the same domain name at
//!    once, and a file another user put under our prefix (or a root
//!    directory that is not ours) is refused with the fix;
//! 2. two launches at once in one domain: exactly one runs;
//! 3. SIGINT / SIGTERM on the launch's process group: a clean stop, the
//!    summary, exit 130, no panic, no file left; a closed stdout panics
//!    nobody;
//! 4. a run that went wrong exits 1 with the reason;
//! 5. bad flags and unwritable outputs are refused before anything starts.
//!
//! The binaries come from [`motion_tests::bins`] like every other test's
//! (a narrower `cargo build -p ... --bins` of their own resolved other
//! features and rebuilt the libraries, and every test executable after this
//! one rebuilt them back). The multi-user parts need root (to act as
//! another user with `setpriv`); without it they say so and skip.

use std::io::Read;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use motion_tests::TestDomain;
use shared_msgs::ipc;

/// `nobody`.
const OTHER_UID: u32 = 65534;

use motion_tests::bins;

fn is_root() -> bool {
    ipc::uid() == 0
}

/// `tools args...` from the workspace root, without `CARGO` (the binaries
/// are built; a `tools` that sees it would run cargo itself).
fn tools(args: &[&str]) -> Command {
    let b = bins();
    let mut c = Command::new(&b.tools);
    c.current_dir(&b.root).args(args).env_remove("CARGO");
    c
}

/// `tools args...` as user `uid` (and group `uid`, no others).
fn tools_as(uid: u32, args: &[&str]) -> Command {
    let b = bins();
    let mut c = Command::new("setpriv");
    c.current_dir(&b.root)
        .arg(format!("--reuid={uid}"))
        .arg(format!("--regid={uid}"))
        .arg("--clear-groups")
        .arg("--")
        .arg(&b.tools)
        .args(args)
        .env_remove("CARGO");
    c
}

/// A finished process.
#[derive(Debug)]
struct Ran {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    report: serde_json::Value,
    wall_s: f64,
}

fn report_path(d: &TestDomain, tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("motion-boundary-{}-{tag}.json", d.name()))
}

/// `launch --domain D --mode M --duration=S --report R extra...` as args.
fn launch_args(d: &TestDomain, mode: &str, duration: f64, report: &Path) -> Vec<String> {
    vec![
        "launch".into(),
        "--domain".into(),
        d.name().into(),
        "--mode".into(),
        mode.into(),
        format!("--duration={duration}"),
        "--json".into(),
        report.display().to_string(),
    ]
}

/// Run `cmd` to the end; the report is read from (and removed at) `report`.
fn run(mut cmd: Command, report: Option<&Path>) -> Ran {
    if let Some(r) = report {
        let _ = std::fs::remove_file(r);
    }
    let t0 = Instant::now();
    let out = cmd.output().expect("run the command");
    let text = report
        .and_then(|r| std::fs::read_to_string(r).ok())
        .unwrap_or_default();
    if let Some(r) = report {
        let _ = std::fs::remove_file(r);
    }
    Ran {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        report: serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
        wall_s: t0.elapsed().as_secs_f64(),
    }
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Files of `domain` of user `uid`: `/dev/shm/iox2_<uid>_<domain>.*` and
/// the same prefix under `/tmp/iceoryx2-<uid>`.
fn files_of(uid: u32, domain: &str) -> Vec<PathBuf> {
    let prefix = format!("iox2_{uid}_{domain}.");
    let mut found = Vec::new();
    let mut dirs = vec![
        PathBuf::from("/dev/shm"),
        PathBuf::from(format!("/tmp/iceoryx2-{uid}")),
    ];
    while let Some(dir) = dirs.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) && !p.starts_with("/dev/shm") {
                dirs.push(p);
            } else if e.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(p);
            }
        }
    }
    found
}

fn assert_no_panic(what: &str, text: &str) {
    for bad in ["panicked", "failed printing", "RUST_BACKTRACE"] {
        assert!(!text.contains(bad), "{what} has {bad:?}:\n{text}");
    }
}

fn assert_domain_clean(d: &TestDomain) {
    let left = ipc::domain_files(d.domain()).unwrap();
    assert!(left.is_empty(), "files left behind: {left:?}");
    let lock = ipc::lock_path(d.domain());
    assert!(!lock.exists(), "lock file left behind: {}", lock.display());
}

// ---------------------------------------------------------------- finding 1

#[test]
fn two_users_run_one_domain_name_at_once() {
    if !is_root() {
        println!("SKIPPED: needs root to run a launch as uid {OTHER_UID} (setpriv)");
        return;
    }
    let d = TestDomain::new("users");
    let (mine, theirs) = (report_path(&d, "me"), report_path(&d, "nobody"));
    let my_args = launch_args(&d, "lockstep", 2.0, &mine);
    let their_args = launch_args(&d, "lockstep", 2.0, &theirs);
    let t0 = Instant::now();
    let (me, them) = std::thread::scope(|s| {
        let a = s.spawn(|| run(tools(&strs(&my_args)), Some(mine.as_path())));
        let b = s.spawn(|| {
            run(
                tools_as(OTHER_UID, &strs(&their_args)),
                Some(theirs.as_path()),
            )
        });
        (a.join().unwrap(), b.join().unwrap())
    });
    println!(
        "both launches in {:.1} s (mine {:.1} s, nobody's {:.1} s)",
        t0.elapsed().as_secs_f64(),
        me.wall_s,
        them.wall_s
    );
    for (who, l) in [("root", &me), ("nobody", &them)] {
        assert_eq!(l.code, Some(0), "{who}: {}\n{}", l.stderr, l.stdout);
        assert_eq!(l.report["ticks"], 2000, "{who}");
        assert_eq!(l.report["messages"]["lost"], 0, "{who}");
        assert_eq!(l.report["sim_plant"]["commands"], 2002, "{who}");
        assert_eq!(l.report["failures"], serde_json::json!([]), "{who}");
        assert_no_panic(who, &l.stderr);
    }
    // Same configuration and seed: a run that saw the other's messages
    // would differ.
    assert_eq!(
        me.report["telemetry_digest"],
        them.report["telemetry_digest"]
    );
    // nobody's files were its own, under its own root, and are gone.
    let root = PathBuf::from(format!("/tmp/iceoryx2-{OTHER_UID}"));
    let m = std::fs::symlink_metadata(&root).unwrap();
    assert_eq!(m.uid(), OTHER_UID);
    assert_eq!(m.mode() & 0o777, 0o700, "{:o}", m.mode());
    assert!(files_of(OTHER_UID, d.name()).is_empty());
    assert_domain_clean(&d);
}

#[test]
fn a_foreign_file_or_root_directory_is_refused_with_the_fix() {
    let d = TestDomain::new("foreign");
    // Our own files of a domain in /dev/shm are ours alone, iceoryx2's
    // 0666 node counter included (the rest is under our 0700 root).
    {
        let bus = ipc::Bus::new(d.domain(), "probe").unwrap();
        let files = ipc::domain_files(d.domain()).unwrap();
        println!("files of a node: {files:?}");
        let shm: Vec<_> = files.iter().filter(|f| f.starts_with("/dev/shm")).collect();
        assert!(!shm.is_empty(), "{files:?}");
        for f in shm {
            let m = std::fs::symlink_metadata(f).unwrap();
            assert_eq!(m.uid(), ipc::uid(), "{}", f.display());
            assert_eq!(m.mode() & 0o077, 0, "{} is {:o}", f.display(), m.mode());
        }
        drop(bus);
    }
    ipc::remove_domain_files(d.domain()).unwrap();
    let root = ipc::root_dir();
    let m = std::fs::symlink_metadata(&root).unwrap();
    assert_eq!(m.mode() & 0o777, 0o700, "{:o}", m.mode());

    if !is_root() {
        println!("SKIPPED (the rest): needs root to make files of another user");
        return;
    }
    // A file of another user under our prefix (as a local user can make
    // one in /dev/shm) would fail every node of the domain.
    let planted = PathBuf::from(format!(
        "/dev/shm/{}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
        ipc::file_prefix(d.domain())
    ));
    std::fs::write(&planted, b"garbage").unwrap();
    std::fs::set_permissions(&planted, std::fs::Permissions::from_mode(0o666)).unwrap();
    let c = std::ffi::CString::new(planted.to_str().unwrap()).unwrap();
    // SAFETY: chown(2) on a path we made.
    assert_eq!(unsafe { libc::chown(c.as_ptr(), OTHER_UID, OTHER_UID) }, 0);
    let report = report_path(&d, "foreign");
    let l = run(
        tools(&strs(&launch_args(&d, "lockstep", 0.5, &report))),
        Some(report.as_path()),
    );
    let _ = std::fs::remove_file(&planted);
    assert_eq!(l.code, Some(3), "{}", l.stderr);
    let want = format!(
        "{} is owned by uid {OTHER_UID}, not you (uid 0): remove it (`rm {}`) or use another \
         --domain",
        planted.display(),
        planted.display()
    );
    assert!(l.stderr.contains(&want), "want {want:?} in\n{}", l.stderr);
    assert!(!l.stdout.contains("ticks"), "nothing ran: {}", l.stdout);
    // Removed, the domain works again.
    let l = run(
        tools(&strs(&launch_args(&d, "lockstep", 0.5, &report))),
        Some(report.as_path()),
    );
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    assert_eq!(l.report["ticks"], 500);
    assert_domain_clean(&d);

    // A root directory of another user (made before this user's first
    // run): uid 65533 finds /tmp/iceoryx2-65533 owned by root.
    let uid = 65533;
    let theirs = PathBuf::from(format!("/tmp/iceoryx2-{uid}"));
    let _ = std::fs::remove_dir_all(&theirs);
    std::fs::create_dir(&theirs).unwrap();
    let r = std::env::temp_dir().join(format!("motion-boundary-{}-65533.json", d.name()));
    let l = run(
        tools_as(uid, &strs(&launch_args(&d, "lockstep", 0.5, &r))),
        Some(r.as_path()),
    );
    let _ = std::fs::remove_dir_all(&theirs);
    assert_eq!(l.code, Some(3), "{}", l.stderr);
    let want = format!(
        "{} is owned by uid 0, not you (uid {uid})",
        theirs.display()
    );
    assert!(l.stderr.contains(&want), "want {want:?} in\n{}", l.stderr);
    assert!(l.stderr.contains("rm -rf"), "{}", l.stderr);
}

// ---------------------------------------------------------------- finding 2

#[test]
fn two_launches_at_once_in_one_domain_exactly_one_runs() {
    let d = TestDomain::new("race");
    // A holder of the lock refuses a launch at once, by name.
    {
        let holder = format!("the boundary test pid {}", std::process::id());
        let lock = ipc::DomainLock::acquire(d.domain(), &holder).unwrap();
        assert!(lock.path().exists());
        let r = report_path(&d, "held");
        let l = run(
            tools(&strs(&launch_args(&d, "lockstep", 1.0, &r))),
            Some(r.as_path()),
        );
        assert_eq!(l.code, Some(3), "{}", l.stderr);
        let want = format!(
            "domain \"{}\" is in use by {holder}; use another --domain",
            d.name()
        );
        assert!(l.stderr.contains(&want), "want {want:?} in\n{}", l.stderr);
        // A second lock in this process is refused too.
        let again = ipc::DomainLock::acquire(d.domain(), "again").unwrap_err();
        assert!(again.to_string().contains(&holder), "{again}");
    }
    assert!(!ipc::lock_path(d.domain()).exists());

    // Two launches started together: one runs all its ticks, the other is
    // refused at once with the first one's pid.
    let (ra, rb) = (report_path(&d, "a"), report_path(&d, "b"));
    let (aa, ab) = (
        launch_args(&d, "lockstep", 3.0, &ra),
        launch_args(&d, "lockstep", 3.0, &rb),
    );
    let go = std::sync::Barrier::new(2);
    let (la, lb) = std::thread::scope(|s| {
        let ja = s.spawn(|| {
            go.wait();
            run(tools(&strs(&aa)), Some(ra.as_path()))
        });
        let jb = s.spawn(|| {
            go.wait();
            run(tools(&strs(&ab)), Some(rb.as_path()))
        });
        (ja.join().unwrap(), jb.join().unwrap())
    });
    println!("launch a {:.1} s, launch b {:.1} s", la.wall_s, lb.wall_s);
    let (won, lost) = match (la.code, lb.code) {
        (Some(0), _) => (&la, &lb),
        _ => (&lb, &la),
    };
    assert_eq!(
        won.code,
        Some(0),
        "neither launch ran; a ({:?}):\n{}\nb ({:?}):\n{}",
        la.code,
        la.stderr,
        lb.code,
        lb.stderr
    );
    assert_eq!(won.report["ticks"], 3000);
    assert_eq!(won.report["sim_plant"]["commands"], 3002);
    assert_eq!(won.report["monitor"]["telemetry_lost"], 0);
    assert_eq!(lost.code, Some(3), "{}\n{}", lost.stderr, won.stderr);
    assert!(
        lost.stderr.contains("is in use by tools launch pid")
            && lost.stderr.contains("use another --domain"),
        "{}",
        lost.stderr
    );
    assert!(lost.report.is_null(), "the refused launch wrote no report");
    assert_domain_clean(&d);
}

// ---------------------------------------------------------------- finding 3

/// Read a child's pipe to the end on a thread.
fn drain(r: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut r) = r {
            let _ = r.read_to_string(&mut s);
        }
        s
    })
}

/// Wait up to `timeout` for `child`; kill it (and fail) if it does not end.
fn wait_for(child: &mut Child, timeout: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > timeout {
            let _ = child.kill();
            panic!("the process did not end within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Wait until the run of `d` has its processes up (launcher's monitor,
/// controller's two nodes, plant) and has run a little.
fn wait_running(d: &TestDomain, child: &mut Child) {
    let t0 = Instant::now();
    while ipc::live_nodes(d.domain()).unwrap_or(0) < 4 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the launch ended before it ran"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the run never came up"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(700));
    println!("run up after {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn sigint_or_sigterm_to_the_launch_group_stops_it_cleanly() {
    for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let d = TestDomain::new(&format!("sig{sig}"));
        let r = report_path(&d, "sig");
        let _ = std::fs::remove_file(&r);
        let mut cmd = tools(&strs(&launch_args(&d, "lockstep", 600.0, &r)));
        cmd.process_group(0)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().unwrap();
        let (out, err) = (drain(child.stdout.take()), drain(child.stderr.take()));
        wait_running(&d, &mut child);
        let pgid = child.id() as libc::pid_t;
        let t0 = Instant::now();
        // SAFETY: kill(2) on the process group of our own child, as a
        // terminal sends Ctrl-C.
        assert_eq!(unsafe { libc::kill(-pgid, sig) }, 0);
        let status = wait_for(&mut child, Duration::from_secs(60));
        println!(
            "{name}: stopped {:.2} s after the signal",
            t0.elapsed().as_secs_f64()
        );
        let (stdout, stderr) = (out.join().unwrap(), err.join().unwrap());
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&r).unwrap_or_default())
                .unwrap_or_default();
        let _ = std::fs::remove_file(&r);
        assert_eq!(status.code(), Some(130), "{name}: {stderr}");
        assert!(
            stdout.contains("launch: lockstep") && stdout.contains("interrupted"),
            "{name}: the summary: {stdout}"
        );
        assert!(stderr.contains("interrupted"), "{name}: {stderr}");
        assert_no_panic(name, &stderr);
        assert_no_panic(name, &stdout);
        // The launcher read every child's report to the end.
        assert!(!stderr.contains("Broken pipe"), "{name}: {stderr}");
        assert_eq!(report["interrupted"], true, "{name}");
        assert_eq!(report["failures"], serde_json::json!([]), "{name}");
        assert!(report["ticks"].as_u64().unwrap() > 0, "{name}");
        assert_eq!(report["exit_codes"]["controller"], 0, "{name}");
        assert_eq!(report["exit_codes"]["sim_plant"], 0, "{name}");
        assert_eq!(report["controller"]["exit"], "stopped by signal", "{name}");
        assert_domain_clean(&d);
    }
}

#[test]
fn a_closed_stdout_panics_neither_the_launcher_nor_the_controller() {
    let d = TestDomain::new("epipe");
    let r = report_path(&d, "epipe");
    // The launcher: stdout a pipe whose reader is gone.
    let mut cmd = tools(&strs(&launch_args(&d, "lockstep", 1.0, &r)));
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().unwrap();
    drop(child.stdout.take());
    let err = drain(child.stderr.take());
    let status = wait_for(&mut child, Duration::from_secs(120));
    let stderr = err.join().unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r).unwrap_or_default()).unwrap_or_default();
    let _ = std::fs::remove_file(&r);
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert_no_panic("tools launch", &stderr);
    assert_eq!(report["ticks"], 1000);
    assert_domain_clean(&d);

    // The controller run by hand with a closed stdout.
    let b = bins();
    let mut ctrl = Command::new(&b.controller)
        .current_dir(&b.root)
        .args([
            "--config",
            "config/controller-maps.toml",
            "--plant",
            "config/maps.toml",
        ])
        .args(["--mode", "lockstep", "--domain", d.name(), "--ticks", "200"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(ctrl.stdout.take());
    let cerr = drain(ctrl.stderr.take());
    let mut plant = Command::new(&b.sim_plant)
        .current_dir(&b.root)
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
    let status = wait_for(&mut ctrl, Duration::from_secs(60));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(plant.id() as libc::pid_t, libc::SIGTERM) };
    let _ = wait_for(&mut plant, Duration::from_secs(30));
    let cerr = cerr.join().unwrap();
    assert_eq!(status.code(), Some(0), "{cerr}");
    assert_no_panic("controller", &cerr);
    assert!(cerr.contains("could not be written to stdout"), "{cerr}");
    ipc::remove_domain_files(d.domain()).unwrap();
}

// ---------------------------------------------------------------- finding 4

/// Pids of the processes whose parent is `ppid` and whose name is `comm`.
fn children_named(ppid: u32, comm: &str) -> Vec<u32> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = &stat[open + 1..close];
        let parent = stat[close + 2..].split(' ').nth(1);
        if name == comm && parent == Some(ppid.to_string().as_str()) {
            found.push(stat[..open].trim().parse().unwrap());
        }
    }
    found
}

#[test]
fn a_run_that_went_wrong_exits_1_with_the_reason() {
    let d = TestDomain::new("wrong");
    let r = report_path(&d, "wrong");
    let _ = std::fs::remove_file(&r);
    let mut cmd = tools(&strs(&launch_args(&d, "lockstep", 600.0, &r)));
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().unwrap();
    let (out, err) = (drain(child.stdout.take()), drain(child.stderr.take()));
    wait_running(&d, &mut child);
    // The plant dies mid-run.
    let plants = children_named(child.id(), "sim-plant");
    assert_eq!(plants.len(), 1, "{plants:?}");
    // SAFETY: kill(2) on a child of our child.
    unsafe { libc::kill(plants[0] as libc::pid_t, libc::SIGKILL) };
    let status = wait_for(&mut child, Duration::from_secs(120));
    let (stdout, stderr) = (out.join().unwrap(), err.join().unwrap());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r).unwrap_or_default()).unwrap_or_default();
    let _ = std::fs::remove_file(&r);
    println!("stderr:\n{stderr}");
    assert_eq!(status.code(), Some(1), "{stderr}");
    let failures: Vec<&str> = report["failures"]
        .as_array()
        .expect("failures in the report")
        .iter()
        .filter_map(|f| f.as_str())
        .collect();
    assert!(
        failures.iter().any(|f| f.contains("sim-plant")),
        "{failures:?}"
    );
    assert!(
        failures.iter().any(|f| f.contains("of 600000 ticks")),
        "{failures:?}"
    );
    let line = stderr
        .lines()
        .find(|l| l.starts_with("error: run failed: "))
        .unwrap_or_else(|| panic!("no reason on stderr: {stderr}"));
    for f in &failures {
        assert!(line.contains(f), "{f:?} not in {line:?}");
    }
    assert!(stdout.contains("launch: lockstep"), "the summary: {stdout}");
    assert_no_panic("tools launch", &stderr);
    assert_domain_clean(&d);
}

// ---------------------------------------------------------------- finding 5

#[test]
fn bad_flags_and_outputs_are_refused_before_anything_starts() {
    let d = TestDomain::new("flags");
    let dir = std::env::temp_dir().join(format!("motion-boundary-dir-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = format!("/nonexistent-{}/r.json", std::process::id());
    let dirs = dir.display().to_string();
    let base = ["launch", "--domain", d.name(), "--mode", "lockstep"];
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["--duration", "-1"],
            vec!["--duration", "-1", "greater than 0 and at most 86400"],
        ),
        (
            vec!["--duration", "1e9"],
            vec!["--duration", "greater than 0 and at most 86400"],
        ),
        (
            vec!["--duration", "soon"],
            vec!["--duration", "not a number"],
        ),
        (
            vec!["--duration", "1e-9"],
            vec!["--duration", "one control period", "0.001 s"],
        ),
        (
            vec!["--duration", "1", "--json", missing.as_str()],
            vec!["--json", "does not exist"],
        ),
        (
            // The old spelling is a hidden alias of `--json`.
            vec!["--duration", "1", "--report", dirs.as_str()],
            vec!["--json", "is a directory"],
        ),
        (
            vec!["--duration", "1", "--record", "/proc/motion-boundary.csv"],
            vec!["--record", "cannot be written"],
        ),
    ];
    for (extra, want) in cases {
        let mut args = base.to_vec();
        args.extend(&extra);
        let l = run(tools(&args), None);
        assert_eq!(l.code, Some(2), "{extra:?}: {}", l.stderr);
        for w in want {
            assert!(
                l.stderr.contains(w),
                "{extra:?}: want {w:?} in {}",
                l.stderr
            );
        }
        assert!(!l.stderr.contains("unexpected argument"), "{}", l.stderr);
        assert!(
            !l.stderr.contains("controller:"),
            "nothing started: {}",
            l.stderr
        );
        assert!(l.stdout.is_empty(), "{}", l.stdout);
        assert_domain_clean(&d);
    }
    assert!(!Path::new(&missing).exists());
    let _ = std::fs::remove_dir_all(&dir);
    // The help names the exit codes.
    let h = run(tools(&["launch", "--help"]), None);
    assert_eq!(h.code, Some(0));
    for w in ["Exit codes:", "130", "interrupted"] {
        assert!(h.stdout.contains(w), "{}", h.stdout);
    }
}
