//! `tools experiment contour`: the time-optimal contour MPC of chapter 4 on
//! the MAPS preset, in lockstep with the real sim-plant code.
//!
//! Runs (deterministic by `--seed`):
//! * nominal: the plant is the controller's model, no measurement noise;
//! * mismatch: the plant's drive gain +10 % and its resonances +10 % in
//!   frequency, with the preset's interferometer noise (figures 4.9-4.10);
//! * `f_max` = 0.85 and 0.425 um/s (figures 4.11-4.12);
//! * horizon sweep, 10 repeats per length (noise seeds differ; figure 4.13);
//! * the constant-feed baseline: the largest constant feed that keeps the
//!   limits, by bisection on the same plant;
//! * Table 4.1 rebuilt: solves per second of the nominal run's QPs by solver
//!   variant.
//!
//! Writes a JSON summary (`--json`) with stable keys and PNG/SVG plots
//! (`--plots`) like figures 4.7-4.13.
//!
//! # Scaling
//!
//! Table 4.2's limits are kept as they are (10 nm, 0.5 um/s, 0.2 V), and so
//! are the `f_max` values of figures 4.9-4.12. What is scaled is the
//! contour: the dissertation gives no size for its diamond; here its half
//! diagonal is 0.5 um (sides of 0.71 um, 2.7 um around), so at the velocity
//! limit a cycle takes about 4 s. The diamond's sides run at 45 degrees, so
//! both axes share the feed: the axis-velocity limit allows a feed of
//! `sqrt(2) x 0.5 = 0.71 um/s` on the sides but only 0.5 um/s where the
//! rounded corners turn through an axis direction.

pub mod reference;
pub mod sim;
pub mod table41;
pub mod telemetry;

use std::path::{Path, PathBuf};

use controller::config::ControllerConfig;
use controller::contour::{Point, Spline};
use controller::factory::{self, BuildContext};
use controller::mpc::contour::Tightening;
use controller::mpc::contour_governor::{ContourMpc, ContourMpcConfig};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use shared_msgs::plant::PlantDescription;

use crate::plot::{Figure, save_grid};
use sim::{ConstantFeed, Evaluation, LoopParts, Trace, evaluate};

/// Which QP solver the runs use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SolverChoice {
    /// The daemon's: the fixed-size interior-point solver, warm-started.
    Qp,
    /// Clarabel, the offline reference (allocates; not real-time).
    Clarabel,
}

/// `tools experiment contour` options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// CSV of contour knots (`x, y` per line, plant length unit; closed if
    /// the last knot repeats the first). Default: the diamond preset.
    #[arg(long)]
    pub contour: Option<PathBuf>,
    /// Controller configuration with `[governor.contour-mpc]` and
    /// `[[feedback.axis]]`.
    #[arg(long, default_value = "config/controller-maps.toml")]
    pub config: PathBuf,
    /// Plant description.
    #[arg(long, default_value = "config/maps.toml")]
    pub plant: PathBuf,
    /// Write the JSON summary here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the plots (PNG and SVG) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Seed of the plant's noise streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Short form: two horizons, two repeats, fewer bisection steps.
    #[arg(long)]
    pub quick: bool,
    /// QP solver of the closed-loop runs.
    #[arg(long, value_enum, default_value_t = SolverChoice::Qp)]
    pub solver: SolverChoice,
    /// Run only these parts (default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub only: Vec<Part>,
    /// Instead of running: summarise this `tools launch --record` CSV of a
    /// contour-MPC run (cycle time, fallbacks, QP and tick compute against
    /// 20 % of the configuration's period); with `--json`, write it there.
    #[arg(long)]
    pub telemetry: Option<PathBuf>,
}

/// The parts of the experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// Nominal and mismatch runs, with the baseline.
    Runs,
    /// The `f_max` sweep.
    Fmax,
    /// The horizon sweep.
    Horizon,
    /// Table 4.1.
    Table41,
}

/// An experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A file could not be read or parsed.
    #[error("{path}: {reason}")]
    Input {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The configuration is not usable.
    #[error(transparent)]
    Config(#[from] controller::mpc::contour_governor::ContourMpcError),
    /// The controller configuration is not usable.
    #[error("{path}: {source}")]
    Controller {
        /// The file.
        path: String,
        /// What is wrong.
        source: controller::config::ConfigError,
    },
    /// The contour file is not usable.
    #[error(transparent)]
    Contour(#[from] controller::contour::ContourError),
    /// A plot could not be written.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// The JSON could not be written.
    #[error("cannot write {path}: {reason}")]
    Output {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
}

fn input_err(path: &Path, reason: impl ToString) -> ExperimentError {
    ExperimentError::Input {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

/// Everything a run is built from.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The controller's plant model (the preset).
    pub model: PlantDescription,
    /// The controller configuration (governor forced to `contour-mpc`).
    pub config: ControllerConfig,
    /// Where it came from (for errors).
    pub config_path: PathBuf,
    /// The contour.
    pub spline: Spline,
    /// Control period, ns.
    pub period_ns: u64,
}

impl Setup {
    /// Read the plant, the controller configuration and the contour.
    pub fn load(args: &Args) -> Result<Self, ExperimentError> {
        let model =
            PlantDescription::from_file(&args.plant).map_err(|e| input_err(&args.plant, e))?;
        let mut config =
            ControllerConfig::from_file(&args.config).map_err(|e| input_err(&args.config, e))?;
        config.governor.kind = "contour-mpc".into();
        if let Some(c) = &args.contour {
            config.governor.contour_mpc.contour_file = c.clone();
        }
        let spline = config.governor.contour_mpc.spline()?;
        Ok(Self {
            period_ns: config.loop_.period_ns(),
            model,
            config,
            config_path: args.config.clone(),
            spline,
        })
    }

    fn dt(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// The contour MPC settings.
    pub fn mpc(&self) -> &ContourMpcConfig {
        &self.config.governor.contour_mpc
    }

    /// Estimator, governor (built by `governor`) and PID of the daemon's
    /// factory for `config`.
    fn parts(
        &self,
        config: &ControllerConfig,
        governor: impl FnOnce(
            &BuildContext<'_>,
        )
            -> Result<Box<dyn controller::governor::Governor>, ExperimentError>,
    ) -> Result<LoopParts, ExperimentError> {
        let ctx = BuildContext {
            config,
            plant: &self.model,
            period_s: self.dt(),
            lockstep: true,
        };
        let err = |e| ExperimentError::Controller {
            path: self.config_path.display().to_string(),
            source: e,
        };
        Ok(LoopParts {
            estimator: factory::build_estimator(&ctx).map_err(err)?,
            governor: governor(&ctx)?,
            pid: factory::build_feedback(&ctx).map_err(err)?,
        })
    }

    /// The inter-sample tightening factors (eqs. 4.12-4.14) the planner of
    /// `mpc` uses on the controller's model.
    pub fn tightening(&self, mpc: &ContourMpcConfig) -> Result<Tightening, ExperimentError> {
        let ctx = BuildContext {
            config: &self.config,
            plant: &self.model,
            period_s: self.dt(),
            lockstep: true,
        };
        let (ac, bc, cc, dc) = factory::build_feedback(&ctx)
            .map_err(|e| ExperimentError::Controller {
                path: self.config_path.display().to_string(),
                source: e,
            })?
            .state_space();
        let planner = mpc.planner(&self.model, (&ac, &bc, &cc, &dc), self.dt())?;
        Ok(planner.qp().tightening_factors())
    }
}

/// The plant the controller does not know exactly: drive gain times
/// `gain`, every resonance (the stiffness block of a `[0 I; -K -C]` model)
/// at `freq` times its frequency, and `noise` of position noise.
///
/// # Panics
/// If the model is not of the second-order form.
pub fn mismatched(
    model: &PlantDescription,
    gain: f64,
    freq: f64,
    noise: f64,
    seed: u64,
) -> PlantDescription {
    let mut d = model.clone();
    let n = d.model.n();
    assert!(n % 2 == 0, "mismatch needs a [0 I; -K -C] model");
    let h = n / 2;
    for i in 0..h {
        for j in 0..h {
            d.model.a[(h + i, j)] *= freq * freq;
        }
    }
    d.model.b *= gain;
    d.sim.position_noise = noise;
    d.sim.seed = seed;
    d
}

/// The nominal plant: the model itself, without noise or jitter.
pub fn nominal_plant(model: &PlantDescription, seed: u64) -> PlantDescription {
    let mut d = model.clone();
    d.sim.position_noise = 0.0;
    d.sim.timestamp_jitter_ns = 0.0;
    d.sim.seed = seed;
    d
}

/// One contour-MPC run with `mpc` settings on `plant`: the trace, the
/// contour's translation, and the heap allocations counted in the ticks'
/// `compute` after the first ten (0 unless the binary installs
/// [`controller::alloc_count::CountingAllocator`]).
pub fn run_mpc(
    setup: &Setup,
    mpc: &ContourMpcConfig,
    plant: &PlantDescription,
    solver: SolverChoice,
    bar: &ProgressBar,
) -> Result<(Trace, Point, u64), ExperimentError> {
    let mut config = setup.config.clone();
    config.governor.contour_mpc = mpc.clone();
    let path = setup.config_path.display().to_string();
    let parts = setup.parts(&config, |ctx| match solver {
        SolverChoice::Qp => factory::build_governor(ctx).map_err(|e| ExperimentError::Controller {
            path: path.clone(),
            source: e,
        }),
        SolverChoice::Clarabel => {
            let (ac, bc, cc, dc) = factory::build_feedback(ctx)
                .map_err(|e| ExperimentError::Controller {
                    path: path.clone(),
                    source: e,
                })?
                .state_space();
            let planner = mpc.planner(ctx.plant, (&ac, &bc, &cc, &dc), ctx.period_s)?;
            let backend = reference::ClarabelBackend::new(&planner);
            Ok(Box::new(ContourMpc::new(
                planner,
                backend,
                mpc.solver.accept_tolerance,
            )))
        }
    })?;
    let max_s = 8.0 * setup.spline.length() / mpc.velocity_bound + 2.0;
    let mut tick = |_| bar.inc(1);
    let mut allocations = 0;
    let mut wrap = |k: u64, f: &mut dyn FnMut()| {
        if k >= 10 {
            allocations += controller::alloc_count::count_allocations(f).0;
        } else {
            f();
        }
    };
    let trace = sim::run_with(
        plant,
        parts,
        setup.period_ns,
        max_s,
        0.05,
        &mut tick,
        &mut wrap,
    );
    Ok((trace, sim::start_shift(plant, &setup.spline), allocations))
}

/// A contour-MPC run on the fixed-size solver (Dyn sizes) that records the
/// QPs of ticks `[from, to)`.
fn run_recorded(
    setup: &Setup,
    mpc: &ContourMpcConfig,
    plant: &PlantDescription,
    (from, to): (u64, u64),
    max_s: f64,
    bar: &ProgressBar,
) -> Result<(Trace, Vec<controller::qp::DynProblem>), ExperimentError> {
    let mut config = setup.config.clone();
    config.governor.contour_mpc = mpc.clone();
    let path = setup.config_path.display().to_string();
    let mut list = None;
    let parts = setup.parts(&config, |ctx| {
        let (ac, bc, cc, dc) = factory::build_feedback(ctx)
            .map_err(|e| ExperimentError::Controller {
                path: path.clone(),
                source: e,
            })?
            .state_space();
        let planner = mpc.planner(ctx.plant, (&ac, &bc, &cc, &dc), ctx.period_s)?;
        let settings = controller::qp::Settings {
            deadline_ns: None,
            ..mpc.solver.settings(controller::qp::Kkt::Reduced)
        };
        let (rec, l) =
            table41::Recorder::new(&planner, settings, mpc.solver.start.start(), from, to);
        list = Some(l);
        Ok(Box::new(ContourMpc::new(
            planner,
            rec,
            mpc.solver.accept_tolerance,
        )))
    })?;
    let mut tick = |_| bar.inc(1);
    let trace = sim::run(plant, parts, setup.period_ns, max_s, 0.05, &mut tick);
    let problems = list
        .map(|l| std::mem::take(&mut *l.lock().expect("not poisoned")))
        .unwrap_or_default();
    Ok((trace, problems))
}

/// Figures of one run, with the JSON keys of the issue.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Cycle time, s (null if the contour was not finished).
    pub cycle_time_s: Option<f64>,
    /// Largest exact contour error of the true position, length unit.
    pub max_contour_error: f64,
    /// The bound.
    pub contour_bound: f64,
    /// Largest axis velocity over a tick (eq. 4.7's `D_p y`).
    pub max_axis_velocity: f64,
    /// Largest instantaneous axis velocity.
    pub max_axis_velocity_instantaneous: f64,
    /// The bound.
    pub velocity_bound: f64,
    /// Largest drive.
    pub max_drive: f64,
    /// The bound.
    pub drive_bound: f64,
    /// Ticks over each bound.
    pub violations: Violations,
    /// QP figures.
    pub qp: QpSummary,
    /// Governor step time (build + solve + bookkeeping) quantiles, ns.
    pub step_ns: Quantiles,
    /// Largest and mean path speed of the true position, length unit / s.
    pub feed_max: f64,
    /// Mean path speed over the cycle.
    pub feed_mean: f64,
}

/// Ticks over each bound.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Violations {
    /// Exact contour error above the bound.
    pub contour: usize,
    /// Axis velocity (over a tick) above the bound.
    pub velocity: usize,
    /// Drive clamped (the feedback asked for more than the bound).
    pub drive: usize,
}

/// QP figures of a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct QpSummary {
    /// Median iterations.
    pub iterations_median: f64,
    /// Most iterations.
    pub iterations_max: u32,
    /// Median solve time, ns.
    pub solve_ns_median: f64,
    /// Longest solve, ns.
    pub solve_ns_max: u64,
    /// Ticks that followed the fallback plan.
    pub failures: usize,
    /// Solves per solver status (`solved`, `max_iterations`, `deadline`, ...).
    pub status: std::collections::BTreeMap<String, usize>,
}

/// Quantiles of a time series, ns.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Quantiles {
    /// Median.
    pub p50: f64,
    /// 99 %.
    pub p99: f64,
    /// 99.9 %.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn quantiles(mut v: Vec<f64>) -> Quantiles {
    v.sort_by(f64::total_cmp);
    Quantiles {
        p50: quantile(&v, 0.5),
        p99: quantile(&v, 0.99),
        p999: quantile(&v, 0.999),
        max: v.last().copied().unwrap_or(f64::NAN),
    }
}

/// Summarise a run (ticks up to the cycle end, or all when unfinished).
pub fn summarise(trace: &Trace, mpc: &ContourMpcConfig, drive_bound: f64) -> Summary {
    let end = trace
        .cycle_time_s
        .map(|t| trace.ticks.iter().take_while(|r| r.t <= t).count())
        .unwrap_or(trace.ticks.len());
    let ticks = &trace.ticks[..end.max(1).min(trace.ticks.len())];
    // Strictly above the bound (the relative 1e-9 only absorbs round-off).
    let tol = 1.0 + 1e-9;
    let mut v = Violations::default();
    let (mut emax, mut vmax, mut vimax, mut umax, mut fmax, mut fsum) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0);
    for r in ticks {
        emax = emax.max(r.contour_error.abs());
        let va = r.vel_avg[0].abs().max(r.vel_avg[1].abs());
        vmax = vmax.max(va);
        vimax = vimax.max(r.vel[0].abs().max(r.vel[1].abs()));
        let u = r.drive.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        umax = umax.max(u);
        let f = (r.vel[0] * r.vel[0] + r.vel[1] * r.vel[1]).sqrt();
        fmax = fmax.max(f);
        fsum += f;
        v.contour += (r.contour_error.abs() > mpc.contour_bound * tol) as usize;
        v.velocity += (va > mpc.velocity_bound * tol) as usize;
        v.drive += r.saturated as usize;
    }
    let solved: Vec<&sim::TickRecord> = ticks.iter().filter(|r| r.qp_status != 0).collect();
    let mut it: Vec<f64> = solved.iter().map(|r| r.qp_iterations as f64).collect();
    it.sort_by(f64::total_cmp);
    let mut ns: Vec<f64> = solved.iter().map(|r| r.qp_ns as f64).collect();
    ns.sort_by(f64::total_cmp);
    Summary {
        cycle_time_s: trace.cycle_time_s,
        max_contour_error: emax,
        contour_bound: mpc.contour_bound,
        max_axis_velocity: vmax,
        max_axis_velocity_instantaneous: vimax,
        velocity_bound: mpc.velocity_bound,
        max_drive: umax,
        drive_bound,
        violations: v,
        qp: QpSummary {
            iterations_median: quantile(&it, 0.5),
            iterations_max: solved.iter().map(|r| r.qp_iterations).max().unwrap_or(0),
            solve_ns_median: quantile(&ns, 0.5),
            solve_ns_max: solved.iter().map(|r| r.qp_ns).max().unwrap_or(0),
            failures: ticks.iter().filter(|r| r.fallback).count(),
            status: {
                let mut m = std::collections::BTreeMap::new();
                for r in &solved {
                    let name = controller::qp::Status::from_code(r.qp_status)
                        .map_or("other", |s| s.name());
                    *m.entry(name.to_string()).or_insert(0) += 1;
                }
                m
            },
        },
        step_ns: quantiles(ticks.iter().map(|r| r.step_ns as f64).collect()),
        feed_max: fmax,
        feed_mean: fsum / ticks.len().max(1) as f64,
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template("{msg:28} [{bar:40}] {pos}/{len} ticks ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    b.set_message(what.to_string());
    b
}

/// One constant-feed run at `feed` on `plant`, evaluated.
pub fn constant_feed_run(
    setup: &Setup,
    plant: &PlantDescription,
    feed: f64,
    bar: &ProgressBar,
) -> (Trace, Summary) {
    let mpc = setup.mpc();
    let drive = plant
        .inputs
        .iter()
        .map(|i| i.limit)
        .fold(f64::INFINITY, f64::min);
    let shift = sim::start_shift(plant, &setup.spline);
    let parts = setup
        .parts(&setup.config, |_| {
            Ok(Box::new(ConstantFeed::new(&setup.spline, feed)))
        })
        .expect("the configuration was built once already");
    let max_s = setup.spline.length() / feed + 1.0;
    let mut tick = |_| bar.inc(1);
    let mut t = sim::run(plant, parts, setup.period_ns, max_s, 0.05, &mut tick);
    let eval = Evaluation {
        spline: &setup.spline,
        shift,
        contour_bound: mpc.contour_bound,
    };
    evaluate(&mut t, &eval);
    let s = summarise(&t, mpc, drive);
    (t, s)
}

/// The largest constant feed keeping the contour and drive bounds (and the
/// velocity bound when `keep_velocity`) on `plant`, by bisection with
/// `steps` halvings; returns it with its run and summary.
pub fn baseline(
    setup: &Setup,
    plant: &PlantDescription,
    keep_velocity: bool,
    steps: usize,
    bar: &ProgressBar,
) -> (f64, Trace, Summary) {
    let run_at = |feed: f64| {
        let (t, s) = constant_feed_run(setup, plant, feed, bar);
        let ok = s.violations.contour == 0
            && s.violations.drive == 0
            && (!keep_velocity || s.violations.velocity == 0)
            && s.cycle_time_s.is_some();
        (ok, t, s)
    };
    let mpc = setup.mpc();
    // Bracket: lo feasible, hi infeasible.
    let mut lo = mpc.velocity_bound * 0.05;
    let mut hi = mpc.velocity_bound * 2f64.sqrt();
    let mut best = run_at(lo);
    let top = run_at(hi);
    if top.0 {
        // Grow until infeasible (contour and drive only).
        let mut cur = top;
        lo = hi;
        loop {
            hi = lo * 2.0;
            let r = run_at(hi);
            if !r.0 || hi > 1e3 * mpc.velocity_bound {
                break;
            }
            lo = hi;
            cur = r;
        }
        best = cur;
    }
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        let r = run_at(mid);
        if r.0 {
            lo = mid;
            best = r;
        } else {
            hi = mid;
        }
    }
    (lo, best.1, best.2)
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

/// Run everything the issue asks for; print the headline figures.
pub fn run(args: &Args) -> Result<(), ExperimentError> {
    let setup = Setup::load(args)?;
    if let Some(path) = &args.telemetry {
        let r = telemetry::summarise(path, setup.period_ns)?;
        telemetry::print(&r);
        if let Some(out) = &args.json {
            write_json(out, &serde_json::to_value(&r).expect("serialisable"))?;
        }
        return Ok(());
    }
    // Check the configuration builds before the long runs.
    setup.parts(&setup.config, |ctx| {
        factory::build_governor(ctx).map_err(|e| ExperimentError::Controller {
            path: setup.config_path.display().to_string(),
            source: e,
        })
    })?;
    let drive = setup
        .model
        .inputs
        .iter()
        .map(|i| i.limit)
        .fold(f64::INFINITY, f64::min);
    let nominal = nominal_plant(&setup.model, args.seed);
    let noisy = mismatched(
        &setup.model,
        1.1,
        1.1,
        setup.model.sim.position_noise,
        args.seed,
    );
    let expect = (setup.spline.length() / setup.mpc().velocity_bound / setup.dt()) as u64;
    let mut out = serde_json::Map::new();

    let want = |p: Part| args.only.is_empty() || args.only.contains(&p);
    let eval0 = Evaluation {
        spline: &setup.spline,
        shift: sim::start_shift(&nominal, &setup.spline),
        contour_bound: setup.mpc().contour_bound,
    };
    let finish = |t: &mut Trace, sh: Point, cfg: &ContourMpcConfig| {
        evaluate(
            t,
            &Evaluation {
                shift: sh,
                ..eval0.clone()
            },
        );
        summarise(t, cfg, drive)
    };
    let mut runs = None;
    if want(Part::Runs) {
        let b = bar(expect, "nominal");
        let (mut t_nom, shift, allocs) = run_mpc(&setup, setup.mpc(), &nominal, args.solver, &b)?;
        b.finish();
        let s_nom = finish(&mut t_nom, shift, setup.mpc());
        out.insert("loop_allocations".into(), json!(allocs));
        for (k, v) in serde_json::to_value(&s_nom)
            .expect("serialisable")
            .as_object()
            .expect("object")
        {
            out.insert(k.clone(), v.clone());
        }
        let b = bar(expect, "mismatch + noise");
        let (mut t_mis, shift_m, _) = run_mpc(&setup, setup.mpc(), &noisy, args.solver, &b)?;
        b.finish();
        let s_mis = finish(&mut t_mis, shift_m, setup.mpc());
        out.insert(
            "mismatch".into(),
            serde_json::to_value(&s_mis).expect("serialisable"),
        );
        // Which of the two makes the mismatch run's figures: the model
        // error alone (no noise) and the noise alone (the model's plant).
        if !args.quick {
            let mut parts = serde_json::Map::new();
            let noise = setup.model.sim.position_noise;
            for (name, plant) in [
                (
                    "model error only",
                    mismatched(&setup.model, 1.1, 1.1, 0.0, args.seed),
                ),
                (
                    "noise only",
                    mismatched(&setup.model, 1.0, 1.0, noise, args.seed),
                ),
            ] {
                let b = bar(expect, name);
                let (mut t, sh, _) = run_mpc(&setup, setup.mpc(), &plant, args.solver, &b)?;
                b.finish_and_clear();
                let s = finish(&mut t, sh, setup.mpc());
                print_run(name, &s);
                parts.insert(
                    name.replace(' ', "_"),
                    serde_json::to_value(&s).expect("serialisable"),
                );
            }
            out.insert("mismatch_parts".into(), Value::Object(parts));
        }
        let steps = if args.quick { 6 } else { 12 };
        let b = bar(u64::MAX / 2, "constant-feed baseline");
        let (feed, t_base, s_base) = baseline(&setup, &nominal, true, steps, &b);
        let (feed_cd, _, s_cd) = baseline(&setup, &nominal, false, steps, &b);
        b.finish_and_clear();
        if let Some(Value::Object(parts)) = out.get_mut("mismatch_parts") {
            // The baseline's feed on the mismatch + noise plant: what the
            // noise does without the MPC.
            let b = bar(expect, "constant feed, mismatch + noise");
            let (_, s) = constant_feed_run(&setup, &noisy, feed, &b);
            b.finish_and_clear();
            print_run("constant feed, mismatch + noise", &s);
            parts.insert(
                "constant_feed_mismatch_noise".into(),
                serde_json::to_value(&s).expect("serialisable"),
            );
        }
        out.insert(
            "baseline_constant_feed".into(),
            json!({
                "feed": feed,
                "cycle_time_s": s_base.cycle_time_s,
                "summary": s_base,
                "limits": "contour error, drive and axis velocity",
                "contour_and_drive_only": {"feed": feed_cd, "cycle_time_s": s_cd.cycle_time_s,
                    "max_axis_velocity": s_cd.max_axis_velocity},
            }),
        );
        print_headline(&s_nom, &s_mis, feed, &s_base, feed_cd, &s_cd);
        runs = Some((t_nom, t_mis, t_base, shift));
    }

    let mut fmax_runs = Vec::new();
    if want(Part::Fmax) {
        let mut fmax_json = Vec::new();
        for f in [0.85e-6, 0.425e-6] {
            let mut cfg = setup.mpc().clone();
            cfg.f_max = f;
            let b = bar(expect * 2, &format!("f_max {:.3} um/s", f * 1e6));
            let (mut t, sh, _) = run_mpc(&setup, &cfg, &nominal, args.solver, &b)?;
            b.finish();
            let s = finish(&mut t, sh, &cfg);
            println!(
                "f_max {:.3} um/s: cycle {}, max contour error {:.2} nm, max axis velocity {:.3} um/s, violations c/v/u {}/{}/{}",
                f * 1e6,
                fmt_opt(s.cycle_time_s),
                s.max_contour_error * 1e9,
                s.max_axis_velocity * 1e6,
                s.violations.contour,
                s.violations.velocity,
                s.violations.drive
            );
            fmax_json.push(json!({"f_max": f, "summary": s}));
            fmax_runs.push((f, t));
        }
        out.insert("fmax_sweep".into(), Value::Array(fmax_json));
    }

    let mut sweep = Vec::new();
    if want(Part::Horizon) {
        let (horizons, repeats): (Vec<f64>, u64) = if args.quick {
            (vec![0.02, 0.05], 2)
        } else {
            (vec![0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1], 10)
        };
        let b = bar(expect * horizons.len() as u64 * repeats, "horizon sweep");
        for &hz in &horizons {
            let mut cycles = Vec::new();
            let mut errors = Vec::new();
            let mut viol = 0;
            // Keep the preset's number of down-sampled intervals (4 over
            // 50 steps at alpha 13): longer horizons get coarser nodes, as
            // in section 4.8 ("because of the down-sampling effect, contour
            // error exceeds the assigned boundary" for long horizons).
            let alpha = sweep_alpha(setup.mpc(), hz, setup.dt());
            let tight = {
                let mut cfg = setup.mpc().clone();
                cfg.horizon_s = hz;
                cfg.downsample = alpha;
                setup.tightening(&cfg)?
            };
            for rep in 0..repeats {
                let mut cfg = setup.mpc().clone();
                cfg.horizon_s = hz;
                cfg.downsample = alpha;
                let plant = mismatched(
                    &setup.model,
                    1.1,
                    1.1,
                    setup.model.sim.position_noise,
                    args.seed + 1000 + rep,
                );
                let (mut t, sh, _) = run_mpc(&setup, &cfg, &plant, args.solver, &b)?;
                let s = finish(&mut t, sh, &cfg);
                cycles.push(s.cycle_time_s.unwrap_or(f64::NAN));
                errors.push(s.max_contour_error);
                viol += s.violations.contour + s.violations.velocity + s.violations.drive;
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            println!(
                "horizon {hz:.3} s (alpha {alpha}, tightening c/v/u {:.2}/{:.2}/{:.2}): cycle mean {:.3} s, max contour error mean {:.2} nm, violating ticks {viol} over {repeats} runs",
                tight.contour,
                tight.velocity,
                tight.drive,
                mean(&cycles),
                mean(&errors) * 1e9
            );
            sweep.push(json!({
                "horizon_s": hz,
                "downsample": alpha,
                "cycle_time_s": cycles,
                "max_contour_error": errors,
                "violations": viol,
            }));
        }
        b.finish();
        out.insert("horizon_sweep".into(), Value::Array(sweep.clone()));
    }

    if want(Part::Table41) {
        let rows = table41_rows(&setup, &nominal, args.quick)?;
        out.insert("table41".into(), Value::Array(rows));
    }

    if let Some(dir) = &args.plots {
        plots(dir, &setup, runs.as_ref(), &fmax_runs, &sweep)?;
    }
    if let Some(path) = &args.json {
        write_json(path, &Value::Object(out))?;
    }
    Ok(())
}

fn write_json(path: &Path, v: &Value) -> Result<(), ExperimentError> {
    let text = serde_json::to_string_pretty(v).expect("serialisable");
    std::fs::write(path, text).map_err(|e| ExperimentError::Output {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    println!("wrote {}", path.display());
    Ok(())
}

/// Table 4.1 rebuilt (see [`table41`]).
fn table41_rows(
    setup: &Setup,
    nominal: &PlantDescription,
    quick: bool,
) -> Result<Vec<Value>, ExperimentError> {
    use controller::qp::{Kkt, Start};
    let expect = (setup.spline.length() / setup.mpc().velocity_bound / setup.dt()) as u64;
    // Down-sampled (the preset, 5 points): every QP of the first seconds.
    let w5 = if quick { (300, 700) } else { (100, 2100) };
    let b = bar(expect, "record QPs (alpha 5)");
    let (_, p5) = run_recorded(
        setup,
        setup.mpc(),
        nominal,
        w5,
        w5.1 as f64 * setup.dt(),
        &b,
    )?;
    b.finish();
    // Full 50-step horizon: a closed-loop run (its on-line figures are the
    // last row) recording the QPs around the first corner.
    let mut full = setup.mpc().clone();
    full.downsample = 1;
    full.dense_samples = 0;
    let w1 = if quick { (470, 478) } else { (460, 500) };
    let max_s = if quick {
        0.5
    } else {
        8.0 * setup.spline.length() / full.velocity_bound + 2.0
    };
    let b = bar((max_s / setup.dt()) as u64, "full horizon (alpha 1)");
    let (mut t1, p1) = run_recorded(setup, &full, nominal, w1, max_s, &b)?;
    b.finish();
    let shift = sim::start_shift(nominal, &setup.spline);
    evaluate(
        &mut t1,
        &Evaluation {
            spline: &setup.spline,
            shift,
            contour_bound: full.contour_bound,
        },
    );
    let drive = setup
        .model
        .inputs
        .iter()
        .map(|i| i.limit)
        .fold(f64::INFINITY, f64::min);
    let s1 = summarise(&t1, &full, drive);
    let (k_cold, k_warm) = if quick { (1, 3) } else { (4, 12) };
    let st = setup.mpc().solver.settings(Kkt::Reduced);
    let timings = [
        (
            "primal-dual, full KKT, cold (50-step horizon)",
            0.0088,
            table41::time_sequence(&p1[..k_cold.min(p1.len())], st, Kkt::Full, Start::Cold),
            1,
        ),
        (
            "+ warm start (residual regulation)",
            0.088,
            table41::time_sequence(&p1[..k_warm.min(p1.len())], st, Kkt::Full, Start::Warm),
            1,
        ),
        (
            "+ analytic (reduced) inversion",
            1.0,
            table41::time_sequence(&p1, st, Kkt::Reduced, Start::Warm),
            1,
        ),
        (
            "+ down-sampling (5 points)",
            1000.0,
            table41::time_sequence(&p5, st, Kkt::Reduced, Start::Warm),
            setup.mpc().downsample,
        ),
    ];
    let (n1, m1, _) = p1[0].dims();
    let (n5, m5, _) = p5[0].dims();
    let mut rows = Vec::new();
    println!(
        "Table 4.1 (solves per second on this machine; dissertation: LabVIEW RT, 2.4 GHz dual core)"
    );
    println!(
        "{:52} {:>12} {:>12} {:>8} {:>10} {:>9}",
        "solver", "hz", "dissertation", "ratio", "iterations", "problems"
    );
    for (name, diss, t, alpha) in &timings {
        let (n, m) = if *alpha == 1 { (n1, m1) } else { (n5, m5) };
        println!(
            "{name:52} {:>12.4} {:>12} {:>8.1} {:>10} {:>9}",
            t.hz,
            diss,
            t.hz / diss,
            t.iterations_median,
            t.problems
        );
        rows.push(json!({
            "solver": name, "hz": t.hz, "dissertation_hz": diss, "ratio": t.hz / diss,
            "timing": t, "variables": n, "rows": m, "alpha": alpha,
        }));
    }
    // On line: the full horizon in the 1 kHz loop.
    let ns: Vec<f64> = t1
        .ticks
        .iter()
        .filter(|r| r.qp_status != 0)
        .map(|r| r.qp_ns as f64)
        .collect();
    let q = quantiles(ns);
    let step = quantiles(t1.ticks.iter().map(|r| r.step_ns as f64).collect());
    println!(
        "{:52} {:>12.4} {:>12} {:>8} {:>10} {:>9}   (in the loop: solve p50 {:.0} us, p99.9 {:.0} us; tick compute p99.9 {:.0} us; fallbacks {}; cycle {})",
        "full 50-step horizon, ws + ai, in the 1 kHz loop",
        1e9 / q.p50,
        "-",
        "-",
        s1.qp.iterations_median,
        t1.ticks.len(),
        q.p50 * 1e-3,
        q.p999 * 1e-3,
        step.p999 * 1e-3,
        s1.qp.failures,
        fmt_opt(s1.cycle_time_s)
    );
    rows.push(json!({
        "solver": "full 50-step horizon, warm start and reduced inversion, on line in the 1 kHz loop",
        "hz": 1e9 / q.p50,
        "solve_ns": q, "step_ns": step, "variables": n1, "rows": m1, "alpha": 1,
        "fallbacks": s1.qp.failures, "cycle_time_s": s1.cycle_time_s,
        "fits_in_tick": step.p999 < setup.period_ns as f64,
    }));
    Ok(rows)
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("unfinished".into(), |t| format!("{t:.3} s"))
}

/// One line of a run's figures.
fn print_run(name: &str, s: &Summary) {
    println!(
        "{name:18} cycle {:>10}  max contour error {:6.2} nm (bound {:.0})  max axis velocity {:.3} um/s (bound {:.2})  max drive {:.4} V  violations c/v/u {}/{}/{}  QP iterations median {} max {}  solve median {:.1} us max {:.1} us  fallbacks {}",
        fmt_opt(s.cycle_time_s),
        s.max_contour_error * 1e9,
        s.contour_bound * 1e9,
        s.max_axis_velocity * 1e6,
        s.velocity_bound * 1e6,
        s.max_drive,
        s.violations.contour,
        s.violations.velocity,
        s.violations.drive,
        s.qp.iterations_median,
        s.qp.iterations_max,
        s.qp.solve_ns_median * 1e-3,
        s.qp.solve_ns_max as f64 * 1e-3,
        s.qp.failures,
    );
    println!("{:18} solver status {:?}", "", s.qp.status);
}

fn print_headline(
    nom: &Summary,
    mis: &Summary,
    feed: f64,
    base: &Summary,
    feed_cd: f64,
    cd: &Summary,
) {
    let line = print_run;
    line("nominal", nom);
    line("mismatch + noise", mis);
    line("constant feed", base);
    println!(
        "constant feed keeping contour, drive and velocity: {:.4} um/s, cycle {}; keeping contour and drive only: {:.4} um/s, cycle {} (axis velocity {:.3} um/s)",
        feed * 1e6,
        fmt_opt(base.cycle_time_s),
        feed_cd * 1e6,
        fmt_opt(cd.cycle_time_s),
        cd.max_axis_velocity * 1e6
    );
    if let (Some(a), Some(b)) = (nom.cycle_time_s, base.cycle_time_s) {
        println!(
            "contour MPC cycle {a:.3} s vs constant feed {b:.3} s: {:.1} % shorter",
            100.0 * (1.0 - a / b)
        );
    }
    println!(
        "governor step (build + solve) nominal: p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        nom.step_ns.p50 * 1e-3,
        nom.step_ns.p99 * 1e-3,
        nom.step_ns.p999 * 1e-3,
        nom.step_ns.max * 1e-3
    );
}

fn series(trace: &Trace, f: impl Fn(&sim::TickRecord) -> f64) -> (Vec<f64>, Vec<f64>) {
    (
        trace.ticks.iter().map(|r| r.t).collect(),
        trace.ticks.iter().map(f).collect(),
    )
}

#[allow(clippy::too_many_arguments)]
fn plots(
    dir: &Path,
    setup: &Setup,
    runs: Option<&(Trace, Trace, Trace, Point)>,
    fmax: &[(f64, Trace)],
    sweep: &[Value],
) -> Result<(), ExperimentError> {
    if let Some((nom, mis, base, shift)) = runs {
        plot_runs(dir, setup, nom, mis, base, *shift)?;
    }
    plot_sweeps(dir, setup, fmax, sweep, runs.map(|r| (&r.0, &r.2)))?;
    println!("wrote plots to {}", dir.display());
    Ok(())
}

fn plot_runs(
    dir: &Path,
    setup: &Setup,
    nom: &Trace,
    mis: &Trace,
    base: &Trace,
    shift: Point,
) -> Result<(), ExperimentError> {
    let nm = 1e9;
    let um = 1e6;
    let eps = setup.mpc().contour_bound;
    let vb = setup.mpc().velocity_bound;
    // Contour and its +-eps offsets, in um.
    let n = 4000;
    let mut cx = Vec::with_capacity(n);
    let mut cy = Vec::with_capacity(n);
    for i in 0..=n {
        let p = setup
            .spline
            .point(setup.spline.tau_end() * i as f64 / n as f64)
            + shift;
        cx.push(p.x * um);
        cy.push(p.y * um);
    }
    let xy = |t: &Trace, f: fn(&sim::TickRecord) -> [f64; 2]| -> (Vec<f64>, Vec<f64>) {
        (
            t.ticks.iter().map(|r| f(r)[0] * um).collect(),
            t.ticks.iter().map(|r| f(r)[1] * um).collect(),
        )
    };
    // Figure 4.7: trajectory profile r.
    let (rx, ry) = xy(nom, |r| r.reference);
    let (px, py) = xy(mis, |r| r.pos);
    Figure::new("Fig. 4.7: reference r for the diamond")
        .x_label("x [um]")
        .y_label("y [um]")
        .line("contour S", &cx, &cy)
        .line("reference r (nominal)", &rx, &ry)
        .line("position (mismatch + noise)", &px, &py)
        .save(dir, "fig4_7_trajectory")?;
    // Figure 4.8: zoom on a straight line and a corner with the +-eps band,
    // in the contour's frame: tangential distance vs contour error.
    let zoom = |tau_c: f64, title: &str| -> Figure {
        let c = setup.spline.point(tau_c) + shift;
        let (t, nrm, _) = setup.spline.frame(tau_c);
        let proj = |x: f64, y: f64| {
            let d = Point::new(x, y) - c;
            (d.dot(&t) * nm, d.dot(&nrm) * nm)
        };
        let mut sx = Vec::new();
        let mut sy = Vec::new();
        let mut up = Vec::new();
        let mut lo = Vec::new();
        let mut ux = Vec::new();
        let mut lx = Vec::new();
        for i in 0..=400 {
            let tau = tau_c - 0.2 + 0.4 * i as f64 / 400.0;
            let p = setup.spline.point(tau) + shift;
            let (_, nn, _) = setup.spline.frame(tau);
            let (a, b) = proj(p.x, p.y);
            sx.push(a);
            sy.push(b);
            let (a, b) = proj(p.x + nn.x * eps, p.y + nn.y * eps);
            ux.push(a);
            up.push(b);
            let (a, b) = proj(p.x - nn.x * eps, p.y - nn.y * eps);
            lx.push(a);
            lo.push(b);
        }
        let mut mx = Vec::new();
        let mut my = Vec::new();
        for r in &mis.ticks {
            let (a, b) = proj(r.pos[0], r.pos[1]);
            if a.abs() < 150.0 && b.abs() < 60.0 {
                mx.push(a);
                my.push(b);
            }
        }
        Figure::new(title)
            .x_label("along the contour [nm]")
            .y_label("across [nm]")
            .line("contour", &sx, &sy)
            .line("+10 nm", &ux, &up)
            .line("-10 nm", &lx, &lo)
            .points("measured (mismatch + noise)", &mx, &my)
    };
    save_grid(
        &[zoom(0.0, "straight line"), zoom(1.5, "corner")],
        2,
        dir,
        "fig4_8_zoom",
    )?;
    // Figure 4.9: contour error and axis velocity, nominal vs mismatch.
    let (t0, e0) = series(nom, |r| r.contour_error * nm);
    let (t1, e1) = series(mis, |r| r.contour_error * nm);
    let (_, vx0) = series(nom, |r| r.vel_avg[0] * um);
    let (_, vx1) = series(mis, |r| r.vel_avg[0] * um);
    let (_, vy0) = series(nom, |r| r.vel_avg[1] * um);
    let (_, vy1) = series(mis, |r| r.vel_avg[1] * um);
    save_grid(
        &[
            Figure::new("Fig. 4.9: contour error")
                .x_label("time [s]")
                .y_label("contour error [nm]")
                .line("nominal", &t0, &e0)
                .line("mismatch + noise", &t1, &e1)
                .limits_pm("bound", eps * nm),
            Figure::new("axis velocity x")
                .x_label("time [s]")
                .y_label("velocity [um/s]")
                .line("nominal", &t0, &vx0)
                .line("mismatch + noise", &t1, &vx1)
                .limits_pm("bound", vb * um),
            Figure::new("axis velocity y")
                .x_label("time [s]")
                .y_label("velocity [um/s]")
                .line("nominal", &t0, &vy0)
                .line("mismatch + noise", &t1, &vy1)
                .limits_pm("bound", vb * um),
        ],
        1,
        dir,
        "fig4_9_error_velocity",
    )?;
    // Figure 4.10: active constraints (within 2 % of a bound).
    let active = |t: &Trace, off: f64| {
        let ts: Vec<f64> = t.ticks.iter().map(|r| r.t).collect();
        let c: Vec<f64> = t
            .ticks
            .iter()
            .map(|r| (r.contour_error.abs() > 0.98 * eps) as u8 as f64 * 3.0 + off)
            .collect();
        let v: Vec<f64> = t
            .ticks
            .iter()
            .map(|r| {
                (r.vel_avg[0].abs().max(r.vel_avg[1].abs()) > 0.98 * vb) as u8 as f64 * 3.0
                    + off
                    + 0.5
            })
            .collect();
        (ts, c, v)
    };
    let (ta, ca, va) = active(nom, 0.0);
    let (tb, cb, vb2) = active(mis, 0.1);
    Figure::new("Fig. 4.10: active constraints (within 2 % of the bound)")
        .x_label("time [s]")
        .y_label("active (3) / inactive (0)")
        .step("contour, nominal", &ta, &ca)
        .step("velocity, nominal", &ta, &va)
        .step("contour, mismatch", &tb, &cb)
        .step("velocity, mismatch", &tb, &vb2)
        .save(dir, "fig4_10_active")?;
    let _ = base;
    Ok(())
}

fn plot_sweeps(
    dir: &Path,
    setup: &Setup,
    fmax: &[(f64, Trace)],
    sweep: &[Value],
    nom_base: Option<(&Trace, &Trace)>,
) -> Result<(), ExperimentError> {
    let nm = 1e9;
    let um = 1e6;
    let eps = setup.mpc().contour_bound;
    let vb = setup.mpc().velocity_bound;
    // Figures 4.11-4.12: f_max.
    let mut f11 = Vec::new();
    let mut f12 = Figure::new("Fig. 4.12: feed for two f_max")
        .x_label("time [s]")
        .y_label("feed [um/s]");
    for (f, t) in fmax {
        let (ts, e) = series(t, |r| r.contour_error * nm);
        let (_, vx) = series(t, |r| r.vel_avg[0].abs().max(r.vel_avg[1].abs()) * um);
        let (_, feed) = series(t, |r| {
            (r.vel[0] * r.vel[0] + r.vel[1] * r.vel[1]).sqrt() * um
        });
        f11.push(
            Figure::new(format!("Fig. 4.11: f_max = {:.3} um/s", f * um))
                .x_label("time [s]")
                .y_label("contour error [nm]")
                .line("contour error", &ts, &e)
                .limits_pm("bound", eps * nm),
        );
        f11.push(
            Figure::new(format!("largest axis velocity, f_max = {:.3} um/s", f * um))
                .x_label("time [s]")
                .y_label("velocity [um/s]")
                .line("max(|vx|, |vy|)", &ts, &vx)
                .limit("bound", vb * um),
        );
        f12 = f12.line(format!("f_max = {:.3} um/s", f * um), &ts, &feed);
    }
    if !fmax.is_empty() {
        save_grid(&f11, 2, dir, "fig4_11_fmax")?;
    }
    if let Some((nom, base)) = nom_base {
        let speed = |r: &sim::TickRecord| (r.vel[0] * r.vel[0] + r.vel[1] * r.vel[1]).sqrt() * um;
        let (tn, fnom) = series(nom, speed);
        let (tbs, fb) = series(base, speed);
        f12 = f12.line("no f_max (velocity bound)", &tn, &fnom).line(
            "constant-feed baseline",
            &tbs,
            &fb,
        );
    }
    if !fmax.is_empty() || nom_base.is_some() {
        f12.save(dir, "fig4_12_feed")?;
    }
    if sweep.is_empty() {
        return Ok(());
    }
    // Figure 4.13: horizon.
    let mut hs = Vec::new();
    let mut cyc = Vec::new();
    let mut err = Vec::new();
    for s in sweep {
        let h = s["horizon_s"].as_f64().unwrap_or(f64::NAN);
        for (c, e) in s["cycle_time_s"]
            .as_array()
            .into_iter()
            .flatten()
            .zip(s["max_contour_error"].as_array().into_iter().flatten())
        {
            hs.push(h);
            cyc.push(c.as_f64().unwrap_or(f64::NAN));
            err.push(e.as_f64().unwrap_or(f64::NAN) * nm);
        }
    }
    save_grid(
        &[
            Figure::new("Fig. 4.13: cycle time vs horizon")
                .x_label("horizon [s]")
                .y_label("cycle time [s]")
                .points("runs", &hs, &cyc),
            Figure::new("max contour error vs horizon")
                .x_label("horizon [s]")
                .y_label("max contour error [nm]")
                .points("runs", &hs, &err)
                .limit("bound", eps * nm),
        ],
        2,
        dir,
        "fig4_13_horizon",
    )?;
    Ok(())
}
