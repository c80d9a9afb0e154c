//! `tools experiment ...`: the studies that reproduce the dissertation's
//! results, one module each.

pub mod ffmpc;

/// The experiments.
#[derive(clap::Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Chapter 3: FF-MPC vs feedback only on the dual-stage fast tool servo.
    Ffmpc(ffmpc::Args),
}

/// Run one experiment.
pub fn run(cmd: ExperimentCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        ExperimentCommand::Ffmpc(a) => ffmpc::run(&a),
    }
}
