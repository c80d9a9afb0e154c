//! `tools experiment ...`: the studies that reproduce the dissertation's
//! results, one folder per chapter. Each runs in lockstep with the real
//! sim-plant code in-process, deterministic by seed, prints its tables and
//! writes a JSON summary (`--json`) and PNG/SVG figures (`--plots`). What
//! they found, and the command for each figure and table:
//! `docs/experiments/`.

pub mod common;
pub mod contour;
pub mod ffmpc;
pub mod subcount;

/// The experiments.
#[derive(clap::Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Chapter 3: FF-MPC vs feedback only on the dual-stage fast tool servo.
    ///
    /// Presets: config/controller-fts.toml, config/fts.toml (paths
    /// relative to the repository root).
    Ffmpc(ffmpc::Args),
    /// Chapter 2: sub-count estimation with continuity constraints (speed
    /// sweep, continuity order, closed loop, quantization sweep).
    ///
    /// Presets: config/controller-pilm-subcount.toml (the table 2.2 PID
    /// and the estimator settings), config/pilm-coarse.toml (the model the
    /// estimators use, 5 um encoder) and config/pilm-coarse-stage.toml
    /// (the stage the sim-plant emulates).
    Subcount(subcount::SubcountArgs),
    /// Chapter 4: time-optimal contour MPC on the MAPS preset (diamond),
    /// constant-feed baseline, sweeps and Table 4.1.
    ///
    /// Presets: config/controller-maps.toml (with [governor.contour-mpc]
    /// and [[feedback.axis]]), config/maps.toml (paths relative to the
    /// repository root).
    Contour(contour::Args),
}

/// Run one experiment.
pub fn run(cmd: ExperimentCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        ExperimentCommand::Ffmpc(a) => ffmpc::run(&a),
        ExperimentCommand::Subcount(a) if a.family.is_some() => {
            let report = subcount::run_family(&a)?;
            subcount::robustness::print_family(&report);
            Ok(())
        }
        ExperimentCommand::Subcount(a) => {
            let report = subcount::run(&a)?;
            subcount::print_summary(&report);
            Ok(())
        }
        ExperimentCommand::Contour(a) => Ok(contour::run(&a)?),
    }
}
