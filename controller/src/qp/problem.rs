//! The QP `minimize 1/2 x'Qx + q'x + r  subject to  Gx <= h,  Ax = b`
//! (section 4.7), owned as nalgebra matrices generic over the dimension
//! type, so the same struct is fixed-size (`Const`) in the loop and
//! heap-backed (`Dyn`) in tools and tests.

#![allow(non_snake_case)]

use super::QpAllocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector};
use thiserror::Error;

/// A requested size does not match a compile-time (`Const`) size, or two
/// operands disagree.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
#[error("dimension `{what}`: expected {expected}, got {got}")]
pub struct DimensionError {
    /// Which dimension (`n`, `m`, `p`, ...).
    pub what: &'static str,
    /// Size required.
    pub expected: usize,
    /// Size given.
    pub got: usize,
}

/// Build the dimension value `D` for size `k`, refusing a `Const` mismatch
/// instead of panicking.
pub(crate) fn dim<D: Dim>(what: &'static str, k: usize) -> Result<D, DimensionError> {
    match D::try_to_usize() {
        Some(expected) if expected != k => Err(DimensionError {
            what,
            expected,
            got: k,
        }),
        _ => Ok(D::from_usize(k)),
    }
}

/// The size `k` of dimension `D`, as a compile-time constant for `Const`
/// sizes: the kernels, all inlined, then run loops of known trip count
/// (unrolled, no bounds checks) instead of loops over a runtime length.
#[inline(always)]
pub(crate) fn size<D: Dim>(k: usize) -> usize {
    D::try_to_usize().unwrap_or(k)
}

/// `minimize 1/2 x'Qx + q'x  s.t.  Gx <= h, Ax = b` with `n` variables,
/// `m` inequalities and `p` equalities. Fields are public: callers
/// overwrite the data in place every tick. `Q` must be symmetric positive
/// semidefinite (singular is fine); only its lower triangle is read by the
/// reduced KKT method, all of it by the residuals.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    /// Quadratic cost, `n x n`.
    pub Q: OMatrix<f64, N, N>,
    /// Linear cost, `n`.
    pub q: OVector<f64, N>,
    /// Inequality matrix, `m x n`.
    pub G: OMatrix<f64, M, N>,
    /// Inequality right-hand side, `m`.
    pub h: OVector<f64, M>,
    /// Equality matrix, `p x n`.
    pub A: OMatrix<f64, P, N>,
    /// Equality right-hand side, `p`.
    pub b: OVector<f64, P>,
    /// Constant cost (0 unless set): part of the reported objective and
    /// of the relative gap, so `reltol` means what it says.
    pub r: f64,
}

impl<N: Dim, M: Dim, P: Dim> Problem<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    /// All-zero problem of the given sizes (which must match `Const` sizes).
    pub fn zeros(n: usize, m: usize, p: usize) -> Result<Self, DimensionError> {
        let (nd, md, pd) = (dim::<N>("n", n)?, dim::<M>("m", m)?, dim::<P>("p", p)?);
        Ok(Self {
            Q: OMatrix::zeros_generic(nd, nd),
            q: OVector::zeros_generic(nd, nalgebra::U1),
            G: OMatrix::zeros_generic(md, nd),
            h: OVector::zeros_generic(md, nalgebra::U1),
            A: OMatrix::zeros_generic(pd, nd),
            b: OVector::zeros_generic(pd, nalgebra::U1),
            r: 0.0,
        })
    }

    /// `(n, m, p)`.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.q.len(), self.h.len(), self.b.len())
    }

    /// Copy of `other` with this type's dimension types (e.g. a `Dyn`
    /// problem read from a file into `Const` sizes).
    pub fn try_from_problem<N2: Dim, M2: Dim, P2: Dim>(
        other: &Problem<N2, M2, P2>,
    ) -> Result<Self, DimensionError>
    where
        DefaultAllocator: QpAllocator<N2, M2, P2>,
    {
        let (n, m, p) = other.dims();
        let mut out = Self::zeros(n, m, p)?;
        out.Q.as_mut_slice().copy_from_slice(other.Q.as_slice());
        out.q.as_mut_slice().copy_from_slice(other.q.as_slice());
        out.G.as_mut_slice().copy_from_slice(other.G.as_slice());
        out.h.as_mut_slice().copy_from_slice(other.h.as_slice());
        out.A.as_mut_slice().copy_from_slice(other.A.as_slice());
        out.b.as_mut_slice().copy_from_slice(other.b.as_slice());
        out.r = other.r;
        Ok(out)
    }

    /// Are the shapes consistent with `(n, m, p)` (relevant for `Dyn`)?
    pub fn shapes_match(&self, n: usize, m: usize, p: usize) -> bool {
        self.Q.shape() == (n, n)
            && self.q.len() == n
            && self.G.shape() == (m, n)
            && self.h.len() == m
            && self.A.shape() == (p, n)
            && self.b.len() == p
    }

    /// Every number finite?
    #[inline(always)]
    pub fn is_finite(&self) -> bool {
        let f = super::linalg::all_finite;
        f(self.Q.as_slice())
            & f(self.q.as_slice())
            & f(self.G.as_slice())
            & f(self.h.as_slice())
            & f(self.A.as_slice())
            & f(self.b.as_slice())
            & self.r.is_finite()
    }

    /// `1/2 x'Qx + q'x + r`.
    pub fn objective(&self, x: &OVector<f64, N>) -> f64 {
        0.5 * x.dot(&(&self.Q * x)) + self.q.dot(x) + self.r
    }

    /// Largest violation of `Gx <= h` and `|Ax - b|` (0 when feasible).
    pub fn primal_violation(&self, x: &OVector<f64, N>) -> f64 {
        let g = (&self.G * x - &self.h)
            .iter()
            .fold(0.0_f64, |v, r| v.max(*r));
        let a = (&self.A * x - &self.b)
            .iter()
            .fold(0.0_f64, |v, r| v.max(r.abs()));
        g.max(a)
    }
}
