//! Solver settings: tolerances, iteration cap, KKT method, time budget.
//!
//! Defaults follow CVXOPT's `coneqp` (section 4.7 builds on it): `feastol`
//! 1e-7, `abstol` 1e-7, `reltol` 1e-6, step to 0.99 of the boundary.

use thiserror::Error;

use crate::validate::Invalid;

/// How the Newton step of each interior-point iteration is solved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Kkt {
    /// The whole `(n + p + 2m)`-sized step system of section 4.7, solved by
    /// LU with partial pivoting (the "primal-dual" baseline of Table 4.1).
    Full,
    /// The algebraic inversion of eq. 4.16: Cholesky of
    /// `M = Q + G' W^-2 G` (plus `A'A` and a Schur complement for the
    /// equalities), `O(n^3 + m n^2)` instead of `O((n + 2m)^3)`.
    #[default]
    Reduced,
}

impl Kkt {
    /// Stable lower-case name (`full`, `reduced`), as used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Kkt::Full => "full",
            Kkt::Reduced => "reduced",
        }
    }
}

/// Settings of [`super::Solver`]. Build with `Settings::default()` and
/// change fields; [`super::Solver::new`] calls [`Settings::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Iteration cap (Newton steps). At least 1.
    pub max_iter: u32,
    /// Primal and dual feasibility tolerance, relative to
    /// `max(1, ||b||)`, `max(1, ||h||)` and `max(1, ||q||)` (CVXOPT `feastol`).
    pub feastol: f64,
    /// Absolute tolerance on the duality gap `s'z` (CVXOPT `abstol`).
    pub abstol: f64,
    /// Relative tolerance on the duality gap, `gap / |objective|` (CVXOPT `reltol`).
    pub reltol: f64,
    /// Method for the Newton step; fixed once the solver is built.
    pub kkt: Kkt,
    /// Time budget of one `solve()` in ns; on expiry the best iterate so far
    /// is returned with `Status::Deadline`. `None`: no budget.
    pub deadline_ns: Option<u64>,
    /// Static regularization added to the positive diagonal of the step
    /// system (relative to its largest diagonal entry, plus this much
    /// absolute); iterative refinement removes its effect on the step.
    pub static_reg: f64,
    /// Iterative-refinement steps after each step solve, applied only when
    /// the factorization needed dynamic regularization (a pivot was floored,
    /// or the full system's pivot ratio was tiny); stopped early once the
    /// step system's residual stops shrinking. A clean factorization's step
    /// is already accurate to round-off, so refining it costs time for
    /// nothing.
    pub refine_steps: u32,
    /// Fraction of the step to the boundary of `s, z > 0` taken (0.99).
    pub step_fraction: f64,
    /// Tolerance of the primal and dual infeasibility certificates.
    pub infeasibility_tol: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            max_iter: 100,
            feastol: 1e-7,
            abstol: 1e-7,
            reltol: 1e-6,
            kkt: Kkt::Reduced,
            deadline_ns: None,
            static_reg: 1e-11,
            refine_steps: 3,
            step_fraction: 0.99,
            infeasibility_tol: 1e-8,
        }
    }
}

/// Why settings (or solver dimensions) were refused.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum SettingsError {
    /// A numeric setting is outside its allowed range (named by its field).
    #[error("solver setting {0}")]
    OutOfRange(#[from] Invalid),
    /// A setting that fixes the workspace changed after `new()`.
    #[error("setting `{name}` cannot change after the solver is built (rebuild it instead)")]
    Structural {
        /// Field name.
        name: &'static str,
    },
    /// The dimensions given do not match the compile-time sizes.
    #[error(transparent)]
    Dimension(#[from] super::problem::DimensionError),
}

/// `Ok` if `ok`, else the error naming the field, its value and the range
/// (shared with the active-set settings).
pub(crate) fn check(name: &str, value: f64, ok: bool, allowed: &str) -> Result<(), SettingsError> {
    Ok(crate::validate::check(ok, name, value, allowed)?)
}

impl SettingsError {
    /// As a settings error of the section `section` (e.g. a governor's
    /// `solver`), for configuration errors.
    pub fn under(self, section: &str) -> Invalid {
        match self {
            SettingsError::OutOfRange(i) => i.under(section),
            other => Invalid::new(section, "", other.to_string()),
        }
    }
}

impl Settings {
    /// Check every field; the error names the field, its value and the range.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let tol = |v: f64| v.is_finite() && v > 0.0 && v < 1.0;
        check(
            "max_iter",
            f64::from(self.max_iter),
            (1..=10_000).contains(&self.max_iter),
            "1..=10000",
        )?;
        check(
            "feastol",
            self.feastol,
            tol(self.feastol),
            "0 < feastol < 1",
        )?;
        check("abstol", self.abstol, tol(self.abstol), "0 < abstol < 1")?;
        check("reltol", self.reltol, tol(self.reltol), "0 < reltol < 1")?;
        if let Some(d) = self.deadline_ns {
            check("deadline_ns", d as f64, d > 0, "None or at least 1 ns")?;
        }
        check(
            "static_reg",
            self.static_reg,
            self.static_reg.is_finite() && (0.0..=1e-3).contains(&self.static_reg),
            "0 <= static_reg <= 1e-3",
        )?;
        check(
            "refine_steps",
            f64::from(self.refine_steps),
            self.refine_steps <= 20,
            "0..=20",
        )?;
        check(
            "step_fraction",
            self.step_fraction,
            self.step_fraction > 0.5 && self.step_fraction < 1.0,
            "0.5 < step_fraction < 1",
        )?;
        check(
            "infeasibility_tol",
            self.infeasibility_tol,
            tol(self.infeasibility_tol),
            "0 < infeasibility_tol < 1",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_cvxopt_like() {
        let s = Settings::default();
        s.validate().unwrap();
        assert_eq!((s.feastol, s.abstol, s.reltol), (1e-7, 1e-7, 1e-6));
    }

    #[test]
    fn bad_values_name_the_field() {
        let s = Settings {
            reltol: -1.0,
            ..Settings::default()
        };
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("reltol") && e.contains("-1"), "{e}");
        let s = Settings {
            step_fraction: 1.0,
            ..Settings::default()
        };
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("step_fraction")
        );
        let s = Settings {
            deadline_ns: Some(0),
            ..Settings::default()
        };
        assert!(s.validate().is_err());
        let s = Settings {
            feastol: f64::NAN,
            ..Settings::default()
        };
        assert!(s.validate().is_err());
    }
}
