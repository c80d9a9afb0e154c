//! `tools`: the command line people use to run, measure and study the controller.
//!
//! Each subcommand's code lives in the `tools` library (one module each);
//! this file only parses the command line and dispatches.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "tools",
    version,
    about = "Launch, measure and study the motion controller"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run sim-plant and controller as separate processes and report.
    Launch(tools::launch::LaunchArgs),
    /// Re-arm a controller whose loop latched a fault (once the cause is gone).
    Arm(tools::arm::ArmArgs),
    /// Write the running controller's trace buffer (the last seconds of its
    /// loop's inputs) to a file, now.
    Dump(tools::dump::DumpArgs),
    /// Act as the controller against a running bridge (or sim-plant) and
    /// check each clause of the contract: a table, exit 1 on any failure.
    CheckBridge(tools::check_bridge::CheckBridgeArgs),
    /// Live terminal scope on the telemetry of a running loop.
    Scope(tools::scope::ScopeArgs),
    /// The standard figures (PNG and SVG) of a telemetry recording.
    Plot(tools::figures::PlotArgs),
    /// OS wake-up floor against the controller loop, in one run.
    Jitter(tools::jitter::JitterArgs),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
    /// Run a study that reproduces a dissertation result.
    Experiment {
        #[command(subcommand)]
        which: tools::experiment::ExperimentCommand,
    },
    /// Solve QP problem files and benchmark the QP solver (section 4.7).
    Qp {
        #[command(subcommand)]
        which: tools::qp::QpCommand,
    },
    /// Identify the stage: an excitation run, a fitted and validated plant
    /// file, and a proposed feedback beside it.
    Identify(tools::identify::IdentifyArgs),
    /// Replay a flight recording through the controller's own loop code:
    /// identical commands? With --controller, a what-if and its difference.
    Replay(tools::replay::ReplayArgs),
    /// Write a demo figure (PNG and SVG) to check plotting works here.
    PlotDemo {
        /// Output directory.
        #[arg(long, default_value = "out/plot-demo")]
        dir: std::path::PathBuf,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Controller-plant round trip over the loop's services.
    Ipc(tools::bench_ipc::IpcBenchArgs),
    /// Estimator per-tick compute time (chapter 2 estimators).
    Estimator(tools::bench_estimator::EstimatorBenchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<(), Box<dyn std::error::Error>> = match cli.command {
        Command::Launch(a) => tools::launch::run(&a).map_err(Into::into),
        Command::Arm(a) => match tools::arm::run(&a) {
            Ok(true) => Ok(()),
            Ok(false) => return ExitCode::FAILURE,
            Err(e) => {
                use tools::arm::ArmError;
                eprintln!("error: {e}");
                return ExitCode::from(match e {
                    ArmError::NoController { .. } => 3,
                    ArmError::Flag(_) | ArmError::Domain(_) => 2,
                    ArmError::Ipc(_) => 1,
                });
            }
        },
        Command::Dump(a) => match tools::dump::run(&a) {
            Ok(_) => Ok(()),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(e.exit_code());
            }
        },
        Command::CheckBridge(a) => match tools::check_bridge::run(&a) {
            Ok(true) => Ok(()),
            Ok(false) => return ExitCode::FAILURE,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(e.exit_code());
            }
        },
        Command::Scope(a) => tools::scope::run(&a).map_err(Into::into),
        Command::Plot(a) => tools::figures::run(&a).map_err(Into::into),
        Command::Jitter(a) => tools::jitter::run(&a).map_err(Into::into),
        Command::Bench {
            which: BenchCommand::Ipc(a),
        } => tools::bench_ipc::run(&a).map_err(Into::into),
        Command::Bench {
            which: BenchCommand::Estimator(a),
        } => tools::bench_estimator::run(&a).map_err(Into::into),
        Command::Replay(a) => match tools::replay::run(&a) {
            Ok(true) => Ok(()),
            Ok(false) => return ExitCode::FAILURE,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(e.exit_code());
            }
        },
        Command::Identify(a) => match tools::identify::run(&a) {
            Ok(_) => Ok(()),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(e.exit_code());
            }
        },
        Command::PlotDemo { dir } => plot_demo(&dir),
        Command::Experiment { which } => tools::experiment::run(which),
        Command::Qp { which } => tools::qp::run(which),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn plot_demo(dir: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let t: Vec<f64> = (0..500).map(|i| i as f64 * 1e-3).collect();
    let y: Vec<f64> = t.iter().map(|t| 8.0 * (t * 20.0).sin()).collect();
    let q: Vec<f64> = y.iter().map(|y| (y / 2.0).floor() * 2.0).collect();
    let paths = tools::plot::Figure::new("Quantised sine")
        .x_label("time [s]")
        .y_label("position [um]")
        .line("true", &t, &y)
        .step("quantised (2 um)", &t, &q)
        .limits_pm("stroke", 10.0)
        .save(dir, "demo")?;
    for p in paths {
        println!("{}", p.display());
    }
    Ok(())
}
