//! `tools experiment ...`: the dissertation's experiments, run in lockstep
//! with the real sim-plant code in-process, deterministic by seed, each
//! writing a JSON summary and PNG/SVG plots.

use clap::Subcommand;

pub mod subcount;

/// The experiments.
#[derive(Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Chapter 2: sub-count estimation with continuity constraints (speed
    /// sweep, continuity order, closed loop, quantization sweep).
    Subcount(subcount::SubcountArgs),
}

/// Run one experiment.
pub fn run(cmd: &ExperimentCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        ExperimentCommand::Subcount(args) => {
            let report = subcount::run(args)?;
            subcount::print_summary(&report);
            Ok(())
        }
    }
}
