//! `tools experiment ffmpc`: chapter 3 on the `fts` preset. Single and dual
//! stage, feedback only (the master-slave cascade of figure 3.1) against
//! feedback + FF-MPC (figure 3.2) on the piston profile (figure 3.4): tool-tip
//! error (figure 3.8), every constrained quantity against its limit (figures
//! 3.9-3.13), the look-ahead convergence check of section 3.2, the baseline
//! variants (repetitive compensator, anti-windup), and per-solve times of
//! the on-line solver and Clarabel on the same QPs. Every closed-loop run is
//! the daemon's tick on the sim-plant library in lockstep ([`sim`]). Writes
//! a JSON summary with stable keys and PNG/SVG plots.

pub mod sim;

use std::path::{Path, PathBuf};

use controller::config::ControllerConfig;
use controller::mpc::ffmpc::FfMpc;
use controller::mpc::ffmpc_qp::{
    ClarabelBackend, QpBackend, Solve, UnconstrainedBackend, online_backend, online_settings,
};
use controller::mpc::fts::{FtsConfig, Quantity, RepetitiveConfig};
use controller::mpc::fts_governor::FtsGovernor;
use controller::mpc::profile::PistonProfile;
use serde_json::{Value, json};
use shared_msgs::plant::PlantDescription;

use self::sim::{Check, Trajectory, Variant, check_limits, configure};
use crate::plot::Figure;

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Profile file (one value in metres per line, or `time value`), sampled
    /// at the loop period; default: the preset's (the piston profile).
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Controller configuration.
    #[arg(long, default_value = "config/controller-fts.toml")]
    pub config: PathBuf,
    /// Plant description.
    #[arg(long, default_value = "config/fts.toml")]
    pub plant: PathBuf,
    /// Write the JSON summary here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the plots (PNG and SVG) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Use the 40 ms test profile (quick look).
    #[arg(long)]
    pub short: bool,
}

/// Feedback only and FF-MPC on the same stages.
#[derive(Debug)]
pub struct Case {
    /// Feedback only.
    pub fb: Trajectory,
    /// Feedback + FF-MPC.
    pub ff: Trajectory,
    /// Limits of the feedback-only run.
    pub fb_checks: Vec<Check>,
    /// Limits of the FF-MPC run.
    pub ff_checks: Vec<Check>,
}

impl Case {
    /// FF-MPC error 2-norm over feedback only.
    pub fn ratio(&self) -> f64 {
        self.ff.error_2norm() / self.fb.error_2norm()
    }
}

/// Run both variants of `ctrl` on the stages `active`, `ticks` ticks.
pub fn case(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    active: &[usize],
    ticks: usize,
) -> Result<Case, Box<dyn std::error::Error>> {
    let fb_cfg = configure(ctrl, Variant::FeedbackOnly, active);
    let ff_cfg = configure(ctrl, Variant::Ffmpc, active);
    let fb = sim::run(&fb_cfg, plant, ticks, None, None)?;
    let ff = sim::run(&ff_cfg, plant, ticks, None, None)?;
    let cfg = FtsConfig::new(&fb_cfg, plant)?;
    Ok(Case {
        fb_checks: check_limits(&cfg, &fb),
        ff_checks: check_limits(&cfg, &ff),
        fb,
        ff,
    })
}

fn stats(solves: &[Solve]) -> Value {
    if solves.is_empty() {
        return Value::Null;
    }
    let mut t: Vec<u64> = solves.iter().map(|s| s.solve_ns).collect();
    t.sort_unstable();
    let mut it: Vec<u32> = solves.iter().map(|s| s.iterations).collect();
    it.sort_unstable();
    json!({
        "count": t.len(),
        "median": t[t.len() / 2],
        "p99": t[(t.len() * 99 / 100).min(t.len() - 1)],
        "max": t[t.len() - 1],
        "failed": solves.iter().filter(|s| !s.ok).count(),
        "iterations_median": it[it.len() / 2],
        "iterations_max": it[it.len() - 1],
    })
}

fn summary(tr: &Trajectory, checks: &[Check]) -> Value {
    let mut v = serde_json::Map::new();
    for c in checks {
        v.insert(
            format!("{}.{}", c.stage, c.quantity.key()),
            json!({"count": c.count, "worst_excess": c.worst_excess, "peak": c.peak, "limit": c.limit}),
        );
    }
    json!({
        "error_2norm": tr.error_2norm(),
        "error_max": tr.error_max(),
        "violations": v,
        "unsolved_qps": tr.unsolved(),
    })
}

fn print_table(title: &str, c: &Case) {
    println!("\n{title}");
    println!(
        "  tool-tip error 2-norm: feedback only {:.4e} m, FF-MPC {:.4e} m, ratio {:.2} %",
        c.fb.error_2norm(),
        c.ff.error_2norm(),
        100.0 * c.ratio()
    );
    println!(
        "  tool-tip error max:    feedback only {:.4e} m, FF-MPC {:.4e} m",
        c.fb.error_max(),
        c.ff.error_max()
    );
    println!(
        "  {:<28} {:>11} | {:>6} {:>11} {:>11} | {:>6} {:>11} {:>11}",
        "limit", "value", "fb n", "fb peak", "fb excess", "ff n", "ff peak", "ff excess"
    );
    for (a, b) in c.fb_checks.iter().zip(&c.ff_checks) {
        println!(
            "  {:<28} {:>11.4e} | {:>6} {:>11.4e} {:>11.4e} | {:>6} {:>11.4e} {:>11.4e}",
            format!("{}.{}", a.stage, a.quantity.key()),
            a.limit,
            a.count,
            a.peak,
            a.worst_excess,
            b.count,
            b.peak,
            b.worst_excess
        );
    }
    println!(
        "  FF-MPC QPs not converged within the cap: {} of {}",
        c.ff.unsolved(),
        c.ff.qp.len()
    );
}

/// The FF-MPC's QP sequence (the daemon's: our plan applied) solved on the
/// same data by our solver as the daemon runs it (warm start from the
/// shifted previous plan), by our solver warm-started from the unshifted
/// previous solution, and by Clarabel, interleaved so that all see the same
/// machine load. All at tolerance `governor.fts.ffmpc.tolerance`.
#[derive(Debug)]
pub struct SolverStudy {
    /// Ours, shifted warm start (applied).
    pub ours: Vec<Solve>,
    /// Ours, unshifted warm start.
    pub ours_unshifted: Vec<Solve>,
    /// Clarabel.
    pub clarabel: Vec<Solve>,
    /// Largest `|z_ours - z_clarabel|` over the sequence.
    pub max_disagreement: f64,
    /// Largest difference of the applied first elements (`u3(t)`, `u4(t)`,
    /// volts) between our solver and Clarabel: what reaches the plant.
    pub max_disagreement_applied: f64,
    /// QP sizes `(variables, inequalities)`.
    pub size: (usize, usize),
}

/// Solve the dual-stage FF-MPC's QPs along `profile` with the solvers.
pub fn solver_study(cfg: &FtsConfig, profile: &[f64]) -> SolverStudy {
    let active: Vec<usize> = (0..cfg.stages.len()).collect();
    let mut mpc = FfMpc::new(cfg, &active, cfg.ffmpc.look_ahead);
    let settings = online_settings(&cfg.ffmpc);
    let mut ours = online_backend(&mpc.qp, settings, Some(mpc.horizon_layout()))
        .expect("valid solver settings");
    let mut plain = online_backend(&mpc.qp, settings, None).expect("valid solver settings");
    let mut clarabel = ClarabelBackend::new(&mpc.qp, cfg.ffmpc.tolerance);
    let (nz, m, _) = mpc.sizes();
    let mut z = nalgebra::DVector::zeros(nz);
    let (mut zp, mut zc) = (z.clone(), z.clone());
    let mut ff = vec![0.0; active.len()];
    let mut st = SolverStudy {
        ours: Vec::with_capacity(profile.len()),
        ours_unshifted: Vec::with_capacity(profile.len()),
        clarabel: Vec::with_capacity(profile.len()),
        max_disagreement: 0.0,
        max_disagreement_applied: 0.0,
        size: (nz, m),
    };
    for k in 0..profile.len() {
        let end = (k + mpc.horizon() + 1).min(profile.len());
        mpc.prepare(&profile[k..end]);
        st.ours.push(ours.solve(&mpc.qp, &mut z));
        st.ours_unshifted.push(plain.solve(&mpc.qp, &mut zp));
        st.clarabel.push(clarabel.solve(&mpc.qp, &mut zc));
        st.max_disagreement = st.max_disagreement.max((&z - &zc).amax());
        let n = mpc.horizon();
        for s in 0..active.len() {
            st.max_disagreement_applied = st
                .max_disagreement_applied
                .max((z[s * n] - zc[s * n]).abs());
        }
        mpc.advance(&z, &mut ff);
    }
    st
}

/// Section 3.2: the unconstrained FF-MPC on the piezo loop alone on the
/// plant, look-ahead 0..=4, on the profile scaled to the piezo's stroke.
///
/// The divergence for `n_d` below the two unstable zeros belongs to the
/// dissertation's horizon n = 20: with `horizon = 40` (same run) every
/// `n_d` in 0..=4 converged. (Likely reason: the longer preview lets the
/// finite-horizon optimum approach the stable, non-causal inverse; the
/// slower unstable zero, -1.458, grows only ~2e3 over 20 steps.)
fn nd_sweep(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    profile: &[f64],
) -> Result<Vec<Value>, Box<dyn std::error::Error>> {
    let piezo = ctrl.governor.fts.stage.len() - 1;
    let mut c = configure(ctrl, Variant::Ffmpc, &[piezo]);
    // The pure eq. 3.6 optimum: regularised only enough to be unique.
    c.governor.fts.ffmpc.input_weight = 1e-9;
    let cfg = FtsConfig::new(&c, plant)?;
    let peak = profile
        .iter()
        .fold(0.0_f64, |a, v| a.max(v.abs()))
        .max(1e-12);
    let len = profile.len().min(2000);
    let small: Vec<f64> = profile[..len].iter().map(|v| v * 5e-6 / peak).collect();
    let mut out = Vec::new();
    for nd in 0..=4 {
        let mpc = FfMpc::new(&cfg, &[0], nd);
        let solver = UnconstrainedBackend::new(&mpc.qp, mpc.horizon());
        let gov = FtsGovernor::with_ffmpc(&cfg, &[0], &small, mpc, Box::new(solver));
        let tr = sim::run(&c, plant, len, Some(&small), Some(Box::new(gov)))?;
        let tail = len * 3 / 4;
        let ff_late = tr.ff[0][tail..].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let e_late = tr.error[tail..].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let converged = ff_late.is_finite() && ff_late < 1e3;
        println!(
            "  n_d = {nd}: feedforward peak (last quarter) {ff_late:.3e} V, error peak {e_late:.3e} m -> {}",
            if converged { "converges" } else { "DIVERGES" }
        );
        let finite = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
        out.push(json!({"nd": nd, "converged": converged,
            "ff_peak_late": finite(ff_late), "error_max_late": finite(e_late)}));
    }
    Ok(out)
}

/// The feedback loops with and without the repetitive compensators and the
/// integrators' anti-windup, each with and without the FF-MPC: is the
/// baseline fair? "Repetitive" uses the configured compensators (or, if
/// none is configured, one on the slowest loop, gain 0.8, lead 10).
fn baseline_study(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    ticks: usize,
) -> Result<Vec<Value>, Box<dyn std::error::Error>> {
    let mut reps: Vec<Option<RepetitiveConfig>> = ctrl
        .governor
        .fts
        .stage
        .iter()
        .map(|s| s.repetitive.clone())
        .collect();
    if reps.iter().all(Option::is_none) {
        reps[0] = Some(RepetitiveConfig {
            // One spindle revolution.
            period: (ctrl.loop_.rate_hz / PistonProfile::piston().spindle_hz).round() as usize,
            gain: 0.8,
            lead: 10,
            q: vec![0.25, 0.5, 0.25],
        });
    }
    let mut out = Vec::new();
    println!(
        "\n  {:<34} | {:>11} {:>6} {:>6} {:>6} | {:>11} {:>7} {:>6}",
        "baseline variant",
        "fb 2-norm",
        "stroke",
        "accel",
        "drive",
        "ff 2-norm",
        "ratio",
        "ff viol"
    );
    for (name, windup, repetitive) in [
        ("no anti-windup, no repetitive", false, false),
        ("anti-windup, no repetitive", true, false),
        ("no anti-windup, repetitive", false, true),
        ("anti-windup, repetitive", true, true),
    ] {
        let mut c = ctrl.clone();
        for (ax, g) in c.feedback.axis.iter_mut().enumerate() {
            g.integrator_limit = if windup {
                plant.inputs[ax].limit
            } else {
                f64::INFINITY
            };
        }
        for (s, r) in c.governor.fts.stage.iter_mut().zip(&reps) {
            s.repetitive = if repetitive { r.clone() } else { None };
        }
        let active: Vec<usize> = (0..c.governor.fts.stage.len()).collect();
        let cs = case(&c, plant, &active, ticks)?;
        let count = |q: Quantity| -> usize {
            cs.fb_checks
                .iter()
                .filter(|x| x.quantity == q)
                .map(|x| x.count)
                .sum()
        };
        let ff_viol: usize = cs.ff_checks.iter().map(|x| x.count).sum();
        println!(
            "  {:<34} | {:>11.4e} {:>6} {:>6} {:>6} | {:>11.4e} {:>6.2}% {:>6}",
            name,
            cs.fb.error_2norm(),
            count(Quantity::Stroke),
            count(Quantity::Acceleration),
            count(Quantity::Drive),
            cs.ff.error_2norm(),
            100.0 * cs.ratio(),
            ff_viol
        );
        out.push(json!({
            "variant": name,
            "anti_windup": windup,
            "repetitive": repetitive,
            "feedback_only": summary(&cs.fb, &cs.fb_checks),
            "ffmpc": summary(&cs.ff, &cs.ff_checks),
            "ratio_error_2norm": cs.ratio(),
        }));
    }
    Ok(out)
}

/// Run the experiment.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut ctrl = ControllerConfig::from_file(&args.config)?;
    let plant = PlantDescription::from_file(&args.plant)?;
    if let Some(p) = &args.profile {
        ctrl.governor.fts.profile = p.display().to_string();
    } else if args.short {
        ctrl.governor.fts.profile = "short".into();
    }
    let cfg = FtsConfig::new(&ctrl, &plant)?;
    let profile = cfg.profile()?;
    let ticks = profile.len();
    println!(
        "FF-MPC experiment: {} samples at {:.0} Hz, horizon {}, look-ahead {}, on sim-plant in lockstep",
        ticks,
        1.0 / cfg.dt,
        cfg.ffmpc.horizon,
        cfg.ffmpc.look_ahead
    );
    let single = case(&ctrl, &plant, &[0], ticks)?;
    print_table("single stage (linear motor)", &single);
    let dual_active: Vec<usize> = (0..cfg.stages.len()).collect();
    let dual = case(&ctrl, &plant, &dual_active, ticks)?;
    print_table("dual stage (linear motor + piezo)", &dual);
    println!("\nconvergence check (section 3.2), piezo loop alone, unconstrained:");
    let sweep = nd_sweep(&ctrl, &plant, &profile)?;
    println!("\nbaseline variants (dual stage):");
    let baselines = baseline_study(&ctrl, &plant, ticks)?;

    let study = solver_study(&cfg, &profile);
    let (ours, plain, clar) = (
        stats(&study.ours),
        stats(&study.ours_unshifted),
        stats(&study.clarabel),
    );
    let med = |v: &Value| v["median"].as_f64().unwrap_or(f64::NAN);
    let max = |v: &Value| v["max"].as_f64().unwrap_or(f64::NAN);
    let speedup = med(&clar) / med(&ours);
    println!(
        "\nper-solve time, dual-stage QPs ({} x {}), same QPs, interleaved, tolerance {:.0e}:",
        study.size.0, study.size.1, cfg.ffmpc.tolerance
    );
    println!(
        "  {:<22} {:>12} {:>12} {:>12} {:>8} {:>8}",
        "solver", "median ns", "p99 ns", "max ns", "it med", "failed"
    );
    for (name, v) in [
        ("ours (shifted warm)", &ours),
        ("ours (unshifted warm)", &plain),
        ("clarabel", &clar),
    ] {
        println!(
            "  {:<22} {:>12} {:>12} {:>12} {:>8} {:>8}",
            name, v["median"], v["p99"], v["max"], v["iterations_median"], v["failed"]
        );
    }
    println!(
        "  median speed-up {speedup:.1}x (max {:.1}x); largest |z_ours - z_clarabel| {:.2e}, of the applied u3(t), u4(t) {:.2e} V",
        max(&clar) / max(&ours),
        study.max_disagreement,
        study.max_disagreement_applied
    );

    let ratio = dual.ratio();
    let ff_clean = dual.ff_checks.iter().all(|c| c.count == 0);
    let fb_breaks = |q| {
        dual.fb_checks
            .iter()
            .any(|c| c.quantity == q && c.count > 0)
    };
    println!("\ntargets:");
    println!(
        "  FF-MPC error 2-norm <= 5 % of feedback only: {:.2} % -> {}",
        100.0 * ratio,
        if ratio <= 0.05 { "met" } else { "NOT met" }
    );
    println!(
        "  FF-MPC zero violations: {}",
        if ff_clean { "met" } else { "NOT met" }
    );
    println!(
        "  feedback only violates stroke and acceleration: stroke {}, acceleration {} -> {}",
        fb_breaks(Quantity::Stroke),
        fb_breaks(Quantity::Acceleration),
        if fb_breaks(Quantity::Stroke) && fb_breaks(Quantity::Acceleration) {
            "met"
        } else {
            "NOT met"
        }
    );
    println!(
        "  our solver >= 20x faster than Clarabel (median per solve): {speedup:.1}x -> {}",
        if speedup >= 20.0 { "met" } else { "NOT met" }
    );

    let out = json!({
        "samples": ticks,
        "dt": cfg.dt,
        "horizon": cfg.ffmpc.horizon,
        "look_ahead": cfg.ffmpc.look_ahead,
        "feedback_only": summary(&dual.fb, &dual.fb_checks),
        "ffmpc": summary(&dual.ff, &dual.ff_checks),
        "ratio_error_2norm": ratio,
        "single_stage": {
            "feedback_only": summary(&single.fb, &single.fb_checks),
            "ffmpc": summary(&single.ff, &single.ff_checks),
            "ratio_error_2norm": single.ratio(),
        },
        "nd_sweep": sweep,
        "baseline_variants": baselines,
        "solve_ns": {
            "ours": ours,
            "ours_unshifted": plain,
            "clarabel": clar,
            "speedup_median": speedup,
            "max_disagreement": study.max_disagreement,
            "max_disagreement_applied": study.max_disagreement_applied,
            "qp_size": [study.size.0, study.size.1],
            "tolerance": cfg.ffmpc.tolerance,
        },
    });
    if let Some(p) = &args.json {
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d)?;
        }
        std::fs::write(p, serde_json::to_string_pretty(&out)?)?;
        println!("wrote {}", p.display());
    }
    if let Some(dir) = &args.plots {
        plots(dir, &cfg, &single, &dual)?;
        println!("wrote plots to {}", dir.display());
    }
    Ok(())
}

fn plots(
    dir: &Path,
    cfg: &FtsConfig,
    single: &Case,
    dual: &Case,
) -> Result<(), Box<dyn std::error::Error>> {
    let t: Vec<f64> = (0..dual.fb.r.len()).map(|k| k as f64 * cfg.dt).collect();
    let um = |v: &[f64]| v.iter().map(|x| x * 1e6).collect::<Vec<_>>();
    let mm = |v: &[f64]| v.iter().map(|x| x * 1e3).collect::<Vec<_>>();
    Figure::new("Piston profile (fig. 3.4)")
        .x_label("time [s]")
        .y_label("radius [mm]")
        .line("r", &t, &mm(&dual.fb.r))
        .save(dir, "fig3_4_profile")?;
    let mut f = Figure::new("Feedforward signals (fig. 3.7)")
        .x_label("time [s]")
        .y_label("[V]");
    for (s, name) in ["u3 (linear motor)", "u4 (piezo)"]
        .iter()
        .enumerate()
        .take(dual.ff.ff.len())
    {
        f = f.line(*name, &t, &dual.ff.ff[s]);
    }
    f.save(dir, "fig3_7_feedforward")?;
    Figure::new("Tool-tip error (fig. 3.8)")
        .x_label("time [s]")
        .y_label("error [um]")
        .line("single, feedback only", &t, &um(&single.fb.error))
        .line("single, FF-MPC", &t, &um(&single.ff.error))
        .line("dual, feedback only", &t, &um(&dual.fb.error))
        .line("dual, FF-MPC", &t, &um(&dual.ff.error))
        .save(dir, "fig3_8_error")?;
    let find = |c: &[Check], stage: &str, q: Quantity| {
        c.iter()
            .find(|x| x.stage == stage && x.quantity == q)
            .cloned()
    };
    let fig = |title: &str,
               stem: &str,
               unit: &str,
               scale: f64,
               stage: &str,
               q: Quantity|
     -> Result<(), Box<dyn std::error::Error>> {
        if let (Some(a), Some(b)) = (
            find(&dual.fb_checks, stage, q),
            find(&dual.ff_checks, stage, q),
        ) {
            let sc = |v: &[f64]| v.iter().map(|x| x * scale).collect::<Vec<_>>();
            let mut f = Figure::new(title).x_label("time [s]").y_label(unit);
            // The motor's quantities exist in the single-stage case too
            // (figs. 3.9, 3.12, 3.13 compare both arrangements).
            if let (Some(sa), Some(sb)) = (
                find(&single.fb_checks, stage, q),
                find(&single.ff_checks, stage, q),
            ) {
                f = f.line("single, feedback only", &t, &sc(&sa.series)).line(
                    "single, FF-MPC",
                    &t,
                    &sc(&sb.series),
                );
            }
            f.line("dual, feedback only", &t, &sc(&a.series))
                .line("dual, FF-MPC", &t, &sc(&b.series))
                .limits_pm("limit", a.limit * scale)
                .save(dir, stem)?;
        }
        Ok(())
    };
    let motor = cfg.stages[0].name.clone();
    let piezo = cfg
        .stages
        .last()
        .map(|s| s.name.clone())
        .unwrap_or_default();
    fig(
        "Linear motor drive (fig. 3.9)",
        "fig3_9_drive_motor",
        "[V]",
        1.0,
        &motor,
        Quantity::Drive,
    )?;
    fig(
        "Piezo drive (fig. 3.9)",
        "fig3_9_drive_piezo",
        "[V]",
        1.0,
        &piezo,
        Quantity::Drive,
    )?;
    fig(
        "Piezo displacement (fig. 3.10)",
        "fig3_10_stroke",
        "[um]",
        1e6,
        &piezo,
        Quantity::Stroke,
    )?;
    fig(
        "Piezo mean position (fig. 3.10)",
        "fig3_10_mean",
        "[um]",
        1e6,
        &piezo,
        Quantity::Mean,
    )?;
    // Fig. 3.11 in amperes: i = Kp Cp du/dt.
    let st = cfg.stages.last().expect("a stage");
    let kc = st.amplifier_gain.unwrap_or(1.0) * st.capacitance.unwrap_or(1.0);
    fig(
        "Piezo current (fig. 3.11)",
        "fig3_11_current",
        "[A]",
        kc,
        &piezo,
        Quantity::DriveRate,
    )?;
    fig(
        "Linear motor acceleration (fig. 3.12)",
        "fig3_12_acceleration",
        "[m/s^2]",
        1.0,
        &motor,
        Quantity::Acceleration,
    )?;
    fig(
        "Linear motor velocity (fig. 3.13)",
        "fig3_13_velocity",
        "[m/s]",
        1.0,
        &motor,
        Quantity::Velocity,
    )?;
    Ok(())
}
