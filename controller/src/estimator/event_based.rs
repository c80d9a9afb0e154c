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

use nalgebra::{SMatrix, SVector};
use shared_msgs::plant::PlantDescription;

use super::EstimatorError;
use super::continuity::{Continuity, ContinuitySettings};
use super::model::{Model, band};

/// Settings of `event_based`: eq. 2.4 at each edge, coarse observer on.
pub const fn settings() -> ContinuitySettings {
    ContinuitySettings::with_order(0)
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
/// nearest point of the band with the least-covariance gain
/// `L = P C_i' / (C_i P C_i')` and update `P`. True if it acted.
///
/// Moving to the band's edge rather than its centre is the smallest
/// correction consistent with the measurement: inside the band the model is
/// trusted (the "free propagation" case of section 2.3).
pub fn coarse_observe<const N: usize, const M: usize, const P: usize>(
    model: &Model<N, M, P>,
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    counts: &[i64; P],
) -> bool {
    let mut acted = false;
    for i in 0..P {
        let ci: SMatrix<f64, 1, N> = model.c.row(i).into_owned();
        let y = (ci * *x)[0];
        let (lo, hi) = band(counts[i], model.resolution[i]);
        let innovation = y.clamp(lo, hi) - y;
        if innovation == 0.0 {
            continue;
        }
        let pc = *p * ci.transpose();
        let s = (ci * pc)[0];
        if !(s.is_finite() && s > 0.0) {
            continue;
        }
        let l = pc / s;
        *x += l * innovation;
        let ika = SMatrix::<f64, N, N>::identity() - l * ci;
        *p = ika * *p * ika.transpose();
        acted = true;
    }
    acted
}
