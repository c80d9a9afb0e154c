//! `tools dump`: ask the controller of a domain to write its trace buffer
//! (the last seconds of its loop's inputs, `controller --trace-seconds`) to
//! a file, now, without stopping it.
//!
//! The request goes over `<domain>/controller/dump` to the controller's
//! flight writer thread (never its real-time thread), which writes
//! `FILE.partial` and renames it to `FILE` when complete; `tools dump`
//! waits for `FILE`. The file is a flight recording (README, "Record and
//! replay") with a `trace` key in its header: `tools replay FILE --csv`
//! exports it, and a trace that holds the run from its start replays
//! bit-exactly. Exit codes: 0 written, 1 the controller did not answer in
//! time, 2 usage, 3 no controller with a trace runs in the domain.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use controller::daemon::flight;
use shared_msgs::ipc::Bus;
use shared_msgs::{Domain, DumpRequest, Header, MAX_DUMP_PATH, Source};

/// `tools dump` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct DumpArgs {
    /// Bus domain of the running controller.
    #[arg(long, default_value = Domain::DEFAULT)]
    pub domain: String,
    /// The file to write (default: `trace-DOMAIN-UNIXMS.flight` here).
    #[arg(long, value_name = "FILE.flight")]
    pub out: Option<PathBuf>,
    /// How long to wait for the file, s.
    #[arg(
        long,
        default_value_t = 5.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub timeout: f64,
}

/// Why no trace was written.
#[derive(Debug, thiserror::Error)]
pub enum DumpError {
    /// A flag is out of range, or the file cannot be written.
    #[error("--{flag} {value}: {allowed}")]
    Flag {
        /// The flag.
        flag: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The bus could not be opened.
    #[error(transparent)]
    Ipc(#[from] shared_msgs::ipc::IpcError),
    /// No controller with its trace on runs in the domain.
    #[error(
        "no controller with a trace buffer runs in domain {domain:?} (live processes there: \
         {nodes}); start one (its trace is on unless --trace-seconds 0) or name its --domain"
    )]
    NoController {
        /// Domain.
        domain: String,
        /// The live nodes.
        nodes: String,
    },
    /// The controller did not write the file in time.
    #[error(
        "the controller in domain {domain:?} did not write {path} within {seconds} s (its \
         stderr says why, e.g. a directory it may not write)"
    )]
    NoAnswer {
        /// Domain.
        domain: String,
        /// The file asked for.
        path: String,
        /// The timeout.
        seconds: f64,
    },
    /// The written file does not read back.
    #[error(transparent)]
    Read(#[from] flight::file::FlightError),
}

impl DumpError {
    /// The process exit code (module docs).
    pub fn exit_code(&self) -> u8 {
        match self {
            DumpError::Flag { .. } => 2,
            DumpError::NoController { .. } => 3,
            DumpError::Ipc(_) | DumpError::NoAnswer { .. } | DumpError::Read(_) => 1,
        }
    }
}

/// The node name of the thread that answers dump requests.
const ANSWERING_NODE: &str = "controller-flight";

/// `tools dump`: ask, wait, check the file; its path.
pub fn run(args: &DumpArgs) -> Result<PathBuf, DumpError> {
    let flag = |flag, value: String, allowed: String| DumpError::Flag {
        flag,
        value,
        allowed,
    };
    if !(args.timeout.is_finite() && args.timeout > 0.0 && args.timeout <= 600.0) {
        return Err(flag(
            "timeout",
            args.timeout.to_string(),
            "seconds, more than 0, at most 600".into(),
        ));
    }
    let domain = Domain::new(&args.domain)
        .map_err(|e| flag("domain", format!("{:?}", args.domain), e.to_string()))?;
    let unix_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("trace-{domain}-{unix_ms}.flight")));
    let path = absolute(&out).map_err(|a| flag("out", out.display().to_string(), a))?;
    if path.exists() {
        return Err(flag(
            "out",
            path.display().to_string(),
            "exists; name another file or remove it".into(),
        ));
    }
    crate::launch::check_output("out", &path).map_err(|e| match e {
        crate::launch::LaunchError::Flag {
            flag,
            value,
            allowed,
        } => DumpError::Flag {
            flag,
            value,
            allowed,
        },
        other => flag("out", path.display().to_string(), other.to_string()),
    })?;
    let text = path.display().to_string();
    let Some(req) = DumpRequest::new(
        Header::new(Source::Tool, 1, 0, shared_msgs::rt::clock::now_ns()),
        &text,
    ) else {
        return Err(flag(
            "out",
            text,
            format!("a path of at most {MAX_DUMP_PATH} bytes"),
        ));
    };
    shared_msgs::ipc::quiet_logs();
    let nodes = shared_msgs::ipc::live_node_names(&domain)?;
    if !nodes.iter().any(|n| n == ANSWERING_NODE) {
        return Err(DumpError::NoController {
            domain: domain.to_string(),
            nodes: if nodes.is_empty() {
                "none".into()
            } else {
                nodes.join(", ")
            },
        });
    }
    let bus = Bus::new(&domain, "tools-dump")?;
    let publisher = bus.dump_publisher()?;
    publisher
        .send_copy(req)
        .map_err(|e| shared_msgs::ipc::IpcError::Service {
            service: format!("{domain}/controller/dump"),
            what: "send the request",
            reason: format!("{e:?}"),
        })?;
    let timeout = Duration::from_secs_f64(args.timeout);
    let start = Instant::now();
    while !path.exists() {
        if start.elapsed() > timeout {
            return Err(DumpError::NoAnswer {
                domain: domain.to_string(),
                path: text,
                seconds: args.timeout,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Header and END record only: the records between are not read (see
    // `flight::file::read_head`).
    let f = flight::file::read_head(&path)?;
    let t = &f.meta["trace"];
    println!(
        "trace written to {}: ticks {}..={}, {} records, {:.1} MB{}",
        path.display(),
        t["from_tick"],
        t["to_tick"],
        f.records,
        std::fs::metadata(&path).map_or(0, |m| m.len()) as f64 * 1e-6,
        if t["starts_at_run_start"].as_bool() == Some(true) {
            " (from the run's start: replays bit-exactly)"
        } else {
            " (from mid-run: a replay starts from a fresh controller)"
        }
    );
    Ok(path)
}

/// `p` made absolute against the current directory (the controller runs
/// elsewhere), its directory resolved.
fn absolute(p: &Path) -> Result<PathBuf, String> {
    let p = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map_err(|e| format!("the current directory is unknown: {e}"))?
            .join(p)
    };
    let name = p
        .file_name()
        .ok_or_else(|| "names no file".to_string())?
        .to_owned();
    let dir = p.parent().unwrap_or(Path::new("/"));
    let dir = std::fs::canonicalize(dir).map_err(|e| {
        format!(
            "its directory {} is not usable ({e}); create it or write elsewhere",
            dir.display()
        )
    })?;
    Ok(dir.join(name))
}
