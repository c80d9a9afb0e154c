//! Piecewise-polynomial spline contours through knots (section 4.1).
//!
//! ```text
//! S(tau) = S_k(tau_k) = K_0,k + K_1,k tau_k + ... + K_d,k tau_k^d,   tau_k = tau - k,  0 <= tau_k < 1
//! S_k(0) = N_k,  S_k(1) = N_k+1,  d^l/dtau^l S_k(1) = d^l/dtau^l S_k+1(0)  for 1 <= l <= q
//! ```
//!
//! Segment `k` runs over `tau` in `[k, k + 1)`; a contour of `K` segments runs
//! over `[0, K]`. The parameter is uniform per segment as in the dissertation
//! (not chord length), so knots should be roughly evenly spaced.
//!
//! Construction: for degree `d` and continuity `q <= d - 1` the interpolation
//! and continuity conditions leave `d - 1 - q` free coefficients per knot
//! (plus end conditions when open). The spline is the one that minimises the
//! "bending energy" `int |S^(r)|^2 dtau` with `r = ceil((d + 1) / 2)`, the
//! variational property of natural splines: for the default quintic `C^4`
//! closed contour the conditions determine the spline exactly and the energy
//! plays no role; for an open quintic it gives the natural end conditions.
//! A tiny weight on `int |S'|^2` keeps the problem definite when `q` is low.
//! It is a dense KKT solve at set-up, which bounds the knot count
//! ([`MAX_KNOTS`]).

use nalgebra::{DMatrix, Vector2};

use super::ContourError;

/// A point (or derivative) in the plane, in the plant's length unit.
pub type Point = Vector2<f64>;

/// Largest number of knots of one contour (the set-up solve is dense).
pub const MAX_KNOTS: usize = 128;

/// Largest polynomial degree.
pub const MAX_DEGREE: usize = 9;

/// Degree and continuity of a spline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplineSpec {
    /// Polynomial degree per segment (5: quintic).
    pub degree: usize,
    /// Continuity order `q`: derivatives `1..=q` agree at every knot.
    pub continuity: usize,
    /// The contour returns to its first knot (last segment `N_K-1 -> N_0`).
    pub closed: bool,
}

impl SplineSpec {
    /// Quintic, `C^4`, closed or open.
    pub fn quintic(closed: bool) -> Self {
        Self {
            degree: 5,
            continuity: 4,
            closed,
        }
    }
}

/// Samples per segment of the arc-length table.
const ARC_STEPS: usize = 32;

/// A planar spline contour, immutable after construction.
#[derive(Clone, Debug, PartialEq)]
pub struct Spline {
    spec: SplineSpec,
    knots: Vec<Point>,
    /// Coefficient `j` of segment `k` at `k * (degree + 1) + j`.
    coeffs: Vec<Point>,
    /// Cumulative arc length at `tau = i / ARC_STEPS`, `i = 0..=K * ARC_STEPS`.
    arc: Vec<f64>,
}

/// `i! / (i - l)!` (zero when `l > i`): the factor `d^l/dt^l t^i = f t^(i-l)`.
fn falling(i: usize, l: usize) -> f64 {
    if l > i {
        return 0.0;
    }
    ((i - l + 1)..=i).map(|v| v as f64).product()
}

impl Spline {
    /// The spline through `knots` with the given degree and continuity.
    ///
    /// A closed spline has as many segments as knots; an open one has one
    /// fewer. Errors name the offending knot or setting.
    pub fn through(knots: &[Point], spec: SplineSpec) -> Result<Self, ContourError> {
        let d = spec.degree;
        if !(1..=MAX_DEGREE).contains(&d) {
            return Err(ContourError::Degree {
                degree: d,
                max: MAX_DEGREE,
            });
        }
        if spec.continuity >= d {
            return Err(ContourError::Continuity {
                continuity: spec.continuity,
                degree: d,
            });
        }
        let min = if spec.closed { 3 } else { 2 };
        if knots.len() < min || knots.len() > MAX_KNOTS {
            return Err(ContourError::KnotCount {
                count: knots.len(),
                min,
                max: MAX_KNOTS,
            });
        }
        if let Some(i) = knots
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(ContourError::NonFinite { index: i });
        }
        let n_knots = knots.len();
        let segs = if spec.closed { n_knots } else { n_knots - 1 };
        for k in 0..segs {
            let (a, b) = (knots[k], knots[(k + 1) % n_knots]);
            if (b - a).norm() <= 1e-12 * (a.norm() + b.norm()).max(f64::MIN_POSITIVE) {
                return Err(ContourError::RepeatedKnot {
                    index: (k + 1) % n_knots,
                });
            }
        }
        let coeffs = Self::solve_coefficients(knots, spec, segs)?;
        let mut s = Self {
            spec,
            knots: knots.to_vec(),
            coeffs,
            arc: Vec::new(),
        };
        s.arc = s.arc_table();
        Ok(s)
    }

    /// Dense KKT solve of the module docs' energy minimisation.
    fn solve_coefficients(
        knots: &[Point],
        spec: SplineSpec,
        segs: usize,
    ) -> Result<Vec<Point>, ContourError> {
        let (d, q) = (spec.degree, spec.continuity);
        let nc = d + 1;
        let nv = segs * nc;
        let n_knots = knots.len();
        let joints = if spec.closed { segs } else { segs - 1 };
        let ne = 2 * segs + q * joints;
        let mut a = DMatrix::<f64>::zeros(ne, nv);
        let mut b = DMatrix::<f64>::zeros(ne, 2);
        let mut row = 0;
        for k in 0..segs {
            // S_k(0) = N_k
            a[(row, k * nc)] = 1.0;
            b[(row, 0)] = knots[k].x;
            b[(row, 1)] = knots[k].y;
            row += 1;
            // S_k(1) = N_k+1
            for j in 0..nc {
                a[(row, k * nc + j)] = 1.0;
            }
            let next = knots[(k + 1) % n_knots];
            b[(row, 0)] = next.x;
            b[(row, 1)] = next.y;
            row += 1;
        }
        for joint in 0..joints {
            let (left, right) = (joint, (joint + 1) % segs);
            for l in 1..=q {
                // S_left^(l)(1) - S_right^(l)(0) = 0
                for j in l..nc {
                    a[(row, left * nc + j)] += falling(j, l);
                }
                a[(row, right * nc + l)] -= falling(l, l);
                row += 1;
            }
        }
        debug_assert_eq!(row, ne);
        // Energy: int_0^1 (S^(r))^2 dt = sum_ij c_i c_j f(i,r) f(j,r) / (i + j - 2r + 1),
        // plus a tiny weight on the first derivative for definiteness.
        let r = d.div_ceil(2).max(1);
        let mut block = DMatrix::<f64>::zeros(nc, nc);
        for (order, weight) in [(r, 1.0), (1, 1e-6)] {
            for i in order..nc {
                for j in order..nc {
                    block[(i, j)] += weight * falling(i, order) * falling(j, order)
                        / (i + j - 2 * order + 1) as f64;
                }
            }
        }
        let n = nv + ne;
        let mut kkt = DMatrix::<f64>::zeros(n, n);
        for k in 0..segs {
            kkt.view_mut((k * nc, k * nc), (nc, nc)).copy_from(&block);
        }
        kkt.view_mut((nv, 0), (ne, nv)).copy_from(&a);
        kkt.view_mut((0, nv), (nv, ne)).copy_from(&a.transpose());
        let mut rhs = DMatrix::<f64>::zeros(n, 2);
        rhs.view_mut((nv, 0), (ne, 2)).copy_from(&b);
        let lu = kkt.lu();
        let sol = lu.solve(&rhs).ok_or(ContourError::Singular {
            degree: d,
            continuity: q,
            closed: spec.closed,
        })?;
        // A near-singular system solves but fails to interpolate: check.
        let coeffs: Vec<Point> = (0..nv)
            .map(|i| Point::new(sol[(i, 0)], sol[(i, 1)]))
            .collect();
        let scale = knots
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max)
            .max(1e-300);
        let resid = (&a * sol.rows(0, nv) - &b).abs().max();
        if !resid.is_finite() || resid > 1e-8 * scale {
            return Err(ContourError::Singular {
                degree: d,
                continuity: q,
                closed: spec.closed,
            });
        }
        Ok(coeffs)
    }

    /// Degree, continuity, closedness.
    pub fn spec(&self) -> SplineSpec {
        self.spec
    }

    /// The knots it passes through, in order.
    pub fn knots(&self) -> &[Point] {
        &self.knots
    }

    /// Number of segments `K`.
    pub fn segments(&self) -> usize {
        self.coeffs.len() / (self.spec.degree + 1)
    }

    /// Closed contours end where they start.
    pub fn is_closed(&self) -> bool {
        self.spec.closed
    }

    /// The last parameter value, `K`.
    pub fn tau_end(&self) -> f64 {
        self.segments() as f64
    }

    /// Segment index and local parameter of `tau`, clamped to `[0, K]`.
    /// `tau = K` maps to the end of the last segment.
    pub fn locate(&self, tau: f64) -> (usize, f64) {
        let k_max = self.segments() - 1;
        let t = if tau.is_nan() {
            0.0
        } else {
            tau.clamp(0.0, self.tau_end())
        };
        let k = (t.floor() as usize).min(k_max);
        (k, t - k as f64)
    }

    /// Coefficients `K_0,k ... K_d,k` of segment `k`.
    pub fn segment_coefficients(&self, k: usize) -> &[Point] {
        let nc = self.spec.degree + 1;
        &self.coeffs[k * nc..(k + 1) * nc]
    }

    /// `d^order/dt^order S_k(t)` of segment `k` at local `t` (any real `t`:
    /// used for one-sided limits at knots).
    pub fn segment_derivative(&self, k: usize, t: f64, order: usize) -> Point {
        let c = self.segment_coefficients(k);
        // Horner on the differentiated polynomial.
        let mut acc = Point::zeros();
        for j in (order..c.len()).rev() {
            acc = acc * t + c[j] * falling(j, order);
        }
        acc
    }

    /// `S(tau)`.
    pub fn point(&self, tau: f64) -> Point {
        let (k, t) = self.locate(tau);
        self.segment_derivative(k, t, 0)
    }

    /// `d^order S / dtau^order` at `tau`.
    pub fn derivative(&self, tau: f64, order: usize) -> Point {
        let (k, t) = self.locate(tau);
        self.segment_derivative(k, t, order)
    }

    /// `S(tau)` and its derivatives: `out[l] = d^l S / dtau^l`.
    pub fn eval(&self, tau: f64, out: &mut [Point]) {
        let (k, t) = self.locate(tau);
        for (l, o) in out.iter_mut().enumerate() {
            *o = self.segment_derivative(k, t, l);
        }
    }

    /// Unit tangent and unit left normal (tangent turned +90 degrees) at
    /// `tau`, and `|dS/dtau|`.
    pub fn frame(&self, tau: f64) -> (Point, Point, f64) {
        let d1 = self.derivative(tau, 1);
        let speed = d1.norm();
        let t = if speed > 0.0 { d1 / speed } else { Point::x() };
        (t, Point::new(-t.y, t.x), speed)
    }

    /// Signed curvature at `tau` (positive turning left).
    pub fn curvature(&self, tau: f64) -> f64 {
        let d1 = self.derivative(tau, 1);
        let d2 = self.derivative(tau, 2);
        let s = d1.norm();
        if s == 0.0 {
            0.0
        } else {
            (d1.x * d2.y - d1.y * d2.x) / (s * s * s)
        }
    }

    /// `int |S_k'(t)| dt` over `[t0, t0 + h]` of segment `k`: 4-point
    /// Gauss-Legendre, exact to far below a nanometre on table steps.
    fn speed_integral(&self, k: usize, t0: f64, h: f64) -> f64 {
        const X: [f64; 4] = [
            -0.861_136_311_594_052_6,
            -0.339_981_043_584_856_3,
            0.339_981_043_584_856_3,
            0.861_136_311_594_052_6,
        ];
        const W: [f64; 4] = [
            0.347_854_845_137_453_9,
            0.652_145_154_862_546_1,
            0.652_145_154_862_546_1,
            0.347_854_845_137_453_9,
        ];
        let mut s = 0.0;
        for (x, w) in X.iter().zip(W) {
            s += w * self
                .segment_derivative(k, t0 + 0.5 * h * (x + 1.0), 1)
                .norm();
        }
        0.5 * h * s
    }

    fn arc_table(&self) -> Vec<f64> {
        let h = 1.0 / ARC_STEPS as f64;
        let mut arc = Vec::with_capacity(self.segments() * ARC_STEPS + 1);
        arc.push(0.0);
        let mut total = 0.0;
        for k in 0..self.segments() {
            for i in 0..ARC_STEPS {
                total += self.speed_integral(k, i as f64 * h, h);
                arc.push(total);
            }
        }
        arc
    }

    /// Total length of the contour.
    pub fn length(&self) -> f64 {
        *self.arc.last().unwrap_or(&0.0)
    }

    /// Arc length from `tau = 0` to `tau` (clamped to `[0, K]`).
    pub fn arc_length(&self, tau: f64) -> f64 {
        let tau = if tau.is_nan() {
            0.0
        } else {
            tau.clamp(0.0, self.tau_end())
        };
        let i = ((tau * ARC_STEPS as f64).floor() as usize).min(self.arc.len() - 2);
        let (k, j) = (i / ARC_STEPS, i % ARC_STEPS);
        let t0 = j as f64 / ARC_STEPS as f64;
        let h = tau - k as f64 - t0;
        if h <= 0.0 {
            self.arc[i]
        } else {
            self.arc[i] + self.speed_integral(k, t0, h)
        }
    }

    /// The parameter at arc length `s` (clamped to `[0, length]`).
    pub fn tau_at_length(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, self.length());
        // Table bracket, then a few Newton steps on arc_length(tau) = s.
        let i = self
            .arc
            .partition_point(|&v| v <= s)
            .clamp(1, self.arc.len() - 1)
            - 1;
        let (a0, a1) = (self.arc[i], self.arc[i + 1]);
        let h = 1.0 / ARC_STEPS as f64;
        let mut tau = (i as f64 + if a1 > a0 { (s - a0) / (a1 - a0) } else { 0.0 }) * h;
        let (lo, hi) = (i as f64 * h, (i + 1) as f64 * h);
        for _ in 0..4 {
            let speed = self.derivative(tau, 1).norm();
            if speed <= 0.0 {
                break;
            }
            tau = (tau - (self.arc_length(tau) - s) / speed).clamp(lo, hi);
        }
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle_knots(n: usize, r: f64) -> Vec<Point> {
        (0..n)
            .map(|i| {
                let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                Point::new(r * a.cos(), r * a.sin())
            })
            .collect()
    }

    fn wiggly_knots(n: usize) -> Vec<Point> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                Point::new(t + 0.3 * (1.7 * t).sin(), 0.5 * (0.9 * t).cos() + 0.1 * t)
            })
            .collect()
    }

    /// Relative jump of derivative `l` across every knot.
    fn max_jump(s: &Spline, l: usize) -> f64 {
        let segs = s.segments();
        let joints = if s.is_closed() { segs } else { segs - 1 };
        let mut worst: f64 = 0.0;
        for j in 0..joints {
            let left = s.segment_derivative(j, 1.0, l);
            let right = s.segment_derivative((j + 1) % segs, 0.0, l);
            let scale = left.norm().max(right.norm()).max(1.0);
            worst = worst.max((left - right).norm() / scale);
        }
        worst
    }

    #[test]
    fn continuity_of_the_requested_order_at_every_knot() {
        for closed in [true, false] {
            for (d, q) in [
                (5, 4),
                (5, 3),
                (5, 2),
                (3, 2),
                (3, 1),
                (7, 6),
                (4, 3),
                (1, 0),
            ] {
                let knots = wiggly_knots(9);
                let s = match Spline::through(
                    &knots,
                    SplineSpec {
                        degree: d,
                        continuity: q,
                        closed,
                    },
                ) {
                    Ok(s) => s,
                    // Even-degree periodic interpolation at the knots is
                    // singular for some knot counts; that must be an error,
                    // never a wrong spline.
                    Err(ContourError::Singular { .. }) if d % 2 == 0 => continue,
                    Err(e) => panic!("d={d} q={q} closed={closed}: {e}"),
                };
                // Passes through every knot.
                for (k, n) in knots.iter().enumerate() {
                    assert!(
                        (s.point(k as f64) - n).norm() < 1e-9,
                        "knot {k} d={d} q={q}"
                    );
                }
                if closed {
                    assert!((s.point(s.tau_end()) - knots[0]).norm() < 1e-9);
                }
                for l in 0..=q {
                    let j = max_jump(&s, l);
                    assert!(j < 1e-8, "d={d} q={q} closed={closed}: C^{l} jump {j}");
                }
                // The check can tell orders apart: a polyline (d = 1) has
                // kinks. (Higher degrees come out smoother than asked: the
                // minimum-energy spline is the natural one, C^(d-1).)
                if d == 1 {
                    assert!(max_jump(&s, 1) > 1e-3, "polyline without kinks");
                }
            }
        }
    }

    #[test]
    fn open_quintic_has_natural_end_conditions() {
        // Minimal int |S'''|^2 gives S''' = S'''' = 0 at the ends.
        let s = Spline::through(&wiggly_knots(7), SplineSpec::quintic(false)).unwrap();
        let last = s.segments() - 1;
        for l in [3, 4] {
            let (a, b) = (
                s.segment_derivative(0, 0.0, l),
                s.segment_derivative(last, 1.0, l),
            );
            assert!(a.norm() < 1e-4 && b.norm() < 1e-4, "order {l}: {a:?} {b:?}");
        }
    }

    #[test]
    fn closed_quintic_through_circle_knots_is_close_to_the_circle() {
        let r = 2.0;
        let s = Spline::through(&circle_knots(16, r), SplineSpec::quintic(true)).unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..1600 {
            let tau = i as f64 * s.tau_end() / 1600.0;
            worst = worst.max((s.point(tau).norm() - r).abs());
        }
        assert!(worst < 1e-5 * r, "radial deviation {worst}");
        let len = 2.0 * std::f64::consts::PI * r;
        assert!(
            (s.length() - len).abs() < 1e-5 * len,
            "{} vs {len}",
            s.length()
        );
        // arc_length and tau_at_length invert each other.
        for i in 0..=37 {
            let tau = i as f64 * s.tau_end() / 37.0;
            let back = s.tau_at_length(s.arc_length(tau));
            assert!((back - tau).abs() < 1e-9, "{tau} -> {back}");
        }
        // Curvature of a circle is 1/r, turning left (counter-clockwise).
        assert!((s.curvature(3.3) - 1.0 / r).abs() < 1e-3);
    }

    #[test]
    fn bad_input_is_refused_with_a_reason() {
        let k = wiggly_knots(5);
        let e = Spline::through(&k[..1], SplineSpec::quintic(false)).unwrap_err();
        assert!(e.to_string().contains("knots"), "{e}");
        let mut dup = k.clone();
        dup[2] = dup[1];
        let e = Spline::through(&dup, SplineSpec::quintic(false)).unwrap_err();
        assert!(matches!(e, ContourError::RepeatedKnot { index: 2 }), "{e}");
        let e = Spline::through(
            &k,
            SplineSpec {
                degree: 5,
                continuity: 5,
                closed: true,
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("continuity"), "{e}");
        let mut nan = k.clone();
        nan[3].y = f64::NAN;
        let e = Spline::through(&nan, SplineSpec::quintic(true)).unwrap_err();
        assert!(matches!(e, ContourError::NonFinite { index: 3 }), "{e}");
    }
}
