//! Down-sampling (section 4.6): the full-horizon vector `x_p` (length
//! `n_full`) is the linear interpolation of a coarse vector `x~_p` by a
//! ratio `alpha`,
//!
//! ```text
//! x_p(i) = x~_p(k) + (i - (k - 1) alpha - 1) / alpha * (x~_p(k + 1) - x~_p(k)),
//! k = floor((i - 1) / alpha) + 1           (1-based)
//! ```
//!
//! i.e. `x_p = S_d x~_p` with `S_d` of size `n_full x n_coarse`,
//! `n_coarse = ceil((n_full - 1) / alpha) + 1`, so the coarse knots sit at
//! full samples `0, alpha, 2 alpha, ...` and the last knot at or past the
//! horizon's end (samples past it are extrapolated back by the last
//! segment: the last row is exact). The text's fraction
//! `(i - (k - 1) alpha + 1) / alpha` is garbled (it would not give
//! `x_p = x~_p(k)` at a knot); this uses the interpolation weight that does.
//!
//! A QP in `x_p` maps to one in `x~_p`: `Q -> S_d' Q S_d`, `q -> S_d' q`,
//! `G -> G S_d` (the constraints stay at every full sample, so the
//! inter-sample limits of eqs. 4.12-4.14 are checked at the fine rate;
//! the dissertation's `S_d' G S_d` / `S_d' h` form, which aggregates
//! constraints, is not used because it loses the per-sample bound).
//! `A -> A S_d`; `h`, `b` unchanged. Multi-channel vectors stacked
//! time-major (`[u(0); u(1); ...]` with `channels` entries each) use
//! [`interpolation_matrix_channels`], `S_d (x) I`.

#![allow(non_snake_case)]

use crate::qp::{DynProblem, Problem, QpAllocator};
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim};
use thiserror::Error;

/// Why a down-sampling operator cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum DownsampleError {
    /// `n_full` must be at least 1.
    #[error("down-sampling: n_full must be at least 1 (got {0})")]
    EmptyHorizon(usize),
    /// `alpha` must be at least 1.
    #[error("down-sampling: ratio alpha must be at least 1 (got {0})")]
    BadRatio(usize),
    /// A matrix does not have `n_full` columns.
    #[error("down-sampling: matrix has {got} columns, S_d has {expected} rows")]
    Shape {
        /// `n_full`.
        expected: usize,
        /// Columns given.
        got: usize,
    },
}

/// Number of coarse knots for `n_full` samples at ratio `alpha`.
pub fn coarse_len(n_full: usize, alpha: usize) -> usize {
    if n_full <= 1 || alpha <= 1 {
        return n_full;
    }
    (n_full - 1).div_ceil(alpha) + 1
}

/// `S_d`: `n_full x coarse_len(n_full, alpha)`, rows sum to 1, row
/// `k alpha` is the unit vector `e_k`.
pub fn interpolation_matrix(n_full: usize, alpha: usize) -> Result<DMatrix<f64>, DownsampleError> {
    interpolation_matrix_channels(n_full, alpha, 1)
}

/// `S_d (x) I_channels` for time-major stacked vectors of `channels`
/// signals: `(n_full channels) x (coarse_len channels)`.
pub fn interpolation_matrix_channels(
    n_full: usize,
    alpha: usize,
    channels: usize,
) -> Result<DMatrix<f64>, DownsampleError> {
    if n_full == 0 {
        return Err(DownsampleError::EmptyHorizon(n_full));
    }
    if alpha == 0 {
        return Err(DownsampleError::BadRatio(alpha));
    }
    let nc = coarse_len(n_full, alpha);
    let c = channels.max(1);
    let mut S = DMatrix::zeros(n_full * c, nc * c);
    for i in 0..n_full {
        // 0-based: knot k = floor(i / alpha), weight t = (i - k alpha) / alpha.
        let k = (i / alpha).min(nc - 1);
        let t = (i - k * alpha) as f64 / alpha as f64;
        for ch in 0..c {
            if t == 0.0 || k + 1 >= nc {
                S[(i * c + ch, k * c + ch)] = 1.0;
            } else {
                S[(i * c + ch, k * c + ch)] = 1.0 - t;
                S[(i * c + ch, (k + 1) * c + ch)] = t;
            }
        }
    }
    Ok(S)
}

/// `S_d' Q S_d`.
pub fn reduce_hessian(Q: &DMatrix<f64>, S: &DMatrix<f64>) -> Result<DMatrix<f64>, DownsampleError> {
    check(Q.ncols(), S)?;
    Ok(S.transpose() * Q * S)
}

/// `S_d' q`.
pub fn reduce_linear(q: &DVector<f64>, S: &DMatrix<f64>) -> Result<DVector<f64>, DownsampleError> {
    check(q.len(), S)?;
    Ok(S.tr_mul(q))
}

/// `G S_d` (also for `A`).
pub fn reduce_constraints(
    G: &DMatrix<f64>,
    S: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DownsampleError> {
    check(G.ncols(), S)?;
    Ok(G * S)
}

fn check(cols: usize, S: &DMatrix<f64>) -> Result<(), DownsampleError> {
    if cols == S.nrows() {
        Ok(())
    } else {
        Err(DownsampleError::Shape {
            expected: S.nrows(),
            got: cols,
        })
    }
}

/// The whole QP in the coarse variables: `x_p = S_d x~_p`. Solve the
/// result and map back with `S_d * x~`.
pub fn reduce_problem<N: Dim, M: Dim, P: Dim>(
    full: &Problem<N, M, P>,
    S: &DMatrix<f64>,
) -> Result<DynProblem, DownsampleError>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let (n, m, p) = full.dims();
    let nc = S.ncols();
    if n != S.nrows() {
        return Err(DownsampleError::Shape {
            expected: S.nrows(),
            got: n,
        });
    }
    let Qd = DMatrix::from_column_slice(n, n, full.Q.as_slice());
    let Gd = DMatrix::from_column_slice(m, n, full.G.as_slice());
    let Ad = DMatrix::from_column_slice(p, n, full.A.as_slice());
    let qd = DVector::from_column_slice(full.q.as_slice());
    let mut out = DynProblem::zeros(nc, m, p).expect("Dyn sizes always match");
    let mut Qr = reduce_hessian(&Qd, S)?;
    // Symmetrize against round-off so the reduced Q stays exactly symmetric.
    let Qt = Qr.transpose();
    Qr += Qt;
    Qr *= 0.5;
    out.Q = Qr;
    out.q = reduce_linear(&qd, S)?;
    out.G = reduce_constraints(&Gd, S)?;
    out.h = DVector::from_column_slice(full.h.as_slice());
    out.A = reduce_constraints(&Ad, S)?;
    out.b = DVector::from_column_slice(full.b.as_slice());
    out.r = full.r;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knots_are_exact_and_rows_interpolate() {
        let S = interpolation_matrix(11, 5).unwrap();
        assert_eq!(S.shape(), (11, 3));
        // knots at samples 0, 5, 10
        assert_eq!(
            S.row(0).iter().copied().collect::<Vec<_>>(),
            vec![1.0, 0.0, 0.0]
        );
        assert_eq!(
            S.row(5).iter().copied().collect::<Vec<_>>(),
            vec![0.0, 1.0, 0.0]
        );
        assert_eq!(
            S.row(10).iter().copied().collect::<Vec<_>>(),
            vec![0.0, 0.0, 1.0]
        );
        assert!((S[(2, 0)] - 0.6).abs() < 1e-15 && (S[(2, 1)] - 0.4).abs() < 1e-15);
        for i in 0..11 {
            assert!((S.row(i).sum() - 1.0).abs() < 1e-15);
        }
        // A linear ramp on the knots is reproduced exactly at every sample.
        let coarse = DVector::from_vec(vec![0.0, 5.0, 10.0]);
        let full = &S * coarse;
        for i in 0..11 {
            assert!((full[i] - i as f64).abs() < 1e-12);
        }
    }

    #[test]
    fn ratio_one_is_identity_and_errors_are_named() {
        let S = interpolation_matrix(4, 1).unwrap();
        assert_eq!(S, DMatrix::identity(4, 4));
        assert_eq!(
            interpolation_matrix(0, 2),
            Err(DownsampleError::EmptyHorizon(0))
        );
        assert_eq!(
            interpolation_matrix(4, 0),
            Err(DownsampleError::BadRatio(0))
        );
        assert!(
            reduce_linear(&DVector::zeros(3), &S)
                .unwrap_err()
                .to_string()
                .contains("columns")
        );
    }

    #[test]
    fn channels_interleave() {
        let S = interpolation_matrix_channels(3, 2, 2).unwrap();
        assert_eq!(S.shape(), (6, 4));
        // sample 1 of channel 1 = 0.5 knot0 + 0.5 knot1 of channel 1
        assert_eq!(S[(3, 1)], 0.5);
        assert_eq!(S[(3, 3)], 0.5);
        assert_eq!(S[(3, 0)], 0.0);
    }
}
