//! The fast tool servo (chapter 3) as the daemon's reference governor:
//! governor kinds `fts-feedback` (the master-slave feedback of figure 3.1)
//! and `ffmpc` (the same loops plus the FF-MPC feedforward of figure 3.2),
//! both configured by `[governor.fts]` (see [`super::settings`]).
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
//!   on-line solver ([`crate::mpc::backend::Fixed`], warm-started by
//!   residual regulation from the previous plan shifted one sample). A
//!   solve that does not converge applies the solver's best iterate if it
//!   is within `solver.accept-tolerance` (default: any finite point; the
//!   nominal model stays consistent with what was applied) and sets
//!   `fallback`; a non-finite or refused one applies no feedforward.
//!
//! The robust laws themselves are the daemon's PID (`[[feedback.axis]]`).
//! Nothing here allocates after construction.

use nalgebra::DVector;

use super::ffmpc::FfMpc;
use super::loops::Repetitive;
use super::system::FtsConfig;
use crate::estimator::Estimate;
use crate::governor::{Governor, QpStats, Setpoint};
use crate::mpc::backend::{QpBackend, SolveReport};
use crate::validate::Invalid;

/// The FF-MPC part of the governor.
struct Feedforward {
    mpc: FfMpc,
    solver: Box<dyn QpBackend>,
    accept_tolerance: f64,
    z: DVector<f64>,
    ff: Vec<f64>,
    last: SolveReport,
}

/// The FTS governor (module docs).
pub struct FtsGovernor {
    profile: Box<[f64]>,
    axes: Vec<usize>,
    reps: Vec<Option<Repetitive>>,
    ff: Option<Feedforward>,
    /// Steps taken since the start (or the last reset): the profile's
    /// sample index. Not the tick: in real time a tick skipped after an
    /// overrun would move the profile on by a period while the repetitive
    /// compensators' delay lines and the FF-MPC's nominal model, which
    /// advance once per step, stayed where they were; every skip put them
    /// a period further out of step with the reference, and the motor loop
    /// ran away (the `fts` preset latched `following_error` in real time).
    /// A skipped tick now delays the profile by a period instead.
    steps: usize,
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
            steps: 0,
            dt: cfg.dt,
        }
    }

    /// Feedback plus the FF-MPC `mpc` (built for the same active stages)
    /// solved by `solver` (with `Q` and `G` loaded, see
    /// [`super::QpData::backend`]); a solution violating a normalised row by
    /// more than `cfg.ffmpc.solver.accept-tolerance` is not applied.
    ///
    /// # Panics
    /// If `profile` is empty or `mpc` has another number of stages.
    pub fn with_ffmpc(
        cfg: &FtsConfig,
        active: &[usize],
        profile: &[f64],
        mpc: FfMpc,
        solver: Box<dyn QpBackend>,
    ) -> Self {
        assert_eq!(mpc.stages(), active.len(), "FF-MPC built for other stages");
        let nz = mpc.qp.q.len();
        let mut g = Self::feedback_only(cfg, active, profile);
        g.ff = Some(Feedforward {
            mpc,
            solver,
            accept_tolerance: cfg.ffmpc.solver.accept_tolerance,
            z: DVector::zeros(nz),
            ff: vec![0.0; active.len()],
            last: SolveReport::default(),
        });
        g
    }

    /// The governor of `cfg` over all its stages: `fts-feedback`, or with
    /// `ffmpc` the FF-MPC on the on-line solver (time budgets only with
    /// `deadlines`, i.e. in real time). Errors name the key relative to
    /// `[governor.fts]`.
    pub fn build(cfg: &FtsConfig, ffmpc: bool, deadlines: bool) -> Result<Self, Invalid> {
        let profile = cfg.profile()?;
        let active: Vec<usize> = (0..cfg.stages.len()).collect();
        if !ffmpc {
            return Ok(Self::feedback_only(cfg, &active, &profile));
        }
        let mpc = FfMpc::new(cfg, &active, cfg.ffmpc.look_ahead);
        let solver = mpc
            .qp
            .backend(&cfg.ffmpc.solver, deadlines, Some(mpc.horizon_layout()))
            .map_err(|e| e.under("ffmpc.solver"))?;
        Ok(Self::with_ffmpc(cfg, &active, &profile, mpc, solver))
    }

    /// The FF-MPC inside, if any.
    pub fn mpc(&self) -> Option<&FfMpc> {
        self.ff.as_ref().map(|f| &f.mpc)
    }

    /// The last solve, if the governor runs the FF-MPC.
    pub fn last_solve(&self) -> Option<SolveReport> {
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
        self.steps = 0;
        for r in self.reps.iter_mut().flatten() {
            r.reset();
        }
        if let Some(f) = &mut self.ff {
            f.mpc.reset();
            f.solver.reset();
        }
    }

    fn step(&mut self, _tick: u64, _t_ns: u64, estimate: &Estimate, out: &mut Setpoint) {
        let k = self.steps.min(self.profile.len() - 1);
        self.steps = self.steps.saturating_add(1);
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
            f.mpc.qp.load_sample(f.solver.as_mut());
            let s = f.solver.solve();
            f.z.as_mut_slice().copy_from_slice(f.solver.solution());
            if !(s.violation <= f.accept_tolerance && f.z.iter().all(|v| v.is_finite())) {
                f.z.fill(0.0);
            }
            f.mpc.advance(&f.z, &mut f.ff);
            for (s, &ax) in self.axes.iter().enumerate() {
                out.feedforward[ax] += f.ff[s];
            }
            out.fallback = !s.solved;
            out.qp = QpStats::from(s);
            f.last = s;
        }
        out.path_param = k as f64 * self.dt;
        out.done = k + 1 >= self.profile.len();
    }
}
