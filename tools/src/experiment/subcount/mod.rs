//! `tools experiment subcount`: the chapter 2 experiments (section 2.7) on
//! the real sim-plant code in lockstep, in-process, deterministic by seed:
//!
//! * speed sweep (figures 2.9-2.12): every estimator on the coarse (5 um)
//!   edges while the table 2.2 PID tracks triangles of 0.5 to 64 um/ms on
//!   the 5 nm encoder; RMS error and correlation (eqs. 2.10-2.13);
//! * continuity order (table 2.3): orders 1 to 3 with `R = 0` (eq. 2.7 as
//!   printed) and with the covariance `R` (eq. 2.8);
//! * closed loop (figures 2.13-2.14): the PID on the count vs on
//!   `continuity_pos_vel`;
//! * quantization sweep (figures 2.15-2.16): the closed loop at several
//!   encoder resolutions.
//!
//! The estimators and the PID use the identified model (`--plant`); the
//! sim-plant emulates the stage as built (`--stage`: model errors and a
//! force disturbance), because a stage that is exactly its model makes
//! every model-based estimate look far better than any real one.
//! Results, the evidence for these choices and the commands for each
//! figure: `docs/experiments/subcount.md`.
//!
//! With `--family N` it runs only the speed sweep, on `N` generated stages
//! ([`family`]: 1-3 axes, unstable to stiff, 0.1-10 um, 1-20 kHz, model
//! errors, each with a PID tuned by a stated rule) and prints the
//! robustness table ([`robustness`]).
//!
//! Files: [`setup`] (model, stage, controller configuration), [`sim`] (one
//! lockstep run), `run` (the four parts), `metrics`, [`report`] (the
//! JSON), `print` (stdout), `plots`, [`family`] and [`robustness`].

mod error;
pub mod family;
mod metrics;
mod plots;
mod print;
pub mod report;
pub mod robustness;
mod run;
pub mod setup;
pub mod sim;

use std::path::PathBuf;

use controller::estimator::EstimatorKind;
use indicatif::ProgressBar;

pub use error::SubcountError;
pub use print::print_summary;
pub use report::{
    ClosedLoop, Metrics, OrderRow, OrderVariant, QuantizationSweep, Ratio, Stage, SubcountReport,
    Targets,
};
pub use setup::{Setup, load_setup};

use crate::experiment::common::{ConfigArgs, OutputArgs, progress_bar, write_json};

/// Ramp speeds of the sweep, um/ms (figure 2.10).
pub const SPEEDS_UM_PER_MS: [f64; 8] = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0];
/// Speeds of the quick (CI) form.
pub const SHORT_SPEEDS_UM_PER_MS: [f64; 2] = [2.0, 32.0];
/// Triangle periods of each run of the full form (the quick form runs
/// one): 4 s, two hundred correlation times of the stage's disturbance.
pub const FULL_PERIODS: u64 = 20;
/// Ticks the time-domain figures show: the warm-up and two triangle periods.
const PLOT_TICKS: usize = WARMUP_TICKS + 400;
/// Ticks at the start of every run left out of every metric: each estimator
/// starts from the count at rest while the triangle starts at full ramp
/// speed, and that start-up transient is not what the comparison is about.
pub const WARMUP_TICKS: usize = 20;
/// Duration of one ramp, s: every speed sees the same number of reversals,
/// which is where the estimators differ (figure 2.9).
pub const RAMP_S: f64 = 0.1;
/// Control period, ns (1 kHz, section 2.6).
pub const TICK_NS: u64 = 1_000_000;
/// The fine encoder the speed-sweep loop is closed on, m (section 2.6).
pub const FINE_RESOLUTION: f64 = 5e-9;
/// Speed of the closed-loop and quantization-sweep runs, um/ms.
pub const CLOSED_LOOP_SPEED_UM_PER_MS: f64 = 1.0;
/// Speed of the continuity-order run, um/ms.
pub const ORDER_SPEED_UM_PER_MS: f64 = 4.0;
/// Encoder resolutions of the quantization sweep, um.
pub const RESOLUTIONS_UM: [f64; 6] = [0.5, 1.0, 2.0, 5.0, 10.0, 20.0];
/// Resolutions of the quick form, um.
pub const SHORT_RESOLUTIONS_UM: [f64; 2] = [2.0, 5.0];

/// The estimators of the speed sweep, in report order.
pub const SWEEP: [EstimatorKind; 8] = [
    EstimatorKind::Quantized,
    EstimatorKind::Kalman,
    EstimatorKind::CurveFitR1,
    EstimatorKind::CurveFitR3,
    EstimatorKind::EventBased,
    EstimatorKind::ContinuityPos,
    EstimatorKind::ContinuityPosVel,
    EstimatorKind::ContinuityPosVelR3,
];

/// The baselines `continuity_pos_vel` must beat in velocity RMS.
pub const BASELINES: [EstimatorKind; 5] = [
    EstimatorKind::Quantized,
    EstimatorKind::Kalman,
    EstimatorKind::CurveFitR1,
    EstimatorKind::CurveFitR3,
    EstimatorKind::EventBased,
];

/// Command line of `tools experiment subcount`.
#[derive(clap::Args, Debug, Clone, Default)]
#[command(
    mut_arg("quick", |a| a.help("Quick form (CI): two speeds, one period, two resolutions")),
)]
pub struct SubcountArgs {
    /// Controller configuration and the plant model.
    #[command(flatten)]
    pub inputs: ConfigArgs,
    /// The stage the sim-plant emulates, when it differs from the model (a
    /// real stage is never its identified model). Same dimensions and
    /// encoders as `--plant`. Default: `config/pilm-coarse-stage.toml` (the
    /// PILM stage as built, with model errors and an input disturbance)
    /// when `--plant` is not given, else the `--plant` file itself.
    #[arg(long, value_name = "FILE")]
    pub stage: Option<PathBuf>,
    /// The idealised world: the stage is exactly the model and has no
    /// input disturbance (`--stage` is ignored, `sim.input-disturbance` is
    /// set to 0).
    #[arg(long)]
    pub ideal: bool,
    /// JSON, plots, quick form.
    #[command(flatten)]
    pub output: OutputArgs,
    /// Seed of the plant's noise and timestamp jitter (default: the plant's
    /// `sim.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Run the speed sweep on this many generated stages (1 to 1000, see
    /// `family`) instead of the chapter 2 parts, and print the robustness
    /// table; `--seed` (default 1) selects the family. Not with `--plant`,
    /// `--controller`, `--stage`, `--ideal` or `--plots`.
    #[arg(
        long,
        value_name = "N",
        value_parser = clap::value_parser!(u64).range(1..=family::MAX_FAMILY as u64),
        conflicts_with_all = ["plant", "controller", "stage", "ideal", "plots"],
    )]
    pub family: Option<u64>,
}

/// `--family`: the robustness sweep on generated stages; writes the JSON if
/// asked.
pub fn run_family(args: &SubcountArgs) -> Result<robustness::FamilyReport, SubcountError> {
    let n = args.family.unwrap_or(1) as usize;
    let pb = progress(n as u64, args.quiet);
    let rep = robustness::run_family(args.seed.unwrap_or(1), n, args.output.quick, &pb)?;
    pb.finish_and_clear();
    if let Some(path) = &args.output.json {
        write_json(path, &rep)?;
    }
    Ok(rep)
}

fn progress(total: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = progress_bar(total, "{prefix:>12} [{bar:40}] {pos}/{len} {msg}");
    pb.set_prefix("subcount");
    pb
}

/// Run every part of the experiment; write the JSON and the plots if asked.
pub fn run(args: &SubcountArgs) -> Result<SubcountReport, SubcountError> {
    let setup = load_setup(args)?;
    let quick = args.output.quick;
    let speeds: &[f64] = if quick {
        &SHORT_SPEEDS_UM_PER_MS
    } else {
        &SPEEDS_UM_PER_MS
    };
    let resolutions: &[f64] = if quick {
        &SHORT_RESOLUTIONS_UM
    } else {
        &RESOLUTIONS_UM
    };
    let periods = if quick { 1 } else { FULL_PERIODS };
    let ticks = (periods as f64 * 2.0 * RAMP_S * 1e3) as u64 + WARMUP_TICKS as u64;
    let pb = progress(
        (speeds.len() + 1 + 2 + 2 * resolutions.len()) as u64,
        args.quiet,
    );
    let (estimators, sweep_traces) = run::speed_sweep(&setup, speeds, ticks, &pb)?;
    pb.set_message("continuity order");
    let order_variants = run::continuity_orders(&setup, ticks)?;
    pb.inc(1);
    let (closed_loop, cl_q, cl_e) = run::closed_loop(&setup, ticks, &pb)?;
    let quantization_sweep = run::quantization_sweep(&setup, resolutions, ticks, &pb)?;
    pb.finish_and_clear();

    let st = &setup.stage;
    let report = SubcountReport {
        plant: setup.model.name.clone(),
        stage: Stage {
            name: st.name.clone(),
            ideal: args.ideal,
            identical_model: st.model == setup.model.model,
            input_disturbance: st.sim.input_disturbance,
            input_disturbance_correlation_s: st.sim.input_disturbance_correlation_s,
        },
        resolution_m: setup.model.outputs.iter().map(|o| o.resolution).collect(),
        seed: st.sim.seed,
        short: quick,
        speeds_um_per_ms: speeds.to_vec(),
        targets: metrics::targets(&estimators, speeds, &closed_loop),
        ratios: metrics::ratios(&estimators),
        estimators,
        continuity_order: order_variants[0].rows.clone(),
        continuity_order_variants: order_variants,
        closed_loop,
        quantization_sweep,
    };
    if let Some(path) = &args.output.json {
        write_json(path, &report)?;
    }
    if let Some(dir) = &args.output.plots {
        let traces = plots::Traces {
            sweep: &sweep_traces,
            closed_quantized: &cl_q,
            closed_estimated: &cl_e,
        };
        plots::plots(dir, &report, &traces)?;
    }
    Ok(report)
}
