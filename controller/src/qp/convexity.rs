//! Is a symmetric `Q` positive semidefinite? An indefinite `Q` is reported
//! as [`crate::qp::Status::NonConvex`], never "solved": both solvers would
//! otherwise return a stationary point, which for an indefinite `Q` may be
//! a saddle (`P = diag(1, -1)` was called "solved" by the interior point).
//! The active set asks only when the plain Cholesky of `Q` has met a pivot
//! that is not clearly positive (to tell a singular convex `Q`, solved by
//! its proximal outer loop, from an indefinite one); the interior point asks
//! at every cold start, whichever KKT form it factors.
//!
//! Cholesky with diagonal pivoting (Higham, *Accuracy and Stability of
//! Numerical Algorithms*, 2nd ed., section 10.3, the LAPACK `dpstrf`
//! strategy): eliminate the largest remaining diagonal entry while it
//! exceeds `tol`; `Q` is semidefinite (to `tol`) exactly when every
//! pivot was positive and the Schur complement left over has no entry
//! above `tol` in magnitude. A negative diagonal or an off-diagonal entry
//! larger than both of its diagonals is an indefinite 2 x 2 minor.

/// Semidefiniteness tolerance of [`is_semidefinite`], relative to
/// `max |Q_ij|`.
pub(crate) const PSD_TOL: f64 = 1e-9;

/// `a` (`n x n`, column-major, both triangles) is overwritten. `tol` is
/// absolute; the caller scales it with `Q` (by [`PSD_TOL`]).
#[inline(always)]
pub(crate) fn is_semidefinite(a: &mut [f64], n: usize, tol: f64) -> bool {
    for k in 0..n {
        // Largest remaining diagonal entry.
        let (mut p, mut best) = (k, a[k + k * n]);
        for i in k + 1..n {
            if a[i + i * n] > best {
                best = a[i + i * n];
                p = i;
            }
        }
        if !best.is_finite() {
            return false;
        }
        if best <= tol {
            // The Schur complement must vanish (to tol).
            return (k..n).all(|j| (k..n).all(|i| a[i + j * n].abs() <= tol));
        }
        if p != k {
            // Symmetric swap of rows and columns k and p.
            for j in 0..n {
                a.swap(k + j * n, p + j * n);
            }
            for i in 0..n {
                a.swap(i + k * n, i + p * n);
            }
        }
        let piv = a[k + k * n].sqrt();
        for i in k + 1..n {
            a[i + k * n] /= piv;
        }
        for j in k + 1..n {
            let ljk = a[j + k * n];
            if ljk == 0.0 {
                continue;
            }
            for i in k + 1..n {
                a[i + j * n] -= a[i + k * n] * ljk;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn test(q: &DMatrix<f64>) -> bool {
        let mut a = q.clone();
        let n = q.nrows();
        is_semidefinite(a.as_mut_slice(), n, 1e-9 * q.amax().max(1e-300))
    }

    #[test]
    fn tells_singular_convex_from_indefinite() {
        let b = DMatrix::from_fn(6, 3, |i, j| ((i * 5 + j * 3) % 7) as f64 - 3.0);
        let psd = &b * b.transpose();
        assert!(test(&psd), "rank-3 B B' is semidefinite");
        assert!(test(&DMatrix::zeros(4, 4)));
        let mut ind = psd.clone();
        ind[(5, 5)] -= 1e-3 * psd.amax() + psd[(5, 5)];
        assert!(!test(&ind), "a negative direction");
        // Zero diagonal, nonzero coupling: [[0, 1], [1, 0]].
        let saddle = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        assert!(!test(&saddle));
        let spd = psd + DMatrix::identity(6, 6);
        assert!(test(&spd));
    }
}
