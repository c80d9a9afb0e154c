//! The four parts of the chapter 4 experiment (`--only`), each a set of
//! closed-loop runs reduced to its report: the runs of figures 4.7-4.10
//! with the constant-feed baseline, the `f_max` sweep (figures
//! 4.11-4.12), the horizon sweep (figure 4.13) and Table 4.1 (section 4.7).

use controller::mpc::backend::{Horizon, Method};
use controller::mpc::contour::ContourMpcConfig;
use controller::path::Point;
use controller::qp::{DynProblem, Kkt, Start};
use indicatif::ProgressBar;
use shared_msgs::plant::PlantDescription;

use super::error::ExperimentError;
use super::metrics::summarise;
use super::report::{
    Baseline, FmaxRun, HorizonPoint, LooseBaseline, MismatchParts, OfflineRow, OnlineRow, Runs,
    Summary, Table41Row, Violations,
};
use super::run::{baseline, constant_feed_run, run_mpc, run_recorded};
use super::setup::{Setup, mismatched, nominal_plant};
use super::sim::{self, Evaluation, Trace, evaluate};
use super::{Args, SolverChoice, table41};
use crate::experiment::common::{progress_bar, quantiles};

/// A progress bar over `len` ticks labelled `what`.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let b = progress_bar(len, "{msg:28} [{bar:40}] {pos}/{len} ticks ({eta})");
    b.set_message(what.to_string());
    b
}

/// What every part runs on.
#[derive(Debug)]
pub struct Context<'a> {
    /// The setup.
    pub setup: &'a Setup,
    /// QP solver of the closed-loop runs.
    pub solver: SolverChoice,
    /// Seed of the plants' noise.
    pub seed: u64,
    /// The quick form.
    pub quick: bool,
    /// The model, without noise.
    pub nominal: PlantDescription,
    /// Drive gain and resonances +10 %, with the preset's noise
    /// (figures 4.9-4.10).
    pub noisy: PlantDescription,
    /// Ticks of one cycle at the velocity bound (progress bars).
    pub expect: u64,
}

impl<'a> Context<'a> {
    /// The plants and figures of `args` on `setup`.
    pub fn new(setup: &'a Setup, args: &Args) -> Self {
        let noise = setup.model.sim.position_noise;
        Self {
            setup,
            solver: args.solver,
            seed: args.seed,
            quick: args.output.quick,
            nominal: nominal_plant(&setup.model, args.seed),
            noisy: mismatched(&setup.model, 1.1, 1.1, noise, args.seed),
            expect: (setup.spline.length() / setup.mpc().velocity_bound / setup.dt()) as u64,
        }
    }

    /// Evaluate `t` (contour translated by `shift`) against the contour
    /// and summarise it under the bounds of `cfg`.
    fn finish(&self, t: &mut Trace, shift: Point, cfg: &ContourMpcConfig) -> Summary {
        let eval = Evaluation {
            spline: &self.setup.spline,
            shift,
            contour_bound: self.setup.mpc().contour_bound,
        };
        evaluate(t, &eval);
        summarise(t, cfg, self.setup.drive_bound())
    }

    /// One contour-MPC run of `cfg` on `plant`, summarised; with its trace
    /// and its allocation count.
    fn run(
        &self,
        cfg: &ContourMpcConfig,
        plant: &PlantDescription,
        bar: &ProgressBar,
    ) -> Result<(Trace, Summary, Point, u64), ExperimentError> {
        let (mut t, shift, allocs) = run_mpc(self.setup, cfg, plant, self.solver, bar)?;
        let s = self.finish(&mut t, shift, cfg);
        Ok((t, s, shift, allocs))
    }
}

/// Each `f_max` run's trace, with its `f_max`.
pub type FmaxTraces = Vec<(f64, Trace)>;

/// The traces of the runs part the figures need.
#[derive(Debug)]
pub struct RunTraces {
    /// Nominal run.
    pub nominal: Trace,
    /// Mismatch + noise run.
    pub mismatch: Trace,
    /// Constant-feed baseline run.
    pub baseline: Trace,
    /// The contour's translation in the nominal run.
    pub shift: Point,
}

/// Nominal and mismatch runs, the mismatch taken apart (full form) and
/// the constant-feed baselines.
pub fn runs(cx: &Context<'_>) -> Result<(Runs, RunTraces), ExperimentError> {
    let mpc = cx.setup.mpc();
    let b = bar(cx.expect, "nominal");
    let (t_nom, nominal, shift, loop_allocations) = cx.run(mpc, &cx.nominal, &b)?;
    b.finish();
    let b = bar(cx.expect, "mismatch + noise");
    let (t_mis, mismatch, _, _) = cx.run(mpc, &cx.noisy, &b)?;
    b.finish();
    let apart = if cx.quick {
        None
    } else {
        Some(mismatch_apart(cx)?)
    };
    let steps = if cx.quick { 6 } else { 12 };
    let b = bar(u64::MAX / 2, "constant-feed baseline");
    let (feed, t_base, s_base) = baseline(cx.setup, &cx.nominal, true, steps, &b);
    let (feed_cd, _, s_cd) = baseline(cx.setup, &cx.nominal, false, steps, &b);
    b.finish_and_clear();
    let mismatch_parts = apart.map(|(model_error_only, noise_only)| {
        let b = bar(cx.expect, "constant feed, mismatch + noise");
        let (_, constant_feed_mismatch_noise) = constant_feed_run(cx.setup, &cx.noisy, feed, &b);
        b.finish_and_clear();
        MismatchParts {
            model_error_only,
            noise_only,
            constant_feed_mismatch_noise,
        }
    });
    let baseline_constant_feed = Baseline {
        feed,
        cycle_time_s: s_base.cycle_time_s,
        summary: s_base,
        limits: "contour error, drive and axis velocity",
        contour_and_drive_only: LooseBaseline {
            feed: feed_cd,
            cycle_time_s: s_cd.cycle_time_s,
            max_axis_velocity: s_cd.max_axis_velocity,
        },
    };
    let report = Runs {
        loop_allocations,
        nominal,
        mismatch,
        mismatch_parts,
        baseline_constant_feed,
    };
    let traces = RunTraces {
        nominal: t_nom,
        mismatch: t_mis,
        baseline: t_base,
        shift,
    };
    Ok((report, traces))
}

/// Which of the two makes the mismatch run's figures: the model error
/// alone (no noise) and the noise alone (the model's plant).
fn mismatch_apart(cx: &Context<'_>) -> Result<(Summary, Summary), ExperimentError> {
    let model = &cx.setup.model;
    let noise = model.sim.position_noise;
    let run = |name: &str, plant: PlantDescription| {
        let b = bar(cx.expect, name);
        let r = cx.run(cx.setup.mpc(), &plant, &b);
        b.finish_and_clear();
        r.map(|(_, s, _, _)| s)
    };
    let model_error = run(
        "model error only",
        mismatched(model, 1.1, 1.1, 0.0, cx.seed),
    )?;
    let noise = run("noise only", mismatched(model, 1.0, 1.0, noise, cx.seed))?;
    Ok((model_error, noise))
}

/// Figures 4.11-4.12: the nominal run at the two `f_max` of the
/// dissertation; with each run's trace.
pub fn fmax_sweep(cx: &Context<'_>) -> Result<(Vec<FmaxRun>, FmaxTraces), ExperimentError> {
    let mut report = Vec::new();
    let mut traces = Vec::new();
    for f in [0.85e-6, 0.425e-6] {
        let mut cfg = cx.setup.mpc().clone();
        cfg.f_max = f;
        let b = bar(cx.expect * 2, &format!("f_max {:.3} um/s", f * 1e6));
        let (t, summary, _, _) = cx.run(&cfg, &cx.nominal, &b)?;
        b.finish();
        report.push(FmaxRun { f_max: f, summary });
        traces.push((f, t));
    }
    Ok((report, traces))
}

/// Figure 4.13: cycle time and contour error over the horizon, repeated
/// on the mismatch + noise plant with different noise seeds.
pub fn horizon_sweep(cx: &Context<'_>) -> Result<Vec<HorizonPoint>, ExperimentError> {
    let (horizons, repeats): (Vec<f64>, u64) = if cx.quick {
        (vec![0.02, 0.05], 2)
    } else {
        (vec![0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1], 10)
    };
    let b = bar(cx.expect * horizons.len() as u64 * repeats, "horizon sweep");
    let sweep = horizons
        .iter()
        .map(|&h| horizon_point(cx, h, repeats, &b))
        .collect();
    b.finish();
    sweep
}

/// `repeats` runs at horizon `horizon_s`.
fn horizon_point(
    cx: &Context<'_>,
    horizon_s: f64,
    repeats: u64,
    b: &ProgressBar,
) -> Result<HorizonPoint, ExperimentError> {
    let model = &cx.setup.model;
    // Keep the preset's number of down-sampled intervals: longer horizons
    // get coarser nodes, as in section 4.8 ("because of the down-sampling
    // effect, contour error exceeds the assigned boundary" for long
    // horizons).
    let mut cfg = cx.setup.mpc().clone();
    cfg.downsample = sweep_alpha(cx.setup.mpc(), horizon_s, cx.setup.dt());
    cfg.horizon_s = horizon_s;
    let tightening = cx.setup.tightening(&cfg)?;
    let mut point = HorizonPoint {
        horizon_s,
        downsample: cfg.downsample,
        cycle_time_s: Vec::new(),
        max_contour_error: Vec::new(),
        violations: Violations::default(),
        plant: "mismatch + noise",
        tightening,
    };
    for rep in 0..repeats {
        let noise = model.sim.position_noise;
        let plant = mismatched(model, 1.1, 1.1, noise, cx.seed + 1000 + rep);
        let (_, s, _, _) = cx.run(&cfg, &plant, b)?;
        point.cycle_time_s.push(s.cycle_time_s.unwrap_or(f64::NAN));
        point.max_contour_error.push(s.max_contour_error);
        point.violations += s.violations;
    }
    Ok(point)
}

/// Down-sampling ratio for a horizon of `horizon_s` keeping the number of
/// down-sampled intervals of `mpc` (`ceil(n / alpha)`).
pub fn sweep_alpha(mpc: &ContourMpcConfig, horizon_s: f64, dt: f64) -> usize {
    let steps = |h: f64| ((h / dt).round() as usize).max(1);
    let n0 = steps(mpc.horizon_s);
    let alpha0 = mpc.downsample.clamp(1, n0);
    let intervals = n0.div_ceil(alpha0);
    steps(horizon_s).div_ceil(intervals).max(1)
}

/// The QPs Table 4.1 times, recorded from closed-loop runs on the
/// nominal plant.
struct Recorded {
    /// Every QP of the first seconds of the preset (down-sampled).
    down: Vec<DynProblem>,
    /// How the down-sampled QPs' rows move from tick to tick (`None`: the
    /// points are too far apart to shift).
    down_horizon: Option<Horizon>,
    /// The full-horizon QPs around the first corner.
    full: Vec<DynProblem>,
    /// How their rows move from tick to tick.
    full_horizon: Option<Horizon>,
    /// The full-horizon run, for the on-line row.
    full_trace: Trace,
    /// Its summary.
    full_summary: Summary,
}

/// Record the down-sampled QPs and run the full 50-step horizon in the
/// loop, recording its QPs around the first corner.
fn record(cx: &Context<'_>) -> Result<Recorded, ExperimentError> {
    let setup = cx.setup;
    let w5 = if cx.quick { (300, 700) } else { (100, 2100) };
    let b = bar(cx.expect, "record QPs (alpha 5)");
    let max_s = w5.1 as f64 * setup.dt();
    let (_, down, down_horizon) = run_recorded(setup, setup.mpc(), &cx.nominal, w5, max_s, &b)?;
    b.finish();
    let mut full = setup.mpc().clone();
    full.downsample = 1;
    full.dense_samples = 0;
    // The down-sampled tick's iteration cap is too tight for the full
    // horizon (lockstep: no deadline).
    full.solver.max_iterations = full.solver.max_iterations.max(30);
    let w1 = if cx.quick { (470, 478) } else { (460, 500) };
    let max_s = if cx.quick {
        0.5
    } else {
        8.0 * setup.spline.length() / full.velocity_bound + 2.0
    };
    let b = bar((max_s / setup.dt()) as u64, "full horizon (alpha 1)");
    let (mut full_trace, full_qps, full_horizon) =
        run_recorded(setup, &full, &cx.nominal, w1, max_s, &b)?;
    b.finish();
    let shift = sim::start_shift(&cx.nominal, &setup.spline);
    let full_summary = cx.finish(&mut full_trace, shift, &full);
    Ok(Recorded {
        down,
        down_horizon,
        full: full_qps,
        full_horizon,
        full_trace,
        full_summary,
    })
}

/// Table 4.1 rebuilt (see [`table41`]): the solver variants on the
/// recorded QPs, then the full horizon on line.
pub fn table41(cx: &Context<'_>) -> Result<Vec<Table41Row>, ExperimentError> {
    let rec = record(cx)?;
    let mut offline = offline_rows(cx, &rec).into_iter().map(Table41Row::Offline);
    // The dissertation's rows and the on-line row first, so that their
    // places in the JSON stay; then the rows the dissertation has not.
    let mut rows: Vec<Table41Row> = offline.by_ref().take(DISSERTATION_ROWS).collect();
    rows.push(Table41Row::Online(online_row(cx, &rec)));
    rows.extend(offline);
    Ok(rows)
}

/// Rows of [`offline_rows`] that are Table 4.1's own.
const DISSERTATION_ROWS: usize = 4;

/// Table 4.1's rows in the dissertation's order: each adds one technique.
fn offline_rows(cx: &Context<'_>, rec: &Recorded) -> Vec<OfflineRow> {
    let (p1, p5) = (&rec.full, &rec.down);
    let (k_cold, k_warm) = if cx.quick { (1, 3) } else { (4, 12) };
    let st = cx.setup.mpc().solver.settings(Kkt::Reduced, false);
    let alpha5 = cx.setup.mpc().downsample;
    let time = table41::time_sequence;
    let ipm = Method::Ipm;
    let timings = [
        (
            "primal-dual, full KKT, cold (50-step horizon)",
            0.0088,
            time(
                &p1[..k_cold.min(p1.len())],
                st,
                Kkt::Full,
                Start::Cold,
                ipm,
                rec.full_horizon,
            ),
            1,
        ),
        (
            "+ warm start (residual regulation)",
            0.088,
            time(
                &p1[..k_warm.min(p1.len())],
                st,
                Kkt::Full,
                Start::Warm,
                ipm,
                rec.full_horizon,
            ),
            1,
        ),
        (
            "+ analytic (reduced) inversion",
            1.0,
            time(p1, st, Kkt::Reduced, Start::Warm, ipm, rec.full_horizon),
            1,
        ),
        (
            "+ down-sampling (5 points)",
            1000.0,
            time(p5, st, Kkt::Reduced, Start::Warm, ipm, rec.down_horizon),
            alpha5,
        ),
        // Not in the dissertation: the dual active set warm-started from
        // the last tick's working set, against the rows it would replace.
        (
            "dual active set (warm working set), 50-step horizon",
            1.0,
            time(
                p1,
                st,
                Kkt::Reduced,
                Start::Warm,
                Method::ActiveSet,
                rec.full_horizon,
            ),
            1,
        ),
        (
            "dual active set (warm working set), down-sampling (5 points)",
            1000.0,
            time(
                p5,
                st,
                Kkt::Reduced,
                Start::Warm,
                Method::ActiveSet,
                rec.down_horizon,
            ),
            alpha5,
        ),
        // The receding-horizon benchmark's cold rows: what the warm starts
        // above save, per backend, on the same sequences.
        (
            "interior point, reduced, cold, 50-step horizon",
            1.0,
            time(p1, st, Kkt::Reduced, Start::Cold, ipm, rec.full_horizon),
            1,
        ),
        (
            "interior point, reduced, cold, down-sampling (5 points)",
            1000.0,
            time(p5, st, Kkt::Reduced, Start::Cold, ipm, rec.down_horizon),
            alpha5,
        ),
        (
            "dual active set, cold, 50-step horizon",
            1.0,
            time(
                p1,
                st,
                Kkt::Reduced,
                Start::Cold,
                Method::ActiveSet,
                rec.full_horizon,
            ),
            1,
        ),
        (
            "dual active set, cold, down-sampling (5 points)",
            1000.0,
            time(
                p5,
                st,
                Kkt::Reduced,
                Start::Cold,
                Method::ActiveSet,
                rec.down_horizon,
            ),
            alpha5,
        ),
    ];
    timings
        .into_iter()
        .map(|(solver, diss, timing, alpha)| {
            let (variables, rows, _) = if alpha == 1 {
                p1[0].dims()
            } else {
                p5[0].dims()
            };
            OfflineRow {
                solver,
                hz: timing.hz,
                hz_cpu: timing.hz_cpu,
                dissertation_hz: diss,
                ratio: timing.hz / diss,
                ratio_cpu: timing.hz_cpu / diss,
                timing,
                variables,
                rows,
                alpha,
            }
        })
        .collect()
}

/// The full horizon with warm start and reduced inversion in the loop.
fn online_row(cx: &Context<'_>, rec: &Recorded) -> OnlineRow {
    let t1 = &rec.full_trace;
    let ns: Vec<f64> = t1
        .ticks
        .iter()
        .filter(|r| r.qp_status != 0)
        .map(|r| r.qp_ns as f64)
        .collect();
    let q = quantiles(ns);
    let step = quantiles(t1.ticks.iter().map(|r| r.step_ns as f64).collect());
    let (variables, rows, _) = rec.full[0].dims();
    let s1 = &rec.full_summary;
    OnlineRow {
        solver: "full 50-step horizon, warm start and reduced inversion, on line in the 1 kHz loop",
        hz: 1e9 / q.p50,
        solve_ns: q,
        step_ns: step,
        variables,
        rows,
        alpha: 1,
        fallbacks: s1.qp.failures,
        cycle_time_s: s1.cycle_time_s,
        fits_in_tick: step.p999 < cx.setup.period_ns as f64,
        iterations_median: s1.qp.iterations_median,
        ticks: t1.ticks.len(),
    }
}
