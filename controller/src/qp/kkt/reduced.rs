//! Eq. 4.16, the algebraic inversion: eliminate `ds` and `dz` and solve
//!
//! ```text
//! M dx + A'dy = r1 + G'(W^-2 r3 - r4 ./ s),   A dx = r2,
//! M = Q + G' W^-2 G,   W^-2 = diag(z ./ s)
//! ```
//!
//! by one Cholesky factorization per iteration. Equalities: the system is
//! rewritten with `M + A'A` (the same solutions, since `A dx = r2`), which
//! is positive definite whenever `[Q; G; A]` has full column rank — so a
//! singular `Q` works — and `dy` comes from the Schur complement
//! `S = A (M + A'A)^-1 A'`. Then `dz = W^-2 (G dx - r3) + r4 ./ s`,
//! `ds = r3 - G dx`.

#![allow(non_snake_case)]

use super::super::linalg::{
    axpy, cholesky, cholesky_scaled, dot, gemv_t, syrk_lower_t, trsm_lower, trsv_lower,
    trsv_lower_t,
};
use super::super::problem::size;
use super::super::structure::Rows;
use super::super::{Problem, QpAllocator, Settings};
use super::KktError;
use super::Newton;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// Workspace of the reduced method (all sized in `new()`).
#[derive(Clone, Debug)]
pub(crate) struct Reduced<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    n: usize,
    m: usize,
    p: usize,
    /// `M + A'A + delta I`, then its Cholesky factor `L` (lower, inverted
    /// diagonal: see `linalg::cholesky`).
    L: OMatrix<f64, N, N>,
    /// `W^-2 = z ./ s`.
    dinv: OVector<f64, M>,
    /// `B = L^-1 A'`.
    B: OMatrix<f64, N, P>,
    /// `S = B'B`, then its Cholesky factor.
    S: OMatrix<f64, P, P>,
    /// Scratch.
    tz: OVector<f64, M>,
    u: OVector<f64, N>,
    w: OVector<f64, P>,
}

impl<N: Dim, M: Dim, P: Dim> Reduced<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) fn new(nd: N, md: M, pd: P) -> Self {
        Self {
            n: nd.value(),
            m: md.value(),
            p: pd.value(),
            L: OMatrix::zeros_generic(nd, nd),
            dinv: OVector::zeros_generic(md, U1),
            B: OMatrix::zeros_generic(nd, pd),
            S: OMatrix::zeros_generic(pd, pd),
            tz: OVector::zeros_generic(md, U1),
            u: OVector::zeros_generic(nd, U1),
            w: OVector::zeros_generic(pd, U1),
        }
    }

    /// Factor at `(s, z)`; `inv_s = 1 ./ s`. Returns the number of pivots
    /// replaced by dynamic regularization (0 for a clean factorization).
    #[inline(always)]
    pub(crate) fn factor(
        &mut self,
        prob: &Problem<N, M, P>,
        rows: &mut Rows<N, M>,
        inv_s: &OVector<f64, M>,
        z: &OVector<f64, M>,
        settings: &Settings,
    ) -> Result<u32, KktError> {
        let (n, m, p) = (size::<N>(self.n), size::<M>(self.m), size::<P>(self.p));
        for i in 0..m {
            self.dinv[i] = z[i] * inv_s[i];
        }
        // eq. 4.16: M = Q + G' W^-1 W^-T G, lower triangle.
        let l = self.L.as_mut_slice();
        let qs = prob.Q.as_slice();
        let mut qdiag = 0.0f64;
        for j in 0..n {
            l[j * n + j..(j + 1) * n].copy_from_slice(&qs[j * n + j..(j + 1) * n]);
            qdiag = qdiag.max(qs[j * n + j].abs());
        }
        // + G' W^-2 G: bounds on the diagonal, general rows packed (range
        // pairs once), over each column's range of nonzero rows.
        let dinv = &self.dinv;
        rows.gram_add(|i| dinv[i], l);
        if p > 0 {
            // + A'A: the same solutions, positive definite for singular Q.
            syrk_lower_t(prob.A.as_slice(), p, p, n, l, n);
        }
        let delta = settings.static_reg * (1.0 + qdiag);
        for j in 0..n {
            l[j * n + j] += delta;
        }
        // Per-column floor (see `cholesky_scaled`): relative to the
        // column's own diagonal, plus an absolute part for empty columns.
        let mut bumped = cholesky_scaled(l, n, n, 1e-13, 1e-13 * (1.0 + qdiag))
            .map_err(|_| KktError::NotFinite)?;
        if p > 0 {
            // B = L^-1 A', S = B'B.
            let b = self.B.as_mut_slice();
            let a = prob.A.as_slice();
            for i in 0..p {
                for j in 0..n {
                    b[j + i * n] = a[i + j * p];
                }
            }
            trsm_lower(self.L.as_slice(), n, n, b, n, p);
            let sm = self.S.as_mut_slice();
            sm.fill(0.0);
            syrk_lower_t(b, n, n, p, sm, p);
            let sdiag = (0..p).fold(0.0f64, |v, j| v.max(sm[j * p + j]));
            bumped += cholesky(sm, p, p, 1e-13 * (1.0 + sdiag)).map_err(|_| KktError::NotFinite)?;
        }
        // Every pivot was checked finite; a non-finite off-diagonal entry
        // shows in the step, which the caller checks.
        Ok(bumped)
    }

    #[inline(always)]
    pub(crate) fn solve(
        &mut self,
        prob: &Problem<N, M, P>,
        rows: &mut Rows<N, M>,
        inv_s: &OVector<f64, M>,
        rhs: &Newton<N, M, P>,
        out: &mut Newton<N, M, P>,
    ) {
        let (n, m, p) = (size::<N>(self.n), size::<M>(self.m), size::<P>(self.p));
        // tz = W^-2 r3 - r4 ./ s
        for i in 0..m {
            self.tz[i] = self.dinv[i] * rhs.z[i] - rhs.s[i] * inv_s[i];
        }
        // u = r1 + G' tz (+ A' r2 for the M + A'A form)
        let u = self.u.as_mut_slice();
        u.copy_from_slice(rhs.x.as_slice());
        rows.tmul_add(1.0, self.tz.as_slice(), u);
        if p > 0 {
            gemv_t(prob.A.as_slice(), p, p, n, rhs.y.as_slice(), u);
        }
        trsv_lower(self.L.as_slice(), n, n, u);
        if p > 0 {
            // S dy = B'u - r2, then u -= B dy.
            let b = self.B.as_slice();
            let w = self.w.as_mut_slice();
            for i in 0..p {
                w[i] = dot(&b[i * n..(i + 1) * n], u) - rhs.y[i];
            }
            trsv_lower(self.S.as_slice(), p, p, w);
            trsv_lower_t(self.S.as_slice(), p, p, w);
            for i in 0..p {
                axpy(-w[i], &b[i * n..(i + 1) * n], u);
            }
            out.y.as_mut_slice().copy_from_slice(w);
        }
        trsv_lower_t(self.L.as_slice(), n, n, u);
        out.x.as_mut_slice().copy_from_slice(u);
        // ds = r3 - G dx;  dz = (r4 - z o ds) ./ s = W^-2 (G dx - r3) + r4 ./ s
        rows.mul(-1.0, out.x.as_slice(), 0.0, out.s.as_mut_slice());
        for i in 0..m {
            let gdx = -out.s[i];
            out.s[i] += rhs.z[i];
            out.z[i] = self.dinv[i] * (gdx - rhs.z[i]) + rhs.s[i] * inv_s[i];
        }
    }
}
