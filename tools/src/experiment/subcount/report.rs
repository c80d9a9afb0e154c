//! The JSON summary of `tools experiment subcount` (stable keys): one type
//! per table or figure group of section 2.7.

use std::collections::BTreeMap;

use serde::Serialize;

/// Per estimator, metrics over the speeds (figures 2.11-2.12).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Metrics {
    /// Position RMS error per speed, um (eq. 2.10).
    pub pos_rms: Vec<f64>,
    /// Position correlation per speed (eq. 2.11).
    pub pos_corr: Vec<f64>,
    /// Velocity RMS error per speed, um/ms (eq. 2.12).
    pub vel_rms: Vec<f64>,
    /// Velocity correlation per speed (eq. 2.13).
    pub vel_corr: Vec<f64>,
    /// Ticks on which the estimator diverged (and contained it), per speed.
    pub divergences: Vec<u64>,
    /// Ticks with a fallback (estimate moved onto the measured band,
    /// event-based form for a few edges) after a divergence or an edge
    /// more than a count from the prior, per speed.
    pub fallbacks: Vec<u64>,
}

/// One row of table 2.3.
#[derive(Debug, Clone, Serialize)]
pub struct OrderRow {
    /// Continuity order.
    pub order: usize,
    /// Position RMS error in counts (with the divergence guard in effect).
    pub pos_rms_counts: f64,
    /// True if the estimator diverged at least once.
    pub diverged: bool,
    /// Restarts after divergence.
    pub divergences: u64,
    /// Corrections skipped as singular.
    pub singular: u64,
}

/// Table 2.3 for one model structure.
#[derive(Debug, Clone, Serialize)]
pub struct OrderVariant {
    /// `translational` (the SISO translational element, as the
    /// dissertation's table) or `mimo` (the whole plant).
    pub plant: String,
    /// Disturbance states per input (0, 1 or 2).
    pub disturbance_order: usize,
    /// `R` of every row: `zero` (eq. 2.7 as printed, every row exact) or
    /// `covariance` (eq. 2.8: the continuity rows weighted by the
    /// uncertainty the estimate had at the anchor, the edge row exact).
    pub r: &'static str,
    /// Estimator states (plant plus disturbance).
    pub states: usize,
    /// Orders 1, 2, 3.
    pub rows: Vec<OrderRow>,
}

/// Figures 2.13-2.14.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoop {
    /// RMS of the true tracking error with quantized feedback.
    pub quantized_rms: f64,
    /// RMS of the true tracking error with `continuity_pos_vel` feedback.
    pub estimated_rms: f64,
    /// `estimated_rms / quantized_rms`.
    pub ratio: f64,
    /// The same PID on the 5 nm encoder: what the stage's disturbance and
    /// the PID alone leave, the floor for any coarse feedback.
    pub fine_rms: f64,
    /// Unit of the RMS values.
    pub unit: &'static str,
    /// Ramp speed, um/ms.
    pub speed_um_per_ms: f64,
}

/// Figures 2.15-2.16.
#[derive(Debug, Clone, Default, Serialize)]
pub struct QuantizationSweep {
    /// Encoder resolutions, um.
    pub resolution_um: Vec<f64>,
    /// Tracking RMS with quantized feedback, um.
    pub quantized_rms: Vec<f64>,
    /// Tracking RMS with `continuity_pos_vel` feedback, um.
    pub estimated_rms: Vec<f64>,
    /// Velocity RMS error of the quantized feedback, um/ms.
    pub quantized_vel_rms: Vec<f64>,
    /// Velocity RMS error of the estimate, um/ms.
    pub estimated_vel_rms: Vec<f64>,
    /// Ramp speed, um/ms.
    pub speed_um_per_ms: f64,
}

/// The section 2.7 claims as pass/fail checks.
#[derive(Debug, Clone, Serialize)]
pub struct Targets {
    /// `continuity_pos_vel` position RMS / `quantized`, per speed.
    pub pos_ratio: Vec<f64>,
    /// Every ratio <= 0.5.
    pub pos_ratio_ok: bool,
    /// `continuity_pos_vel` velocity RMS below every baseline (quantized,
    /// kalman, both curve fits, event_based) at every speed.
    pub vel_below_baselines: bool,
    /// The same without `event_based` (the fixed-rate and curve-fitting
    /// methods).
    pub vel_below_fixed_rate_and_curve_fit: bool,
    /// `continuity_pos_vel` position RMS below `curve_fit_r3` at >= 16 um/ms.
    pub beats_curve_fit_r3_fast: bool,
    /// Closed-loop ratio <= 0.55.
    pub closed_loop_ok: bool,
}

/// Ratios of one estimator's RMS errors to a baseline's, per speed.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Ratio {
    /// Position RMS ratio.
    pub pos: Vec<f64>,
    /// Velocity RMS ratio.
    pub vel: Vec<f64>,
}

/// The emulated stage, as the report records it.
#[derive(Debug, Clone, Serialize)]
pub struct Stage {
    /// Its name.
    pub name: String,
    /// `--ideal`: the stage is the model, without disturbance.
    pub ideal: bool,
    /// Its dynamics are exactly the model's.
    pub identical_model: bool,
    /// `sim.input-disturbance`, input unit.
    pub input_disturbance: f64,
    /// `sim.input-disturbance-correlation-s`.
    pub input_disturbance_correlation_s: f64,
}

/// The JSON summary (stable keys).
#[derive(Debug, Clone, Serialize)]
pub struct SubcountReport {
    /// Name of the model the estimators use.
    pub plant: String,
    /// The emulated stage.
    pub stage: Stage,
    /// Coarse encoder resolution per output, m.
    pub resolution_m: Vec<f64>,
    /// Seed of the plant's noise and jitter.
    pub seed: u64,
    /// Quick (CI) form (`--quick`; the key keeps its first name).
    pub short: bool,
    /// Ramp speeds, um/ms.
    pub speeds_um_per_ms: Vec<f64>,
    /// Per estimator name.
    pub estimators: BTreeMap<String, Metrics>,
    /// `ratios.<estimator>.<baseline>`: RMS ratios per speed against
    /// `quantized`, `kalman`, `curve_fit_r1`, `curve_fit_r3`, `event_based`.
    pub ratios: BTreeMap<String, BTreeMap<String, Ratio>>,
    /// Table 2.3: orders 1 to 3 with `R = 0` on the translational element
    /// with disturbance states (the first of `continuity_order_variants`).
    pub continuity_order: Vec<OrderRow>,
    /// Table 2.3 for every model structure.
    pub continuity_order_variants: Vec<OrderVariant>,
    /// Figures 2.13-2.14.
    pub closed_loop: ClosedLoop,
    /// Figures 2.15-2.16.
    pub quantization_sweep: QuantizationSweep,
    /// The targets.
    pub targets: Targets,
}
