//! Sub-count estimation with continuity constraints (sections 2.4-2.5).
//!
//! Between events the state is propagated with the truncated Taylor series
//! of eq. 2.5 (order `l`) and the applied input. At every encoder edge the
//! state is corrected by eq. 2.7,
//!
//! ```text
//! x^ = x- + K (b_e - A_e x-),   K = M A_e' (A_e M A_e' + R)^-1
//! ```
//!
//! the correction of least error covariance `M` that satisfies
//!
//! * row 0, eq. 2.4: the output equals the edge's boundary at the edge time;
//! * rows 1..=order, the continuity conditions: the corrected trajectory,
//!   propagated back to the anchor `t_i` (the previous tick or correction,
//!   the dissertation's `t_i*`), has the same position (order 1), velocity
//!   (order 2) and acceleration (order 3) as the estimate had there. The rows
//!   are `C A^k sum_j A^j (-dt)^j / j!`, exactly eq. 2.7's `A_e`;
//! * multi-trigger rows, eq. 2.6: the corrected trajectory also passes
//!   through the previous `r - 1` edges of the same encoder.
//!
//! `R = 0` enforces every row exactly (eq. 2.7 as printed); a non-zero `R`
//! (eq. 2.8) relaxes them (the matrix-inversion-lemma form of eq. 2.8 is
//! algebraically the same `(A_e M A_e' + R)^-1`, which is what is solved
//! here, by Cholesky, falling back to LU when `R = 0` makes it
//! semi-definite). The presets take `R` from the covariance
//! ([`ContinuityR::Covariance`]): a continuity row fixes what the estimate
//! said at the anchor, which it knew only to its covariance there. With
//! `R = 0` a row treats that estimate as exact, and a residual `r` at an
//! edge `dt` after the anchor becomes a velocity change `r / dt` (order 1)
//! or an acceleration `2 r / dt^2` (order 2) of an anchor that is itself
//! uncertain: `tools experiment subcount` shows orders 2 and 3 diverge with
//! `R = 0` (table 2.3) and none does with the covariance `R`.

//! The multi-trigger rows need the trajectory *before* the correction at past
//! times. Instead of storing histories, each past edge keeps a
//! "shadow": the state it had then, propagated forward with the same inputs
//! but never corrected. (A continuity row needs no shadow: what the
//! estimate had at the anchor is the current trajectory there.) The current trajectory differs from a shadow by
//! `e^(A tau)` times their difference at the earlier time, so one
//! back-propagation matrix per row gives the residual exactly.
//!
//! After the edges of a tick the coarse observer of section 2.3
//! ([`super::coarse`]: clamp, covariance projection or, by default,
//! truncation of the prior to the measured band) keeps the estimate inside
//! the measured count band, which bounds an open-loop unstable model.
//!
//! With `order = 0` and `r = 1` this is the event-based correction of
//! section 2.2; [`ContinuitySettings::event_based`] builds that configuration.
//!
//! A state that becomes non-finite or leaves the measured band by more than
//! `divergence_counts` is *divergence* (table 2.3's order 3 shows why this
//! guard exists). It is contained, not just restarted: the estimate falls
//! back onto the band and to the event-based form for [`FALLBACK_EDGES`]
//! edges, then the continuity rows resume; only a non-finite state (or a
//! second divergence inside the fallback) restarts at rest. Each is counted
//! ([`EstimatorStats`]) and flagged ([`super::status::DIVERGED`],
//! [`super::status::FALLBACK`]).

use nalgebra::{SMatrix, SVector};
use shared_msgs::plant::PlantDescription;

use super::coarse::{CoarseGain, coarse_observe, coarse_project, coarse_truncate};
use super::model::{FilterState, MAX_TAYLOR_ORDER, Model, edge_position, for_each_edge};
use super::{EdgeBatch, Estimate, Estimator, EstimatorError, EstimatorStats, status};
use crate::validate::Invalid;

/// Largest number of triggers `r` in one correction (eq. 2.6).
pub const MAX_TRIGGERS: usize = 4;

/// Highest continuity order: position, velocity, acceleration.
pub const MAX_ORDER: usize = 3;

/// Rows of `A_e`: the edge, the continuity rows, the past edges. Unused rows
/// are zero with `R = 1`, so they change nothing.
const ROWS: usize = 1 + MAX_ORDER + MAX_TRIGGERS - 1;

/// What `R` of the constraint rows other than the edge itself is (eq. 2.8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContinuityR {
    /// `(continuity_sigma * resolution)^2` on the continuity rows and the
    /// edge's `R` on the multi-trigger rows; all zero makes every row exact
    /// (eq. 2.7 with `R = 0`).
    Fixed,
    /// Each row as uncertain as what it constrains. A continuity row of
    /// order `k` fixes the anchor's `k`-th derivative to what the estimate
    /// said there, which was known to `C A^k P_anchor A'^k C'` (the
    /// covariance the estimate had at the anchor): that is its `R`. A
    /// multi-trigger row asks the back-propagated trajectory to pass through
    /// an edge `tau` ago, which the model can do only up to the process noise
    /// over `tau`: `R = edge R + C e^(-A tau) (Q tau) e^(-A' tau) C'`. The
    /// fixed `continuity_sigma` terms are added on top.
    Covariance,
}

/// Settings of a continuity-constrained estimator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContinuitySettings {
    /// Continuity order: 0 none (eq. 2.4 only), 1 position, 2 position and
    /// velocity, 3 up to acceleration.
    pub order: usize,
    /// Triggers `r` of eq. 2.6: the edge itself and `r - 1` previous edges of
    /// the same encoder.
    pub triggers: usize,
    /// Order `l` of the Taylor series of eq. 2.5.
    pub taylor_order: usize,
    /// Standard deviation of an edge row (sqrt R), counts, added in
    /// quadrature to `edge_noise`. Both 0 enforce it exactly.
    pub edge_sigma: f64,
    /// Standard deviation of an edge's position in the length unit: the
    /// encoder's interpolation noise and the timestamp jitter times the
    /// speed (a datasheet figure, independent of the resolution).
    pub edge_noise: f64,
    /// Standard deviation of the continuity rows (sqrt R of eq. 2.8):
    /// position in counts, velocity in counts/s, acceleration in counts/s^2.
    pub continuity_sigma: [f64; MAX_ORDER],
    /// What `R` of the continuity rows is.
    pub continuity_r: ContinuityR,
    /// Run the coarse observer of section 2.3 at every tick.
    pub coarse_observer: bool,
    /// Its gain `L`.
    pub coarse_gain: CoarseGain,
    /// Disturbance states per input when the model has them (see
    /// [`Model::with_disturbance_order`]): 1 or 2.
    pub disturbance_order: usize,
    /// Random-walk intensity of the input-disturbance states (input unit per
    /// sqrt(s)); the process noise that makes the covariance `M` grow.
    pub disturbance_sigma: f64,
    /// White input noise intensity (input unit times sqrt(s)).
    pub input_noise_sigma: f64,
    /// Relative uncertainty of the model's input gain (0.05: 5 %); see
    /// [`FilterState::set_gain_uncertainty`].
    pub gain_uncertainty: f64,
    /// Leaving the measured band by this many counts is divergence.
    pub divergence_counts: f64,
    /// An anchor closer than this to the edge is replaced by the one before
    /// (the continuity rows of a very short span are nearly the edge row).
    pub min_anchor_s: f64,
    /// Longest single Taylor step, s; longer spans are split.
    pub max_step_s: f64,
}

impl Default for ContinuitySettings {
    fn default() -> Self {
        Self::pos_vel()
    }
}

impl ContinuitySettings {
    /// Common values; `order` and `triggers` set by the named presets.
    /// Every value has a physical reason (the `pilm` stage of
    /// config/pilm.toml, inputs in volts, 38 m/s^2 per volt; the same
    /// reasons are written out in config/controller-pilm-subcount.toml),
    /// none is tuned per speed:
    ///
    /// * `edge_noise` 1.2 nm: the heads' 1 nm interpolation noise and 10 ns
    ///   of timestamp jitter at up to 64 mm/s (0.64 nm), in quadrature;
    /// * `disturbance_sigma` 0.05 V/sqrt(s): a force disturbance of 0.2 N rms
    ///   per motor (0.005 V) with a 20 ms correlation time has increments of
    ///   a random walk of intensity `sigma sqrt(2 / tau)`;
    /// * `gain_uncertainty` 5 %: mass and force constants identified to a few
    ///   per cent;
    /// * `input_noise_sigma` 0.1 mV sqrt(s): the amplifier's noise;
    /// * `continuity_r` [`ContinuityR::Covariance`]: eq. 2.8's `R` as the
    ///   uncertainty of what each row constrains, no free constant;
    /// * `coarse_gain` [`CoarseGain::Truncation`]: the band of the measured
    ///   count used as the measurement it is;
    /// * `taylor_order` 4: the local truncation error of eq. 2.5 over a 1 ms
    ///   step is below 1e-3 counts at 64 um/ms even if the 60 Hz yaw mode
    ///   carried the whole motion; orders 3 to 6 give the same RMS errors to
    ///   three digits in `tools experiment subcount`.
    const BASE: Self = Self {
        order: 2,
        triggers: 1,
        taylor_order: 4,
        edge_sigma: 0.0,
        edge_noise: 1.2e-9,
        continuity_sigma: [0.0; MAX_ORDER],
        continuity_r: ContinuityR::Covariance,
        coarse_observer: true,
        coarse_gain: CoarseGain::Truncation,
        disturbance_order: 1,
        disturbance_sigma: 0.05,
        input_noise_sigma: 1e-4,
        gain_uncertainty: 0.05,
        divergence_counts: 8.0,
        min_anchor_s: 50e-6,
        max_step_s: 1e-3,
    };

    /// `event_based` (sections 2.2-2.3): the position equality of eq. 2.4 at
    /// each edge with the least-covariance gain (eq. 2.7 with `A_e = C`, no
    /// continuity rows) and the coarse observer ([`super::coarse`]). The
    /// dissertation notes that its order-1 continuity estimator
    /// (`continuity_pos`) belongs to this family; `event_based` is its plain
    /// member, so the comparison shows what the continuity rows add.
    pub const fn event_based() -> Self {
        Self {
            order: 0,
            ..Self::BASE
        }
    }

    /// `continuity_pos`: order 1, one trigger.
    pub const fn pos() -> Self {
        Self {
            order: 1,
            ..Self::BASE
        }
    }

    /// `continuity_pos_vel`: order 2, one trigger.
    pub const fn pos_vel() -> Self {
        Self {
            order: 2,
            ..Self::BASE
        }
    }

    /// `continuity_pos_vel_r3`: order 2 over three triggers (eq. 2.6).
    pub const fn pos_vel_r3() -> Self {
        Self {
            order: 2,
            triggers: 3,
            ..Self::BASE
        }
    }

    /// Order `order` with one trigger and `R = 0` on every row (eq. 2.7 as
    /// printed): table 2.3. With `R = 0` a continuity row treats the
    /// estimate at the anchor as exact; see `tools experiment subcount` for
    /// what that does.
    pub const fn with_order(order: usize) -> Self {
        Self {
            order,
            edge_sigma: 0.0,
            edge_noise: 0.0,
            continuity_r: ContinuityR::Fixed,
            ..Self::BASE
        }
    }

    /// Check every field; errors name the field and the allowed range.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad = |key: &'static str, value: String, allowed: &'static str| {
            Err(EstimatorError::Setting(Invalid::new(key, value, allowed)))
        };
        if self.order > MAX_ORDER {
            return bad("order", self.order.to_string(), "0, 1, 2 or 3");
        }
        if !(1..=MAX_TRIGGERS).contains(&self.triggers) {
            return bad("triggers", self.triggers.to_string(), "1 to 4");
        }
        if !(1..=MAX_TAYLOR_ORDER).contains(&self.taylor_order) {
            return bad("taylor-order", self.taylor_order.to_string(), "1 to 16");
        }
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !nonneg(self.edge_noise) {
            return bad(
                "edge-noise",
                self.edge_noise.to_string(),
                "a finite number >= 0 (length unit)",
            );
        }
        if !nonneg(self.edge_sigma) {
            return bad(
                "edge-sigma",
                self.edge_sigma.to_string(),
                "a finite number >= 0 (counts)",
            );
        }
        if !self.continuity_sigma.iter().all(|v| nonneg(*v)) {
            return bad(
                "continuity-sigma",
                format!("{:?}", self.continuity_sigma),
                "three finite numbers >= 0 (counts, counts/s, counts/s^2)",
            );
        }
        if !(1..=2).contains(&self.disturbance_order) {
            return bad(
                "disturbance-order",
                self.disturbance_order.to_string(),
                "1 or 2 disturbance states per input",
            );
        }
        if !nonneg(self.disturbance_sigma) {
            return bad(
                "disturbance-sigma",
                self.disturbance_sigma.to_string(),
                "a finite number >= 0",
            );
        }
        if !nonneg(self.input_noise_sigma) {
            return bad(
                "input-noise-sigma",
                self.input_noise_sigma.to_string(),
                "a finite number >= 0",
            );
        }
        if !(self.gain_uncertainty.is_finite() && (0.0..=1.0).contains(&self.gain_uncertainty)) {
            return bad(
                "gain-uncertainty",
                self.gain_uncertainty.to_string(),
                "0 to 1 (relative)",
            );
        }
        if !(self.divergence_counts.is_finite() && self.divergence_counts >= 1.0) {
            return bad(
                "divergence-counts",
                self.divergence_counts.to_string(),
                "a finite number >= 1",
            );
        }
        if !(self.min_anchor_s.is_finite() && self.min_anchor_s >= 1e-7 && self.min_anchor_s <= 0.1)
        {
            return bad("min-anchor-s", self.min_anchor_s.to_string(), "1e-7 to 0.1");
        }
        if !(self.max_step_s.is_finite() && self.max_step_s >= 1e-6 && self.max_step_s <= 0.1) {
            return bad("max-step-s", self.max_step_s.to_string(), "1e-6 to 0.1");
        }
        Ok(())
    }
}

/// An anchor of the continuity rows: the time of an earlier correction or
/// tick. Its state is the current trajectory there (see `correct`).
#[derive(Clone, Copy, Debug)]
struct Anchor {
    t_ns: u64,
}

/// A state at an earlier time propagated with the inputs but never corrected.
#[derive(Clone, Copy, Debug)]
struct Shadow<const N: usize> {
    /// The earlier time.
    t_ns: u64,
    /// That state, now at the estimator's time.
    x: SVector<f64, N>,
}

/// A previous edge of one encoder, for the multi-trigger rows.
#[derive(Clone, Copy, Debug)]
struct PastEdge<const N: usize> {
    /// Its boundary.
    y: f64,
    /// The estimated output right after its correction.
    y_hat: f64,
    /// The state right after its correction, propagated without corrections.
    shadow: Shadow<N>,
}

/// Model-based estimator with continuity constraints; `N` states (plant plus
/// disturbances), `M` inputs, `P` encoders.
#[derive(Clone, Debug)]
pub struct Continuity<const N: usize, const M: usize, const P: usize> {
    name: &'static str,
    f: FilterState<N, M, P>,
    s: ContinuitySettings,
    last_count: [i64; P],
    /// Newest anchor first.
    anchors: [Anchor; 2],
    /// The covariance each anchor had at its time.
    anchor_p: [SMatrix<f64, N, N>; 2],
    past: [heapless::Deque<PastEdge<N>, { MAX_TRIGGERS - 1 }>; P],
    /// Per encoder, the count the current batch ends at: until its edges
    /// are processed an encoder's true band lies anywhere between
    /// `last_count` and this (see [`Continuity::check_divergence`]).
    frame_count: [i64; P],
    /// Edges still to be corrected in the fallback form (order 0, one
    /// trigger) after a divergence.
    fallback_left: u32,
    /// The last edge's prior was more than [`INNOVATION_COUNTS`] from its
    /// boundary.
    off_count: bool,
    status: u32,
    stats: EstimatorStats,
}

/// Edges a divergence is answered with in the fallback form (the
/// event-based correction, eq. 2.4 alone, and a fresh covariance) before the
/// continuity rows come back. The event-based form re-converges in a few
/// edges on every stage of `tools experiment subcount --family`; 16 leaves a
/// margin and is still under a tick at the edge rates where it matters.
pub const FALLBACK_EDGES: u32 = 16;

/// An edge whose prior output lies further than this many counts from the
/// edge's boundary triggers the fallback too (counted as a fallback, not
/// flagged a divergence; with the covariance `R` only): at that instant the
/// estimate was worse than the count (whose error is below one count). A healthy
/// estimate, kept inside the band by the coarse observer between edges,
/// is within a count of the next boundary.
pub const INNOVATION_COUNTS: f64 = 1.0;

impl<const N: usize, const M: usize, const P: usize> Continuity<N, M, P> {
    /// Build for a plant description. `disturbance` adds one disturbance
    /// state per input (see [`super::model`]); `N` must count them.
    pub fn new(
        name: &'static str,
        desc: &PlantDescription,
        disturbance: bool,
        settings: ContinuitySettings,
    ) -> Result<Self, EstimatorError> {
        settings.validate()?;
        let order = if disturbance {
            settings.disturbance_order
        } else {
            0
        };
        let model = Model::<N, M, P>::with_disturbance_order(desc, order)?;
        let mut f = FilterState::new(
            model,
            settings.disturbance_sigma,
            settings.input_noise_sigma,
            settings.taylor_order,
            settings.max_step_s,
        );
        f.set_gain_uncertainty(settings.gain_uncertainty);
        let p0 = f.p;
        Ok(Self {
            name,
            f,
            s: settings,
            last_count: [0; P],
            anchors: [Anchor { t_ns: 0 }; 2],
            anchor_p: [p0; 2],
            past: core::array::from_fn(|_| heapless::Deque::new()),
            frame_count: [0; P],
            fallback_left: 0,
            off_count: false,
            status: 0,
            stats: EstimatorStats::default(),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &ContinuitySettings {
        &self.s
    }

    /// The full state estimate at the last update (plant states, then the
    /// disturbances).
    pub fn state(&self) -> &SVector<f64, N> {
        &self.f.x
    }

    /// Divergences detected (and contained by a fallback or a restart)
    /// since `new`.
    pub fn divergences(&self) -> u64 {
        self.stats.divergences
    }

    /// Divergences, fallbacks and restarts since `new`.
    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// True while the fallback form is in use after a divergence.
    pub fn in_fallback(&self) -> bool {
        self.fallback_left > 0
    }

    fn restart(&mut self, t_ns: u64) {
        self.f.restart(t_ns, &self.last_count);
        self.forget_history(t_ns);
    }

    /// Anchors at `t_ns` with the current covariance, no past edges.
    fn forget_history(&mut self, t_ns: u64) {
        self.anchors = [Anchor { t_ns }; 2];
        self.anchor_p = [self.f.p; 2];
        for q in &mut self.past {
            q.clear();
        }
    }

    /// Advance estimate and shadows to `t_ns`; restart on a gap.
    fn advance(&mut self, t_ns: u64) {
        let past = &mut self.past;
        let ok = self.f.advance(t_ns, |model, u, h, l| {
            for q in past.iter_mut() {
                for e in q.iter_mut() {
                    model.taylor_step(&mut e.shadow.x, u, h, l);
                }
            }
        });
        if !ok {
            self.status |= status::GAP;
            self.restart(t_ns);
        }
    }

    /// Eq. 2.7 at an edge of encoder `j` with boundary `y_e`, at the current
    /// time.
    fn correct(&mut self, j: usize, y_e: f64) {
        let model = &self.f.model;
        let x = self.f.x;
        let t_ns = self.f.t_ns;
        let res = model.resolution[j];
        let l = self.s.taylor_order;
        let cj: SMatrix<f64, 1, N> = model.c.row(j).into_owned();
        let mut ae = SMatrix::<f64, ROWS, N>::zeros();
        let mut resid = SVector::<f64, ROWS>::zeros();
        let mut r = SVector::<f64, ROWS>::from_element(1.0);
        // Row 0, eq. 2.4: C x^ = y at the edge.
        ae.set_row(0, &cj);
        resid[0] = y_e - (cj * x)[0];
        // The boundary is where the stage is now; a prior further from it
        // than a count was worse than the count itself.
        // With R = 0 (eq. 2.7 as printed, table 2.3) the guard is the band
        // alone, so the table shows what the printed form does.
        self.off_count |= self.s.continuity_r == ContinuityR::Covariance
            && resid[0].abs() > INNOVATION_COUNTS * res;
        r[0] = (self.s.edge_sigma * res).powi(2) + self.s.edge_noise.powi(2);
        let mut k = 1;
        let (order, triggers) = if self.fallback_left > 0 {
            (0, 1)
        } else {
            (self.s.order, self.s.triggers)
        };
        // Continuity rows at the newest anchor far enough back.
        let min_ns = (self.s.min_anchor_s * 1e9) as u64;
        let anchor = (0..2).find(|&i| t_ns >= self.anchors[i].t_ns + min_ns);
        if let (true, Some(ai)) = (order > 0, anchor) {
            let a = &self.anchors[ai];
            let pa = &self.anchor_p[ai];
            let tau = (t_ns - a.t_ns) as f64 * 1e-9;
            // sum_j A^j (-tau)^j / j!
            let back = model.transition(-tau, l);
            let mut ca = cj;
            for ord in 0..order {
                // Row C A^ord e^(-A tau). "What the estimate had at the
                // anchor" is the current trajectory there: every correction
                // since (another encoder's edge inside `min-anchor-s`, the
                // coarse observer) moved it, and asking the trajectory back
                // to an uncorrected shadow would undo them. So
                // b_e - A_e x- = 0 and the row only keeps this correction
                // from moving the anchor.
                let row = ca * back;
                ae.set_row(k, &row);
                r[k] = (self.s.continuity_sigma[ord] * res).powi(2);
                if self.s.continuity_r == ContinuityR::Covariance {
                    // The uncertainty the estimate itself had at the anchor.
                    r[k] += (ca * pa * ca.transpose())[0];
                }
                k += 1;
                ca *= model.a;
            }
        }
        let continuity_end = k;
        // Eq. 2.6: the previous r - 1 edges of this encoder.
        for e in self.past[j].iter().rev().take(triggers - 1) {
            let tau = (t_ns - e.shadow.t_ns) as f64 * 1e-9;
            let row = cj * model.transition(-tau, l);
            ae.set_row(k, &row);
            resid[k] = e.y - e.y_hat - (row * (x - e.shadow.x))[0];
            r[k] = r[0];
            if self.s.continuity_r == ContinuityR::Covariance {
                r[k] += (row * self.f.q_c * row.transpose())[0] * tau;
            }
            k += 1;
        }
        // With the covariance R the continuity rows are constraints on the
        // gain (their residual is zero, their R the anchor's own
        // uncertainty); with a fixed R they are eq. 2.7's measurements.
        let constraints = match self.s.continuity_r {
            ContinuityR::Covariance => 1..continuity_end,
            ContinuityR::Fixed => 0..0,
        };
        if !self.f.correct_constrained(&ae, &resid, &r, constraints) {
            self.status |= status::SINGULAR;
        }
    }

    /// Detect a divergence and contain it; true if the state was replaced.
    ///
    /// The band an encoder may be in spans `last_count` to the batch's
    /// count: another encoder's edge is processed while this one's later
    /// edges of the same batch are not yet (at high edge rates, or when the
    /// oldest edges of a batch were lost, that is many counts).
    ///
    /// A finite divergence falls back: the outputs move to the nearest
    /// point of that band (the least-norm state change, velocity and
    /// disturbance kept), the covariance restarts, and the next
    /// [`FALLBACK_EDGES`] edges use the event-based form. The estimate never
    /// lies further from the band than the count itself and does not jump
    /// past it. A non-finite state, or a divergence inside a fallback,
    /// restarts at rest from the count.
    fn check_divergence(&mut self) -> bool {
        let mut lo = [0i64; P];
        let mut hi = [0i64; P];
        for i in 0..P {
            lo[i] = self.last_count[i].min(self.frame_count[i]);
            hi[i] = self.last_count[i].max(self.frame_count[i]);
        }
        let off_count = core::mem::take(&mut self.off_count);
        let diverged = self.f.diverged_span(&lo, &hi, self.s.divergence_counts);
        if !off_count && !diverged {
            return false;
        }
        if diverged {
            self.stats.divergences += 1;
            self.status |= status::DIVERGED;
        }
        let t_ns = self.f.t_ns;
        if (self.fallback_left == 0 || !diverged) && self.f.is_finite() {
            self.stats.fallbacks += 1;
            self.status |= status::FALLBACK;
            self.f.clamp_to_span(&lo, &hi);
            self.f.p = self.f.p0;
            self.forget_history(t_ns);
        } else {
            self.stats.restarts += 1;
            self.restart(t_ns);
        }
        self.fallback_left = FALLBACK_EDGES;
        true
    }

    /// The newest anchor becomes the current time and state.
    fn push_anchor(&mut self) {
        self.anchors[1] = self.anchors[0];
        self.anchor_p[1] = self.anchor_p[0];
        self.anchor_p[0] = self.f.p;
        self.anchors[0] = Anchor { t_ns: self.f.t_ns };
    }

    fn on_edge(&mut self, j: usize, t_ns: u64, count: i64) {
        let prev = self.last_count[j];
        self.last_count[j] = count;
        if count == prev {
            return;
        }
        let y_e = edge_position(prev, count, self.f.model.resolution[j]);
        let gap_before = self.status & status::GAP;
        self.advance(t_ns);
        let gap = self.status & status::GAP != gap_before;
        self.correct(j, y_e);
        self.fallback_left = self.fallback_left.saturating_sub(1);
        if self.check_divergence() || gap {
            // Restarted: no history to keep.
            return;
        }
        self.push_anchor();
        let y_hat = self.f.outputs()[j];
        let q = &mut self.past[j];
        if q.is_full() {
            q.pop_front();
        }
        let _ = q.push_back(PastEdge {
            y: y_e,
            y_hat,
            shadow: Shadow {
                t_ns: self.f.t_ns,
                x: self.f.x,
            },
        });
    }
}

impl<const N: usize, const M: usize, const P: usize> Estimator for Continuity<N, M, P> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn reset(&mut self, t_ns: u64, counts: &[i64]) {
        for i in 0..P {
            self.last_count[i] = counts.get(i).copied().unwrap_or(0);
        }
        self.frame_count = self.last_count;
        self.f.inputs.clear();
        self.restart(t_ns);
        self.fallback_left = 0;
        self.status = 0;
    }

    fn update(&mut self, t_ns: u64, batch: &EdgeBatch, out: &mut Estimate) {
        self.status = 0;
        for j in 0..P {
            if batch.overflow[j] {
                self.status |= status::LOST_EDGES;
            }
            self.frame_count[j] = batch.counts[j];
        }
        for_each_edge(batch, P, |j, e| self.on_edge(j, e.t_ns, e.count));
        // The frame's count is authoritative (edges may have been lost).
        for j in 0..P {
            self.last_count[j] = batch.counts[j];
        }
        self.advance(t_ns);
        if self.s.coarse_observer {
            let acted = match self.s.coarse_gain {
                CoarseGain::Position => {
                    coarse_observe(&self.f.model, &mut self.f.x, &self.last_count)
                }
                CoarseGain::Covariance => coarse_project(&mut self.f, &self.last_count),
                CoarseGain::Truncation => coarse_truncate(&mut self.f, &self.last_count),
            };
            if acted {
                self.status |= status::COARSE_OBSERVER;
            }
        }
        self.check_divergence();
        self.push_anchor();
        self.f.write(out);
        out.status = self.status;
    }

    fn apply_input(&mut self, t_ns: u64, u: &[f64]) {
        self.f.push_input(t_ns, u);
    }

    fn stats(&self) -> EstimatorStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use shared_msgs::Edge;
    use shared_msgs::plant::{InputSpec, OutputSpec, SimSettings, StateSpace};

    const RES: f64 = 1e-6;
    const TICK: u64 = 1_000_000;

    /// Two free unit masses, one encoder each (1 um).
    fn two_masses() -> PlantDescription {
        let mut a = DMatrix::zeros(4, 4);
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        let mut b = DMatrix::zeros(4, 2);
        b[(2, 0)] = 1.0;
        b[(3, 1)] = 1.0;
        let mut c = DMatrix::zeros(2, 4);
        c[(0, 0)] = 1.0;
        c[(1, 1)] = 1.0;
        PlantDescription {
            name: "two masses".into(),
            length_unit: "m".into(),
            input_unit: "N".into(),
            model: StateSpace {
                a,
                b,
                c,
                d: DMatrix::zeros(2, 2),
            },
            inputs: (0..2)
                .map(|i| InputSpec {
                    name: format!("u{i}"),
                    limit: 1.0,
                })
                .collect(),
            outputs: (0..2)
                .map(|i| OutputSpec {
                    name: format!("y{i}"),
                    resolution: RES,
                    max_velocity: None,
                })
                .collect(),
            sim: SimSettings::default(),
        }
    }

    fn pos_vel() -> Continuity<6, 2, 2> {
        let mut e = Continuity::<6, 2, 2>::new(
            "continuity_pos_vel",
            &two_masses(),
            true,
            ContinuitySettings::pos_vel(),
        )
        .unwrap();
        e.reset(0, &[0, 0]);
        e.apply_input(0, &[0.0, 0.0]);
        e
    }

    /// Both masses at `v` m/s from 0 at t = 0: the edges of tick `k`
    /// (axis 1 lags axis 0 by `lag_ns`), all of them or only the newest
    /// `keep` per axis (the older ones lost, as a full frame drops them).
    fn batch(k: u64, v: f64, lag_ns: u64, keep: Option<usize>) -> EdgeBatch {
        let mut b = EdgeBatch {
            n_axes: 2,
            ..Default::default()
        };
        let t_edge = |c: i64, lag: u64| (c as f64 * RES / v * 1e9).round() as u64 + lag;
        for (axis, lag) in [(0, 0), (1, lag_ns)] {
            let mut edges = Vec::new();
            let mut c = 1i64;
            loop {
                let t = t_edge(c, lag);
                if t > k * TICK {
                    break;
                }
                if t > (k - 1) * TICK {
                    edges.push(Edge { t_ns: t, count: c });
                }
                c += 1;
            }
            let n = edges.len();
            let from = keep.map_or(0, |kp| n.saturating_sub(kp));
            for e in &edges[from..] {
                b.push(axis, *e);
            }
            b.overflow[axis] = from > 0;
            b.counts[axis] = c - 1;
        }
        b.frame_t_ns = k * TICK;
        b
    }

    #[test]
    fn lost_edges_on_one_encoder_are_not_a_divergence_of_the_other() {
        // 20 um/ms, axis 1's edges 300 us behind axis 0's: in the tick with
        // lost edges axis 0's first kept edge comes while axis 1's count is
        // still the one of the previous tick, 10 counts behind its estimate.
        let mut e = pos_vel();
        let mut out = Estimate::default();
        for k in 1..=20 {
            let keep = if k == 15 { Some(5) } else { None };
            e.update(k * TICK, &batch(k, 0.02, 300_000, keep), &mut out);
            e.apply_input(k * TICK, &[0.0, 0.0]);
            if k == 15 {
                assert_ne!(out.status & status::LOST_EDGES, 0);
            }
        }
        // The start from rest to 20 um/ms may take a fallback (its first
        // edges' priors are counts off); the lost edges take no divergence
        // and no restart.
        let s = e.stats();
        assert_eq!((s.divergences, s.restarts), (0, 0), "{s:?}");
        let truth = 20.0 * TICK as f64 * 1e-9 * 0.02;
        assert!((out.position[0] - truth).abs() < 0.05 * RES, "{out:?}");
        assert!((out.velocity[0] - 0.02).abs() < 1e-4, "{out:?}");
    }

    #[test]
    fn an_unexplained_count_jump_is_contained_on_the_band_and_recovers() {
        let mut e = pos_vel();
        let mut out = Estimate::default();
        let v = 0.005;
        for k in 1..=10 {
            e.update(k * TICK, &batch(k, v, 100_000, None), &mut out);
            e.apply_input(k * TICK, &[0.0, 0.0]);
        }
        // Axis 1 jumps 40 counts with no edge and no overflow flag (a
        // glitch the model cannot explain). The band of that axis spans the
        // old and the new count (lost edges look the same), so it is no
        // divergence; the frame's count is authoritative and the estimate
        // lands in its band, without a restart.
        let restarts = e.stats().restarts;
        let mut b = batch(11, v, 100_000, None);
        b.counts[1] += 40;
        e.update(11 * TICK, &b, &mut out);
        assert_eq!(e.stats().restarts, restarts, "{:?}", e.stats());
        // Contained: each output inside its count's band, no worse than the
        // count, and the other axis undisturbed (it keeps its velocity).
        for i in 0..2 {
            let (lo, hi) = super::super::model::band(b.counts[i], RES);
            assert!(
                out.position[i] >= lo && out.position[i] <= hi,
                "{i}: {out:?}"
            );
        }
        assert!((out.velocity[0] - v).abs() < 0.2 * v, "{out:?}");
        // The stage carries on from the jumped count: the continuity form is
        // back after FALLBACK_EDGES edges (5 per tick per axis here) and no
        // further divergence.
        let offset = 40;
        for k in 12..=20 {
            let mut b = batch(k, v, 100_000, None);
            b.counts[1] += offset;
            for ed in b.edges[1].iter_mut() {
                ed.count += offset;
            }
            e.update(k * TICK, &b, &mut out);
            e.apply_input(k * TICK, &[0.0, 0.0]);
        }
        // While the trajectory settles on the new count a second divergence
        // inside the fallback may restart it once; by the end both axes
        // track again.
        assert!(!e.in_fallback());
        assert!(e.stats().restarts <= restarts + 1, "{:?}", e.stats());
        assert!((out.velocity[0] - v).abs() < 0.01 * v, "{out:?}");
        assert!((out.velocity[1] - v).abs() < 0.05 * v, "{out:?}");
    }

    #[test]
    fn a_non_finite_input_is_the_zero_drive_and_never_poisons_the_estimate() {
        let mut e = pos_vel();
        let mut out = Estimate::default();
        e.update(TICK, &batch(1, 0.005, 0, None), &mut out);
        e.apply_input(TICK, &[f64::NAN, f64::INFINITY]);
        for k in 2..=4 {
            let b = batch(k, 0.005, 0, None);
            e.update(k * TICK, &b, &mut out);
            for i in 0..2 {
                let (lo, hi) = super::super::model::band(b.counts[i], RES);
                assert!(out.position[i].is_finite() && out.velocity[i].is_finite());
                assert!(out.position[i] >= lo && out.position[i] <= hi, "{out:?}");
            }
        }
        assert_eq!(e.stats().restarts, 0, "{:?}", e.stats());
    }
}
