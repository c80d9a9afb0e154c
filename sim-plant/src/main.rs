//! `sim-plant`: the emulated stage as a process on the bus.
//!
//! ```text
//! sim-plant --plant config/maps.toml [--mode realtime|lockstep] [--domain NAME]
//!           [--priority N | --no-rt] [--cpu N|none] [--rt-fatal]
//!           [--fault KIND[=VALUE][@T]]...
//! ```
//!
//! Runs until SIGINT/SIGTERM, then prints its counters as one JSON line on
//! stdout and exits 0 (a closed stdout is reported on stderr, not a panic).
//! See the `process` module for the two modes.
//!
//! # Fault injection
//!
//! `--fault KIND[=VALUE][@T]` (repeatable, at most 16) makes the plant break
//! the bus contract on purpose at plant time `T` seconds (lockstep:
//! simulated time, real time: wall time since the start; default 0). A bad
//! spec is a usage error (exit 2) naming what was wrong and the kinds. Fired
//! faults are counted in the stats (`"faults_injected":{"drop":1,...}`) and
//! listed on stderr at exit. The kinds (details and the choices behind them
//! in `sim_plant::faults`):
//!
//! | kind | effect |
//! |---|---|
//! | `drop=N` | the next N frames are not published: a sequence gap, their edges lost, `edge_total` counting them |
//! | `duplicate` | one frame published twice (same sequence number) |
//! | `reorder` | one frame held back and published after the next one |
//! | `seq-jump=K` | K added to the frame sequence numbers from T on |
//! | `time-jump=S` | ONE frame stamped S seconds in the future (negative: the past) |
//! | `count-jump=K` | axis 0 reports K counts more from T on, with no edge for the step |
//! | `stall=S` | no frames, command reads or heartbeats for S wall seconds, then resume |
//! | `die` | `_exit(137)`: no clean-up, no report |
//! | `ignore-commands` | commands no longer applied; the last stays held (the watchdog still runs) |
//! | `new-epoch` | a restarted plant without a restart: new epoch, sequence and `edge_total` from 0 |
//! | `wrong-mode` | frames carry the other clock mode's `LOCKSTEP` bit |
//! | `no-watchdog` | the command watchdog never trips |
//! | `ignore-safe-stop` | `SAFE_STOP` not honoured: voltages applied, no `SAFE_STOP` frame flag |
//! | `no-limits` | commands applied beyond the plant file's input limits (normally clamped) |
//! | `no-echo` | frames' `command_seq` stays `u64::MAX` |
//! | `plant-fault` | frames carry `frame_flags::FAULT` |

mod process;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser};
use shared_msgs::Domain;
use shared_msgs::plant::PlantDescription;
use shared_msgs::rt::setup::RtRequest;
use sim_plant::faults::Faults;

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
    /// Inject a fault: KIND[=VALUE][@T], T in seconds of plant time
    /// (repeatable; the kinds are listed below).
    #[arg(long = "fault", value_name = "SPEC")]
    faults: Vec<String>,
}

fn main() -> ExitCode {
    let matches = Cli::command()
        .after_help(sim_plant::faults::help_text())
        .get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    shared_msgs::ipc::quiet_logs();
    let faults = match Faults::parse(&cli.faults) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("sim-plant: {e}");
            return ExitCode::from(2);
        }
    };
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
    if cli.mode == ClockMode::Realtime {
        match sim_plant::realtime_cost(&desc) {
            Ok(cost) if cost > 1.0 => {
                eprintln!(
                    "sim-plant: {}: emulating this plant in real time needs {cost:.1} s of CPU \
                     per second even at rest (its fastest dynamics need steps of a few ns, \
                     or its frames come faster than they can be computed): it cannot keep \
                     real time on this machine. Allowed are plants whose emulation costs at \
                     most 1 s per s; slow the model (model.a) or sim.frame-rate-hz down, or \
                     run --mode lockstep, which keeps no clock",
                    cli.plant.display()
                );
                return ExitCode::from(2);
            }
            Ok(cost) if cost > 0.5 => eprintln!(
                "sim-plant: {}: emulating this plant takes {:.0} % of real time at rest; \
                 motion adds edges: expect overruns",
                cli.plant.display(),
                cost * 100.0
            ),
            Ok(_) => {}
            Err(e) => {
                eprintln!("sim-plant: {}: {e}", cli.plant.display());
                return ExitCode::from(1);
            }
        }
    }
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    let mut p = match Process::new(&desc, &cli.domain, cli.mode, faults) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("sim-plant: {}: {e}", cli.plant.display());
            return ExitCode::from(1);
        }
    };
    let mode = cli.mode;
    if mode == ClockMode::Realtime && !cli.no_rt {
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
    p.run(stop);
    let _ = p.report_faults(&mut std::io::stderr().lock());
    // A closed stdout (EPIPE) must not turn a clean stop into a panic: say
    // so on stderr, with the report, and still exit 0.
    let json = p.stats_json(mode);
    if let Err(e) = writeln!(std::io::stdout().lock(), "{json}") {
        let _ = writeln!(
            std::io::stderr(),
            "sim-plant: cannot write the report to stdout ({e}): {json}"
        );
    }
    ExitCode::SUCCESS
}
