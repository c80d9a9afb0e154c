//! Preset contours: the 12-segment diamond of section 4.8.
//!
//! The dissertation tracks "a 12-segment diamond-shape contour" of quintic
//! segments and gives neither its size nor its knots. Here: a square
//! standing on a corner (vertices `half_diagonal` from the centre on the
//! axes), three knots per side at 10 %, 50 % and 90 % of its length,
//! counter-clockwise from the middle of the side between `(a, 0)` and
//! `(0, a)`, closed, quintic `C^4`.
//!
//! Why not knots at the vertices: a `C^4` spline through a vertex rings
//! along the neighbouring sides (side curvature a fifth of the corner's, 3 %
//! of a half diagonal off the straight line). With knots at 10/50/90 % the
//! sides are straight to 0.03 % of the half diagonal and each corner is one
//! segment rounded to a radius of 6 % of the half diagonal, bulging at most
//! 0.2 % of it outside the square. So the sides drive the stage to its velocity limit and the
//! corners force it to slow down, the two regimes section 4.8 is about. The
//! sides run at 45 degrees: both axes share the feed, `f = sqrt(2) v_axis`.

use super::ContourError;
use super::spline::{Point, Spline, SplineSpec};

/// Names of the presets.
pub const PRESETS: &str = "`diamond`";

/// The 12 knots of a diamond whose vertices lie `half_diagonal` from the
/// centre `(0, 0)`.
pub fn diamond_knots(half_diagonal: f64) -> Vec<Point> {
    let a = half_diagonal;
    let v = [
        Point::new(a, 0.0),
        Point::new(0.0, a),
        Point::new(-a, 0.0),
        Point::new(0.0, -a),
    ];
    let mut knots = Vec::with_capacity(12);
    for i in 0..4 {
        let (p, q) = (v[i], v[(i + 1) % 4]);
        for f in [0.5, 0.9] {
            knots.push(p + (q - p) * f);
        }
        let (p2, q2) = (v[(i + 1) % 4], v[(i + 2) % 4]);
        knots.push(p2 + (q2 - p2) * 0.1);
    }
    knots
}

/// The closed quintic diamond of section 4.8 (12 segments).
///
/// # Panics
/// If `half_diagonal` is not finite and positive.
pub fn diamond(half_diagonal: f64) -> Spline {
    assert!(
        half_diagonal.is_finite() && half_diagonal > 0.0,
        "diamond size must be finite and > 0"
    );
    // Cannot fail: 12 distinct finite knots, odd degree.
    Spline::through(&diamond_knots(half_diagonal), SplineSpec::quintic(true))
        .expect("the diamond spline is well posed")
}

/// A preset by name, scaled by `size` (the diamond's half diagonal).
pub fn by_name(name: &str, size: f64) -> Result<Spline, ContourError> {
    match name {
        "diamond" => Ok(diamond(size)),
        _ => Err(ContourError::UnknownPreset {
            name: name.to_string(),
            allowed: PRESETS,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diamond_has_twelve_quintic_segments_and_rounded_corners() {
        let a = 5e-7;
        let s = diamond(a);
        assert_eq!(s.segments(), 12);
        assert!(s.is_closed());
        assert_eq!(s.spec().degree, 5);
        // Corners are the segments 1, 4, 7, 10; their middles are the
        // vertices' neighbourhood, where the curvature peaks.
        let side = a * 2f64.sqrt();
        for corner_seg in [1.5, 4.5, 7.5, 10.5] {
            let corner = s.curvature(corner_seg);
            assert!(corner > 10.0 / a, "corner curvature {corner}");
            assert!(s.curvature(corner_seg - 1.5).abs() < corner / 100.0);
            assert!(s.curvature(corner_seg + 1.0).abs() < corner / 100.0);
        }
        // Never outside the square |x| + |y| <= a.
        for i in 0..=1200 {
            let p = s.point(i as f64 * 0.01);
            assert!(p.x.abs() + p.y.abs() <= a * 1.002, "{p:?}");
        }
        // Length close to the perimeter of the square.
        let per = 4.0 * side;
        assert!(
            (s.length() - per).abs() < 0.05 * per,
            "{} vs {per}",
            s.length()
        );
    }
}
