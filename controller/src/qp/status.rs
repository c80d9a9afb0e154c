//! What a solve did: [`Status`] and the figures of [`Info`].

/// Outcome of one `solve()`. Never a panic: every failure is a variant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Status {
    /// Residuals and gap within `feastol`, `abstol`/`reltol`.
    #[default]
    Solved,
    /// The iteration cap was reached; the best iterate is returned.
    MaxIterations,
    /// The time budget ran out; the best iterate is returned.
    Deadline,
    /// `(y, z)` is a certificate: `z >= 0`, `A'y + G'z = 0`, `b'y + h'z < 0`.
    PrimalInfeasible,
    /// `x` is a certificate (a ray): `Qx = 0`, `Ax = 0`, `Gx <= 0`, `q'x < 0`.
    DualInfeasible,
    /// The step system could not be solved or produced non-finite numbers;
    /// the best finite iterate is returned.
    NumericalError,
    /// The problem data contain non-finite numbers or do not match the
    /// solver's dimensions; nothing was solved.
    InvalidInput,
    /// `Q` is not positive semidefinite (the QP is not convex): no
    /// stationary point is reported as a solution. Only the active-set
    /// backend tests for it (see `active_set`).
    NonConvex,
}

impl Status {
    /// Stable code for telemetry (`0` is reserved for "no QP this tick").
    pub fn code(self) -> u32 {
        match self {
            Status::Solved => 1,
            Status::MaxIterations => 2,
            Status::Deadline => 3,
            Status::PrimalInfeasible => 4,
            Status::DualInfeasible => 5,
            Status::NumericalError => 6,
            Status::InvalidInput => 7,
            Status::NonConvex => 8,
        }
    }

    /// Inverse of [`Status::code`] (`None` for 0 and unknown codes).
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            1 => Status::Solved,
            2 => Status::MaxIterations,
            3 => Status::Deadline,
            4 => Status::PrimalInfeasible,
            5 => Status::DualInfeasible,
            6 => Status::NumericalError,
            7 => Status::InvalidInput,
            8 => Status::NonConvex,
            _ => return None,
        })
    }

    /// Stable snake-case name, as printed by the tools.
    pub fn name(self) -> &'static str {
        match self {
            Status::Solved => "solved",
            Status::MaxIterations => "max_iterations",
            Status::Deadline => "deadline",
            Status::PrimalInfeasible => "primal_infeasible",
            Status::DualInfeasible => "dual_infeasible",
            Status::NumericalError => "numerical_error",
            Status::InvalidInput => "invalid_input",
            Status::NonConvex => "non_convex",
        }
    }

    /// `true` for [`Status::Solved`].
    pub fn is_solved(self) -> bool {
        self == Status::Solved
    }

    /// The solver returned a point worth looking at: solved, or stopped by
    /// the iteration cap or the deadline with its best iterate (whether to
    /// follow it is the caller's decision, from its residuals). Not for
    /// infeasible, numerical-error or invalid-input outcomes.
    pub fn is_usable(self) -> bool {
        matches!(
            self,
            Status::Solved | Status::MaxIterations | Status::Deadline
        )
    }
}

/// Figures of one solve, at the returned point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Info {
    /// Outcome.
    pub status: Status,
    /// Newton steps taken.
    pub iterations: u32,
    /// Largest violation of `Gx <= h` and `|Ax - b|` at the returned `x`
    /// (absolute, infinity norm).
    pub primal_residual: f64,
    /// `||Qx + q + A'y + G'z||_inf` at the returned point.
    pub dual_residual: f64,
    /// Duality gap `s'z`.
    pub gap: f64,
    /// `1/2 x'Qx + q'x + r` at the returned `x`.
    pub objective: f64,
    /// Wall time of the solve, ns.
    pub solve_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_stable_distinct_and_nonzero() {
        let all = [
            Status::Solved,
            Status::MaxIterations,
            Status::Deadline,
            Status::PrimalInfeasible,
            Status::DualInfeasible,
            Status::NumericalError,
            Status::InvalidInput,
            Status::NonConvex,
        ];
        for (i, s) in all.iter().enumerate() {
            assert_eq!(s.code(), i as u32 + 1);
            assert_eq!(Status::from_code(s.code()), Some(*s));
        }
        assert_eq!(Status::from_code(0), None);
    }
}
