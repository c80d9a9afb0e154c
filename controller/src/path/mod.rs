//! Contours for the time-optimal contour-tracking MPC (chapter 4).
//!
//! * [`spline`]: piecewise-polynomial (quintic by default) splines through
//!   knots with `C^q` continuity, open or closed, evaluated with derivatives
//!   (section 4.1);
//! * [`error`]: the contour error by projection on the linearised contour
//!   (eq. 4.8, figure 4.2) that the MPC constrains, and the exact
//!   nearest-point distance used to evaluate runs;
//! * [`preset`]: the 12-segment diamond of section 4.8;
//! * [`mod@file`]: contours from a CSV of knots, so users bring their own.
//!
//! Everything here is set-up code except evaluation ([`Spline::point`],
//! [`Spline::derivative`], [`error::Linearised`]), which allocates nothing
//! and runs in the loop.

pub mod error;
pub mod file;
pub mod preset;
pub mod spline;

pub use error::{Linearised, Nearest};
pub use spline::{Point, Spline, SplineSpec};

/// A contour could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContourError {
    /// Too few or too many knots.
    #[error("{count} knots: a contour needs {min} to {max} knots")]
    KnotCount {
        /// Knots given.
        count: usize,
        /// Fewest allowed (3 closed, 2 open).
        min: usize,
        /// Most allowed.
        max: usize,
    },
    /// Degree outside the supported range.
    #[error("spline degree {degree}: allowed 1 to {max}")]
    Degree {
        /// Requested degree.
        degree: usize,
        /// Largest supported degree.
        max: usize,
    },
    /// Continuity order too high for the degree.
    #[error("continuity C^{continuity} with degree {degree}: allowed 0 to {}", degree.saturating_sub(1))]
    Continuity {
        /// Requested continuity order.
        continuity: usize,
        /// Degree.
        degree: usize,
    },
    /// A knot coordinate is NaN or infinite.
    #[error("knot {index} is not finite")]
    NonFinite {
        /// Knot index (0-based).
        index: usize,
    },
    /// Two consecutive knots coincide (a segment of zero length).
    #[error("knot {index} repeats the knot before it: consecutive knots must differ")]
    RepeatedKnot {
        /// Index of the second of the two knots.
        index: usize,
    },
    /// The interpolation conditions have no unique solution.
    #[error(
        "no unique spline of degree {degree} with C^{continuity} continuity (closed: {closed}) through these knots; \
         use an odd degree or a lower continuity"
    )]
    Singular {
        /// Degree.
        degree: usize,
        /// Continuity order.
        continuity: usize,
        /// Closed contour.
        closed: bool,
    },
    /// A line of a knot file could not be read.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file (or `<text>`).
        path: String,
        /// 1-based line number.
        line: usize,
        /// What was wrong and what is expected.
        reason: String,
    },
    /// A knot file could not be read.
    #[error("cannot read contour file {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// Unknown preset name.
    #[error("unknown contour preset `{name}`: allowed {allowed}")]
    UnknownPreset {
        /// The name given.
        name: String,
        /// The preset names.
        allowed: &'static str,
    },
}
