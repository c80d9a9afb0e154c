//! `tools experiment ...`: the studies that reproduce the dissertation's
//! results, one module each.

pub mod contour;
pub mod ffmpc;

/// The experiments.
#[derive(clap::Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Chapter 3: FF-MPC vs feedback only on the dual-stage fast tool servo.
    Ffmpc(ffmpc::Args),
    /// Chapter 4: time-optimal contour MPC on the MAPS preset (diamond),
    /// constant-feed baseline, sweeps and Table 4.1.
    Contour(contour::Args),
}

/// Run one experiment.
pub fn run(cmd: ExperimentCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        ExperimentCommand::Ffmpc(a) => ffmpc::run(&a),
        ExperimentCommand::Contour(a) => Ok(contour::run(&a)?),
    }
}
