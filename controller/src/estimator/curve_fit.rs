//! Curve fitting through timestamped edges: the non-model-based baseline of
//! figure 2.7 (the family of Merry, van de Molengraft and Steinbuch).
//!
//! Each edge gives an exact (time, position) pair: the boundary it crossed.
//! At a tick the least-squares polynomial through the newest `r + 1` edges
//! (the newest edge and `r` past triggers) is extrapolated to the tick time.
//! `r = 1` is the line through the last two edges; `r = 3` fits a quadratic
//! through four, which follows accelerations but overshoots at reversals,
//! the behaviour figure 2.9 shows.
//!
//! Two facts every estimate must respect are enforced: the position lies in
//! the band of the measured count, and with no edge for `dt` seconds the
//! speed cannot exceed one count per `dt` (or an edge would have come).

use shared_msgs::MAX_AXES;

use super::model::{band, band_centre, edge_position};
use super::{EdgeBatch, Estimate, Estimator, EstimatorError};
use crate::validate::Invalid;

/// Most past triggers a fit may use.
pub const MAX_FIT_TRIGGERS: usize = 7;

/// Polynomial degrees supported.
const MAX_DEGREE: usize = 2;

/// Least-squares polynomial extrapolation through the last edges.
#[derive(Clone, Debug)]
pub struct CurveFit {
    name: &'static str,
    r: usize,
    degree: usize,
    n_axes: usize,
    resolution: [f64; MAX_AXES],
    last_count: [i64; MAX_AXES],
    /// Per axis, the newest edges as (time ns, boundary position), oldest
    /// first.
    points: [heapless::Deque<(u64, f64), { MAX_FIT_TRIGGERS + 1 }>; MAX_AXES],
}

impl CurveFit {
    /// `r` past triggers (1 to [`MAX_FIT_TRIGGERS`]) and a polynomial of
    /// `degree` (1 or 2, at most `r`), one resolution per encoder.
    pub fn new(
        name: &'static str,
        r: usize,
        degree: usize,
        resolution: &[f64],
    ) -> Result<Self, EstimatorError> {
        if !(1..=MAX_FIT_TRIGGERS).contains(&r) {
            return Err(EstimatorError::Setting(Invalid::new(
                "triggers",
                r.to_string(),
                "1 to 7 past triggers",
            )));
        }
        if !(1..=MAX_DEGREE).contains(&degree) || degree > r {
            return Err(EstimatorError::Setting(Invalid::new(
                "degree",
                degree.to_string(),
                "1 or 2, and at most the number of past triggers",
            )));
        }
        if resolution.is_empty() || resolution.len() > MAX_AXES {
            return Err(EstimatorError::Setting(Invalid::new(
                "output",
                resolution.len().to_string(),
                "1 to 4 encoders",
            )));
        }
        let mut res = [1.0; MAX_AXES];
        res[..resolution.len()].copy_from_slice(resolution);
        Ok(Self {
            name,
            r,
            degree,
            n_axes: resolution.len(),
            resolution: res,
            last_count: [0; MAX_AXES],
            points: core::array::from_fn(|_| heapless::Deque::new()),
        })
    }

    /// `curve_fit_r1`: the line through the last two edges.
    pub fn r1(resolution: &[f64]) -> Result<Self, EstimatorError> {
        Self::new("curve_fit_r1", 1, 1, resolution)
    }

    /// `curve_fit_r3`: the least-squares quadratic through the last four edges.
    pub fn r3(resolution: &[f64]) -> Result<Self, EstimatorError> {
        Self::new("curve_fit_r3", 3, 2, resolution)
    }

    /// Position and velocity of axis `i` at `t_ns`.
    fn estimate(&self, i: usize, t_ns: u64) -> (f64, f64) {
        let res = self.resolution[i];
        let (lo, hi) = band(self.last_count[i], res);
        let pts = &self.points[i];
        let Some(&(t_new, y_new)) = pts.back() else {
            return (band_centre(self.last_count[i], res), 0.0);
        };
        let dt_new = t_ns.saturating_sub(t_new) as f64 * 1e-9;
        let (pos, vel) = if pts.len() < 2 {
            (y_new, 0.0)
        } else {
            let degree = self.degree.min(pts.len() - 1);
            let (t_old, _) = pts.front().copied().unwrap_or((t_new, y_new));
            // Time relative to the newest edge, scaled by the span for
            // conditioning.
            let span = ((t_new - t_old) as f64 * 1e-9).max(1e-9);
            let mut ata = nalgebra::SMatrix::<f64, 3, 3>::zeros();
            let mut atb = nalgebra::SVector::<f64, 3>::zeros();
            for &(t, y) in pts.iter() {
                let s = -((t_new - t) as f64 * 1e-9) / span;
                let phi = nalgebra::SVector::<f64, 3>::new(1.0, s, s * s);
                for a in 0..=degree {
                    atb[a] += phi[a] * (y - y_new);
                    for b in 0..=degree {
                        ata[(a, b)] += phi[a] * phi[b];
                    }
                }
            }
            for a in degree + 1..3 {
                ata[(a, a)] = 1.0;
            }
            let coef = ata
                .lu()
                .solve(&atb)
                .unwrap_or_else(nalgebra::SVector::zeros);
            let s = dt_new / span;
            let pos = y_new + coef[0] + coef[1] * s + coef[2] * s * s;
            let vel = (coef[1] + 2.0 * coef[2] * s) / span;
            (pos, vel)
        };
        let vmax = if dt_new > 0.0 {
            res / dt_new
        } else {
            f64::INFINITY
        };
        (pos.clamp(lo, hi), vel.clamp(-vmax, vmax))
    }
}

impl Estimator for CurveFit {
    fn name(&self) -> &'static str {
        self.name
    }

    fn reset(&mut self, _t_ns: u64, counts: &[i64]) {
        for i in 0..self.n_axes {
            self.last_count[i] = counts.get(i).copied().unwrap_or(0);
            self.points[i].clear();
        }
    }

    fn update(&mut self, t_ns: u64, batch: &EdgeBatch, out: &mut Estimate) {
        for i in 0..self.n_axes {
            for e in &batch.edges[i] {
                if e.count == self.last_count[i] {
                    continue;
                }
                let y = edge_position(self.last_count[i], e.count, self.resolution[i]);
                self.last_count[i] = e.count;
                let q = &mut self.points[i];
                if q.len() > self.r {
                    q.pop_front();
                }
                let _ = q.push_back((e.t_ns, y));
            }
            self.last_count[i] = batch.counts[i];
            let (p, v) = self.estimate(i, t_ns);
            out.position[i] = p;
            out.velocity[i] = v;
        }
        out.status = 0;
    }

    fn apply_input(&mut self, _t_ns: u64, _u: &[f64]) {}
}
