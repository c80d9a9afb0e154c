//! The JSON summary of `tools experiment contour` (stable keys): one run's
//! [`Summary`], and one type per part (`--only`): the runs of figures
//! 4.7-4.10 with the constant-feed baseline, the `f_max` sweep (figures
//! 4.11-4.12), the horizon sweep (figure 4.13) and Table 4.1.

use std::collections::BTreeMap;

use controller::mpc::contour::Tightening;
use serde::Serialize;

use super::table41::Timing;
use crate::experiment::common::Quantiles;

/// Figures of one run.
#[derive(Clone, Debug, Serialize)]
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
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Violations {
    /// Exact contour error above the bound.
    pub contour: usize,
    /// Axis velocity (over a tick) above the bound.
    pub velocity: usize,
    /// Drive clamped (the feedback asked for more than the bound).
    pub drive: usize,
}

impl std::ops::AddAssign for Violations {
    fn add_assign(&mut self, o: Self) {
        self.contour += o.contour;
        self.velocity += o.velocity;
        self.drive += o.drive;
    }
}

/// QP figures of a run.
#[derive(Clone, Debug, Default, Serialize)]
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
    pub status: BTreeMap<String, usize>,
}

/// The whole summary; a part left out by `--only` leaves out its keys.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ContourReport {
    /// Nominal, mismatch and baseline runs (figures 4.7-4.10).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub runs: Option<Runs>,
    /// Figures 4.11-4.12.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fmax_sweep: Option<Vec<FmaxRun>>,
    /// Figure 4.13.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon_sweep: Option<Vec<HorizonPoint>>,
    /// Table 4.1: the four offline rows, then the on-line row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub table41: Option<Vec<Table41Row>>,
}

/// The runs part: the nominal run's [`Summary`] at the top level of the
/// JSON, the others under their keys.
#[derive(Clone, Debug, Serialize)]
pub struct Runs {
    /// Heap allocations in the nominal run's ticks after the first ten.
    pub loop_allocations: u64,
    /// The nominal run (the model, no noise).
    #[serde(flatten)]
    pub nominal: Summary,
    /// Drive gain and resonances +10 %, with the preset's noise.
    pub mismatch: Summary,
    /// What makes the mismatch run's figures (full form only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mismatch_parts: Option<MismatchParts>,
    /// The largest constant feed keeping the bounds.
    pub baseline_constant_feed: Baseline,
}

/// The mismatch run taken apart.
#[derive(Clone, Debug, Serialize)]
pub struct MismatchParts {
    /// The model error alone (no noise).
    pub model_error_only: Summary,
    /// The noise alone (the model's plant).
    pub noise_only: Summary,
    /// The baseline's feed on the mismatch + noise plant: what the noise
    /// does without the MPC.
    pub constant_feed_mismatch_noise: Summary,
}

/// The constant-feed baseline on the nominal plant.
#[derive(Clone, Debug, Serialize)]
pub struct Baseline {
    /// The feed, length unit / s.
    pub feed: f64,
    /// Its cycle time, s.
    pub cycle_time_s: Option<f64>,
    /// Its run.
    pub summary: Summary,
    /// The bounds it keeps.
    pub limits: &'static str,
    /// The largest feed keeping only the contour and drive bounds.
    pub contour_and_drive_only: LooseBaseline,
}

/// The baseline without the axis-velocity bound.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LooseBaseline {
    /// The feed, length unit / s.
    pub feed: f64,
    /// Its cycle time, s.
    pub cycle_time_s: Option<f64>,
    /// Its largest axis velocity over a tick.
    pub max_axis_velocity: f64,
}

/// One run of the `f_max` sweep.
#[derive(Clone, Debug, Serialize)]
pub struct FmaxRun {
    /// The maximum feed, length unit / s.
    pub f_max: f64,
    /// The run.
    pub summary: Summary,
}

/// One horizon of the sweep, over its repeats.
#[derive(Clone, Debug, Serialize)]
pub struct HorizonPoint {
    /// Horizon, s.
    pub horizon_s: f64,
    /// Down-sampling ratio.
    pub downsample: usize,
    /// Cycle time per repeat, s (null: unfinished).
    pub cycle_time_s: Vec<f64>,
    /// Largest contour error per repeat.
    pub max_contour_error: Vec<f64>,
    /// Ticks over each bound, over the repeats.
    pub violations: Violations,
    /// The plant of the repeats.
    pub plant: &'static str,
    /// The planner's tightening factors (printed, not in the JSON).
    #[serde(skip)]
    pub tightening: Tightening,
}

/// One row of Table 4.1.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Table41Row {
    /// A solver variant on recorded QPs.
    Offline(OfflineRow),
    /// The full horizon in the closed loop.
    Online(OnlineRow),
}

/// A solver variant timed on the recorded QP sequence.
#[derive(Clone, Debug, Serialize)]
pub struct OfflineRow {
    /// The variant.
    pub solver: &'static str,
    /// Solves per second (wall clock).
    pub hz: f64,
    /// Solves per second (thread CPU time).
    pub hz_cpu: f64,
    /// Table 4.1's figure.
    pub dissertation_hz: f64,
    /// `hz / dissertation_hz`.
    pub ratio: f64,
    /// `hz_cpu / dissertation_hz`.
    pub ratio_cpu: f64,
    /// The timing.
    pub timing: Timing,
    /// QP variables.
    pub variables: usize,
    /// QP inequality rows.
    pub rows: usize,
    /// Down-sampling ratio.
    pub alpha: usize,
}

/// The full 50-step horizon solved on line in the loop.
#[derive(Clone, Debug, Serialize)]
pub struct OnlineRow {
    /// The variant.
    pub solver: &'static str,
    /// Solves per second, `1 / median solve`.
    pub hz: f64,
    /// Solve time over the ticks that solved, ns.
    pub solve_ns: Quantiles,
    /// Governor step time, ns.
    pub step_ns: Quantiles,
    /// QP variables.
    pub variables: usize,
    /// QP inequality rows.
    pub rows: usize,
    /// Down-sampling ratio.
    pub alpha: usize,
    /// Ticks that followed the fallback plan.
    pub fallbacks: usize,
    /// Cycle time, s.
    pub cycle_time_s: Option<f64>,
    /// The p99.9 step time is below the period.
    pub fits_in_tick: bool,
    /// Median QP iterations (printed, not in the JSON).
    #[serde(skip)]
    pub iterations_median: f64,
    /// Ticks of the run (printed, not in the JSON).
    #[serde(skip)]
    pub ticks: usize,
}
