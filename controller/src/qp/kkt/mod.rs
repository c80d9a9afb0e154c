//! The Newton step of one interior-point iteration (section 4.7, step 1):
//!
//! ```text
//! Q dx + A'dy + G'dz      = r1      (dual residual)
//! A dx                    = r2      (equalities)
//! G dx            + ds    = r3      (inequalities)
//!        z o ds  + s o dz = r4      (complementarity: lambda o (W dz + W^-T ds))
//! ```
//!
//! solved either whole ([`Kkt::Full`](super::Kkt::Full), [`full`]) or by the
//! algebraic inversion of eq. 4.16 ([`Kkt::Reduced`](super::Kkt::Reduced),
//! [`reduced`]). Both are refined iteratively against this unregularized
//! system.

#![allow(non_snake_case)]

pub(crate) mod full;
pub(crate) mod reduced;

use super::linalg::{all_finite, amax, gemv_n, gemv_t};
use super::structure::Rows;
use super::{Kkt, Problem, QpAllocator, Settings};
use nalgebra::{DefaultAllocator, Dim, OVector, U1};

/// A vector of the step system: blocks `x` (n), `y` (p), `z` (m), `s` (m).
#[derive(Clone, Debug)]
pub(crate) struct Newton<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) x: OVector<f64, N>,
    pub(crate) y: OVector<f64, P>,
    pub(crate) z: OVector<f64, M>,
    pub(crate) s: OVector<f64, M>,
}

impl<N: Dim, M: Dim, P: Dim> Newton<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) fn zeros(nd: N, md: M, pd: P) -> Self {
        Self {
            x: OVector::zeros_generic(nd, U1),
            y: OVector::zeros_generic(pd, U1),
            z: OVector::zeros_generic(md, U1),
            s: OVector::zeros_generic(md, U1),
        }
    }

    #[inline(always)]
    pub(crate) fn copy_from(&mut self, o: &Self) {
        self.x.copy_from(&o.x);
        self.y.copy_from(&o.y);
        self.z.copy_from(&o.z);
        self.s.copy_from(&o.s);
    }

    /// `self += alpha o`.
    #[inline(always)]
    pub(crate) fn axpy(&mut self, alpha: f64, o: &Self) {
        self.x.axpy(alpha, &o.x, 1.0);
        self.y.axpy(alpha, &o.y, 1.0);
        self.z.axpy(alpha, &o.z, 1.0);
        self.s.axpy(alpha, &o.s, 1.0);
    }

    /// Largest absolute entry (NaN if any is NaN or infinite).
    #[inline(always)]
    pub(crate) fn amax(&self) -> f64 {
        let m = amax(self.x.as_slice())
            .max(amax(self.y.as_slice()))
            .max(amax(self.z.as_slice()))
            .max(amax(self.s.as_slice()));
        if self.is_finite() { m } else { f64::NAN }
    }

    #[inline(always)]
    pub(crate) fn is_finite(&self) -> bool {
        all_finite(self.x.as_slice())
            & all_finite(self.y.as_slice())
            & all_finite(self.z.as_slice())
            & all_finite(self.s.as_slice())
    }
}

/// Why a factorization failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum KktError {
    /// Non-finite numbers in the step system.
    NotFinite,
}

/// Why a Newton step could not be computed (the solve ends in
/// [`super::Status::NumericalError`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum StepError {
    /// The step system could not be factored.
    Factor(KktError),
    /// Its solution is not finite.
    NonFinite,
}

impl From<KktError> for StepError {
    fn from(e: KktError) -> Self {
        StepError::Factor(e)
    }
}

/// The iterate's scaling `W = diag(sqrt(s ./ z))` as the step system sees
/// it: `s`, `1 ./ s` and `z` of the current iterate.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Scaling<'a, M: Dim>
where
    DefaultAllocator: nalgebra::allocator::Allocator<M>,
{
    /// Slacks.
    pub s: &'a OVector<f64, M>,
    /// Their reciprocals.
    pub inv_s: &'a OVector<f64, M>,
    /// Multipliers.
    pub z: &'a OVector<f64, M>,
}

/// The selected method with its workspace.
#[derive(Debug)]
pub(crate) enum KktSystem<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    Full(full::Full),
    Reduced(reduced::Reduced<N, M, P>),
}

impl<N: Dim, M: Dim, P: Dim> KktSystem<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) fn new(kkt: Kkt, nd: N, md: M, pd: P) -> Self {
        match kkt {
            Kkt::Full => KktSystem::Full(full::Full::new(nd.value(), md.value(), pd.value())),
            Kkt::Reduced => KktSystem::Reduced(reduced::Reduced::new(nd, md, pd)),
        }
    }

    /// Factor the step system at the scaling `w`. Returns how many pivots
    /// needed dynamic regularization: refine only then.
    #[inline(always)]
    pub(crate) fn factor(
        &mut self,
        prob: &Problem<N, M, P>,
        rows: &mut Rows<N, M>,
        w: &Scaling<'_, M>,
        settings: &Settings,
    ) -> Result<u32, KktError> {
        match self {
            KktSystem::Full(f) => f.factor(prob, w.s, w.z, settings),
            KktSystem::Reduced(r) => r.factor(prob, rows, w.inv_s, w.z, settings),
        }
    }

    #[inline(always)]
    fn solve_once(
        &mut self,
        prob: &Problem<N, M, P>,
        rows: &mut Rows<N, M>,
        w: &Scaling<'_, M>,
        rhs: &Newton<N, M, P>,
        out: &mut Newton<N, M, P>,
    ) {
        match self {
            KktSystem::Full(f) => f.solve(w.s, w.z, rhs, out),
            KktSystem::Reduced(r) => r.solve(prob, rows, w.inv_s, rhs, out),
        }
    }
}

/// `res = rhs - K d` for the unregularized step system at the scaling `w`.
#[inline(always)]
pub(crate) fn residual<N: Dim, M: Dim, P: Dim>(
    prob: &Problem<N, M, P>,
    rows: &mut Rows<N, M>,
    w: &Scaling<'_, M>,
    rhs: &Newton<N, M, P>,
    d: &Newton<N, M, P>,
    res: &mut Newton<N, M, P>,
) where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let (n, _, p) = prob.dims();
    res.copy_from(rhs);
    // r1 - Q dx - A'dy - G'dz
    let rx = res.x.as_mut_slice();
    for v in rx.iter_mut() {
        *v = -*v;
    }
    gemv_n(prob.Q.as_slice(), n, n, n, d.x.as_slice(), rx);
    gemv_t(prob.A.as_slice(), p, p, n, d.y.as_slice(), rx);
    rows.tmul_add(1.0, d.z.as_slice(), rx);
    for v in rx.iter_mut() {
        *v = -*v;
    }
    // r2 - A dx
    let ry = res.y.as_mut_slice();
    for v in ry.iter_mut() {
        *v = -*v;
    }
    gemv_n(prob.A.as_slice(), p, p, n, d.x.as_slice(), ry);
    for v in ry.iter_mut() {
        *v = -*v;
    }
    // r3 - G dx - ds
    rows.mul(-1.0, d.x.as_slice(), 1.0, res.z.as_mut_slice());
    res.z -= &d.s;
    // r4 - z o ds - s o dz
    let (s, z) = (w.s, w.z);
    for i in 0..res.s.len() {
        res.s[i] -= z[i] * d.s[i] + s[i] * d.z[i];
    }
}

/// Workspace for iterative refinement.
#[derive(Clone, Debug)]
pub(crate) struct Refine<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    res: Newton<N, M, P>,
    corr: Newton<N, M, P>,
    keep: Newton<N, M, P>,
}

impl<N: Dim, M: Dim, P: Dim> Refine<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) fn new(nd: N, md: M, pd: P) -> Self {
        Self {
            res: Newton::zeros(nd, md, pd),
            corr: Newton::zeros(nd, md, pd),
            keep: Newton::zeros(nd, md, pd),
        }
    }

    /// Solve `K out = rhs` with the system factored at `w`, then refine up
    /// to `steps` times while the residual shrinks. Returns the final
    /// residual's largest entry.
    #[inline(always)]
    pub(crate) fn solve(
        &mut self,
        kkt: &mut KktSystem<N, M, P>,
        prob: &Problem<N, M, P>,
        rows: &mut Rows<N, M>,
        w: &Scaling<'_, M>,
        rhs: &Newton<N, M, P>,
        out: &mut Newton<N, M, P>,
        steps: u32,
    ) -> Result<f64, StepError> {
        kkt.solve_once(prob, rows, w, rhs, out);
        if steps == 0 {
            return if out.is_finite() {
                Ok(0.0)
            } else {
                Err(StepError::NonFinite)
            };
        }
        let scale = 1.0 + rhs.amax();
        residual(prob, rows, w, rhs, out, &mut self.res);
        let mut err = self.res.amax();
        for _ in 0..steps {
            if !(err > 1e-14 * scale) {
                break;
            }
            self.keep.copy_from(out);
            kkt.solve_once(prob, rows, w, &self.res, &mut self.corr);
            out.axpy(1.0, &self.corr);
            residual(prob, rows, w, rhs, out, &mut self.res);
            let e = self.res.amax();
            if !(e < err) {
                out.copy_from(&self.keep);
                break;
            }
            err = e;
        }
        if err.is_finite() {
            Ok(err)
        } else {
            Err(StepError::NonFinite)
        }
    }
}
