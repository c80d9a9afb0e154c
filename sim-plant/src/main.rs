//! `sim-plant`: the emulated stage as a process on the bus.
//!
//! ```text
//! sim-plant --plant config/maps.toml [--mode realtime|lockstep] [--domain NAME]
//!           [--priority N | --no-rt] [--cpu N|none] [--rt-fatal]
//! ```
//!
//! Runs until SIGINT/SIGTERM, then prints its counters as one JSON line on
//! stdout and exits 0. See the `process` module for the two modes.

mod process;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use shared_msgs::Domain;
use shared_msgs::plant::PlantDescription;
use shared_msgs::rt::setup::RtRequest;

use process::Process;
use shared_msgs::rt::ClockMode;

#[derive(Parser, Debug)]
#[command(
    name = "sim-plant",
    version,
    about = "Emulated precision stage on the iceoryx2 bus"
)]
struct Cli {
    /// Plant description (TOML), the same file the controller reads.
    #[arg(long, value_name = "FILE")]
    plant: PathBuf,
    /// Clock mode; must match the controller's.
    #[arg(long, default_value = "realtime")]
    mode: ClockMode,
    /// Bus domain: services and files of this run live under it.
    #[arg(long, default_value = Domain::DEFAULT)]
    domain: Domain,
    /// SCHED_FIFO priority of the frame loop in real-time mode (1..=99).
    #[arg(long, default_value_t = 70, value_parser = clap::value_parser!(i32).range(1..=99))]
    priority: i32,
    /// Do not ask for SCHED_FIFO, memory lock or affinity.
    #[arg(long)]
    no_rt: bool,
    /// CPU for the frame loop in real-time mode, or "none" (default: CPU 0;
    /// the controller takes the last CPU).
    #[arg(long, default_value = "0")]
    cpu: String,
    /// A refused real-time step is fatal.
    #[arg(long)]
    rt_fatal: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    shared_msgs::ipc::quiet_logs();
    let cpu = match cli.cpu.as_str() {
        "none" => None,
        s => match s.parse::<usize>() {
            Ok(c) => Some(c),
            Err(_) => {
                eprintln!("sim-plant: --cpu {s:?}: allowed are a CPU index or \"none\"");
                return ExitCode::from(2);
            }
        },
    };
    let desc = match PlantDescription::from_file(&cli.plant) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("sim-plant: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    let mut p = match Process::new(&desc, &cli.domain) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("sim-plant: {}: {e}", cli.plant.display());
            return ExitCode::from(1);
        }
    };
    let mode = cli.mode;
    match mode {
        ClockMode::Lockstep => p.run_lockstep(stop),
        ClockMode::Realtime => {
            if !cli.no_rt {
                let req = RtRequest {
                    lock_memory: true,
                    fifo_priority: Some(cli.priority),
                    cpu,
                    prefault_stack_bytes: 128 * 1024,
                    fatal: cli.rt_fatal,
                };
                if let Err(e) = p.apply_rt(&req) {
                    eprintln!("sim-plant: {e}");
                    return ExitCode::from(1);
                }
            }
            p.run_realtime(stop)
        }
    }
    println!("{}", p.stats_json(mode));
    ExitCode::SUCCESS
}
