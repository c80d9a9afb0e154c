//! Finding and running the workspace binaries (`controller`, `sim-plant`)
//! as child processes, and the files the tools use by default.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A binary or file could not be found or started.
#[derive(Debug, thiserror::Error)]
pub enum ProcError {
    /// The binary is not next to the `tools` binary.
    #[error(
        "cannot find the `{name}` binary next to {dir} (build the workspace first: \
         `cargo build --release`, or run through `cargo run --release -p tools -- ...`)"
    )]
    Missing {
        /// Binary name.
        name: String,
        /// Where it was looked for.
        dir: String,
    },
    /// Bringing the binaries up to date failed.
    #[error(
        "cannot bring `{name}` up to date: `cargo build -p tools -p controller -p sim-plant` failed (its errors \
         are above); fix them, or run the built `tools` binary directly to use the binaries as \
         they are"
    )]
    Build {
        /// Binary name.
        name: String,
    },
    /// Spawning failed.
    #[error("cannot start {path}: {reason}")]
    Spawn {
        /// The binary.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// A default file could not be found.
    #[error("cannot find {what} {name:?} in ./config or {root}/config; pass it explicitly")]
    NoFile {
        /// What it is.
        what: &'static str,
        /// File name.
        name: String,
        /// Workspace root looked in.
        root: String,
    },
}

/// The directory of the running `tools` binary (the workspace's
/// `target/<profile>`, where cargo puts every binary of the workspace).
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Path of the workspace binary `name`.
///
/// Under `cargo run` (the `CARGO` variable is set; `cargo run -p tools`
/// builds only `tools`) the two binaries are brought up to date first, once
/// per process, by `cargo build --profile <this profile> -p tools -p
/// controller -p sim-plant --bins`: a stale `controller` from before an
/// edit would otherwise run silently. With `tools` in the selection the
/// features resolve as in the `cargo run -p tools` that started us
/// (`tools` enables the controller's `reference` feature), so the libraries
/// `tools` was just built with are reused rather than built a second time. Cargo knows every source, feature and the lock file, so asking
/// it is exact where comparing file times would not be (a changed
/// dependency or feature leaves every mtime alone), and on fresh binaries it
/// is a no-op of about a second. Without cargo (a `tools` run directly) the
/// binaries next to it are used as they are.
pub fn binary(name: &str) -> Result<PathBuf, ProcError> {
    static BUILT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    if let Some(cargo) = std::env::var_os("CARGO")
        && !*BUILT.get_or_init(|| build_binaries(&cargo))
    {
        return Err(ProcError::Build { name: name.into() });
    }
    find_binary(name).ok_or_else(|| ProcError::Missing {
        name: name.into(),
        dir: bin_dir().display().to_string(),
    })
}

/// `cargo build --profile P -p controller -p sim-plant --bins` in this
/// `tools`'s profile;
/// `false` if it failed (cargo's errors are on stderr).
fn build_binaries(cargo: &std::ffi::OsStr) -> bool {
    // target/<profile>, or target/<profile>/deps for a test binary.
    let mut dir = bin_dir();
    if dir.file_name().is_some_and(|d| d == "deps") {
        dir.pop();
    }
    let profile = match dir.file_name().and_then(|d| d.to_str()) {
        Some("debug") | None => "dev".to_string(),
        Some(p) => p.to_string(),
    };
    // The target directory this `tools` lives in, whatever CARGO_TARGET_DIR
    // the shell has now.
    let target = dir.parent().map(Path::to_path_buf);
    eprintln!(
        "tools: bringing controller and sim-plant up to date \
         (cargo build --profile {profile} -p tools -p controller -p sim-plant --bins)"
    );
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--profile", &profile])
        .args([
            "-p",
            "tools",
            "-p",
            "controller",
            "-p",
            "sim-plant",
            "--bins",
        ])
        .current_dir(workspace_root());
    if let Some(t) = target {
        cmd.arg("--target-dir").arg(t);
    }
    cmd.status().map(|s| s.success()).unwrap_or(false)
}

fn find_binary(name: &str) -> Option<PathBuf> {
    let dir = bin_dir();
    // A test binary runs from target/<profile>/deps: look one level up too.
    [dir.clone(), dir.join("..")]
        .into_iter()
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// The workspace root this `tools` was built from.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// `config/<name>` from the current directory, else from the workspace.
pub fn config_file(what: &'static str, name: &str) -> Result<PathBuf, ProcError> {
    let local = Path::new("config").join(name);
    if local.is_file() {
        return Ok(local);
    }
    let root = workspace_root();
    let p = root.join("config").join(name);
    if p.is_file() {
        return Ok(p);
    }
    Err(ProcError::NoFile {
        what,
        name: name.into(),
        root: root.display().to_string(),
    })
}

/// A running child whose stdout is collected line by line (its stderr goes
/// to ours, prefixed by nothing: both children prefix their messages).
#[derive(Debug)]
pub struct Running {
    /// Short name for messages.
    pub name: &'static str,
    child: Child,
    stdout: Option<std::thread::JoinHandle<Vec<String>>>,
}

/// A child that has ended.
#[derive(Debug)]
pub struct Finished {
    /// Short name.
    pub name: &'static str,
    /// Exit status.
    pub status: ExitStatus,
    /// Its stdout lines.
    pub stdout: Vec<String>,
    /// It was killed after not stopping on SIGTERM.
    pub killed: bool,
}

impl Finished {
    /// Exit code, or 128 + signal, as a shell shows it.
    pub fn code(&self) -> i32 {
        use std::os::unix::process::ExitStatusExt;
        self.status
            .code()
            .unwrap_or_else(|| 128 + self.status.signal().unwrap_or(0))
    }

    /// The last stdout line that parses as a JSON object.
    pub fn json(&self) -> Option<serde_json::Value> {
        self.stdout.iter().rev().find_map(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .filter(|v| v.is_object())
        })
    }
}

/// Start `path args...` in a process group of its own, so a Ctrl-C in the
/// terminal (SIGINT to the foreground group) reaches only the launcher,
/// which stops its children in order ([`Running::stop`]). Should the
/// launcher die without stopping it, the child gets SIGTERM
/// (`PR_SET_PDEATHSIG`), its clean stop.
pub fn spawn(name: &'static str, path: &Path, args: &[String]) -> Result<Running, ProcError> {
    use std::os::unix::process::CommandExt;
    // SAFETY: getpid(2) has no preconditions.
    let parent = unsafe { libc::getpid() };
    let mut cmd = Command::new(path);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .process_group(0);
    // SAFETY: between fork and exec the closure calls only prctl(2),
    // getppid(2) and _exit(2), all async-signal-safe, and allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong);
            // The launcher died before the prctl: it cannot stop us.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().map_err(|e| ProcError::Spawn {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let out = child.stdout.take().expect("piped stdout");
    let stdout = std::thread::spawn(move || read_lines(out));
    Ok(Running {
        name,
        child,
        stdout: Some(stdout),
    })
}

fn read_lines(r: impl Read) -> Vec<String> {
    BufReader::new(r).lines().map_while(Result::ok).collect()
}

impl Running {
    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// `Some` once it has exited.
    pub fn try_finished(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Send SIGTERM.
    pub fn terminate(&self) {
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }

    /// Wait up to `timeout` for it to exit, then SIGKILL it.
    pub fn wait(mut self, timeout: Duration) -> Finished {
        let start = Instant::now();
        let mut killed = false;
        let status = loop {
            if let Some(s) = self.try_finished() {
                break s;
            }
            if start.elapsed() > timeout {
                let _ = self.child.kill();
                killed = true;
                break self.child.wait().expect("wait for a killed child");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let stdout = self
            .stdout
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        Finished {
            name: self.name,
            status,
            stdout,
            killed,
        }
    }

    /// SIGTERM, then [`Running::wait`].
    pub fn stop(self, timeout: Duration) -> Finished {
        self.terminate();
        self.wait(timeout)
    }
}
