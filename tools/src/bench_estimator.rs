//! `tools bench estimator`: per-tick compute time of every chapter 2
//! estimator in the loop of the sub-count speed sweep (section 2.7), on
//! the same lockstep run the experiment uses. Figures, not assertions:
//! pre-emptions by other processes show in the max, compare medians.

use std::path::PathBuf;

use controller::estimator::{EstimatorConfig, EstimatorKind};

use crate::experiment::common::{ConfigArgs, quantile};
use crate::experiment::subcount::sim::{Feedback, run_estimators};
use crate::experiment::subcount::{RAMP_S, SubcountArgs, SubcountError, load_setup};

/// Command line of `tools bench estimator`.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimatorBenchArgs {
    /// Plant description (default: the `pilm-coarse` preset).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Ramp speed of the triangle, um/ms (edges per tick grow with it).
    #[arg(long, default_value_t = 16.0)]
    pub speed: f64,
    /// Triangle periods to run (200 ticks each).
    #[arg(long, default_value_t = 10)]
    pub periods: u64,
}

/// Time `update` (all edges of the tick plus the propagation to the tick)
/// of every estimator kind; print median, p99 and max per kind, with the
/// mean edges per tick.
pub fn run(args: &EstimatorBenchArgs) -> Result<(), SubcountError> {
    let inputs = ConfigArgs {
        plant: args.plant.clone(),
        controller: None,
    };
    let setup = load_setup(&SubcountArgs {
        inputs,
        ..Default::default()
    })?;
    let desc = &setup.model;
    let cfgs: Vec<EstimatorConfig> = EstimatorKind::ALL
        .iter()
        .map(|k| setup.estimator(*k))
        .collect();
    let ticks = args.periods.max(1) * (2.0 * RAMP_S * 1e3) as u64;
    let (ests, tr) = run_estimators(&setup, &cfgs, Feedback::Fine, args.speed, ticks)?;
    let res = desc.outputs[0].resolution;
    let edges_per_tick = args.speed * 1e-3 * 1e-3 / res * desc.outputs.len() as f64;
    println!(
        "estimator per-tick compute time, plant {}, triangle at {} um/ms (~{:.1} edges per tick), {} ticks",
        desc.name, args.speed, edges_per_tick, ticks
    );
    println!(
        "{:>24} {:>12} {:>12} {:>12}",
        "estimator", "median [us]", "p99 [us]", "max [us]"
    );
    for (j, e) in ests.iter().enumerate() {
        let mut t = tr.compute_ns[j].clone();
        t.sort_unstable();
        let q = |f: f64| quantile(&t, f).expect("at least one tick") as f64 * 1e-3;
        println!(
            "{:>24} {:>12.2} {:>12.2} {:>12.2}",
            e.name(),
            q(0.5),
            q(0.99),
            q(1.0)
        );
    }
    Ok(())
}
