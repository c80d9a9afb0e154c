//! The fast tool servo (chapter 3) as the daemon's reference governor:
//! governor kinds `fts-feedback` (the master-slave feedback of figure 3.1)
//! and `ffmpc` (the same loops plus the FF-MPC feedforward of figure 3.2),
//! both configured by `[governor.fts]` (see [`super::fts`]).
//!
//! Every tick, with `r` the profile sample and `y_s` the estimate of stage
//! `s`'s axis:
//!
//! * references: stage 0 tracks `r`; stage `s + 1` tracks stage `s`'s
//!   tracking error (figure 3.1), so the last stage's PID sees the tool-tip
//!   error `r - sum y`;
//! * repetitive compensators (optional, per stage, plug-in form): their
//!   output is added to the stage's reference, so its law sees `e + v`,
//!   and they learn from the stage's error `e`;
//! * FF-MPC (`ffmpc` only): the first element of the plan of each stage,
//!   `u3`, `u4`, is added to the stage's drive. The QP is solved by the
//!   on-line solver ([`super::ffmpc_qp::OnlineBackend`], warm-started by
//!   residual regulation from the previous plan shifted one sample). A solve that does not converge applies the
//!   solver's best iterate (the nominal model stays consistent with what
//!   was applied) and sets `fallback`; a non-finite one applies no
//!   feedforward.
//!
//! The robust laws themselves are the daemon's PID (`[[feedback.axis]]`).
//! Nothing here allocates after construction.

use nalgebra::DVector;

use super::ffmpc::FfMpc;
use super::ffmpc_qp::{QpBackend, Solve, online_backend, online_settings};
use super::fts::FtsConfig;
use super::loops::Repetitive;
use crate::config::{ConfigError, invalid};
use crate::estimator::Estimate;
use crate::factory::BuildContext;
use crate::governor::{Governor, QpStats, Setpoint};

/// The FF-MPC part of the governor.
struct Feedforward {
    mpc: FfMpc,
    solver: Box<dyn QpBackend + Send>,
    z: DVector<f64>,
    ff: Vec<f64>,
    last: Solve,
}

/// The FTS governor (module docs).
pub struct FtsGovernor {
    profile: Box<[f64]>,
    axes: Vec<usize>,
    reps: Vec<Option<Repetitive>>,
    ff: Option<Feedforward>,
    tick0: Option<u64>,
    dt: f64,
}

impl std::fmt::Debug for FtsGovernor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FtsGovernor")
            .field("axes", &self.axes)
            .field("samples", &self.profile.len())
            .field("ffmpc", &self.ff.is_some())
            .finish_non_exhaustive()
    }
}

impl FtsGovernor {
    /// The feedback-only baseline over the active stages of `cfg`
    /// (indices into `cfg.stages`, slowest first) following `profile` (one
    /// sample per period; it holds the last sample when done).
    ///
    /// # Panics
    /// If `profile` is empty.
    pub fn feedback_only(cfg: &FtsConfig, active: &[usize], profile: &[f64]) -> Self {
        assert!(!profile.is_empty(), "a profile needs at least one sample");
        Self {
            profile: profile.into(),
            axes: active.iter().map(|&s| cfg.stages[s].axis).collect(),
            reps: cfg.repetitive(active),
            ff: None,
            tick0: None,
            dt: cfg.dt,
        }
    }

    /// Feedback plus the FF-MPC `mpc` (built for the same active stages)
    /// solved by `solver`.
    ///
    /// # Panics
    /// If `profile` is empty or `mpc` has another number of stages.
    pub fn with_ffmpc(
        cfg: &FtsConfig,
        active: &[usize],
        profile: &[f64],
        mpc: FfMpc,
        solver: Box<dyn QpBackend + Send>,
    ) -> Self {
        assert_eq!(mpc.stages(), active.len(), "FF-MPC built for other stages");
        let nz = mpc.qp.q.len();
        let mut g = Self::feedback_only(cfg, active, profile);
        g.ff = Some(Feedforward {
            mpc,
            solver,
            z: DVector::zeros(nz),
            ff: vec![0.0; active.len()],
            last: Solve::default(),
        });
        g
    }

    /// The FF-MPC inside, if any.
    pub fn mpc(&self) -> Option<&FfMpc> {
        self.ff.as_ref().map(|f| &f.mpc)
    }

    /// The last solve, if the governor runs the FF-MPC.
    pub fn last_solve(&self) -> Option<Solve> {
        self.ff.as_ref().map(|f| f.last)
    }
}

impl Governor for FtsGovernor {
    fn name(&self) -> &'static str {
        if self.ff.is_some() {
            "ffmpc"
        } else {
            "fts-feedback"
        }
    }

    fn reset(&mut self, _t_ns: u64, _estimate: &Estimate) {
        // Feedforward: the nominal model restarts at rest, like the profile.
        self.tick0 = None;
        for r in self.reps.iter_mut().flatten() {
            r.reset();
        }
        if let Some(f) = &mut self.ff {
            f.mpc.reset();
            f.solver.reset();
        }
    }

    fn step(&mut self, tick: u64, _t_ns: u64, estimate: &Estimate, out: &mut Setpoint) {
        let tick0 = *self.tick0.get_or_insert(tick);
        let k = (tick.saturating_sub(tick0) as usize).min(self.profile.len() - 1);
        *out = Setpoint::default();
        // Figure 3.1: each stage tracks the previous stage's error.
        let mut reference = self.profile[k];
        for (s, &ax) in self.axes.iter().enumerate() {
            let e = reference - estimate.position[ax];
            // Plug-in repetitive control: the law sees e + v.
            let v = self.reps[s].as_mut().map_or(0.0, |rc| {
                let v = rc.predict(0);
                rc.push(v, e);
                v
            });
            out.position[ax] = reference + v;
            reference = e;
        }
        if let Some(f) = &mut self.ff {
            let end = (k + f.mpc.horizon() + 1).min(self.profile.len());
            f.mpc.prepare(&self.profile[k..end]);
            let s = f.solver.solve(&f.mpc.qp, &mut f.z);
            if !f.z.iter().all(|v| v.is_finite()) {
                f.z.fill(0.0);
            }
            f.mpc.advance(&f.z, &mut f.ff);
            for (s, &ax) in self.axes.iter().enumerate() {
                out.feedforward[ax] += f.ff[s];
            }
            out.fallback = !s.ok;
            out.qp = QpStats {
                status: s.status,
                iterations: s.iterations,
                active: s.active,
                solve_ns: s.solve_ns,
            };
            f.last = s;
        }
        out.path_param = k as f64 * self.dt;
        out.done = k + 1 >= self.profile.len();
    }
}

fn setup(ctx: &BuildContext<'_>) -> Result<(FtsConfig, Vec<f64>, Vec<usize>), ConfigError> {
    let cfg = FtsConfig::new(ctx.config, ctx.plant)?;
    let profile = cfg.profile()?;
    let active = (0..cfg.stages.len()).collect();
    Ok((cfg, profile, active))
}

/// Factory entry `fts-feedback`: the feedback-only baseline.
pub fn build_feedback(ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    let (cfg, profile, active) = setup(ctx)?;
    Ok(Box::new(FtsGovernor::feedback_only(
        &cfg, &active, &profile,
    )))
}

/// Factory entry `ffmpc`: feedback plus the FF-MPC on the on-line solver.
pub fn build_ffmpc(ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    let (cfg, profile, active) = setup(ctx)?;
    let mpc = FfMpc::new(&cfg, &active, cfg.ffmpc.look_ahead);
    let solver = online_backend(
        &mpc.qp,
        online_settings(&cfg.ffmpc),
        Some(mpc.horizon_layout()),
    )
    .map_err(|e| {
        invalid(
            "governor.fts.ffmpc",
            e.to_string(),
            "solver settings the QP solver accepts",
        )
    })?;
    Ok(Box::new(FtsGovernor::with_ffmpc(
        &cfg, &active, &profile, mpc, solver,
    )))
}
