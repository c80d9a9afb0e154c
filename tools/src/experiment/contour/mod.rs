//! `tools experiment contour`: the time-optimal contour MPC of chapter 4 on
//! the MAPS preset (section 4.8), in lockstep with the real sim-plant code,
//! deterministic by `--seed`. Its parts (`--only`):
//!
//! * `runs`: nominal (the plant is the controller's model, no noise) and
//!   mismatch (drive gain and resonances +10 %, the preset's noise) runs
//!   around the diamond, figures 4.7-4.10, against the constant-feed
//!   baseline (the largest constant feed that keeps the bounds);
//! * `fmax`: `f_max` = 0.85 and 0.425 um/s, figures 4.11-4.12;
//! * `horizon`: the horizon sweep, repeated with other noise seeds,
//!   figure 4.13;
//! * `table41`: Table 4.1 rebuilt, solves per second by solver variant.
//!
//! Table 4.2's bounds are kept; the dissertation gives no size for its
//! diamond, so the preset sets one (0.5 um half diagonal). Results and the
//! commands for each figure: `docs/experiments/contour.md`.
//!
//! Files: [`setup`], [`sim`] (the daemon's tick on the sim-plant), `run`
//! (one run of each kind), `parts` (the four parts), [`metrics`],
//! [`report`] (the JSON), `print` (stdout), `plots`, [`table41`] (QP
//! recording and timing), [`telemetry`] (`--telemetry`: a recorded daemon run).

mod error;
pub mod metrics;
mod parts;
mod plots;
mod print;
pub mod report;
mod run;
pub mod setup;
pub mod sim;
pub mod table41;
pub mod telemetry;

use std::path::PathBuf;

pub use error::ExperimentError;
pub use metrics::summarise;
pub use parts::sweep_alpha;
pub use report::{ContourReport, QpSummary, Summary, Violations};
pub use run::{baseline, constant_feed_run, run_mpc};
pub use setup::{Setup, mismatched, nominal_plant};

use crate::experiment::common::{ConfigArgs, OutputArgs, write_json};

/// Which QP solver the runs use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SolverChoice {
    /// The daemon's: the fixed-size interior-point solver, warm-started.
    Qp,
    /// Clarabel, the offline reference (allocates; not real-time).
    Clarabel,
}

/// The parts of the experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// Nominal and mismatch runs, with the baseline (figures 4.7-4.10).
    Runs,
    /// The `f_max` sweep (figures 4.11-4.12).
    Fmax,
    /// The horizon sweep (figure 4.13).
    Horizon,
    /// Table 4.1.
    Table41,
}

/// The MAPS preset's controller configuration (relative to the
/// repository root, where the experiments run).
pub const CONTROLLER: &str = "config/controller-maps.toml";
/// The MAPS preset's plant description (section 4.8).
pub const PLANT: &str = "config/maps.toml";

/// `tools experiment contour` options.
#[derive(clap::Args, Debug, Clone)]
#[command(
    mut_arg("quick", |a| a.help(
        "Quick form (CI): two horizons, two repeats, fewer bisection steps, no mismatch break-down, shorter QP recordings"
    )),
)]
pub struct Args {
    /// CSV of contour knots (`x, y` per line, plant length unit; closed if
    /// the last knot repeats the first). Default: the diamond preset.
    #[arg(long, value_name = "FILE")]
    pub contour: Option<PathBuf>,
    /// Controller configuration and plant description.
    #[command(flatten)]
    pub inputs: ConfigArgs,
    /// JSON, plots, quick form.
    #[command(flatten)]
    pub output: OutputArgs,
    /// Seed of the plant's noise streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// QP solver of the closed-loop runs.
    #[arg(long, value_enum, default_value_t = SolverChoice::Qp)]
    pub solver: SolverChoice,
    /// Run only these parts (comma-separated; default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub only: Vec<Part>,
    /// Instead of running: summarise this `tools launch --record` CSV of a
    /// contour-MPC run (cycle time, fallbacks, QP and tick compute against
    /// 20 % of the configuration's period); with `--json`, write it there.
    #[arg(long, value_name = "FILE")]
    pub telemetry: Option<PathBuf>,
}

/// Run the parts `args` select; print each part's table, then write the
/// plots and the JSON if asked.
pub fn run(args: &Args) -> Result<(), ExperimentError> {
    let setup = Setup::load(args)?;
    if let Some(path) = &args.telemetry {
        let r = telemetry::summarise(path, setup.period_ns)?;
        telemetry::print(&r);
        if let Some(dir) = &args.output.plots {
            let rec = crate::recording::Recording::read(path)
                .map_err(crate::figures::FiguresError::from)?;
            for f in crate::figures::draw(&rec, &rec.limits(), dir)? {
                println!("{}", f.display());
            }
        }
        return write(args, &r);
    }
    // Check the configuration builds before the long runs.
    setup.parts(&setup.config, |ctx| {
        controller::factory::build_governor(ctx).map_err(|e| setup.controller_err(e))
    })?;
    let cx = parts::Context::new(&setup, args);
    let want = |p: Part| args.only.is_empty() || args.only.contains(&p);
    let mut report = ContourReport::default();
    let mut traces = plots::Traces::default();
    if want(Part::Runs) {
        let (r, t) = parts::runs(&cx)?;
        print::runs(&r);
        report.runs = Some(r);
        traces.runs = Some(t);
    }
    if want(Part::Fmax) {
        let (r, t) = parts::fmax_sweep(&cx)?;
        print::fmax(&r);
        report.fmax_sweep = Some(r);
        traces.fmax = t;
    }
    if want(Part::Horizon) {
        let r = parts::horizon_sweep(&cx)?;
        print::horizon(&r);
        report.horizon_sweep = Some(r);
    }
    if want(Part::Table41) {
        let r = parts::table41(&cx)?;
        print::table41(&r);
        report.table41 = Some(r);
    }
    if let Some(dir) = &args.output.plots {
        traces.horizon = report.horizon_sweep.as_deref().unwrap_or_default();
        plots::plots(dir, &setup, &traces)?;
    }
    write(args, &report)
}

/// Write `value` to `--json`, if given.
fn write(args: &Args, value: &impl serde::Serialize) -> Result<(), ExperimentError> {
    if let Some(path) = &args.output.json {
        write_json(path, value)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
