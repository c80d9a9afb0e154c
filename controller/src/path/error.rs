//! Contour error: the projection on the linearised contour (eq. 4.8, figure
//! 4.2) and the exact nearest-point distance.
//!
//! ```text
//! eps = min_tau |S(tau) - y|  ~=  q_perp / |q_perp| . (S(tau_bar) - y),   q_perp . dS/dtau(tau_bar) = 0
//! S(tau) ~= S(tau_bar) + dS/dtau(tau_bar) dtau
//! ```
//!
//! The MPC constrains the projection, which is linear in `y`; experiments
//! report the exact distance ([`nearest`]), which the projection
//! approximates to second order in the distance of `tau_bar` from the true
//! foot point.

use super::spline::{Point, Spline};

/// The contour linearised at a nodal point `tau_bar` (eq. 4.8).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Linearised {
    /// Nodal point `tau_bar`.
    pub tau: f64,
    /// `S(tau_bar)` (the dissertation's `K_tau` entry).
    pub s: Point,
    /// `dS/dtau(tau_bar)` (the `K_v` entry).
    pub ds: Point,
    /// Unit normal `q_perp / |q_perp|`, the tangent turned +90 degrees.
    pub normal: Point,
    /// `ds / |ds|^2`: `g . (y - s)` is the parameter step to the foot point
    /// of `y` on the tangent line.
    pub g: Point,
}

impl Linearised {
    /// Linearise `spline` at `tau_bar`. No allocation.
    pub fn at(spline: &Spline, tau_bar: f64) -> Self {
        let s = spline.point(tau_bar);
        let ds = spline.derivative(tau_bar, 1);
        let n2 = ds.norm_squared();
        let (normal, g) = if n2 > 0.0 {
            let t = ds / n2.sqrt();
            (Point::new(-t.y, t.x), ds / n2)
        } else {
            (Point::new(0.0, 1.0), Point::zeros())
        };
        Self {
            tau: tau_bar,
            s,
            ds,
            normal,
            g,
        }
    }

    /// Signed contour error of eq. 4.8, `eps = n . (S(tau_bar) - y)`
    /// (positive when `y` lies to the right of the direction of travel).
    pub fn error(&self, y: &Point) -> f64 {
        self.normal.dot(&(self.s - y))
    }

    /// `delta_tau` of the foot point of `y` on the tangent line.
    pub fn delta_tau(&self, y: &Point) -> f64 {
        self.g.dot(&(y - self.s))
    }
}

/// The nearest point of a contour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Its parameter.
    pub tau: f64,
    /// `|S(tau) - y|`.
    pub distance: f64,
    /// Distance with the sign of eq. 4.8 (positive right of travel).
    pub signed: f64,
}

/// Samples per segment of the global search.
const SAMPLES: usize = 24;

/// Exact nearest point of `spline` to `y`: a sampled global search followed
/// by safeguarded Newton steps on `S'(tau) . (S(tau) - y) = 0` around every
/// sampled local minimum. Set-up and evaluation code: allocation-free but
/// not bounded by the tick.
pub fn nearest(spline: &Spline, y: &Point) -> Nearest {
    let k = spline.segments();
    let n = k * SAMPLES;
    let h = 1.0 / SAMPLES as f64;
    let d2 = |tau: f64| (spline.point(tau) - y).norm_squared();
    let mut best = Nearest {
        tau: 0.0,
        distance: f64::INFINITY,
        signed: 0.0,
    };
    let closed = spline.is_closed();
    let sample = |i: isize| -> f64 {
        if closed {
            d2(i.rem_euclid(n as isize) as f64 * h)
        } else if i < 0 || i > n as isize {
            f64::INFINITY
        } else {
            d2(i as f64 * h)
        }
    };
    let count = if closed { n } else { n + 1 } as isize;
    let (mut prev, mut cur) = (sample(-1), sample(0));
    for i in 0..count {
        let next = sample(i + 1);
        // A sampled local minimum (the ends of an open contour count).
        if cur <= prev && cur <= next {
            let tau = refine(spline, y, i as f64 * h, h);
            let dist = (spline.point(tau) - y).norm();
            if dist < best.distance {
                best.tau = tau;
                best.distance = dist;
            }
        }
        prev = cur;
        cur = next;
    }
    let lin = Linearised::at(spline, best.tau);
    let sign = if lin.error(y) < 0.0 { -1.0 } else { 1.0 };
    best.signed = sign * best.distance;
    if closed && best.tau >= spline.tau_end() {
        best.tau -= spline.tau_end();
    }
    best
}

/// Newton on `f(tau) = S' . (S - y)` in `[tau0 - h, tau0 + h]`, falling back
/// to bisection when a step leaves the bracket.
fn refine(spline: &Spline, y: &Point, tau0: f64, h: f64) -> f64 {
    let closed = spline.is_closed();
    let end = spline.tau_end();
    let (mut lo, mut hi) = (tau0 - h, tau0 + h);
    if !closed {
        lo = lo.max(0.0);
        hi = hi.min(end);
    }
    let wrap = |t: f64| if closed { t.rem_euclid(end) } else { t };
    let f = |t: f64| {
        let w = wrap(t);
        let d1 = spline.derivative(w, 1);
        d1.dot(&(spline.point(w) - y))
    };
    let mut t = tau0;
    for _ in 0..40 {
        let w = wrap(t);
        let s = spline.point(w) - y;
        let d1 = spline.derivative(w, 1);
        let d2 = spline.derivative(w, 2);
        let fv = d1.dot(&s);
        let df = d1.norm_squared() + d2.dot(&s);
        let mut next = if df > 0.0 { t - fv / df } else { f64::NAN };
        if !(next > lo && next < hi) {
            // Keep the half of the bracket with the sign change (or the end
            // of an open contour if there is none).
            let (flo, fhi) = (f(lo), f(hi));
            if flo >= 0.0 {
                return wrap(lo);
            }
            if fhi <= 0.0 {
                return wrap(hi);
            }
            next = 0.5 * (lo + hi);
        }
        if f(next) > 0.0 {
            hi = next;
        } else {
            lo = next;
        }
        if (next - t).abs() < 1e-14 * end.max(1.0) {
            return wrap(next);
        }
        t = next;
    }
    wrap(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::SplineSpec;

    #[test]
    fn projection_on_a_line_is_the_exact_distance() {
        // Collinear knots: the spline is the line itself, so the projection
        // from any nodal point on it equals the exact distance.
        let knots: Vec<Point> = (0..6)
            .map(|i| Point::new(1.0 + 2.0 * i as f64, -1.0 + 1.0 * i as f64))
            .collect();
        let s = Spline::through(&knots, SplineSpec::quintic(false)).unwrap();
        let dir = (knots[1] - knots[0]).normalize();
        let left = Point::new(-dir.y, dir.x);
        for (i, tau_bar) in [0.3, 1.9, 2.5, 4.2].into_iter().enumerate() {
            let off = 0.37 * (i as f64 - 1.5);
            let y = s.point(tau_bar + 0.11) + left * off;
            let lin = Linearised::at(&s, tau_bar);
            let exact = nearest(&s, &y);
            assert!((lin.error(&y).abs() - exact.distance).abs() < 1e-9);
            // Left of travel is negative in eq. 4.8's sign.
            assert!(
                (lin.error(&y) + off).abs() < 1e-9,
                "{} vs {off}",
                lin.error(&y)
            );
            assert!((exact.signed - lin.error(&y)).abs() < 1e-9);
            // The foot point parameter is exact on a line.
            assert!((tau_bar + lin.delta_tau(&y) - exact.tau).abs() < 1e-9);
        }
    }

    #[test]
    fn projection_on_a_circle_matches_the_exact_distance_to_second_order() {
        let r = 1.0;
        let knots: Vec<Point> = (0..24)
            .map(|i| {
                let a = 2.0 * std::f64::consts::PI * i as f64 / 24.0;
                Point::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let s = Spline::through(&knots, SplineSpec::quintic(true)).unwrap();
        let per_tau = 2.0 * std::f64::consts::PI / 24.0; // angle per unit tau
        for &off in &[-0.05, -0.01, 0.0, 0.02, 0.08] {
            for &angle in &[0.3, 1.7, 4.0] {
                let y = Point::new((r + off) * f64::cos(angle), (r + off) * f64::sin(angle));
                let exact = nearest(&s, &y);
                // Exact distance agrees with the analytic circle distance to
                // the spline's own deviation from the circle.
                assert!(
                    (exact.distance - off.abs()).abs() < 1e-6,
                    "{}",
                    exact.distance
                );
                assert!((exact.tau * per_tau - angle).abs() < 1e-5);
                for &dtau in &[0.0, 0.05, 0.2] {
                    let lin = Linearised::at(&s, angle / per_tau + dtau);
                    // Outside the circle is right of counter-clockwise travel:
                    // positive in eq. 4.8's sign. Error of the projection:
                    // (r + off)(1 - cos(phi)) for the angle phi to the foot.
                    let phi = dtau * per_tau;
                    let want = (r + off) * phi.cos() - r;
                    let got = lin.error(&y);
                    assert!(
                        (got - want).abs() < 1e-5,
                        "off {off} dtau {dtau}: {got} vs {want}"
                    );
                    // So the projection is exact at the foot point and off by
                    // O(phi^2) away from it.
                    assert!(
                        (got.abs() - exact.distance).abs() <= (r + off.abs()) * phi * phi + 1e-5
                    );
                }
            }
        }
    }

    #[test]
    fn nearest_handles_the_ends_of_an_open_contour() {
        let knots = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(2.0, 0.0),
        ];
        let s = Spline::through(&knots, SplineSpec::quintic(false)).unwrap();
        let n = nearest(&s, &Point::new(-1.0, 1.0));
        assert!(n.tau.abs() < 1e-12 && (n.distance - 2f64.sqrt()).abs() < 1e-9);
        let n = nearest(&s, &Point::new(3.0, 0.0));
        assert!((n.tau - 2.0).abs() < 1e-12 && (n.distance - 1.0).abs() < 1e-9);
    }
}
