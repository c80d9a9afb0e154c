//! `controller`: the motion controller daemon.
//!
//! ```text
//! controller --config config/controller-maps.toml --plant config/maps.toml \
//!            [--mode realtime|lockstep] [--domain NAME] [--ticks N] [--telemetry-out FILE.csv]
//! ```
//!
//! Runs until SIGINT/SIGTERM (or `--ticks`), then latches a safe-stop
//! command, prints the final statistics as one JSON line on stdout and exits
//! 0. Set-up errors (bad file, bad key, no plant) are printed on stderr with
//! exit code 2 (configuration) or 1 (run time). `--telemetry-out run.csv`
//! also writes `run.csv.meta.json` (what the recording is: files, units,
//! status meanings; see `controller::daemon::telemetry`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use controller::config::ControllerConfig;
use controller::daemon::{self, DaemonError, Mode, Options};
use shared_msgs::Domain;
use shared_msgs::plant::PlantDescription;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    shared_msgs::ipc::quiet_logs();
    let config = match ControllerConfig::from_file(&cli.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("controller: {e}");
            return ExitCode::from(2);
        }
    };
    let plant = match PlantDescription::from_file(&cli.plant) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("controller: {e}");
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
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    let opts = Options {
        config,
        plant,
        domain: cli.domain,
        mode: cli.mode,
        max_ticks: cli.ticks,
        record,
    };
    match daemon::run(opts, stop) {
        Ok(report) => {
            println!("{}", report.json());
            ExitCode::SUCCESS
        }
        Err(e @ DaemonError::Config(_)) => {
            eprintln!("controller: {}: {e}", cli.config.display());
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("controller: {e}");
            ExitCode::from(1)
        }
    }
}
