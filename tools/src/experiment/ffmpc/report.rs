//! The JSON summary of `tools experiment ffmpc` (stable keys): the
//! tool-tip error and limit checks of each run (figures 3.8-3.13), the
//! section 3.2 convergence check, the baseline variants and the per-solve
//! times of the on-line solver and Clarabel.

use std::collections::BTreeMap;

use controller::mpc::fts::Quantity;
use serde::Serialize;

/// One constrained quantity of a run against its limit.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Violation {
    /// Samples over the limit.
    pub count: usize,
    /// Largest `|value| - limit` (0 when never exceeded).
    pub worst_excess: f64,
    /// Largest `|value|`.
    pub peak: f64,
    /// The limit.
    pub limit: f64,
}

/// One closed-loop run.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// 2-norm of the tool-tip error, m (figure 3.8).
    pub error_2norm: f64,
    /// Largest absolute tool-tip error, m.
    pub error_max: f64,
    /// Per `<stage>.<quantity>`.
    pub violations: BTreeMap<String, Violation>,
    /// QPs that did not converge within the cap.
    pub unsolved_qps: usize,
}

impl RunSummary {
    /// Samples over the limit of `q`, over every stage.
    pub fn count(&self, q: Quantity) -> usize {
        let suffix = format!(".{}", q.key());
        self.violations
            .iter()
            .filter(|(key, _)| key.ends_with(&suffix))
            .map(|(_, v)| v.count)
            .sum()
    }

    /// Samples over any limit.
    pub fn total_count(&self) -> usize {
        self.violations.values().map(|v| v.count).sum()
    }
}

/// Feedback only and FF-MPC on the same stages.
#[derive(Clone, Debug, Serialize)]
pub struct CaseSummary {
    /// The cascade alone (figure 3.1).
    pub feedback_only: RunSummary,
    /// The cascade with the FF-MPC (figure 3.2).
    pub ffmpc: RunSummary,
    /// FF-MPC error 2-norm over feedback only.
    pub ratio_error_2norm: f64,
}

/// One look-ahead of the section 3.2 convergence check.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct NdRun {
    /// Look-ahead `n_d`.
    pub nd: usize,
    /// The feedforward stayed bounded.
    pub converged: bool,
    /// Largest feedforward over the last quarter, V (JSON null when it is
    /// not finite, as for every non-finite number).
    pub ff_peak_late: f64,
    /// Largest tool-tip error over the last quarter, m (null when not
    /// finite).
    pub error_max_late: f64,
}

/// One baseline variant (dual stage), with and without the FF-MPC.
#[derive(Clone, Debug, Serialize)]
pub struct BaselineVariant {
    /// Its name.
    pub variant: &'static str,
    /// Integrators with anti-windup.
    pub anti_windup: bool,
    /// With the repetitive compensators.
    pub repetitive: bool,
    /// The cascade alone.
    pub feedback_only: RunSummary,
    /// With the FF-MPC.
    pub ffmpc: RunSummary,
    /// FF-MPC error 2-norm over feedback only.
    pub ratio_error_2norm: f64,
}

/// Per-solve times of one solver over the QP sequence, ns.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SolveStats {
    /// Solves.
    pub count: usize,
    /// Median solve time.
    pub median: u64,
    /// 99 % solve time.
    pub p99: u64,
    /// Longest solve.
    pub max: u64,
    /// Solves that failed.
    pub failed: usize,
    /// Median iterations.
    pub iterations_median: u32,
    /// Most iterations.
    pub iterations_max: u32,
    /// Mean iterations (working-set changes for the active set).
    pub iterations_mean: f64,
}

/// How far Clarabel's solutions were from ours over the QP sequence.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Agreement {
    /// Largest `|z_ours - z_clarabel|`.
    pub max_disagreement: f64,
    /// Largest difference of the applied first elements (`u3(t)`, `u4(t)`,
    /// volts): what reaches the plant.
    pub max_disagreement_applied: f64,
}

/// The solver study: the same QPs solved by each solver.
#[derive(Clone, Debug, Serialize)]
pub struct SolverTimes {
    /// The interior point, shifted warm start.
    pub ours: Option<SolveStats>,
    /// Ours, unshifted warm start.
    pub ours_unshifted: Option<SolveStats>,
    /// Ours, cold.
    pub ours_cold: Option<SolveStats>,
    /// The dual active set, warm from the last tick's working set (the
    /// daemon's, see `controller::mpc::backend::backend`).
    pub active_set: Option<SolveStats>,
    /// The dual active set, cold.
    pub active_set_cold: Option<SolveStats>,
    /// Clarabel.
    pub clarabel: Option<SolveStats>,
    /// The method the configuration runs (`ipm` or `active-set`).
    pub method: &'static str,
    /// Clarabel's median over the configured method's.
    pub speedup_median: f64,
    /// How far apart the solutions were.
    #[serde(flatten)]
    pub agreement: Agreement,
    /// `[variables, inequalities]`.
    pub qp_size: [usize; 2],
    /// The solvers' tolerance.
    pub tolerance: f64,
}

impl SolverTimes {
    /// The figures of the method the configuration runs.
    pub fn configured(&self) -> &Option<SolveStats> {
        if self.method == "active-set" {
            &self.active_set
        } else {
            &self.ours
        }
    }
}

/// The JSON summary.
#[derive(Clone, Debug, Serialize)]
pub struct FfmpcReport {
    /// Profile samples (ticks of every run).
    pub samples: usize,
    /// Sampling period, s.
    pub dt: f64,
    /// FF-MPC horizon, samples.
    pub horizon: usize,
    /// FF-MPC look-ahead, samples.
    pub look_ahead: usize,
    /// The dual stage at the top level.
    #[serde(flatten)]
    pub dual_stage: CaseSummary,
    /// The linear motor alone.
    pub single_stage: CaseSummary,
    /// Section 3.2, `n_d` = 0..=4.
    pub nd_sweep: Vec<NdRun>,
    /// The baseline variants.
    pub baseline_variants: Vec<BaselineVariant>,
    /// Per-solve times.
    pub solve_ns: SolverTimes,
}
