//! Helpers for the cross-process integration tests: fresh workspace
//! binaries, one iceoryx2 domain per test, clean-up.
//!
//! # How the binaries get built
//!
//! The tests run the real `tools`, `controller` and `sim-plant` executables
//! as separate processes, the way users launch them. Cargo has no stable way
//! for one package's tests to depend on another package's binaries, so
//! [`bins`] runs, once per test executable,
//!
//! ```text
//! cargo test --no-run --workspace [--release | --profile P] --target-dir T
//! ```
//!
//! with the profile and target directory the test executable itself was built
//! with (read from its path, `T/<profile>/deps/<test>`), and then uses
//! `T/<profile>/<name>`. `test --no-run --workspace` compiles exactly the
//! units `cargo test --workspace` compiles, with the same feature
//! unification (dev-dependencies included), and that set contains the three
//! binaries because `controller`, `sim-plant` and `tools` each have
//! integration tests (whose `CARGO_BIN_EXE_*` need them). So under
//! `cargo test --release --workspace` everything is already fresh and the
//! call returns in a second; a narrower `cargo build --bins -p ...` selects
//! other units and features and would rebuild the libraries a second time
//! (seen here: +200 s). Under `cargo test -p motion-tests` it builds or
//! refreshes them, so a test never runs a stale binary. This cannot deadlock on cargo's build-directory lock:
//! cargo releases it when compilation ends, before it runs any test
//! executable (checked with cargo 1.9x: a test that runs `cargo build` on its
//! own target directory completes). Test executables of one `cargo test` run
//! one after another, so two of these builds never race.
//!
//! # Domains and files
//!
//! Every test uses its own [`TestDomain`] (name from the test, the process
//! id and a counter), so tests running in parallel never share services;
//! dropping it removes the domain's files from `/dev/shm` and
//! `/tmp/iceoryx2` ([`shared_msgs::ipc::remove_domain_files`]).
#![deny(missing_docs)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};

use shared_msgs::Domain;

/// Paths of the workspace binaries and the workspace root.
#[derive(Debug, Clone)]
pub struct Bins {
    /// `tools`.
    pub tools: PathBuf,
    /// `controller`.
    pub controller: PathBuf,
    /// `sim-plant`.
    pub sim_plant: PathBuf,
    /// The workspace root (where `config/` is).
    pub root: PathBuf,
}

fn profile_and_target_dir() -> (String, PathBuf) {
    let exe = std::env::current_exe().expect("the test executable has a path");
    // T/<profile>/deps/<test>
    let deps = exe.parent().expect("deps directory");
    let profile_dir = deps.parent().expect("profile directory");
    let target = profile_dir.parent().expect("target directory");
    let profile = profile_dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("debug")
        .to_string();
    (profile, target.to_path_buf())
}

/// Build (or refresh) the binaries once, then return their paths.
///
/// # Panics
/// If the build fails (its output is shown).
pub fn bins() -> &'static Bins {
    static BINS: OnceLock<Bins> = OnceLock::new();
    BINS.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .expect("workspace root")
            .to_path_buf();
        let (profile, target) = profile_and_target_dir();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(&root)
            .args(["test", "--no-run", "--workspace"]);
        match profile.as_str() {
            "debug" => {}
            "release" => {
                cmd.arg("--release");
            }
            p => {
                cmd.args(["--profile", p]);
            }
        }
        cmd.arg("--target-dir").arg(&target);
        let out = cmd.output().expect("run cargo build");
        assert!(
            out.status.success(),
            "building the workspace binaries failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let dir = target.join(&profile);
        Bins {
            tools: dir.join("tools"),
            controller: dir.join("controller"),
            sim_plant: dir.join("sim-plant"),
            root,
        }
    })
}

/// A domain of its own for one test, and a directory of its own for the
/// test's files (recordings, configs, reports, fault traces: see
/// [`Self::work`]); the domain's files are removed on drop, and so is the
/// directory when the test passes.
#[derive(Debug)]
pub struct TestDomain(Domain, WorkDir);

impl TestDomain {
    /// `t-<tag>-<pid>-<n>`, with the directory `motion-t-<tag>-<n>-<pid>`.
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let name = format!("t-{tag}-{}-{n}", std::process::id());
        let dir = WorkDir::new(&format!("t-{tag}-{n}"));
        Self(
            Domain::new(&name).expect("test domain names are valid"),
            dir,
        )
    }

    /// The test's directory.
    pub fn work(&self) -> &WorkDir {
        &self.1
    }

    /// Where the controller of this test writes its fault traces (pass it
    /// as `--trace-dir`): inside [`Self::work`], not the user's default
    /// `motion-traces-UID`.
    pub fn trace_dir(&self) -> PathBuf {
        self.1.join("traces")
    }

    /// The domain.
    pub fn domain(&self) -> &Domain {
        &self.0
    }

    /// Its name, for `--domain`.
    pub fn name(&self) -> &str {
        self.0.as_str()
    }
}

impl Drop for TestDomain {
    fn drop(&mut self) {
        let _ = shared_msgs::ipc::remove_domain_files(&self.0);
    }
}

/// A fresh directory of one test, `motion-<tag>-<pid>` in the temporary
/// directory, removed on drop when the test passes (kept for a look when it
/// fails).
#[derive(Debug)]
pub struct WorkDir(PathBuf);

impl WorkDir {
    /// Create it empty.
    pub fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("motion-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("a test directory in the temporary directory");
        Self(d)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// A path inside it.
    pub fn join(&self, p: impl AsRef<Path>) -> PathBuf {
        self.0.join(p)
    }

    /// Write `text` to the file `name` inside it; its path.
    pub fn file(&self, name: &str, text: &str) -> PathBuf {
        let p = self.join(name);
        std::fs::write(&p, text).expect("a file in the test directory");
        p
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A finished `tools launch`.
#[derive(Debug)]
pub struct Launch {
    /// Exit status.
    pub code: Option<i32>,
    /// The report (`--json FILE` parsed), `Null` if none was written.
    pub report: serde_json::Value,
    /// The summary on stdout.
    pub stdout: String,
    /// Everything on stderr.
    pub stderr: String,
}

/// `tools` with `args`, from the workspace root, ready to run. `CARGO` is
/// removed from its environment: [`bins`] already built everything, and a
/// `tools` that sees `CARGO` would rebuild the binaries itself, in another
/// feature set than `cargo test --workspace` built them in.
pub fn tools_command(args: &[&str]) -> Command {
    let b = bins();
    let mut c = Command::new(&b.tools);
    c.current_dir(&b.root).args(args).env_remove("CARGO");
    c
}

/// Run `tools` with `args` from the workspace root.
pub fn tools(args: &[&str]) -> Output {
    tools_command(args).output().expect("run tools")
}

/// `tools launch --domain D --mode M --duration S --json R extra...`;
/// the report is read from R (stdout has the summary).
pub fn launch(domain: &TestDomain, mode: &str, duration: f64, extra: &[&str]) -> Launch {
    // `--duration=X`, so a negative value reaches the launcher's own check.
    let d = format!("--duration={duration}");
    let report = domain.work().join("report.json");
    let _ = std::fs::remove_file(&report);
    let r = report.display().to_string();
    let traces = domain.trace_dir().display().to_string();
    let mut args = vec![
        "launch",
        "--domain",
        domain.name(),
        "--mode",
        mode,
        &d,
        "--json",
        &r,
    ];
    if !extra.contains(&"--trace-dir") {
        args.extend_from_slice(&["--trace-dir", &traces]);
    }
    args.extend_from_slice(extra);
    let out = tools(&args);
    let text = std::fs::read_to_string(&report).unwrap_or_default();
    let _ = std::fs::remove_file(&report);
    Launch {
        code: out.status.code(),
        report: serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The name of a CSV header column without its `[unit]`.
pub fn column_name(h: &str) -> &str {
    controller::daemon::telemetry::column_name(h)
}

/// A telemetry CSV recording without its wall-clock timing columns
/// ([`controller::daemon::telemetry::TIMING_COLUMNS`]), as rows of fields
/// (header first).
pub fn deterministic_columns(csv: &str) -> Vec<Vec<String>> {
    let timing = controller::daemon::telemetry::TIMING_COLUMNS;
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|i| !timing.contains(&column_name(header[*i])))
        .collect();
    let mut rows = vec![keep.iter().map(|&i| header[i].to_string()).collect()];
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        rows.push(
            keep.iter()
                .map(|&i| f.get(i).copied().unwrap_or("").to_string())
                .collect(),
        );
    }
    rows
}
