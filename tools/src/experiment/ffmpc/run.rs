//! The studies of chapter 3, each a set of lockstep runs ([`sim`]) or QP
//! solves: feedback only against FF-MPC on one or both stages (section
//! 3.3), the convergence check of section 3.2, the baseline variants, and
//! the on-line solver against Clarabel on the same QPs.

use controller::config::ControllerConfig;
use controller::factory::fts_config;
use controller::mpc::backend::{Method, SolveReport, SolverConfig, StartConfig};
use controller::mpc::fts::profile::PistonProfile;
use controller::mpc::fts::settings::FfMpcSolver;
use controller::mpc::fts::{FfMpc, FtsConfig, FtsGovernor, RepetitiveConfig, UnconstrainedBackend};
use controller::reference::{ClarabelBackend, tolerance_settings};
use shared_msgs::plant::PlantDescription;

use super::Error;
use super::metrics::{Check, check_limits, summary};
use super::report::{Agreement, BaselineVariant, CaseSummary, NdRun};
use super::sim::{self, Trajectory, Variant, configure};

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

    /// Both runs' figures.
    pub fn summary(&self) -> CaseSummary {
        CaseSummary {
            feedback_only: summary(&self.fb, &self.fb_checks),
            ffmpc: summary(&self.ff, &self.ff_checks),
            ratio_error_2norm: self.ratio(),
        }
    }
}

/// Run both variants of `ctrl` on the stages `active`, `ticks` ticks.
pub fn case(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    active: &[usize],
    ticks: usize,
) -> Result<Case, Error> {
    let fb_cfg = configure(ctrl, Variant::FeedbackOnly, active);
    let ff_cfg = configure(ctrl, Variant::Ffmpc, active);
    let fb = sim::run(&fb_cfg, plant, ticks, None, None)?;
    let ff = sim::run(&ff_cfg, plant, ticks, None, None)?;
    let cfg = fts_config(&fb_cfg, plant)?;
    Ok(Case {
        fb_checks: check_limits(&cfg, &fb),
        ff_checks: check_limits(&cfg, &ff),
        fb,
        ff,
    })
}

/// The FF-MPC's QP sequence (the interior point's plan applied) solved on
/// the same data by our interior point warm-started from the shifted
/// previous plan, from the unshifted previous solution and cold, by the
/// dual active set as the daemon runs it (`method = "active-set"` or
/// `"auto"`: warm from the last tick's working set, factors of the
/// constant `Q`, `G` once) and cold, and by Clarabel, interleaved so that
/// all see the same machine load: the receding-horizon benchmark of the
/// FF-MPC. All at tolerance `governor.fts.ffmpc.solver.tolerance`.
#[derive(Debug)]
pub struct SolverStudy {
    /// The interior point, shifted warm start (applied).
    pub ours: Vec<SolveReport>,
    /// Ours, unshifted warm start.
    pub ours_unshifted: Vec<SolveReport>,
    /// Ours, cold.
    pub ours_cold: Vec<SolveReport>,
    /// The active set, warm from the last working set.
    pub active_set: Vec<SolveReport>,
    /// The active set, cold.
    pub active_set_cold: Vec<SolveReport>,
    /// Clarabel.
    pub clarabel: Vec<SolveReport>,
    /// How far Clarabel's solutions were from ours.
    pub agreement: Agreement,
    /// QP sizes `(variables, inequalities)`.
    pub size: (usize, usize),
}

/// Solve the dual-stage FF-MPC's QPs along `profile` with the solvers.
pub fn solver_study(cfg: &FtsConfig, profile: &[f64]) -> SolverStudy {
    let active: Vec<usize> = (0..cfg.stages.len()).collect();
    let mut mpc = FfMpc::new(cfg, &active, cfg.ffmpc.look_ahead);
    let solver = &cfg.ffmpc.solver;
    let backend = |solver: &SolverConfig<FfMpcSolver>, horizon| {
        mpc.qp
            .backend(solver, false, horizon)
            .expect("valid solver settings")
    };
    let ipm = {
        let mut c = *solver;
        c.method = Method::Ipm;
        c
    };
    let mut ours = backend(&ipm, Some(mpc.horizon_layout()));
    let mut plain = backend(&ipm, None);
    let cold_of = |mut c: SolverConfig<FfMpcSolver>| {
        c.start = StartConfig::Cold;
        c
    };
    let active_of = |mut c: SolverConfig<FfMpcSolver>| {
        c.method = Method::ActiveSet;
        c
    };
    let mut ours_cold = backend(&cold_of(ipm), None);
    let mut warm_set = backend(&active_of(*solver), Some(mpc.horizon_layout()));
    let mut active_cold = backend(&cold_of(active_of(*solver)), None);
    let (nz, m, _) = mpc.sizes();
    let mut clarabel = ClarabelBackend::new(nz, m, tolerance_settings(solver.tolerance));
    mpc.qp.load(&mut clarabel);
    clarabel.prebuild();
    let mut z = nalgebra::DVector::zeros(nz);
    let (mut zp, mut zc, mut zs) = (z.clone(), z.clone(), z.clone());
    let mut ff = vec![0.0; active.len()];
    let mut st = SolverStudy {
        ours: Vec::with_capacity(profile.len()),
        ours_unshifted: Vec::with_capacity(profile.len()),
        ours_cold: Vec::with_capacity(profile.len()),
        active_set: Vec::with_capacity(profile.len()),
        active_set_cold: Vec::with_capacity(profile.len()),
        clarabel: Vec::with_capacity(profile.len()),
        agreement: Agreement::default(),
        size: (nz, m),
    };
    for k in 0..profile.len() {
        let end = (k + mpc.horizon() + 1).min(profile.len());
        mpc.prepare(&profile[k..end]);
        st.ours.push(mpc.qp.solve_on(ours.as_mut(), &mut z));
        st.ours_unshifted
            .push(mpc.qp.solve_on(plain.as_mut(), &mut zp));
        st.ours_cold
            .push(mpc.qp.solve_on(ours_cold.as_mut(), &mut zs));
        st.active_set
            .push(mpc.qp.solve_on(warm_set.as_mut(), &mut zs));
        st.active_set_cold
            .push(mpc.qp.solve_on(active_cold.as_mut(), &mut zs));
        st.clarabel.push(mpc.qp.solve_on(&mut clarabel, &mut zc));
        let a = &mut st.agreement;
        a.max_disagreement = a.max_disagreement.max((&z - &zc).amax());
        let n = mpc.horizon();
        for s in 0..active.len() {
            a.max_disagreement_applied =
                a.max_disagreement_applied.max((z[s * n] - zc[s * n]).abs());
        }
        mpc.advance(&z, &mut ff);
    }
    st
}

/// Section 3.2: the unconstrained FF-MPC on the piezo loop alone on the
/// plant, look-ahead 0..=4, on the profile scaled to the piezo's stroke.
/// Whether `n_d` below the number of unstable zeros diverges depends on
/// the horizon (see docs/experiments/ffmpc.md).
pub fn nd_sweep(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    profile: &[f64],
) -> Result<Vec<NdRun>, Error> {
    let piezo = ctrl.governor.fts.stage.len() - 1;
    let mut c = configure(ctrl, Variant::Ffmpc, &[piezo]);
    // The pure eq. 3.6 optimum: regularised only enough to be unique.
    c.governor.fts.ffmpc.input_weight = 1e-9;
    let cfg = fts_config(&c, plant)?;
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
        let peak_late = |v: &[f64]| v[tail..].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let ff_late = peak_late(&tr.ff[0]);
        out.push(NdRun {
            nd,
            converged: ff_late.is_finite() && ff_late < 1e3,
            ff_peak_late: ff_late,
            error_max_late: peak_late(&tr.error),
        });
    }
    Ok(out)
}

/// The feedback loops with and without the repetitive compensators and the
/// integrators' anti-windup, each with and without the FF-MPC: is the
/// baseline fair? "Repetitive" uses the configured compensators (or, if
/// none is configured, one on the slowest loop, gain 0.8, lead 10).
pub fn baseline_study(
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
    ticks: usize,
) -> Result<Vec<BaselineVariant>, Error> {
    let reps = repetitive_compensators(ctrl);
    let mut out = Vec::new();
    for (variant, anti_windup, repetitive) in [
        ("no anti-windup, no repetitive", false, false),
        ("anti-windup, no repetitive", true, false),
        ("no anti-windup, repetitive", false, true),
        ("anti-windup, repetitive", true, true),
    ] {
        let mut c = ctrl.clone();
        for (ax, g) in c.feedback.axis.iter_mut().enumerate() {
            g.integrator_limit = if anti_windup {
                plant.inputs[ax].limit
            } else {
                f64::INFINITY
            };
        }
        for (s, r) in c.governor.fts.stage.iter_mut().zip(&reps) {
            s.repetitive = if repetitive { r.clone() } else { None };
        }
        let active: Vec<usize> = (0..c.governor.fts.stage.len()).collect();
        let CaseSummary {
            feedback_only,
            ffmpc,
            ratio_error_2norm,
        } = case(&c, plant, &active, ticks)?.summary();
        out.push(BaselineVariant {
            variant,
            anti_windup,
            repetitive,
            feedback_only,
            ffmpc,
            ratio_error_2norm,
        });
    }
    Ok(out)
}

/// The configured repetitive compensator of each stage, or one on the
/// slowest loop (one spindle revolution, gain 0.8, lead 10) if none is.
fn repetitive_compensators(ctrl: &ControllerConfig) -> Vec<Option<RepetitiveConfig>> {
    let mut reps: Vec<Option<RepetitiveConfig>> = ctrl
        .governor
        .fts
        .stage
        .iter()
        .map(|s| s.repetitive.clone())
        .collect();
    if reps.iter().all(Option::is_none) {
        reps[0] = Some(RepetitiveConfig {
            period: (ctrl.loop_.rate_hz / PistonProfile::piston().spindle_hz).round() as usize,
            gain: 0.8,
            lead: 10,
            q: vec![0.25, 0.5, 0.25],
        });
    }
    reps
}
