//! `tools experiment ffmpc`: chapter 3 on the `fts` preset. Single and dual
//! stage, feedback only (the master-slave cascade of figure 3.1) against
//! feedback + FF-MPC (figure 3.2) on the piston profile (figure 3.4): tool-tip
//! error (figure 3.8), every constrained quantity against its limit (figures
//! 3.9-3.13), the look-ahead convergence check of section 3.2, and per-solve
//! times of the solvers. Writes a JSON summary with stable keys and PNG/SVG
//! plots.

use std::path::{Path, PathBuf};

use controller::mpc::ffmpc::{ClarabelBackend, FfMpc, Solve, UnconstrainedBackend};
use controller::mpc::fts::{FtsConfig, Quantity};
use controller::mpc::fts_sim::{Check, FeedforwardRun, Trajectory, check_limits, run as run_loop};
use controller::mpc::profile::{PistonProfile, read_profile};
use serde_json::{Value, json};

use crate::plot::Figure;

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Profile file (one value in metres per line, or `time value`), sampled
    /// at the loop period; default: the generated piston profile.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Controller preset.
    #[arg(long, default_value = "config/fts-controller.toml")]
    pub config: PathBuf,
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

struct Case {
    fb: Trajectory,
    ff: Trajectory,
    fb_checks: Vec<Check>,
    ff_checks: Vec<Check>,
}

fn stats(solves: &[Solve]) -> Value {
    if solves.is_empty() {
        return Value::Null;
    }
    let mut t: Vec<u64> = solves.iter().map(|s| s.solve_ns).collect();
    t.sort_unstable();
    let it: Vec<u32> = solves.iter().map(|s| s.iterations).collect();
    json!({
        "count": t.len(),
        "median": t[t.len() / 2],
        "p99": t[(t.len() * 99 / 100).min(t.len() - 1)],
        "max": t[t.len() - 1],
        "failed": solves.iter().filter(|s| !s.ok).count(),
        "iterations_max": it.iter().max(),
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
    })
}

fn case(cfg: &FtsConfig, active: &[usize], profile: &[f64]) -> Case {
    let fb = run_loop(cfg, active, profile, None);
    let mut mpc = FfMpc::new(cfg, active, cfg.ffmpc.look_ahead);
    let mut clarabel = ClarabelBackend::new(&mpc.qp);
    let ff = run_loop(
        cfg,
        active,
        profile,
        Some(FeedforwardRun {
            mpc: &mut mpc,
            primary: &mut clarabel,
            reference: None,
        }),
    );
    Case {
        fb_checks: check_limits(cfg, active, &fb),
        ff_checks: check_limits(cfg, active, &ff),
        fb,
        ff,
    }
}

fn print_table(title: &str, c: &Case) {
    println!("\n{title}");
    println!(
        "  tool-tip error 2-norm: feedback only {:.4e} m, FF-MPC {:.4e} m, ratio {:.2} %",
        c.fb.error_2norm(),
        c.ff.error_2norm(),
        100.0 * c.ff.error_2norm() / c.fb.error_2norm()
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
    println!("  FF-MPC largest plan slack {:.3e}", c.ff.max_slack);
}

/// Section 3.2: the unconstrained FF-MPC on the piezo loop alone, look-ahead
/// 0..=4, on the profile scaled to the piezo's stroke.
fn nd_sweep(cfg: &FtsConfig, profile: &[f64]) -> Vec<Value> {
    let mut cfg = cfg.clone();
    // The pure eq. 3.6 optimum: regularised only enough to be unique.
    cfg.ffmpc.input_weight = 1e-9;
    let peak = profile
        .iter()
        .fold(0.0_f64, |a, v| a.max(v.abs()))
        .max(1e-12);
    let scale = 5e-6 / peak;
    let len = profile.len().min(2000);
    let small: Vec<f64> = profile[..len].iter().map(|v| v * scale).collect();
    let piezo = cfg.stages.len() - 1;
    (0..=4)
        .map(|nd| {
            let mut mpc = FfMpc::new(&cfg, &[piezo], nd);
            let nu = mpc.horizon();
            let mut solver = UnconstrainedBackend::new(&mpc.qp, nu);
            let tr = run_loop(
                &cfg,
                &[piezo],
                &small,
                Some(FeedforwardRun {
                    mpc: &mut mpc,
                    primary: &mut solver,
                    reference: None,
                }),
            );
            let tail = len * 3 / 4;
            let ff_late = tr.ff[0][tail..].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            let e_late = tr.error[tail..].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            let converged = ff_late.is_finite() && ff_late < 1e3;
            println!(
                "  n_d = {nd}: feedforward peak (last quarter) {ff_late:.3e} V, error peak {e_late:.3e} m -> {}",
                if converged { "converges" } else { "DIVERGES" }
            );
            json!({"nd": nd, "converged": converged, "ff_peak_late": if ff_late.is_finite() { json!(ff_late) } else { Value::Null },
                   "error_max_late": if e_late.is_finite() { json!(e_late) } else { Value::Null }})
        })
        .collect()
}

/// Run the experiment.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let cfg = FtsConfig::from_file(&args.config)?;
    let profile = match (&args.profile, args.short) {
        (Some(p), _) => read_profile(p, cfg.dt)?,
        (None, true) => PistonProfile::short().sample(cfg.dt),
        (None, false) => PistonProfile::piston().sample(cfg.dt),
    };
    println!(
        "FF-MPC experiment: {} samples at {:.0} Hz, horizon {}, look-ahead {}",
        profile.len(),
        1.0 / cfg.dt,
        cfg.ffmpc.horizon,
        cfg.ffmpc.look_ahead
    );
    let single = case(&cfg, &[0], &profile);
    print_table("single stage (linear motor)", &single);
    let dual_active: Vec<usize> = (0..cfg.stages.len()).collect();
    let dual = case(&cfg, &dual_active, &profile);
    print_table("dual stage (linear motor + piezo)", &dual);
    println!("\nconvergence check (section 3.2), piezo loop alone, unconstrained:");
    let sweep = nd_sweep(&cfg, &profile);

    let ratio = dual.ff.error_2norm() / dual.fb.error_2norm();
    let ff_clean = dual.ff_checks.iter().all(|c| c.count == 0);
    let fb_breaks = |q| {
        dual.fb_checks
            .iter()
            .any(|c| c.quantity == q && c.count > 0)
    };
    let clar = stats(&dual.ff.solves);
    println!(
        "\nper-solve time, dual-stage QPs ({} x {}):",
        dual_qp_sizes(&cfg).0,
        dual_qp_sizes(&cfg).1
    );
    println!("  clarabel: {clar}");
    println!("  ours (controller::qp): not on main yet; the on-line solver comparison is pending");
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
        "  feedback only violates stroke and acceleration: stroke {}, acceleration {}",
        fb_breaks(Quantity::Stroke),
        fb_breaks(Quantity::Acceleration)
    );

    let out = json!({
        "samples": profile.len(),
        "dt": cfg.dt,
        "horizon": cfg.ffmpc.horizon,
        "look_ahead": cfg.ffmpc.look_ahead,
        "feedback_only": summary(&dual.fb, &dual.fb_checks),
        "ffmpc": summary(&dual.ff, &dual.ff_checks),
        "ratio_error_2norm": ratio,
        "single_stage": {
            "feedback_only": summary(&single.fb, &single.fb_checks),
            "ffmpc": summary(&single.ff, &single.ff_checks),
            "ratio_error_2norm": single.ff.error_2norm() / single.fb.error_2norm(),
        },
        "ffmpc_max_slack": dual.ff.max_slack,
        "nd_sweep": sweep,
        "solve_ns": {"clarabel": clar, "ours": Value::Null},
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

fn dual_qp_sizes(cfg: &FtsConfig) -> (usize, usize) {
    let ng: usize = (0..cfg.stages.len()).map(|s| cfg.limits(s).len()).sum();
    let n = cfg.ffmpc.horizon;
    (cfg.stages.len() * n + ng, 2 * ng * n + ng)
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
            Figure::new(title)
                .x_label("time [s]")
                .y_label(unit)
                .line("feedback only", &t, &sc(&a.series))
                .line("FF-MPC", &t, &sc(&b.series))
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
