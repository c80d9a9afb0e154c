//! Event-based state correction with the coarse observer (sections 2.2-2.3).
//!
//! The event-triggered method of section 2.2 corrects the propagated state
//! only when an edge arrives, enforcing the position equality of eq. 2.4 with
//! the least-covariance gain (eq. 2.7 with `A_e = C`, no continuity rows).
//! Section 2.3's coarse observer keeps it bounded on an open-loop unstable
//! plant: free propagation while the predicted output stays inside the band
//! of the measured count, a correction `x^ = x- + L (y - y^)` as soon as it
//! leaves it.
//!
//! The dissertation notes that its order-1 continuity estimator
//! (`continuity_pos`) belongs to this family; `event_based` is the plain
//! member, without continuity rows, so the comparison shows what the
//! continuity constraints add.

use nalgebra::SVector;
use shared_msgs::plant::PlantDescription;

use super::EstimatorError;
use super::continuity::{Continuity, ContinuitySettings};
use super::model::{Model, band};

/// Settings of `event_based`: eq. 2.4 at each edge, coarse observer on.
pub const fn settings() -> ContinuitySettings {
    ContinuitySettings {
        order: 0,
        ..ContinuitySettings::pos()
    }
}

/// The event-based estimator with the coarse observer.
pub fn new<const N: usize, const M: usize, const P: usize>(
    desc: &PlantDescription,
    disturbance: bool,
) -> Result<Continuity<N, M, P>, EstimatorError> {
    Continuity::new("event_based", desc, disturbance, settings())
}

/// Section 2.3's coarse observer at a tick: for every encoder whose predicted
/// output `C_i x` lies outside the band of its measured count, move it to the
/// nearest point of the band, `x^ = x- + L (y - y^)`. True if it acted.
///
/// The gain is `L = C'(C C')^-1 e_i`, the least-norm change of the state that
/// moves output `i` alone: it changes position states only. A covariance
/// gain would also move velocity and disturbance by the position-velocity
/// correlation, and after an exact edge that correlation over the tiny
/// position variance is large: an estimate that reaches the band edge a
/// little early would have its velocity wiped out. Reaching the band edge
/// early says the position is off, not the velocity. Moving to the band's
/// edge rather than its centre is the smallest correction consistent with the
/// measurement; inside the band the model is trusted (the "free
/// propagation" case of section 2.3).
pub fn coarse_observe<const N: usize, const M: usize, const P: usize>(
    model: &Model<N, M, P>,
    x: &mut SVector<f64, N>,
    counts: &[i64; P],
) -> bool {
    let mut acted = false;
    for i in 0..P {
        let y = (model.c.row(i) * *x)[0];
        let (lo, hi) = band(counts[i], model.resolution[i]);
        let innovation = y.clamp(lo, hi) - y;
        if innovation == 0.0 {
            continue;
        }
        x.axpy(innovation, &model.c_pinv.column(i), 1.0);
        acted = true;
    }
    acted
}
