//! `controller`: the motion controller daemon.
//!
//! ```text
//! controller --config config/controller-maps.toml --plant config/maps.toml \
//!            [--mode realtime|lockstep] [--domain NAME] [--ticks N] [--telemetry-out FILE.csv]
//!            [--flight FILE.flight] [--trace-seconds S] [--trace-dir DIR]
//! ```
//!
//! Runs until SIGINT/SIGTERM (or `--ticks`), then latches a safe-stop
//! command, prints the final statistics as one JSON line on stdout and exits
//! 0, or 3 if the loop latched a fault during the run (the report's `fault`
//! says which and when; a line on stderr too). Set-up errors (bad file, bad
//! key, no plant) are printed on stderr with exit code 2 (configuration) or
//! 1 (run time). `--telemetry-out run.csv`
//! also writes `run.csv.meta.json` (what the recording is: files, units,
//! status meanings; see `controller::daemon::telemetry`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use controller::config::ControllerConfig;
use controller::daemon::{self, DaemonError, Mode, Options};
use shared_msgs::Domain;
use shared_msgs::plant::PlantDescription;

/// `eprintln!` that cannot panic: a closed stderr loses the line, nothing
/// else.
macro_rules! err {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

#[global_allocator]
static ALLOC: controller::alloc_count::CountingAllocator =
    controller::alloc_count::CountingAllocator;

#[derive(Parser, Debug)]
#[command(
    name = "controller",
    version,
    about = "The 1 kHz motion controller daemon"
)]
struct Cli {
    /// Controller configuration (TOML).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Plant description (TOML), the same file the plant reads.
    #[arg(long, value_name = "FILE")]
    plant: PathBuf,
    /// Clock mode; must match the plant's.
    #[arg(long, default_value = "realtime")]
    mode: Mode,
    /// Bus domain: services and files of this run live under it.
    #[arg(long, default_value = Domain::DEFAULT)]
    domain: Domain,
    /// Stop after this many ticks (default: run until SIGINT/SIGTERM).
    #[arg(long, value_name = "N")]
    ticks: Option<u64>,
    /// Record every telemetry sample as CSV.
    #[arg(long, value_name = "FILE")]
    telemetry_out: Option<PathBuf>,
    /// Flight recording: every input of the loop (frames, ticks, clock
    /// readings, commands), for `tools replay FILE`.
    #[arg(long, value_name = "FILE.flight")]
    flight: Option<PathBuf>,
    /// Trace buffer: keep the last S seconds of the loop's inputs in memory
    /// and write them out when a fault latches or on `tools dump` (0: off).
    #[arg(
        long,
        value_name = "S",
        default_value_t = 5.0,
        allow_negative_numbers = true
    )]
    trace_seconds: f64,
    /// Where fault traces go (default: `motion-traces-UID` in the
    /// temporary directory; it keeps the newest 16).
    #[arg(long, value_name = "DIR")]
    trace_dir: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    shared_msgs::ipc::quiet_logs();
    let config = match ControllerConfig::from_file(&cli.config) {
        Ok(c) => c,
        Err(e) => {
            err!("controller: {e}");
            return ExitCode::from(2);
        }
    };
    let plant = match PlantDescription::from_file(&cli.plant) {
        Ok(p) => p,
        Err(e) => {
            err!("controller: {e}");
            return ExitCode::from(2);
        }
    };
    let record = cli.telemetry_out.map(|path| daemon::telemetry::Recording {
        path,
        info: daemon::telemetry::RecordingInfo::new(
            &cli.plant,
            &plant,
            &cli.config,
            &config,
            cli.mode,
            &cli.domain,
        ),
    });
    if !daemon::flight::trace::seconds_ok(cli.trace_seconds) {
        err!(
            "controller: --trace-seconds {}: allowed are {}",
            cli.trace_seconds,
            daemon::flight::trace::SECONDS_ALLOWED
        );
        return ExitCode::from(2);
    }
    let trace = (cli.trace_seconds > 0.0).then(|| daemon::flight::trace::TraceSettings {
        seconds: cli.trace_seconds,
        dir: cli
            .trace_dir
            .clone()
            .unwrap_or_else(daemon::flight::trace::TraceSettings::default_dir),
    });
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    let opts = Options {
        config,
        plant,
        domain: cli.domain,
        mode: cli.mode,
        max_ticks: cli.ticks,
        record,
        flight: cli.flight,
        trace,
        sources: daemon::Sources {
            config_path: cli.config.clone(),
            plant_path: cli.plant.clone(),
        },
    };
    match daemon::run(opts, stop) {
        Ok(report) => {
            // Not `println!`: it panics when stdout is a pipe whose reader
            // is gone (a launcher killed by Ctrl-C). The run itself was fine.
            let mut out = std::io::stdout().lock();
            if let Err(e) = writeln!(out, "{}", report.json()).and_then(|()| out.flush()) {
                err!("controller: the report could not be written to stdout: {e}");
            }
            let j = report.json();
            if j["flight"]["lost"].as_u64().unwrap_or(0) > 0 {
                err!(
                    "controller: the flight recording {} lost {} records (ring full); a replay \
                     is exact only up to the first gap",
                    j["flight"]["path"].as_str().unwrap_or("?"),
                    j["flight"]["lost"]
                );
            }
            if let Some(e) = j["flight"]["error"].as_str() {
                err!("controller: writing the flight recording failed: {e}");
            }
            if j["fault"].is_null() {
                ExitCode::SUCCESS
            } else {
                err!(
                    "controller: the loop latched the fault {} at tick {} ({} faults, {} re-arms in the run)",
                    j["fault"]["name"].as_str().unwrap_or("?"),
                    j["fault"]["tick"],
                    j["faults"],
                    j["rearms"]
                );
                ExitCode::from(3)
            }
        }
        Err(e @ DaemonError::Config(_)) => {
            err!("controller: {}: {e}", cli.config.display());
            ExitCode::from(2)
        }
        Err(e) => {
            err!("controller: {e}");
            ExitCode::from(1)
        }
    }
}
