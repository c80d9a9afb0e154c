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

use std::path::{Path, PathBuf};

use controller::contour::{Point, Spline, file};
use controller::governor::Governor;
use controller::mpc::contour_governor::{ContourBackend, ContourMpc, ContourMpcConfig};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use shared_msgs::plant::PlantDescription;

use crate::plot::{Figure, save_grid};
use sim::{ConstantFeed, Evaluation, PidAxis, Trace, evaluate};

/// Which QP solver the runs use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SolverChoice {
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
    #[arg(long, value_enum, default_value_t = SolverChoice::Clarabel)]
    pub solver: SolverChoice,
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
    /// Contour MPC settings.
    pub mpc: ContourMpcConfig,
    /// The contour.
    pub spline: Spline,
    /// PID per axis.
    pub pid: Vec<PidAxis>,
    /// Control period, ns.
    pub period_ns: u64,
}

#[derive(serde::Deserialize, Default)]
#[serde(default)]
struct ConfigFile {
    #[serde(rename = "loop")]
    loop_: Option<toml::Value>,
    governor: Option<GovernorSection>,
    feedback: Option<FeedbackSection>,
}

#[derive(serde::Deserialize, Default)]
#[serde(default)]
struct GovernorSection {
    #[serde(rename = "contour-mpc")]
    contour_mpc: Option<ContourMpcConfig>,
}

#[derive(serde::Deserialize, Default)]
#[serde(default)]
struct FeedbackSection {
    axis: Vec<PidFile>,
}

#[derive(serde::Deserialize, Default)]
#[serde(default, rename_all = "kebab-case")]
struct PidFile {
    kp: f64,
    ki: f64,
    kd: f64,
    derivative_filter_s: f64,
}

impl Setup {
    /// Read the plant, the controller configuration and the contour.
    pub fn load(args: &Args) -> Result<Self, ExperimentError> {
        let model =
            PlantDescription::from_file(&args.plant).map_err(|e| input_err(&args.plant, e))?;
        let text = std::fs::read_to_string(&args.config).map_err(|e| input_err(&args.config, e))?;
        let cfg: ConfigFile = toml::from_str(&text).map_err(|e| input_err(&args.config, e))?;
        let rate = cfg
            .loop_
            .as_ref()
            .and_then(|l| l.get("rate-hz"))
            .and_then(|v| v.as_float())
            .unwrap_or(1000.0);
        let mpc = cfg.governor.and_then(|g| g.contour_mpc).unwrap_or_default();
        let axes = cfg.feedback.map(|f| f.axis).unwrap_or_default();
        if axes.len() != model.model.p() {
            return Err(input_err(
                &args.config,
                format!(
                    "{} [[feedback.axis]] tables; plant {:?} has {} outputs",
                    axes.len(),
                    model.name,
                    model.model.p()
                ),
            ));
        }
        if let Some(a) = axes.iter().position(|a| a.derivative_filter_s != 0.0) {
            return Err(input_err(
                &args.config,
                format!(
                    "feedback.axis[{a}].derivative-filter-s: the experiment's loop supports 0 only"
                ),
            ));
        }
        let pid = axes
            .iter()
            .map(|a| PidAxis {
                kp: a.kp,
                ki: a.ki,
                kd: a.kd,
            })
            .collect();
        let spline = match &args.contour {
            Some(p) => file::from_csv_file(p)?,
            None => mpc.spline()?,
        };
        Ok(Self {
            model,
            mpc,
            spline,
            pid,
            period_ns: (1e9 / rate).round() as u64,
        })
    }

    fn dt(&self) -> f64 {
        self.period_ns as f64 * 1e-9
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

fn nominal_plant(model: &PlantDescription, seed: u64) -> PlantDescription {
    let mut d = model.clone();
    d.sim.position_noise = 0.0;
    d.sim.timestamp_jitter_ns = 0.0;
    d.sim.seed = seed;
    d
}

/// One contour-MPC run with the configured solver.
fn run_mpc(
    setup: &Setup,
    mpc: &ContourMpcConfig,
    plant: &PlantDescription,
    solver: SolverChoice,
    bar: &ProgressBar,
) -> Result<(Trace, Point), ExperimentError> {
    let fb = sim::pid_state_space(&setup.pid, setup.dt());
    let planner = mpc.planner_for(
        &setup.spline,
        &setup.model,
        (&fb.0, &fb.1, &fb.2, &fb.3),
        setup.dt(),
    )?;
    let tol = mpc.solver.accept_tolerance;
    let mut gov: Box<dyn GovernorWithShift> = match solver {
        SolverChoice::Clarabel => {
            let backend = reference::ClarabelBackend::new(&planner);
            Box::new(ContourMpc::new(planner, backend, tol))
        }
    };
    let max_s = 8.0 * setup.spline.length() / mpc.velocity_bound + 2.0;
    let mut tick = || bar.inc(1);
    let trace = sim::run(
        plant,
        &setup.pid,
        gov.as_governor(),
        setup.period_ns,
        max_s,
        0.05,
        &mut tick,
    );
    Ok((trace, gov.shift()))
}

/// A contour MPC whatever its backend, with the translation it applied.
trait GovernorWithShift {
    fn as_governor(&mut self) -> &mut dyn Governor;
    fn shift(&self) -> Point;
}

impl<B: ContourBackend + 'static> GovernorWithShift for ContourMpc<B> {
    fn as_governor(&mut self) -> &mut dyn Governor {
        self
    }
    fn shift(&self) -> Point {
        self.planner().qp().shift()
    }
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
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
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

/// The largest constant feed keeping the contour, drive and velocity
/// bounds on `plant`, by bisection; returns it with its run.
fn baseline(
    setup: &Setup,
    plant: &PlantDescription,
    keep_velocity: bool,
    steps: usize,
    bar: &ProgressBar,
) -> (f64, Trace, Summary) {
    let mpc = &setup.mpc;
    let drive = plant
        .inputs
        .iter()
        .map(|i| i.limit)
        .fold(f64::INFINITY, f64::min);
    let run_at = |feed: f64| {
        let mut g = ConstantFeed::new(&setup.spline, feed);
        let max_s = setup.spline.length() / feed + 1.0;
        let mut tick = || bar.inc(1);
        let mut t = sim::run(
            plant,
            &setup.pid,
            &mut g,
            setup.period_ns,
            max_s,
            0.05,
            &mut tick,
        );
        let eval = Evaluation {
            spline: &setup.spline,
            shift: g.shift(),
            contour_bound: mpc.contour_bound,
        };
        evaluate(&mut t, &eval);
        let s = summarise(&t, mpc, drive);
        let ok = s.violations.contour == 0
            && s.violations.drive == 0
            && (!keep_velocity || s.violations.velocity == 0)
            && s.cycle_time_s.is_some();
        (ok, t, s)
    };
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

/// Run everything the issue asks for; print the headline figures.
pub fn run(args: &Args) -> Result<(), ExperimentError> {
    let setup = Setup::load(args)?;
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
    let expect = (setup.spline.length() / setup.mpc.velocity_bound / setup.dt()) as u64;
    let mut out = serde_json::Map::new();

    // Nominal.
    let b = bar(expect, "nominal");
    let (mut t_nom, shift) = run_mpc(&setup, &setup.mpc, &nominal, args.solver, &b)?;
    b.finish();
    let eval = Evaluation {
        spline: &setup.spline,
        shift,
        contour_bound: setup.mpc.contour_bound,
    };
    evaluate(&mut t_nom, &eval);
    let s_nom = summarise(&t_nom, &setup.mpc, drive);
    for (k, v) in serde_json::to_value(&s_nom)
        .expect("serialisable")
        .as_object()
        .expect("object")
    {
        out.insert(k.clone(), v.clone());
    }

    // Mismatch and noise.
    let b = bar(expect, "mismatch + noise");
    let (mut t_mis, shift_m) = run_mpc(&setup, &setup.mpc, &noisy, args.solver, &b)?;
    b.finish();
    evaluate(
        &mut t_mis,
        &Evaluation {
            shift: shift_m,
            ..eval.clone()
        },
    );
    let s_mis = summarise(&t_mis, &setup.mpc, drive);
    out.insert(
        "mismatch".into(),
        serde_json::to_value(&s_mis).expect("serialisable"),
    );

    // f_max sweep.
    let mut fmax_runs = Vec::new();
    let mut fmax_json = Vec::new();
    for f in [0.85e-6, 0.425e-6] {
        let mut cfg = setup.mpc.clone();
        cfg.f_max = f;
        let b = bar(expect * 2, &format!("f_max {:.3} um/s", f * 1e6));
        let (mut t, sh) = run_mpc(&setup, &cfg, &nominal, args.solver, &b)?;
        b.finish();
        evaluate(
            &mut t,
            &Evaluation {
                shift: sh,
                ..eval.clone()
            },
        );
        let s = summarise(&t, &cfg, drive);
        fmax_json.push(json!({"f_max": f, "summary": s}));
        fmax_runs.push((f, t));
    }
    out.insert("fmax_sweep".into(), Value::Array(fmax_json));

    // Horizon sweep.
    let (horizons, repeats): (Vec<f64>, u64) = if args.quick {
        (vec![0.02, 0.05], 2)
    } else {
        (vec![0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1], 10)
    };
    let mut sweep = Vec::new();
    let b = bar(expect * horizons.len() as u64 * repeats, "horizon sweep");
    for &hz in &horizons {
        let mut cycles = Vec::new();
        let mut errors = Vec::new();
        let mut viol = 0;
        for rep in 0..repeats {
            let mut cfg = setup.mpc.clone();
            cfg.horizon_s = hz;
            let plant = mismatched(
                &setup.model,
                1.1,
                1.1,
                setup.model.sim.position_noise,
                args.seed + 1000 + rep,
            );
            let (mut t, sh) = run_mpc(&setup, &cfg, &plant, args.solver, &b)?;
            evaluate(
                &mut t,
                &Evaluation {
                    shift: sh,
                    ..eval.clone()
                },
            );
            let s = summarise(&t, &cfg, drive);
            cycles.push(s.cycle_time_s.unwrap_or(f64::NAN));
            errors.push(s.max_contour_error);
            viol += s.violations.contour + s.violations.velocity + s.violations.drive;
        }
        sweep.push(json!({
            "horizon_s": hz,
            "cycle_time_s": cycles,
            "max_contour_error": errors,
            "violations": viol,
        }));
    }
    b.finish();
    out.insert("horizon_sweep".into(), Value::Array(sweep.clone()));

    // Constant-feed baseline.
    let steps = if args.quick { 6 } else { 12 };
    let b = bar(0, "constant-feed baseline");
    b.set_length(u64::MAX / 2);
    let (feed, t_base, s_base) = baseline(&setup, &nominal, true, steps, &b);
    let (feed_cd, _, s_cd) = baseline(&setup, &nominal, false, steps, &b);
    b.finish_and_clear();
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

    if let Some(dir) = &args.plots {
        plots(
            dir, &setup, &t_nom, &t_mis, &fmax_runs, &sweep, &t_base, shift,
        )?;
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&Value::Object(out)).expect("serialisable");
        std::fs::write(path, text).map_err(|e| ExperimentError::Output {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("unfinished".into(), |t| format!("{t:.3} s"))
}

fn print_headline(
    nom: &Summary,
    mis: &Summary,
    feed: f64,
    base: &Summary,
    feed_cd: f64,
    cd: &Summary,
) {
    let line = |name: &str, s: &Summary| {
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
    };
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
    nom: &Trace,
    mis: &Trace,
    fmax: &[(f64, Trace)],
    sweep: &[Value],
    base: &Trace,
    shift: Point,
) -> Result<(), ExperimentError> {
    let nm = 1e9;
    let um = 1e6;
    let eps = setup.mpc.contour_bound;
    let vb = setup.mpc.velocity_bound;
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
    save_grid(&f11, 2, dir, "fig4_11_fmax")?;
    let (tn, fnom) = series(nom, |r| {
        (r.vel[0] * r.vel[0] + r.vel[1] * r.vel[1]).sqrt() * um
    });
    let (tbs, fb) = series(base, |r| {
        (r.vel[0] * r.vel[0] + r.vel[1] * r.vel[1]).sqrt() * um
    });
    f12.line("no f_max (velocity bound)", &tn, &fnom)
        .line("constant-feed baseline", &tbs, &fb)
        .save(dir, "fig4_12_feed")?;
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
    println!("wrote plots to {}", dir.display());
    Ok(())
}
