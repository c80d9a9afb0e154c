//! `tools experiment ffmpc`: chapter 3 on the `fts` preset. Single and dual
//! stage, feedback only (the master-slave cascade of figure 3.1) against
//! feedback + FF-MPC (figure 3.2) on the piston profile (figure 3.4):
//! tool-tip error (figure 3.8), every constrained quantity against its
//! limit (figures 3.9-3.13), the look-ahead convergence check of section
//! 3.2, the baseline variants (repetitive compensator, anti-windup), and
//! per-solve times of the on-line solver and Clarabel on the same QPs.
//! Every closed-loop run is the daemon's tick on the sim-plant library in
//! lockstep. Results and the commands for each figure:
//! `docs/experiments/ffmpc.md`.
//!
//! Files: [`sim`] (the lockstep runs), `run` (the studies), [`metrics`]
//! (limit checks, summaries, solve statistics), [`report`] (the JSON),
//! `print` (stdout), `plots`.

pub mod metrics;
mod plots;
mod print;
pub mod report;
mod run;
pub mod sim;

use std::path::PathBuf;

use controller::config::ControllerConfig;
use controller::factory::fts_config;
use controller::mpc::backend::{Method, SolverConfig};
use controller::mpc::fts::ProfileSource;
use controller::mpc::fts::settings::FfMpcSolver;
use shared_msgs::plant::PlantDescription;

pub use metrics::{Check, check_limits};
pub use report::FfmpcReport;
pub use run::{Case, SolverStudy, case, solver_study};

use crate::experiment::common::{ConfigArgs, OutputArgs, write_json};
use report::SolverTimes;

/// What the experiment can fail with: a configuration, plant, profile or
/// output file error, with its message.
pub type Error = Box<dyn std::error::Error>;

/// The fast tool servo preset's controller configuration (relative to the
/// repository root, where the experiments run).
pub const CONTROLLER: &str = "config/controller-fts.toml";
/// The fast tool servo preset's plant description.
pub const PLANT: &str = "config/fts.toml";

/// Command-line arguments.
#[derive(clap::Args, Debug)]
#[command(
    mut_arg("quick", |a| a.help(
        "Quick form (CI): the 40 ms test profile instead of the piston profile"
    )),
)]
pub struct Args {
    /// Profile file (one value in metres per line, or `time value`), sampled
    /// at the loop period; default: the preset's (the piston profile).
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// Controller configuration and plant description.
    #[command(flatten)]
    pub inputs: ConfigArgs,
    /// JSON, plots, quick form.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Run the experiment: print every table, then write the JSON and the
/// plots if asked.
pub fn run(args: &Args) -> Result<(), Error> {
    let mut ctrl = ControllerConfig::from_file(&args.inputs.controller_or(CONTROLLER))?;
    let plant = PlantDescription::from_file(&args.inputs.plant_or(PLANT))?;
    if let Some(p) = &args.profile {
        ctrl.governor.fts.profile = ProfileSource::File(p.clone());
    } else if args.output.quick {
        ctrl.governor.fts.profile = ProfileSource::Short;
    }
    let cfg = fts_config(&ctrl, &plant)?;
    let profile = sim::profile_of(&cfg)?;
    let ticks = profile.len();
    print::header(&cfg, ticks);
    let single = case(&ctrl, &plant, &[0], ticks)?;
    print::case("single stage (linear motor)", &single);
    let dual_active: Vec<usize> = (0..cfg.stages.len()).collect();
    let dual = case(&ctrl, &plant, &dual_active, ticks)?;
    print::case("dual stage (linear motor + piezo)", &dual);
    let nd_sweep = run::nd_sweep(&ctrl, &plant, &profile)?;
    print::convergence(&nd_sweep);
    let baseline_variants = run::baseline_study(&ctrl, &plant, ticks)?;
    print::baselines(&baseline_variants);
    let solve_ns = solver_times(&solver_study(&cfg, &profile), &cfg.ffmpc.solver);
    print::solvers(&solve_ns);
    let report = FfmpcReport {
        samples: ticks,
        dt: cfg.dt,
        horizon: cfg.ffmpc.horizon,
        look_ahead: cfg.ffmpc.look_ahead,
        dual_stage: dual.summary(),
        single_stage: single.summary(),
        nd_sweep,
        baseline_variants,
        solve_ns,
    };
    print::targets(&report);
    if let Some(p) = &args.output.json {
        write_json(p, &report)?;
        println!("wrote {}", p.display());
    }
    if let Some(dir) = &args.output.plots {
        plots::plots(dir, &cfg, &single, &dual)?;
        println!("wrote plots to {}", dir.display());
    }
    Ok(())
}

/// The solver study's statistics.
fn solver_times(study: &SolverStudy, solver: &SolverConfig<FfMpcSolver>) -> SolverTimes {
    let median = |v: &Option<report::SolveStats>| v.map_or(f64::NAN, |v| v.median as f64);
    let method = solver.method.resolve();
    let mut t = SolverTimes {
        ours: metrics::stats(&study.ours),
        ours_unshifted: metrics::stats(&study.ours_unshifted),
        ours_cold: metrics::stats(&study.ours_cold),
        active_set: metrics::stats(&study.active_set),
        active_set_cold: metrics::stats(&study.active_set_cold),
        clarabel: metrics::stats(&study.clarabel),
        method: if method == Method::ActiveSet {
            "active-set"
        } else {
            "ipm"
        },
        speedup_median: f64::NAN,
        agreement: study.agreement,
        qp_size: [study.size.0, study.size.1],
        tolerance: solver.tolerance,
    };
    t.speedup_median = median(&t.clarabel) / median(t.configured());
    t
}
