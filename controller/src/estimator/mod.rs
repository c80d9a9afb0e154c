//! Position and velocity estimation from encoder edges (chapter 2).
//!
//! The loop gathers, per tick, every edge received since the previous tick
//! into an [`EdgeBatch`] and calls [`Estimator::update`]; after it has chosen
//! the command it calls [`Estimator::apply_input`] so model-based estimators
//! know the input held from then on. Implementations allocate in their
//! constructor only.
//!
//! The estimators, each in its own file, and their stable names:
//!
//! | name | module | dissertation |
//! |---|---|---|
//! | `quantized` | [`Quantized`] | the raw encoder |
//! | `kalman` | [`kalman`] | eq. 2.3, fixed rate on the quantized count |
//! | `curve_fit_r1`, `curve_fit_r3` | [`curve_fit`] | figure 2.7 |
//! | `event_based` | [`continuity`] (order 0, [`ContinuitySettings::event_based`]) | sections 2.2-2.3 (eq. 2.4 + the coarse observer, [`coarse`]) |
//! | `continuity_pos`, `continuity_pos_vel`, `continuity_pos_vel_r3`, `continuity_pos_vel_acc` | [`continuity`] | sections 2.4-2.5, eqs. 2.5-2.8 |
//!
//! [`select::build`] picks one by kind for a plant description; the shared
//! model, propagation and quantization convention are in [`model`].

use shared_msgs::{Edge, MAX_AXES};

pub mod coarse;
pub mod continuity;
pub mod curve_fit;
pub mod kalman;
pub mod model;
pub mod select;

pub use coarse::CoarseGain;
pub use continuity::{Continuity, ContinuitySettings};
pub use curve_fit::CurveFit;
pub use kalman::{Kalman, KalmanSettings};
pub use select::{EstimatorConfig, EstimatorKind, SUPPORTED, build};

/// Bits of [`Estimate::status`] (0 = nominal), shared by every estimator.
pub mod status {
    /// The estimate diverged (non-finite, or outside the measured band by
    /// more than the configured counts) and was restarted from the
    /// measurement this tick.
    pub const DIVERGED: u32 = 1 << 0;
    /// The coarse observer (section 2.3) pulled the estimate back into the
    /// measured band this tick.
    pub const COARSE_OBSERVER: u32 = 1 << 1;
    /// A correction was skipped: `A_e M A_e' + R` was singular.
    pub const SINGULAR: u32 = 1 << 2;
    /// Edge timestamps were lost (batch or frame overflow) this tick.
    pub const LOST_EDGES: u32 = 1 << 3;
    /// The time since the last update was too long to propagate; restarted.
    pub const GAP: u32 = 1 << 4;
    /// A divergence this tick was contained by the fallback (the estimate
    /// moved onto the measured band, the event-based form for the next
    /// edges) rather than a restart at rest.
    pub const FALLBACK: u32 = 1 << 5;
}

/// What an estimator did since it was built, for telemetry and reports
/// (all zero for estimators without a divergence guard).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EstimatorStats {
    /// Divergences detected: the estimate left the measured band by more
    /// than `divergence-counts`, or the state became non-finite.
    pub divergences: u64,
    /// Fallbacks, after a divergence or an edge whose prior lay further than
    /// [`continuity::INNOVATION_COUNTS`] from its boundary: the outputs moved to the
    /// nearest point of the measured band (no jump past it), the covariance
    /// reset, the next [`continuity::FALLBACK_EDGES`] edges corrected in the
    /// event-based form.
    pub fallbacks: u64,
    /// Divergences answered by a restart at rest from the count (a
    /// non-finite state, or a divergence inside a fallback).
    pub restarts: u64,
}

/// Why an estimator cannot be built (set-up time only).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// The plant's dimensions do not match the instantiation.
    #[error(
        "estimator built for (states, inputs, outputs) = {built:?}, but the plant model gives {states} states (with any disturbance states), {inputs} inputs, {outputs} outputs"
    )]
    Size {
        /// Estimator states the plant needs.
        states: usize,
        /// Plant inputs.
        inputs: usize,
        /// Plant outputs.
        outputs: usize,
        /// What was instantiated.
        built: (usize, usize, usize),
    },
    /// No instantiation exists for the plant's dimensions.
    #[error(
        "no estimator is compiled for {states} estimator states (plant plus disturbance states), {inputs} inputs, {outputs} outputs; supported: {supported}"
    )]
    Unsupported {
        /// Estimator states (plant plus disturbance states).
        states: usize,
        /// Plant inputs.
        inputs: usize,
        /// Plant outputs.
        outputs: usize,
        /// The supported sizes.
        supported: &'static str,
    },
    /// A setting is out of range (the key relative to
    /// `[estimator.subcount]`).
    #[error("estimator setting {0}")]
    Setting(#[from] crate::validate::Invalid),
    /// An unknown estimator name.
    #[error(
        "unknown estimator `{0}`; one of quantized, kalman, curve_fit_r1, curve_fit_r3, event_based, continuity_pos, continuity_pos_vel, continuity_pos_vel_r3, continuity_pos_vel_acc"
    )]
    UnknownKind(String),
}

/// Edges one axis can carry in one tick's batch. More set
/// [`EdgeBatch::overflow`] for that axis (the newest are kept).
pub const MAX_TICK_EDGES: usize = 256;

/// Everything the encoders said since the previous tick.
#[derive(Clone, Debug, Default)]
pub struct EdgeBatch {
    /// Axes in use.
    pub n_axes: usize,
    /// Per axis, oldest first, timestamps in ns on the loop's clock.
    pub edges: [heapless::Vec<Edge, MAX_TICK_EDGES>; MAX_AXES],
    /// Per axis, true if edges were dropped (frame or batch overflow, lost
    /// frames): the count is still right, some timestamps are missing.
    pub overflow: [bool; MAX_AXES],
    /// Per axis, the count at `frame_t_ns`.
    pub counts: [i64; MAX_AXES],
    /// Latch time of the newest frame, ns.
    pub frame_t_ns: u64,
}

impl EdgeBatch {
    /// Empty the batch for the next tick; counts and frame time are kept.
    pub fn clear(&mut self) {
        for e in &mut self.edges {
            e.clear();
        }
        self.overflow = [false; MAX_AXES];
    }

    /// Append an edge to `axis`, dropping the oldest when full.
    pub fn push(&mut self, axis: usize, edge: Edge) {
        let v = &mut self.edges[axis];
        if let Err(edge) = v.push(edge) {
            v.remove(0);
            // Cannot fail: one slot was just freed.
            let _ = v.push(edge);
            self.overflow[axis] = true;
        }
        self.counts[axis] = edge.count;
    }
}

/// An estimate at a tick, in the plant's length unit (and per second).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    /// Position per output.
    pub position: [f64; MAX_AXES],
    /// Velocity per output.
    pub velocity: [f64; MAX_AXES],
    /// Estimator-specific status word, 0 when nominal; see each estimator.
    pub status: u32,
}

/// A feedback source: turns encoder edges into position and velocity.
pub trait Estimator: Send {
    /// Short stable name, as used in configs and reports.
    fn name(&self) -> &'static str;

    /// Start (or restart after a fault) at `t_ns` with the given counts, at
    /// rest.
    fn reset(&mut self, t_ns: u64, counts: &[i64]);

    /// Process the batch and write the estimate at the tick time `t_ns`
    /// (>= every edge time in the batch).
    fn update(&mut self, t_ns: u64, batch: &EdgeBatch, out: &mut Estimate);

    /// The input `u` (one per plant input) is held from `t_ns` on.
    fn apply_input(&mut self, t_ns: u64, u: &[f64]);

    /// Divergences, fallbacks and restarts since construction.
    fn stats(&self) -> EstimatorStats {
        EstimatorStats::default()
    }
}

/// Count times resolution; velocity by backward difference over the tick.
/// The baseline every other estimator is compared with.
#[derive(Clone, Debug)]
pub struct Quantized {
    resolution: [f64; MAX_AXES],
    n_axes: usize,
    last_pos: [f64; MAX_AXES],
    last_t_ns: Option<u64>,
}

impl Quantized {
    /// One resolution (length per count) per axis.
    ///
    /// # Panics
    /// If more than [`MAX_AXES`] resolutions are given.
    pub fn new(resolution: &[f64]) -> Self {
        assert!(resolution.len() <= MAX_AXES, "at most {MAX_AXES} axes");
        let mut r = [0.0; MAX_AXES];
        r[..resolution.len()].copy_from_slice(resolution);
        Self {
            resolution: r,
            n_axes: resolution.len(),
            last_pos: [0.0; MAX_AXES],
            last_t_ns: None,
        }
    }
}

impl Estimator for Quantized {
    fn name(&self) -> &'static str {
        "quantized"
    }

    fn reset(&mut self, t_ns: u64, counts: &[i64]) {
        for i in 0..self.n_axes {
            self.last_pos[i] = counts[i] as f64 * self.resolution[i];
        }
        self.last_t_ns = Some(t_ns);
    }

    fn update(&mut self, t_ns: u64, batch: &EdgeBatch, out: &mut Estimate) {
        let dt = self
            .last_t_ns
            .map(|t0| t_ns.saturating_sub(t0) as f64 * 1e-9);
        for i in 0..self.n_axes {
            let pos = batch.counts[i] as f64 * self.resolution[i];
            out.position[i] = pos;
            out.velocity[i] = match dt {
                Some(dt) if dt > 0.0 => (pos - self.last_pos[i]) / dt,
                _ => 0.0,
            };
            self.last_pos[i] = pos;
        }
        self.last_t_ns = Some(t_ns);
        out.status = 0;
    }

    fn apply_input(&mut self, _t_ns: u64, _u: &[f64]) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantized_is_count_times_resolution_with_backward_difference() {
        let mut q = Quantized::new(&[5e-9, 1e-6]);
        q.reset(0, &[0, 0]);
        let mut b = EdgeBatch {
            n_axes: 2,
            ..Default::default()
        };
        b.push(
            0,
            Edge {
                t_ns: 100,
                count: 1,
            },
        );
        b.push(
            0,
            Edge {
                t_ns: 200,
                count: 2,
            },
        );
        b.push(
            1,
            Edge {
                t_ns: 300,
                count: -1,
            },
        );
        let mut e = Estimate::default();
        q.update(1_000_000, &b, &mut e);
        assert_eq!(e.position[0], 2.0 * 5e-9);
        assert_eq!(e.position[1], -1e-6);
        assert!((e.velocity[0] - 1e-5).abs() < 1e-18);
        assert!((e.velocity[1] + 1e-3).abs() < 1e-15);
    }

    #[test]
    fn batch_overflow_keeps_the_newest_edges() {
        let mut b = EdgeBatch {
            n_axes: 1,
            ..Default::default()
        };
        for i in 0..(MAX_TICK_EDGES as i64 + 3) {
            b.push(
                0,
                Edge {
                    t_ns: i as u64,
                    count: i + 1,
                },
            );
        }
        assert!(b.overflow[0]);
        assert_eq!(b.edges[0].len(), MAX_TICK_EDGES);
        assert_eq!(b.edges[0][0].count, 4);
        assert_eq!(b.counts[0], MAX_TICK_EDGES as i64 + 3);
        b.clear();
        assert!(!b.overflow[0] && b.edges[0].is_empty());
    }
}
