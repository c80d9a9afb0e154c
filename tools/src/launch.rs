//! `tools launch`: run `sim-plant` and `controller` as separate processes,
//! watch the run from outside, stop them, report.
//!
//! The launcher subscribes to `<domain>/controller/telemetry` and
//! `<domain>/plant/truth` before starting the children and computes the
//! true tracking error: the controller's reference at each tick against the
//! plant's true output at the same time (lockstep: the truth sample of that
//! very frame; real time: cubic Hermite interpolation between the two truth
//! samples around the tick, from their positions and velocities).
//!
//! Order: the controller starts first (it waits for the plant's first
//! frame), then the plant, so the plant's command watchdog does not trip at
//! start. Lockstep runs exactly `duration x rate` ticks (`controller
//! --ticks`); real time runs for `duration` wall-clock seconds from the
//! loop's first tick and stops the controller with SIGTERM (safe stop,
//! report), then the plant.
//!
//! One launch per domain: the launcher holds the domain's
//! [`ipc::DomainLock`] for the whole run, and refuses a domain with live
//! processes (a controller or plant started by hand).
//!
//! `tools launch` prints a short summary for people on stdout; the JSON
//! report goes to `--json FILE.json` only. The children run in their own
//! process group, so a Ctrl-C in the terminal (SIGINT) reaches the launcher
//! alone; it, or SIGTERM, ends the run early and cleanly: both children are
//! stopped in order, the summary is printed and the report written, with
//! `interrupted: true`, and the exit code is 130 ([`exit_code`]). A run that
//! went wrong exits 1 and lists why in `failures` ([`run_failures`]).
//!
//! Report keys (stable): `mode`, `ticks`, `period_ns`, `overruns`,
//! `missed_ticks`, `wake_latency_ns`, `compute_ns` and `e2e_latency_ns` (each
//! `p50`, `p99`, `p999`, `max`, ns), `loop_allocations`, `messages` (`lost`,
//! `invalid`, `received`, `edges_lost`), `tracking_rms` and `tracking_max`
//! (per axis, plant length unit), `tracking_samples`, `length_unit`,
//! `exit_codes` (`controller`, `sim_plant`), `telemetry_digest`, `monitor`,
//! `governor`, `estimator`, `interrupted`, `failures` (one line per thing
//! that went wrong, empty for a good run), what the telemetry says of the
//! governor (`qp_ticks`, `qp_fallbacks`, `saturated_ticks`, `cycle_time_s`:
//! first tick flagged `DONE` minus the first tick, null if never,
//! `max_contour_error_estimate`, the governor's own contour error, and
//! `contour_bound`, null unless the governor is `contour-mpc`), and the
//! children's own reports under `controller` and `sim_plant`.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use controller::config::{ControllerConfig, GovernorKind};
use shared_msgs::ipc::{self, Bus};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{Domain, MAX_AXES, SequenceTracker, status_bits};

use crate::procs::{self, Finished, ProcError};

pub use shared_msgs::rt::ClockMode as Mode;

/// The exit codes, for `tools launch --help`.
const EXIT_CODES_HELP: &str = "\
Exit codes:
  0    the run went as asked
  1    the run went wrong: no ticks, fewer ticks than asked (lockstep), a
       deadline, a child that failed, was killed or stopped early, loop
       allocations, a latched fault (one line on stderr; `failures` in the
       report)
  2    usage: a bad flag, file or output path (nothing was started)
  3    cannot start: the domain is in use, a file of it belongs to another
       user, a binary is missing
  130  interrupted by SIGINT (Ctrl-C) or SIGTERM: children stopped cleanly,
       summary and report still written";

/// `tools launch` arguments.
#[derive(Clone, Debug, clap::Args)]
#[command(after_help = EXIT_CODES_HELP)]
pub struct LaunchArgs {
    /// Clock mode.
    #[arg(long, default_value = "realtime")]
    pub mode: Mode,
    /// Run length, s (lockstep: simulated); greater than 0, at most 86400,
    /// and at least one control period.
    #[arg(
        long,
        default_value_t = 10.0,
        value_name = "S",
        allow_negative_numbers = true,
        value_parser = parse_duration
    )]
    pub duration: f64,
    /// Plant description (default: config/maps.toml).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Controller configuration (default: `STAGE.controller.toml` beside a
    /// plant file `STAGE.toml`, else `config/controller-<plant name>.toml`).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Bus domain of this run.
    #[arg(long, default_value = Domain::DEFAULT)]
    pub domain: String,
    /// Write the JSON report to this file (stdout has the summary only).
    #[arg(long = "json", value_name = "FILE.json", alias = "report")]
    pub report: Option<PathBuf>,
    /// Record every telemetry sample as CSV (written by the controller, with
    /// units in the header and FILE.csv.meta.json beside it).
    #[arg(long, value_name = "FILE.csv")]
    pub record: Option<PathBuf>,
    /// Flight recording of every input of the controller's loop (written by
    /// the controller, `controller --flight`), for `tools replay FILE`.
    #[arg(long, value_name = "FILE.flight")]
    pub flight: Option<PathBuf>,
    /// The controller's trace buffer: the last S seconds of its inputs,
    /// written out when a fault latches and on `tools dump` (0: off).
    #[arg(
        long,
        value_name = "S",
        default_value_t = 5.0,
        allow_negative_numbers = true
    )]
    pub trace_seconds: f64,
    /// Where the controller writes fault traces (default: `motion-traces-UID`
    /// in the temporary directory).
    #[arg(long, value_name = "DIR")]
    pub trace_dir: Option<PathBuf>,
    /// Do not print the human summary.
    #[arg(long)]
    pub quiet: bool,
    /// Start this bridge instead of sim-plant: a program and its own
    /// arguments, split at spaces (no shell), run with the arguments
    /// sim-plant takes appended (`--plant FILE --mode M --domain D`).
    #[arg(long, value_name = "CMD", conflicts_with = "no_plant")]
    pub bridge: Option<String>,
    /// Start no plant: run the controller against the bridge (or sim-plant)
    /// already running in the domain.
    #[arg(long)]
    pub no_plant: bool,
}

impl Default for LaunchArgs {
    fn default() -> Self {
        Self {
            mode: Mode::Realtime,
            duration: 10.0,
            plant: None,
            controller: None,
            domain: Domain::DEFAULT.into(),
            report: None,
            record: None,
            flight: None,
            trace_seconds: 5.0,
            trace_dir: None,
            quiet: false,
            bridge: None,
            no_plant: false,
        }
    }
}

/// The range of `--duration`, s.
const MAX_DURATION_S: f64 = 86_400.0;

/// What `--duration` allows, for messages.
const DURATION_RANGE: &str = "seconds, greater than 0 and at most 86400";

/// clap's parser of `--duration`: a number in range, or a message naming
/// the range (clap adds the flag and the value).
fn parse_duration(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("not a number; {DURATION_RANGE}"))?;
    if duration_ok(v) {
        Ok(v)
    } else {
        Err(format!("out of range; {DURATION_RANGE}"))
    }
}

fn duration_ok(v: f64) -> bool {
    v.is_finite() && v > 0.0 && v <= MAX_DURATION_S
}

/// Exit codes of `tools launch` (also in its `--help` and the README).
pub mod exit_code {
    /// The run went as asked.
    pub const OK: i32 = 0;
    /// The run went wrong: see `failures` in the report and the line on
    /// stderr (no ticks, fewer ticks than asked, a deadline, a child that
    /// failed or stopped early, loop allocations, a latched fault).
    pub const RUN_FAILED: i32 = 1;
    /// A bad flag, file or output path (clap's own errors exit 2 too).
    pub const USAGE: i32 = 2;
    /// The run could not start: the domain is in use, a file of it belongs
    /// to another user, a binary is missing.
    pub const CANNOT_START: i32 = 3;
    /// Stopped by SIGINT or SIGTERM (summary and report still written).
    pub const INTERRUPTED: i32 = 130;
}

/// Why a launch failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A flag's value is out of range.
    #[error("--{flag} {value}: {allowed}")]
    Flag {
        /// The flag.
        flag: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A file is wrong.
    #[error("{0}")]
    File(String),
    /// Finding or starting a binary failed.
    #[error(transparent)]
    Proc(#[from] ProcError),
    /// iceoryx2 set-up failed.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// The domain is used by a live run.
    #[error(
        "domain {domain:?} is in use by {nodes} live process(es) of another run; pass another \
         --domain or stop that run"
    )]
    DomainInUse {
        /// Domain.
        domain: String,
        /// Live nodes.
        nodes: usize,
    },
    /// `--no-plant` found no bridge, or a controller already, in the domain.
    #[error("--no-plant: {0}")]
    NoPlant(String),
    /// A child failed; the report (if any) was still printed.
    #[error("{0}")]
    Child(String),
    /// The run went wrong (its report lists `failures`).
    #[error("run failed: {}", .0.join("; "))]
    Failed(Vec<String>),
    /// SIGINT or SIGTERM stopped the run; the report was still written.
    #[error("interrupted: the run was stopped early and cleanly (report `interrupted: true`)")]
    Interrupted,
    /// Writing the report failed.
    #[error("cannot write the report {path}: {reason}")]
    Report {
        /// File.
        path: String,
        /// What the OS said.
        reason: String,
    },
}

impl LaunchError {
    /// The process exit code for this error ([`exit_code`]).
    pub fn exit_code(&self) -> i32 {
        match self {
            LaunchError::Flag { .. } | LaunchError::File(_) => exit_code::USAGE,
            LaunchError::Proc(_)
            | LaunchError::Ipc(_)
            | LaunchError::DomainInUse { .. }
            | LaunchError::NoPlant(_) => exit_code::CANNOT_START,
            LaunchError::Interrupted => exit_code::INTERRUPTED,
            LaunchError::Child(_) | LaunchError::Failed(_) | LaunchError::Report { .. } => {
                exit_code::RUN_FAILED
            }
        }
    }
}

/// Check that `path` can be written, before anything starts: its directory
/// exists, and the file can be opened for writing (created and removed
/// again if it did not exist).
pub fn check_output(flag: &'static str, path: &Path) -> Result<(), LaunchError> {
    let bad = |allowed: String| LaunchError::Flag {
        flag,
        value: path.display().to_string(),
        allowed,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(bad(format!(
            "the directory {} does not exist; create it or write elsewhere",
            dir.display()
        )));
    }
    if path.is_dir() {
        return Err(bad("is a directory; name a file".into()));
    }
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map_err(|x| bad(format!("cannot be written: {x}")))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// What the launcher saw on the bus.
#[derive(Clone, Debug, Default)]
pub struct Tracking {
    n_axes: usize,
    truth: VecDeque<(u64, [f64; MAX_AXES], [f64; MAX_AXES])>,
    pending: VecDeque<(u64, [f64; MAX_AXES])>,
    sumsq: [f64; MAX_AXES],
    max_abs: [f64; MAX_AXES],
    /// Ticks compared with the truth.
    pub samples: u64,
    /// Ticks without truth around them (before the first or after a gap).
    pub unmatched: u64,
    /// Telemetry samples received.
    pub telemetry_received: u64,
    /// Truth samples received.
    pub truth_received: u64,
    telemetry_seq: SequenceTracker,
    truth_seq: SequenceTracker,
    /// What the telemetry says of the governor.
    pub governor: GovernorStats,
}

/// The governor's side of a run, from its telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GovernorStats {
    /// Ticks that solved a QP.
    pub qp_ticks: u64,
    /// Ticks that followed the last plan (`QP_FALLBACK`).
    pub qp_fallbacks: u64,
    /// Ticks whose command was clamped (`SATURATED`).
    pub saturated_ticks: u64,
    /// Time of the first tick, ns.
    pub first_t_ns: Option<u64>,
    /// Time of the first tick flagged `DONE`, ns.
    pub done_t_ns: Option<u64>,
    /// Largest |contour error| the governor reported, length unit.
    pub max_contour_error: f64,
}

impl GovernorStats {
    /// Count one telemetry sample.
    pub fn add(&mut self, t: &shared_msgs::Telemetry) {
        let t_ns = t.header.t_ns;
        self.first_t_ns.get_or_insert(t_ns);
        if t.status & status_bits::DONE != 0 && self.done_t_ns.is_none() {
            self.done_t_ns = Some(t_ns);
        }
        self.qp_ticks += (t.qp_status != 0) as u64;
        self.qp_fallbacks += (t.status & status_bits::QP_FALLBACK != 0) as u64;
        self.saturated_ticks += (t.status & status_bits::SATURATED != 0) as u64;
        self.max_contour_error = self.max_contour_error.max(t.contour_error.abs());
    }

    /// First `DONE` minus first tick, s.
    pub fn cycle_time_s(&self) -> Option<f64> {
        Some(self.done_t_ns?.saturating_sub(self.first_t_ns?) as f64 * 1e-9)
    }
}

/// Cubic Hermite interpolation from positions and velocities at both ends.
fn hermite(t0: f64, y0: f64, v0: f64, t1: f64, y1: f64, v1: f64, t: f64) -> f64 {
    let h = t1 - t0;
    if h <= 0.0 {
        return y0;
    }
    let s = (t - t0) / h;
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * y0
        + (s3 - 2.0 * s2 + s) * h * v0
        + (-2.0 * s3 + 3.0 * s2) * y1
        + (s3 - s2) * h * v1
}

impl Tracking {
    /// Add a truth sample (time ns, outputs, their rates).
    pub fn truth(&mut self, t: u64, y: [f64; MAX_AXES], v: [f64; MAX_AXES]) {
        if self.truth.back().is_some_and(|b| b.0 >= t) {
            return;
        }
        self.truth.push_back((t, y, v));
        self.truth_received += 1;
        self.match_pending();
    }

    /// Add a controlled tick's reference.
    pub fn reference(&mut self, t: u64, r: [f64; MAX_AXES]) {
        self.pending.push_back((t, r));
        self.match_pending();
    }

    fn match_pending(&mut self) {
        while let Some(&(t, r)) = self.pending.front() {
            let (Some(first), Some(last)) = (self.truth.front(), self.truth.back()) else {
                break;
            };
            if t < first.0 {
                self.pending.pop_front();
                self.unmatched += 1;
                continue;
            }
            if t > last.0 {
                break;
            }
            // Drop truth older than the bracket.
            while self.truth.len() >= 2 && self.truth[1].0 <= t {
                self.truth.pop_front();
            }
            let a = self.truth[0];
            let b = if self.truth.len() > 1 {
                self.truth[1]
            } else {
                a
            };
            for i in 0..self.n_axes {
                let y = if a.0 == t {
                    a.1[i]
                } else {
                    hermite(
                        a.0 as f64 * 1e-9,
                        a.1[i],
                        a.2[i],
                        b.0 as f64 * 1e-9,
                        b.1[i],
                        b.2[i],
                        t as f64 * 1e-9,
                    )
                };
                let e = r[i] - y;
                self.sumsq[i] += e * e;
                self.max_abs[i] = self.max_abs[i].max(e.abs());
            }
            self.samples += 1;
            self.pending.pop_front();
        }
    }

    /// RMS error per axis.
    pub fn rms(&self) -> Vec<f64> {
        let n = self.samples.max(1) as f64;
        self.sumsq[..self.n_axes]
            .iter()
            .map(|s| (s / n).sqrt())
            .collect()
    }

    /// Largest error per axis.
    pub fn max(&self) -> Vec<f64> {
        self.max_abs[..self.n_axes].to_vec()
    }
}

fn monitor(
    domain: Domain,
    n_axes: usize,
    ready: std::sync::mpsc::Sender<Result<(), ipc::IpcError>>,
    stop: Arc<AtomicBool>,
    seen: Arc<AtomicU64>,
) -> Tracking {
    let mut tr = Tracking {
        n_axes,
        ..Default::default()
    };
    let ports = (|| {
        let bus = Bus::new(&domain, "tools-launch")?;
        let tel = bus.telemetry_subscriber()?;
        let truth = bus.truth_subscriber()?;
        Ok::<_, ipc::IpcError>((bus, tel, truth))
    })();
    let (_bus, tel, truth) = match ports {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return tr;
        }
    };
    loop {
        let finishing = stop.load(Ordering::Acquire);
        let mut got = false;
        while let Ok(Some(s)) = truth.receive() {
            got = true;
            let _ = tr.truth_seq.accept(&s.header);
            tr.truth(s.header.t_ns, s.y, s.v);
        }
        while let Ok(Some(s)) = tel.receive() {
            got = true;
            tr.telemetry_received += 1;
            seen.store(tr.telemetry_received, Ordering::Release);
            let _ = tr.telemetry_seq.accept(&s.header);
            tr.governor.add(&s);
            if s.status & (status_bits::NO_FRAMES | status_bits::SAFE_STOP) == 0 {
                tr.reference(s.header.t_ns, s.reference);
            }
        }
        if finishing && !got {
            break;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    tr
}

fn pick(v: &serde_json::Value, keys: &[&str]) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for k in keys {
        if let Some(x) = v.get(*k) {
            m.insert((*k).into(), x.clone());
        }
    }
    serde_json::Value::Object(m)
}

/// The controller configuration of a plant file when none is given:
/// `STAGE.controller.toml` beside the plant file `STAGE.toml` (what `tools
/// identify` writes), else [`default_controller_for`] of its name.
pub fn default_controller_of(plant_path: &Path, name: &str) -> Result<PathBuf, ProcError> {
    match controller_beside(plant_path) {
        Some(c) => Ok(c),
        None => default_controller_for(name),
    }
}

/// `STAGE.controller.toml` beside the plant file `STAGE.toml` (the name
/// `tools identify` gives it), if there is one.
pub fn controller_beside(plant_path: &Path) -> Option<PathBuf> {
    let beside = plant_path.with_extension("controller.toml");
    beside.is_file().then_some(beside)
}

/// The default controller configuration for a plant named `name`:
/// `controller-<name>.toml`, else `controller-<name up to the first '-'>.toml`.
pub fn default_controller_for(name: &str) -> Result<PathBuf, ProcError> {
    procs::config_file("controller config", &format!("controller-{name}.toml")).or_else(|e| {
        match name.split_once('-') {
            Some((base, _)) => {
                procs::config_file("controller config", &format!("controller-{base}.toml"))
            }
            None => Err(e),
        }
    })
}

/// Run a launch; returns the report (also when a child failed, together
/// with the error).
pub fn launch(
    args: &LaunchArgs,
) -> Result<serde_json::Value, (Option<serde_json::Value>, LaunchError)> {
    let e = |x: LaunchError| (None, x);
    if !duration_ok(args.duration) {
        return Err(e(LaunchError::Flag {
            flag: "duration",
            value: args.duration.to_string(),
            allowed: DURATION_RANGE.into(),
        }));
    }
    if !controller::daemon::flight::trace::seconds_ok(args.trace_seconds) {
        return Err(e(LaunchError::Flag {
            flag: "trace-seconds",
            value: args.trace_seconds.to_string(),
            allowed: controller::daemon::flight::trace::SECONDS_ALLOWED.into(),
        }));
    }
    let domain = Domain::new(&args.domain).map_err(|x| {
        e(LaunchError::Flag {
            flag: "domain",
            value: format!("{:?}", args.domain),
            allowed: x.to_string(),
        })
    })?;
    let plant_path = match &args.plant {
        Some(p) => p.clone(),
        None => procs::config_file("plant description", "maps.toml").map_err(|x| e(x.into()))?,
    };
    let plant = PlantDescription::from_file(&plant_path)
        .map_err(|x| e(LaunchError::File(x.to_string())))?;
    let ctrl_path = match &args.controller {
        Some(p) => p.clone(),
        None => default_controller_of(&plant_path, &plant.name).map_err(|x| e(x.into()))?,
    };
    let ctrl =
        ControllerConfig::from_file(&ctrl_path).map_err(|x| e(LaunchError::File(x.to_string())))?;
    let rate_hz = ctrl.loop_.rate_hz;
    if args.duration * rate_hz < 1.0 {
        return Err(e(LaunchError::Flag {
            flag: "duration",
            value: args.duration.to_string(),
            allowed: format!(
                "shorter than one control period ({} s at the {rate_hz} Hz of {}); pass at \
                 least that",
                1.0 / rate_hz,
                ctrl_path.display()
            ),
        }));
    }
    for (flag, path) in [
        ("json", &args.report),
        ("record", &args.record),
        ("flight", &args.flight),
    ] {
        if let Some(p) = path {
            check_output(flag, p).map_err(e)?;
        }
    }
    let controller_bin = procs::binary("controller").map_err(|x| e(x.into()))?;
    // The plant process: sim-plant, a user's bridge, or none.
    let plant_proc: Option<(&'static str, PathBuf, Vec<String>)> =
        match (&args.bridge, args.no_plant) {
            (_, true) => None,
            (Some(cmd), false) => {
                let mut words = cmd.split_whitespace().map(str::to_string);
                let Some(program) = words.next() else {
                    return Err(e(LaunchError::Flag {
                        flag: "bridge",
                        value: format!("{cmd:?}"),
                        allowed: "a program and its arguments, split at spaces".into(),
                    }));
                };
                Some(("bridge", PathBuf::from(program), words.collect()))
            }
            (None, false) => Some((
                "sim-plant",
                procs::binary("sim-plant").map_err(|x| e(x.into()))?,
                Vec::new(),
            )),
        };

    // Held to the end of the run, files removed: of two launches at once in
    // one domain exactly one gets past here.
    let _lock =
        ipc::DomainLock::acquire(&domain, &format!("tools launch pid {}", std::process::id()))
            .map_err(|x| e(x.into()))?;
    ipc::cleanup_dead_nodes(&domain).map_err(|x| e(x.into()))?;
    let live = ipc::live_node_names(&domain).map_err(|x| e(x.into()))?;
    if plant_proc.is_none() {
        // `--no-plant`: the bridge is expected, a controller is not.
        if live.is_empty() {
            return Err(e(LaunchError::NoPlant(format!(
                "no process runs in domain {:?}; start the bridge first (or drop --no-plant)",
                domain.to_string()
            ))));
        }
        if live.iter().any(|n| n.starts_with("controller")) {
            return Err(e(LaunchError::DomainInUse {
                domain: domain.to_string(),
                nodes: live.len(),
            }));
        }
    } else {
        if !live.is_empty() {
            return Err(e(LaunchError::DomainInUse {
                domain: domain.to_string(),
                nodes: live.len(),
            }));
        }
        // Nobody lives in the domain: whatever files remain are stale.
        let _ = ipc::remove_domain_files(&domain);
    }

    let (_, _, p) = plant.dims();
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(AtomicU64::new(0));
    let (tx, rx) = std::sync::mpsc::channel();
    let mon = {
        let (d, s, n) = (domain.clone(), stop.clone(), seen.clone());
        std::thread::spawn(move || monitor(d, p, tx, s, n))
    };
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(x)) => return Err(e(x.into())),
        Err(_) => return Err(e(LaunchError::Child("the monitor thread died".into()))),
    }

    let ticks = (args.duration * rate_hz).round() as u64;
    let mut c_args = vec![
        "--config".to_string(),
        ctrl_path.display().to_string(),
        "--plant".into(),
        plant_path.display().to_string(),
        "--mode".into(),
        args.mode.as_str().into(),
        "--domain".into(),
        domain.to_string(),
    ];
    if args.mode == Mode::Lockstep {
        c_args.extend(["--ticks".into(), ticks.to_string()]);
    }
    if let Some(r) = &args.record {
        c_args.extend(["--telemetry-out".into(), r.display().to_string()]);
    }
    if let Some(f) = &args.flight {
        c_args.extend(["--flight".into(), f.display().to_string()]);
    }
    c_args.extend(["--trace-seconds".into(), args.trace_seconds.to_string()]);
    if let Some(d) = &args.trace_dir {
        c_args.extend(["--trace-dir".into(), d.display().to_string()]);
    }
    let started = Instant::now();
    let mut ctrl_child =
        procs::spawn("controller", &controller_bin, &c_args).map_err(|x| e(x.into()))?;
    let mut plant_child = match &plant_proc {
        None => None,
        Some((name, bin, own)) => {
            let mut p_args = own.clone();
            p_args.extend([
                "--plant".to_string(),
                plant_path.display().to_string(),
                "--mode".into(),
                args.mode.as_str().into(),
                "--domain".into(),
                domain.to_string(),
            ]);
            match procs::spawn(name, bin, &p_args) {
                Ok(c) => Some(c),
                Err(x) => {
                    ctrl_child.stop(Duration::from_secs(5));
                    return Err(e(x.into()));
                }
            }
        }
    };

    // Run: real time for the duration (stopping early if a child dies);
    // lockstep until the controller has run its ticks.
    let mut early: Option<&'static str> = None;
    let mut deadline_hit = false;
    // Set by SIGINT/SIGTERM once `run` installed the handlers.
    let interrupt = shared_msgs::rt::signals::stop_flag();
    let mut interrupted = false;
    // Real time: `duration` from the loop's first tick (its first telemetry
    // sample), so a short run is not stopped before the controller is up;
    // the controller's own start timeout ends a run whose plant never
    // answers, and `deadline` one whose controller never ticks.
    let deadline = match args.mode {
        Mode::Realtime => {
            started + Duration::from_secs_f64(ctrl.loop_.start_timeout_s + 10.0 + args.duration)
        }
        Mode::Lockstep => started + Duration::from_secs_f64(60.0 + 20.0 * args.duration),
    };
    let mut rt_end: Option<Instant> = None;
    loop {
        let now = Instant::now();
        if now >= deadline {
            deadline_hit = true;
            break;
        }
        if args.mode == Mode::Realtime {
            if rt_end.is_none() && seen.load(Ordering::Acquire) > 0 {
                rt_end = Some(now + Duration::from_secs_f64(args.duration));
            }
            if rt_end.is_some_and(|end| now >= end) {
                break;
            }
        }
        if interrupt.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        if ctrl_child.try_finished().is_some() {
            if args.mode == Mode::Realtime {
                early = Some("controller");
            }
            break;
        }
        if let Some(pc) = &mut plant_child
            && pc.try_finished().is_some()
        {
            early = Some(pc.name);
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // The children run in their own process group ([`procs::spawn`]): a
    // Ctrl-C in the terminal reaches only us, and we stop them in order,
    // the controller first (safe stop, report), then the plant.
    let c_done = ctrl_child.stop(Duration::from_secs(10));
    let p_done = plant_child.map(|p| p.stop(Duration::from_secs(10)));
    interrupted |= interrupt.load(Ordering::Relaxed);
    if interrupted {
        early = None;
        deadline_hit = false;
    }
    let wall_s = started.elapsed().as_secs_f64();
    stop.store(true, Ordering::Release);
    let tracking = mon.join().unwrap_or_default();
    if p_done.is_some() {
        // The run's own files; a bridge that was already running (and
        // goes on) keeps its own.
        let _ = ipc::remove_domain_files(&domain);
    }

    let mut report = build_report(
        args,
        &domain,
        &plant,
        (&plant_path, &ctrl_path, &ctrl),
        &c_done,
        p_done.as_ref(),
        &tracking,
        wall_s,
    );
    report["interrupted"] = interrupted.into();
    let mut problems = Vec::new();
    for f in std::iter::once(&c_done).chain(&p_done) {
        if f.killed {
            problems.push(format!("{} did not stop on SIGTERM and was killed", f.name));
        } else if f.code() != 0 {
            problems.push(format!("{} exited with code {}", f.name, f.code()));
        }
    }
    if let Some(who) = early {
        problems.push(format!("{who} ended before the run was over"));
    }
    if c_done.json().is_none() {
        problems.push("the controller printed no report".into());
    }
    // The children's failures make an error; the run's own (no ticks, a
    // deadline, allocations, a fault) are in `failures` for the caller to
    // judge (`tools launch` exits 1 on them, `tools jitter` keeps its round).
    let mut failures = problems.clone();
    if let Some(cj) = c_done.json() {
        failures.extend(run_failures(
            &cj,
            args.mode,
            ticks,
            deadline_hit.then_some(deadline - started),
            interrupted,
        ));
    }
    report["failures"] = failures.into();
    if let Some(path) = &args.report
        && let Err(x) = write_report(path, &report)
    {
        return Err((Some(report), x));
    }
    if problems.is_empty() {
        Ok(report)
    } else {
        Err((Some(report), LaunchError::Child(problems.join("; "))))
    }
}

/// What went wrong in a run, from the controller's report `cj`: one line
/// each. `asked` is the lockstep tick count; `deadline` is set when the
/// launcher's lockstep deadline ended the run. An interrupted run may have
/// fewer ticks; the other checks hold for it too.
pub fn run_failures(
    cj: &serde_json::Value,
    mode: Mode,
    asked: u64,
    deadline: Option<Duration>,
    interrupted: bool,
) -> Vec<String> {
    let mut f = Vec::new();
    let ticks = cj["ticks"].as_u64().unwrap_or(0);
    if let Some(d) = deadline {
        f.push(match mode {
            Mode::Lockstep => format!(
                "the lockstep run hit the launcher's deadline of {:.0} s after {ticks} of \
                 {asked} ticks",
                d.as_secs_f64()
            ),
            Mode::Realtime => format!(
                "the controller's loop did not start within the launcher's deadline of {:.0} s",
                d.as_secs_f64()
            ),
        });
    }
    if ticks == 0 && !interrupted {
        f.push(format!(
            "the controller ran 0 ticks (it says: {})",
            cj["exit"].as_str().unwrap_or("?")
        ));
    } else if mode == Mode::Lockstep && ticks < asked && !interrupted && deadline.is_none() {
        f.push(format!(
            "the lockstep run stopped after {ticks} of {asked} ticks (the controller says: {})",
            cj["exit"].as_str().unwrap_or("?")
        ));
    }
    if mode == Mode::Realtime
        && !interrupted
        && let Some(x) = cj["exit"].as_str()
        && x != "stopped by signal"
    {
        f.push(format!("the real-time controller ended by itself: {x}"));
    }
    match cj["loop_allocations"].as_u64() {
        Some(0) | None => {}
        Some(n) => f.push(format!(
            "the control loop allocated {n} times (loop_allocations must be 0)"
        )),
    }
    // `fault`: null, absent (an older controller) or the latched fault.
    if let Some(x) = cj.get("fault").filter(|x| !x.is_null()) {
        f.push(format!(
            "the controller latched fault {} (code {}) at tick {}, t = {} ns; {} re-arms",
            x["name"].as_str().unwrap_or("?"),
            x["code"],
            x["tick"],
            x["t_ns"],
            cj.get("rearms").unwrap_or(&serde_json::Value::Null),
        ));
    }
    f
}

/// Write `report` as pretty JSON to `path`.
pub fn write_report(path: &Path, report: &serde_json::Value) -> Result<(), LaunchError> {
    let text = serde_json::to_string_pretty(report).expect("a JSON value serialises");
    std::fs::write(path, text + "\n").map_err(|x| LaunchError::Report {
        path: path.display().to_string(),
        reason: x.to_string(),
    })
}

#[allow(clippy::too_many_arguments)]
fn build_report(
    args: &LaunchArgs,
    domain: &Domain,
    plant: &PlantDescription,
    (plant_path, ctrl_path, ctrl): (&Path, &Path, &ControllerConfig),
    c: &Finished,
    p: Option<&Finished>,
    tr: &Tracking,
    wall_s: f64,
) -> serde_json::Value {
    let cj = c.json().unwrap_or(serde_json::Value::Null);
    let pj = p
        .and_then(Finished::json)
        .unwrap_or(serde_json::Value::Null);
    let stat = |k: &str| pick(&cj[k], &["p50", "p99", "p999", "max"]);
    let g = &tr.governor;
    let contour_bound = (ctrl.governor.kind == GovernorKind::ContourMpc)
        .then_some(ctrl.governor.contour_mpc.contour_bound);
    serde_json::json!({
        "mode": args.mode.as_str(),
        "duration_s": args.duration,
        "wall_s": wall_s,
        "ticks": cj["ticks"],
        "period_ns": cj["period_ns"],
        "overruns": cj["overruns"],
        "missed_ticks": cj["missed_ticks"],
        "wake_latency_ns": stat("wake_latency_ns"),
        "compute_ns": stat("compute_ns"),
        "e2e_latency_ns": stat("e2e_latency_ns"),
        "loop_allocations": cj["loop_allocations"],
        "messages": pick(&cj["messages"], &["lost", "invalid", "received", "edges_lost"]),
        "tracking_rms": tr.rms(),
        "tracking_max": tr.max(),
        "tracking_samples": tr.samples,
        "length_unit": plant.length_unit,
        "exit_codes": {"controller": c.code(), "sim_plant": p.map(Finished::code)},
        "plant_process": match (&args.bridge, p) {
            (_, None) => "none (--no-plant)".to_string(),
            (Some(cmd), Some(_)) => format!("bridge: {cmd}"),
            (None, Some(_)) => "sim-plant".to_string(),
        },
        "telemetry_digest": cj["telemetry"]["digest"],
        "domain": domain.as_str(),
        "plant": plant.name,
        "plant_file": plant_path.display().to_string(),
        "controller_file": ctrl_path.display().to_string(),
        "governor": ctrl.governor.kind.name(),
        "estimator": ctrl.estimator.kind.name(),
        "estimator_stats": cj["estimator_stats"],
        "qp_ticks": g.qp_ticks,
        "qp_fallbacks": g.qp_fallbacks,
        "saturated_ticks": g.saturated_ticks,
        "cycle_time_s": g.cycle_time_s(),
        "max_contour_error_estimate": g.max_contour_error,
        "contour_bound": contour_bound,
        "monitor": {
            "telemetry_received": tr.telemetry_received,
            "telemetry_lost": tr.telemetry_seq.lost,
            "truth_received": tr.truth_received,
            "truth_lost": tr.truth_seq.lost,
            "unmatched_ticks": tr.unmatched,
        },
        "controller": cj,
        "sim_plant": pj,
    })
}

fn us(v: &serde_json::Value) -> String {
    v.as_f64()
        .map(|ns| {
            if ns >= 1e6 {
                format!("{:.2} ms", ns * 1e-6)
            } else {
                format!("{:.0} us", ns * 1e-3)
            }
        })
        .unwrap_or_else(|| "-".into())
}

/// Lengths for people: nm when the unit is metres.
fn length(v: &serde_json::Value, unit: &str) -> String {
    match (v.as_f64(), unit) {
        (Some(x), "m") => format!("{:.2} nm", x * 1e9),
        (Some(x), u) => format!("{x:.4} {u}"),
        (None, _) => "-".into(),
    }
}

/// A few lines for people: what ran, how the loop kept time, how well it
/// tracked, and for a contour run its cycle, contour error and fallbacks.
pub fn summary(r: &serde_json::Value) -> String {
    let unit = r["length_unit"].as_str().unwrap_or("");
    let rms: Vec<String> = r["tracking_rms"]
        .as_array()
        .map(|a| a.iter().map(|v| length(v, unit)).collect())
        .unwrap_or_default();
    let mode = r["mode"].as_str().unwrap_or("?");
    let mut s = format!(
        "launch: {mode}, {} s{} ({:.1} s wall){}: plant {}, governor {}, estimator {}\n",
        r["duration_s"],
        if mode == "lockstep" { " simulated" } else { "" },
        r["wall_s"].as_f64().unwrap_or(0.0),
        if r["interrupted"] == true {
            ", interrupted"
        } else {
            ""
        },
        r["plant"].as_str().unwrap_or("?"),
        r["governor"].as_str().unwrap_or("?"),
        r["estimator"].as_str().unwrap_or("?"),
    );
    s += &format!(
        "  {} ticks, {} overruns ({} missed ticks); wake latency p50 {} p99.9 {} max {}; \
         compute p50 {} max {}\n",
        r["ticks"],
        r["overruns"],
        r["missed_ticks"],
        us(&r["wake_latency_ns"]["p50"]),
        us(&r["wake_latency_ns"]["p999"]),
        us(&r["wake_latency_ns"]["max"]),
        us(&r["compute_ns"]["p50"]),
        us(&r["compute_ns"]["max"]),
    );
    // A bridge has no truth service: no true error to show.
    let truth = if r["monitor"]["truth_received"].as_u64().unwrap_or(0) == 0 {
        "no true tracking error (the plant publishes no truth)".to_string()
    } else {
        format!("true tracking error rms [{}]", rms.join(", "))
    };
    s += &format!(
        "  {} loop allocations; frames lost {}, invalid {}; {truth}\n",
        r["loop_allocations"], r["messages"]["lost"], r["messages"]["invalid"],
    );
    // Only the model-based estimators diverge or fall back.
    let es = &r["estimator_stats"];
    let n = |k: &str| es[k].as_u64().unwrap_or(0);
    if n("divergences") + n("fallbacks") + n("restarts") > 0 {
        s += &format!(
            "  estimator: {} divergences, {} fallbacks, {} restarts (contained: the estimate \
             kept to the count's band)\n",
            n("divergences"),
            n("fallbacks"),
            n("restarts"),
        );
    }
    if let Some(w) = r["controller"]["trace"]["written"].as_array() {
        for t in w {
            s += &format!(
                "  trace ({}): ticks {}..={} in {}{}\n",
                t["reason"].as_str().unwrap_or("?"),
                t["from_tick"],
                t["to_tick"],
                t["path"].as_str().unwrap_or("?"),
                t["error"]
                    .as_str()
                    .map_or(String::new(), |e| format!(" (failed: {e})")),
            );
        }
    }
    if !r["contour_bound"].is_null() {
        let cycle = r["cycle_time_s"]
            .as_f64()
            .map_or("not finished".into(), |t| format!("{t:.3} s"));
        s += &format!(
            "  contour: cycle {cycle}, max contour error {} (estimate) against the {} bound, \
             {} QP fallbacks in {} QP ticks, {} saturated ticks\n",
            length(&r["max_contour_error_estimate"], unit),
            length(&r["contour_bound"], unit),
            r["qp_fallbacks"],
            r["qp_ticks"],
            r["saturated_ticks"],
        );
    }
    s += &match r["plant_process"].as_str() {
        Some("sim-plant") | None => format!(
            "  exit codes controller {} sim-plant {}",
            r["exit_codes"]["controller"], r["exit_codes"]["sim_plant"],
        ),
        Some(other) if r["exit_codes"]["sim_plant"].is_null() => format!(
            "  exit code controller {}; plant: {other}",
            r["exit_codes"]["controller"]
        ),
        Some(other) => format!(
            "  exit codes controller {}, {other} {}",
            r["exit_codes"]["controller"], r["exit_codes"]["sim_plant"],
        ),
    };
    s
}

/// Print `text` and a newline on stdout, ignoring a closed stdout (a
/// pipe whose reader is gone must not panic the launcher).
fn say(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}

/// The subcommand: the summary on stdout, the report to `--json`.
/// SIGINT/SIGTERM end the run early and cleanly. Exits with the codes of
/// [`exit_code`]: errors other than [`exit_code::RUN_FAILED`] print their
/// line on stderr and exit here.
pub fn run(args: &LaunchArgs) -> Result<(), LaunchError> {
    shared_msgs::rt::signals::install_stop_handlers();
    let said = |r: &serde_json::Value| {
        if !args.quiet {
            say(&summary(r));
            match &args.report {
                Some(p) => say(&format!("  report: {}", p.display())),
                None => say("  (--json FILE.json writes the full report)"),
            }
        }
    };
    let (report, err) = match launch(args) {
        Ok(r) => (Some(r), None),
        Err((r, err)) => (r, Some(err)),
    };
    if let Some(r) = &report {
        said(r);
    }
    let interrupted = report.as_ref().is_some_and(|r| r["interrupted"] == true);
    let failures: Vec<String> = report
        .as_ref()
        .and_then(|r| r["failures"].as_array())
        .map(|a| {
            a.iter()
                .filter_map(|f| f.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    let err = match err {
        _ if interrupted => LaunchError::Interrupted,
        Some(e @ LaunchError::Report { .. }) => e,
        _ if !failures.is_empty() => LaunchError::Failed(failures),
        Some(e) => e,
        None => return Ok(()),
    };
    match err.exit_code() {
        exit_code::RUN_FAILED => Err(err),
        code => {
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "error: {err}");
            std::process::exit(code)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracking_matches_ticks_to_interpolated_truth() {
        let mut t = Tracking {
            n_axes: 1,
            ..Default::default()
        };
        // Truth: y = 2 t (m, s), sampled every 100 us; reference = y + 1 nm.
        let mut y = [0.0; MAX_AXES];
        let mut v = [0.0; MAX_AXES];
        v[0] = 2.0;
        for k in 0..=100u64 {
            y[0] = 2.0 * k as f64 * 1e-4;
            t.truth(k * 100_000, y, v);
            if k % 10 == 3 {
                // A tick between frames, 30 us after one.
                let tt = k * 100_000 + 30_000;
                let mut r = [0.0; MAX_AXES];
                r[0] = 2.0 * tt as f64 * 1e-9 + 1e-9;
                t.reference(tt, r);
            }
        }
        assert_eq!(t.samples, 10);
        assert!((t.rms()[0] - 1e-9).abs() < 1e-15, "{:?}", t.rms());
        // A tick before the first truth sample cannot be compared.
        let mut late = Tracking {
            n_axes: 1,
            ..Default::default()
        };
        late.truth(1000, y, v);
        late.reference(500, y);
        assert_eq!((late.samples, late.unmatched), (0, 1));
    }

    #[test]
    fn run_failures_name_each_reason() {
        use serde_json::json;
        let ok = json!({"ticks": 1000, "loop_allocations": 0, "exit": "tick limit reached"});
        assert!(run_failures(&ok, Mode::Lockstep, 1000, None, false).is_empty());
        // `fault` null or absent (a controller without the key) is no fault.
        let mut null_fault = ok.clone();
        null_fault["fault"] = json!(null);
        null_fault["rearms"] = json!(0);
        assert!(run_failures(&null_fault, Mode::Lockstep, 1000, None, false).is_empty());
        let zero =
            json!({"ticks": 0, "loop_allocations": 0, "exit": "stopped before the plant answered"});
        let f = run_failures(&zero, Mode::Realtime, 0, None, false);
        assert!(f[0].contains("0 ticks"), "{f:?}");
        let short = json!({"ticks": 80, "loop_allocations": 0, "exit": "tick limit reached"});
        let f = run_failures(&short, Mode::Lockstep, 1000, None, false);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("80 of 1000"), "{f:?}");
        let f = run_failures(
            &short,
            Mode::Lockstep,
            1000,
            Some(Duration::from_secs(80)),
            false,
        );
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(
            f[0].contains("deadline") && f[0].contains("80 of 1000"),
            "{f:?}"
        );
        // Interrupted: fewer ticks are expected.
        assert!(run_failures(&short, Mode::Lockstep, 1000, None, true).is_empty());
        let allocs = json!({"ticks": 1000, "loop_allocations": 57});
        let f = run_failures(&allocs, Mode::Lockstep, 1000, None, false);
        assert!(f[0].contains("57"), "{f:?}");
        let fault = json!({"ticks": 1000, "loop_allocations": 0,
            "fault": {"code": 3, "name": "stale_frames", "t_ns": 5, "tick": 7}, "rearms": 1});
        let f = run_failures(&fault, Mode::Lockstep, 1000, None, false);
        assert!(
            f[0].contains("stale_frames") && f[0].contains("tick 7"),
            "{f:?}"
        );
        let rt = json!({"ticks": 10, "loop_allocations": 0, "exit": "tick limit reached"});
        let f = run_failures(&rt, Mode::Realtime, 0, None, false);
        assert!(f[0].contains("tick limit reached"), "{f:?}");
    }

    #[test]
    fn duration_parser_names_the_range() {
        assert_eq!(parse_duration("2.5"), Ok(2.5));
        for bad in ["-1", "0", "1e9", "nan", "inf", "x"] {
            let e = parse_duration(bad).unwrap_err();
            assert!(e.contains("greater than 0 and at most 86400"), "{bad}: {e}");
        }
    }

    #[test]
    fn bad_flags_are_named() {
        let a = LaunchArgs {
            duration: -1.0,
            ..Default::default()
        };
        let msg = launch(&a).unwrap_err().1.to_string();
        assert!(msg.contains("--duration") && msg.contains("-1"), "{msg}");
        let a = LaunchArgs {
            domain: "a/b".into(),
            ..Default::default()
        };
        let msg = launch(&a).unwrap_err().1.to_string();
        assert!(msg.contains("--domain") && msg.contains("'/'"), "{msg}");
    }
}
