//! `tools experiment ...`: the dissertation's experiments, each in its own
//! module, run in-process in lockstep with the real sim-plant code.

pub mod contour;

/// The experiments.
#[derive(clap::Subcommand, Debug)]
pub enum Experiment {
    /// Chapter 4: time-optimal contour MPC on the MAPS preset (diamond),
    /// baseline, sweeps and Table 4.1.
    Contour(contour::Args),
}

/// Run one experiment.
pub fn run(which: &Experiment) -> Result<(), Box<dyn std::error::Error>> {
    match which {
        Experiment::Contour(a) => Ok(contour::run(a)?),
    }
}
