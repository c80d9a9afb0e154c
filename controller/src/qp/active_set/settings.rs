//! Settings of the active-set backend: iteration cap, time budget and
//! DAQP's tolerances (Arnstrom, Bemporad, Axehill 2022, section 6), plus
//! the proximal regularisation used when `Q` is only semidefinite.

use crate::qp::SettingsError;
use crate::qp::settings::check;

/// Settings of [`super::ActiveSetSolver`]. Build with
/// `Settings::default()` and change fields; `new()` calls
/// [`Settings::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Cap on working-set changes (additions and removals) plus proximal
    /// outer iterations in one `solve()`; reaching it returns
    /// `Status::MaxIterations`, the signal for a governor to fall back to
    /// the interior-point solver. At least 1.
    pub max_iter: u32,
    /// Time budget of one `solve()` in ns, checked every iteration; on
    /// expiry the latest dual-feasible iterate (the best one: the dual
    /// objective rises monotonically) is returned with `Status::Deadline`.
    /// `None`: no budget.
    pub deadline_ns: Option<u64>,
    /// A constraint is violated, and may enter the working set, when its
    /// slack in the normalised least-distance problem (rows of
    /// `M = G L'^-1` scaled to unit length) is below `-primal_tol`.
    pub primal_tol: f64,
    /// A multiplier of the working set counts as negative (its constraint
    /// blocks the dual step) below `-dual_tol`.
    pub dual_tol: f64,
    /// A new row of `M` whose squared distance from the span of the
    /// working set's rows (a pivot of `D`, rows having unit length) is at
    /// most `sing_tol` is treated as linearly dependent.
    pub sing_tol: f64,
    /// Proximal weight, relative to the largest diagonal entry of `Q`,
    /// used only when `Q` is semidefinite but singular: the outer loop then
    /// solves `min 1/2 x'Qx + q'x + rho/2 |x - x_k|^2` (`rho = prox_eps
    /// max Q_ii`) from `x_k` to `x_k+1` until `rho |x_k+1 - x_k|` is below
    /// `prox_tol`.
    pub prox_eps: f64,
    /// Stationarity tolerance of the proximal outer loop, relative to
    /// `max(1, |q|_inf)`.
    pub prox_tol: f64,
    /// Tolerance of the dual-infeasibility (unbounded ray) test of the
    /// proximal loop, as the interior-point solver's `infeasibility_tol`.
    pub infeasibility_tol: f64,
    /// Once the worst violation of the inactive rows (as `primal_tol`
    /// measures it) is at most `polish_tol`, at most `polish_changes`
    /// more working-set changes are made to bring it below `primal_tol`;
    /// then the point is returned as solved, its residual reported as it
    /// is. Without this budget two rows that are nearly dependent on the
    /// working set (pivots near `sing_tol`) can swap in and out on
    /// round-off until `max_iter`: the `fts` FF-MPC did so at one tick of
    /// its piston profile, 200 changes at violations of 1e-9 and 5e-7 (DAQP
    /// stops such a cycle after 10 changes without progress and returns a
    /// flag; its default primal tolerance is 1e-6).
    pub polish_tol: f64,
    /// See `polish_tol`.
    pub polish_changes: u32,
    /// A warm start whose working set, in its own subproblem, gives more
    /// than this share of its inequality rows a negative multiplier (at
    /// least 3 rows) is dropped for a cold start: the dual loop would
    /// remove those rows one change at a time (WHLIPBAL1-4 warm from a
    /// 1 % perturbation: 39-44 changes where a cold solve needs 0-2; the
    /// FF-MPC's sequence is the same with and without it). In `(0, 1]`;
    /// 1 never restarts.
    pub restart_share: f64,
    /// The caller promises that `Q`, `G` and `A` never change after the
    /// first solve (FF-MPC: only `q`, `h`, `b` move): the factors are then
    /// reused without comparing the matrices to the last solve's (an
    /// `O(n^2 + m n)` bit comparison otherwise made every solve).
    /// [`super::ActiveSetSolver::reset`] forgets them.
    pub constant_matrices: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            max_iter: 1000,
            deadline_ns: None,
            primal_tol: 1e-9,
            dual_tol: 1e-12,
            sing_tol: 1e-10,
            prox_eps: 1e-6,
            prox_tol: 1e-9,
            infeasibility_tol: 1e-8,
            polish_tol: 1e-6,
            polish_changes: 10,
            restart_share: 0.5,
            constant_matrices: false,
        }
    }
}

impl Settings {
    /// Check every field; the error names the field, its value and the range.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let small = |v: f64| v.is_finite() && v > 0.0 && v < 1e-2;
        check(
            "max_iter",
            f64::from(self.max_iter),
            (1..=1_000_000).contains(&self.max_iter),
            "1..=1000000",
        )?;
        if let Some(d) = self.deadline_ns {
            check("deadline_ns", d as f64, d > 0, "None or at least 1 ns")?;
        }
        check(
            "primal_tol",
            self.primal_tol,
            small(self.primal_tol),
            "0 < primal_tol < 1e-2",
        )?;
        check(
            "dual_tol",
            self.dual_tol,
            small(self.dual_tol),
            "0 < dual_tol < 1e-2",
        )?;
        check(
            "sing_tol",
            self.sing_tol,
            small(self.sing_tol),
            "0 < sing_tol < 1e-2",
        )?;
        check(
            "prox_eps",
            self.prox_eps,
            small(self.prox_eps),
            "0 < prox_eps < 1e-2",
        )?;
        check(
            "prox_tol",
            self.prox_tol,
            small(self.prox_tol),
            "0 < prox_tol < 1e-2",
        )?;
        check(
            "polish_tol",
            self.polish_tol,
            small(self.polish_tol) && self.polish_tol >= self.primal_tol,
            "primal_tol <= polish_tol < 1e-2",
        )?;
        check(
            "restart_share",
            self.restart_share,
            self.restart_share > 0.0 && self.restart_share <= 1.0,
            "0 < restart_share <= 1",
        )?;
        check(
            "infeasibility_tol",
            self.infeasibility_tol,
            small(self.infeasibility_tol),
            "0 < infeasibility_tol < 1e-2",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_the_field() {
        Settings::default().validate().unwrap();
        let e = Settings {
            primal_tol: 0.5,
            ..Settings::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("primal_tol") && e.contains("0.5"), "{e}");
        let e = Settings {
            max_iter: 0,
            ..Settings::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("max_iter"), "{e}");
        assert!(
            Settings {
                prox_eps: f64::NAN,
                ..Settings::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            Settings {
                deadline_ns: Some(0),
                ..Settings::default()
            }
            .validate()
            .is_err()
        );
    }
}
