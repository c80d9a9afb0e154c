//! The whole step system of section 4.7 solved directly: the
//! `(n + p + 2m)`-sized matrix
//!
//! ```text
//! [ Q   A'  G'   0  ] [dx]   [r1]
//! [ A   0   0    0  ] [dy] = [r2]
//! [ G   0   0    I  ] [dz]   [r3]
//! [ 0   0   W   W^-1] [ds]   [r4 ./ lambda]
//! ```
//!
//! (the last block row is the dissertation's `lambda W dz + lambda W^-T ds`
//! divided by `lambda = sqrt(s z)`, which keeps it well scaled as `s` or
//! `z` go to zero), factored by dense LU with partial pivoting, about
//! `(n + p + 2m)^3` flops per iteration: the "primal-dual" baseline of
//! Table 4.1. Its matrix is always on the heap, allocated in `new()`:
//! nalgebra cannot name `N + P + 2M` for `Const` sizes past 127.

#![allow(non_snake_case)]

use super::super::linalg::{amax, lu, lu_solve};
use super::super::{Problem, QpAllocator, Settings};
use super::{KktError, Newton};
use nalgebra::{DefaultAllocator, Dim, OVector};
use std::vec::Vec;

/// Workspace of the full method.
#[derive(Clone, Debug)]
pub(crate) struct Full {
    n: usize,
    m: usize,
    p: usize,
    /// Order `n + p + 2m`, column-major, then its LU factors.
    K: Vec<f64>,
    piv: Vec<usize>,
    /// `lambda = sqrt(s z)` of the last factorization.
    lambda: Vec<f64>,
    rhs: Vec<f64>,
}

impl Full {
    pub(crate) fn new(n: usize, m: usize, p: usize) -> Self {
        let k = n + p + 2 * m;
        Self {
            n,
            m,
            p,
            K: vec![0.0; k * k],
            piv: vec![0; k],
            lambda: vec![0.0; m],
            rhs: vec![0.0; k],
        }
    }

    #[inline(always)]
    pub(crate) fn factor<N: Dim, M: Dim, P: Dim>(
        &mut self,
        prob: &Problem<N, M, P>,
        s: &OVector<f64, M>,
        z: &OVector<f64, M>,
        settings: &Settings,
    ) -> Result<u32, KktError>
    where
        DefaultAllocator: QpAllocator<N, M, P>,
    {
        let (n, m, p) = (self.n, self.m, self.p);
        let k = n + p + 2 * m;
        let (oy, oz, os) = (n, n + p, n + p + m);
        let K = &mut self.K;
        K.fill(0.0);
        let q = prob.Q.as_slice();
        let g = prob.G.as_slice();
        let a = prob.A.as_slice();
        let mut qdiag = 0.0f64;
        for j in 0..n {
            for i in 0..n {
                K[i + j * k] = q[i + j * n];
            }
            qdiag = qdiag.max(q[j + j * n].abs());
            for i in 0..p {
                K[oy + i + j * k] = a[i + j * p]; // A
                K[j + (oy + i) * k] = a[i + j * p]; // A'
            }
            for i in 0..m {
                K[oz + i + j * k] = g[i + j * m]; // G
                K[j + (oz + i) * k] = g[i + j * m]; // G'
            }
        }
        for i in 0..m {
            let lam = (s[i] * z[i]).sqrt();
            let w = (s[i] / z[i]).sqrt();
            self.lambda[i] = lam;
            K[oz + i + (os + i) * k] = 1.0; // I
            K[os + i + (oz + i) * k] = w; // W dz
            K[os + i + (os + i) * k] = 1.0 / w; // W^-1 ds
        }
        // Static regularization, quasi-definite signs; refinement removes it.
        let delta = settings.static_reg * (1.0 + qdiag);
        for j in 0..n {
            K[j + j * k] += delta;
        }
        for i in 0..p {
            K[oy + i + (oy + i) * k] -= delta;
        }
        if !amax(K).is_finite() {
            return Err(KktError::NotFinite);
        }
        let rcond = lu(K, k, k, &mut self.piv).map_err(|_| KktError::NotFinite)?;
        if rcond == 0.0 {
            return Err(KktError::NotFinite);
        }
        // A tiny pivot ratio plays the part of a regularized pivot: refine.
        Ok(u32::from(rcond < 1e-12))
    }

    #[inline(always)]
    pub(crate) fn solve<N: Dim, M: Dim, P: Dim>(
        &mut self,
        _s: &OVector<f64, M>,
        _z: &OVector<f64, M>,
        rhs: &Newton<N, M, P>,
        out: &mut Newton<N, M, P>,
    ) where
        DefaultAllocator: QpAllocator<N, M, P>,
    {
        let (n, m, p) = (self.n, self.m, self.p);
        let k = n + p + 2 * m;
        let (oy, oz, os) = (n, n + p, n + p + m);
        let r = &mut self.rhs;
        r[..n].copy_from_slice(rhs.x.as_slice());
        r[oy..oz].copy_from_slice(rhs.y.as_slice());
        r[oz..os].copy_from_slice(rhs.z.as_slice());
        for i in 0..m {
            r[os + i] = rhs.s[i] / self.lambda[i];
        }
        lu_solve(&self.K, k, k, &self.piv, r);
        out.x.as_mut_slice().copy_from_slice(&r[..n]);
        out.y.as_mut_slice().copy_from_slice(&r[oy..oz]);
        out.z.as_mut_slice().copy_from_slice(&r[oz..os]);
        out.s.as_mut_slice().copy_from_slice(&r[os..k]);
    }
}
