//! `tools scope --domain D`: a live terminal scope on the telemetry of a
//! running loop, started next to `tools launch` (or a bridge run) in a
//! second terminal.
//!
//! Rolling plots over a time window: tracking and contour error against the
//! contour bound, commands against the input limits (from the plant file,
//! `--plant`, default the preset `tools launch` uses), the estimate against
//! the raw count, QP iterations and solve time, wake latency and compute.
//! A status line decodes the loop state (status bits) and shows overruns,
//! lost frames and lost telemetry. Keys: `space` pause, `+`/`-` zoom,
//! `1`-`5` panels, `a` axis, `q` quit.
//!
//! It subscribes from its own process and only reads ([`feed`]): the loop's
//! allocation count stays 0 with a scope attached. `--snapshot N` runs
//! without a terminal: it waits for a run, takes N samples, prints their
//! summary (per signal min / max / mean / last, state, counts) and, with
//! `--json FILE`, writes it as JSON.

pub mod feed;
mod ui;
pub mod view;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{self, Event, KeyEventKind};
use shared_msgs::Domain;

use crate::launch::{self, LaunchError};
use crate::signals::Limits;

use self::feed::Feed;
use self::view::{CAPACITY, View};

/// `tools scope` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct ScopeArgs {
    /// Bus domain of the run to watch.
    #[arg(long, default_value = Domain::DEFAULT)]
    pub domain: String,
    /// Plant description, for the input limits and units (default:
    /// config/maps.toml, as `tools launch`).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Controller configuration, for the contour bound (default:
    /// `config/controller-<plant name>.toml`, as `tools launch`).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Time window shown at start, s (zoom with + and -).
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub window: f64,
    /// No terminal: take N samples, print their summary, exit.
    #[arg(long, value_name = "N")]
    pub snapshot: Option<usize>,
    /// With --snapshot: also write the summary as JSON to this file.
    #[arg(long, value_name = "FILE.json", requires = "snapshot")]
    pub json: Option<PathBuf>,
    /// With --snapshot: give up after this long without N samples, s.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    pub timeout: f64,
}

/// Why the scope stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ScopeError {
    /// A flag or file is wrong.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// The terminal failed.
    #[error("terminal: {0}")]
    Terminal(#[from] std::io::Error),
    /// `--snapshot`: not a single sample arrived.
    #[error(
        "no telemetry in domain {domain:?} within {seconds} s (is a run going with --domain \
         {domain}?{detail})"
    )]
    NoTelemetry {
        /// Domain.
        domain: String,
        /// The timeout.
        seconds: f64,
        /// The last set-up error, if any.
        detail: String,
    },
}

fn flag(flag: &'static str, value: String, allowed: &str) -> ScopeError {
    ScopeError::Launch(LaunchError::Flag {
        flag,
        value,
        allowed: allowed.into(),
    })
}

/// Run the subcommand.
pub fn run(args: &ScopeArgs) -> Result<(), ScopeError> {
    let domain = Domain::new(&args.domain)
        .map_err(|e| flag("domain", format!("{:?}", args.domain), &e.to_string()))?;
    if !(args.window.is_finite() && args.window > 0.0) {
        return Err(flag(
            "window",
            args.window.to_string(),
            "seconds, greater than 0",
        ));
    }
    // Without a plant file the scope still runs; it says so.
    let limits = match Limits::from_files(args.plant.as_deref(), args.controller.as_deref()) {
        Ok(l) => l,
        Err(e) if args.plant.is_none() => Limits::new(None, None, format!("none ({e})")),
        Err(e) => return Err(e.into()),
    };
    shared_msgs::ipc::quiet_logs();
    match args.snapshot {
        Some(0) => Err(flag(
            "snapshot",
            "0".into(),
            "a number of samples, at least 1",
        )),
        Some(n) => snapshot(args, domain, limits, n),
        None => live(domain, View::new(limits, CAPACITY, args.window)),
    }
}

fn snapshot(args: &ScopeArgs, domain: Domain, limits: Limits, n: usize) -> Result<(), ScopeError> {
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return Err(flag(
            "timeout",
            args.timeout.to_string(),
            "seconds, greater than 0",
        ));
    }
    let mut view = View::new(limits, n, f64::MAX);
    let mut feed = Feed::new(domain.clone());
    let start = Instant::now();
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    // Until N samples, the run's end (after some samples), a signal or the
    // timeout.
    while view.received < n as u64
        && start.elapsed().as_secs_f64() < args.timeout
        && !stop.load(std::sync::atomic::Ordering::Relaxed)
    {
        let was_attached = feed.attached();
        if feed.poll(|t| view.push(t)) == 0 {
            if was_attached && !feed.attached() && !view.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    if view.is_empty() {
        return Err(ScopeError::NoTelemetry {
            domain: domain.to_string(),
            seconds: args.timeout,
            detail: feed
                .last_error
                .map(|e| format!("; last error: {e}"))
                .unwrap_or_default(),
        });
    }
    let snap = view.snapshot(n, domain.as_str());
    print!("{}", snap.text(view.signals()));
    if let Some(path) = &args.json {
        let json = serde_json::to_value(&snap).expect("a snapshot serialises");
        launch::write_report(path, &json)?;
    }
    Ok(())
}

/// Restores the terminal however the scope ends.
struct TerminalGuard;

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        ratatui::restore();
    }
}

fn live(domain: Domain, mut view: View) -> Result<(), ScopeError> {
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    let mut feed = Feed::new(domain.clone());
    let mut term = ratatui::try_init()?;
    let _guard = TerminalGuard;
    let frame = Duration::from_millis(50);
    let mut drawn: Option<Instant> = None;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        feed.poll(|t| view.push(t));
        if drawn.is_none_or(|d| d.elapsed() >= frame) {
            let note = feed.last_error.clone().unwrap_or_default();
            term.draw(|f| ui::draw(f, &view, domain.as_str(), feed.attached(), &note))?;
            drawn = Some(Instant::now());
        }
        // Keys, or a few ms of sleep: the subscriber buffers 4096 samples.
        if event::poll(Duration::from_millis(5))?
            && let Event::Key(k) = event::read()?
            && k.kind == KeyEventKind::Press
            && ui::key(&mut view, k) == ui::Action::Quit
        {
            break;
        }
    }
    Ok(())
}
