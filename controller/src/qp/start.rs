//! Starting points (section 4.7): CVXOPT's cold start, the naive warm
//! start (the previous `x, y, z, s` as they are) and the warm start with
//! residual regulation (eq. 4.15, figure 4.4).
//!
//! Residual regulation, as implemented here. Let `(x-, y-, z-, s-)` be
//! the previous solution and `r_x-`, `r_z-` its dual and primal residuals
//! on the previous data. With the new data, eq. 4.15 keeps those
//! residuals:
//!
//! ```text
//! s = r_z- + h - G x-                               (primal, exact)
//! z = z- - (G')^+ (Q x- + q + A'y- + G'z- - r_x-)    (dual, least norm)
//! ```
//!
//! Near the constraint boundary (where a time-optimal MPC lives) these can
//! be zero or negative. The regulation keeps them strictly positive and
//! centred: every pair gets `s_i z_i >= mu_w`, raising the smaller-side
//! member (a nearly active constraint gets a slack, an inactive one a
//! multiplier), where `mu_w` is the complementarity the data change needs,
//! `mean(|s_i - s-_i| z-_i + |z_i - z-_i| s-_i)`, and at least the previous
//! solve's final `mu`. The residual this adds to the primal rows is
//! bounded by `mu_w / z_i` — the "regulated" residual of figure 4.4. The
//! interior-point iterations then start close to the new central path
//! instead of on the old boundary, which is what the naive warm start does
//! (and why it stalls, see the tests).
//!
//! The pseudo-inverse `(G')^+ v = G (G'G + eps I)^-1 v` is one `n x n`
//! Cholesky per warm start; with bound rows `G'G` is built in `O(m)`.

#![allow(non_snake_case)]

use super::linalg::{cholesky, syrk_lower_t, trsv_lower, trsv_lower_t};
use super::structure::Rows;
use super::{Problem, QpAllocator};
use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// Where `solve()` starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Start {
    /// CVXOPT's initial point: a least-squares solve with `W = I`, then `s`
    /// and `z` shifted into the interior.
    #[default]
    Cold,
    /// From this solver's previous solution with residual regulation
    /// (eq. 4.15). Falls back to `Cold` when there is no usable previous
    /// solution (first solve, or the previous one failed).
    Warm,
    /// From the previous `x, y, z, s` as they are, for comparison. Falls
    /// back to `Cold` like `Warm`.
    NaiveWarm,
}

impl Start {
    /// Stable lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Start::Cold => "cold",
            Start::Warm => "warm",
            Start::NaiveWarm => "naive_warm",
        }
    }
}

/// What the previous solve leaves for the next warm start.
#[derive(Clone, Debug)]
pub(crate) struct WarmMemory<N: Dim, M: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<M, N> + Allocator<N> + Allocator<M>,
{
    /// A finite, usable previous solution is in the solver's iterate.
    pub(crate) valid: bool,
    /// Dual residual of the previous solution on its data.
    pub(crate) rx: OVector<f64, N>,
    /// Primal residual `Gx + s - h` of the previous solution on its data.
    pub(crate) rz: OVector<f64, M>,
    /// Final complementarity `s'z / m` of the previous solve.
    pub(crate) mu: f64,
    /// `G'G + eps I` and its factor.
    gtg: OMatrix<f64, N, N>,
    /// Scratch.
    v: OVector<f64, N>,
    sprev: OVector<f64, M>,
    zprev: OVector<f64, M>,
    dz: OVector<f64, M>,
}

impl<N: Dim, M: Dim> WarmMemory<N, M>
where
    DefaultAllocator: Allocator<N, N> + Allocator<M, N> + Allocator<N> + Allocator<M>,
{
    pub(crate) fn new(nd: N, md: M) -> Self {
        Self {
            valid: false,
            rx: OVector::zeros_generic(nd, U1),
            rz: OVector::zeros_generic(md, U1),
            mu: 0.0,
            gtg: OMatrix::zeros_generic(nd, nd),
            v: OVector::zeros_generic(nd, U1),
            sprev: OVector::zeros_generic(md, U1),
            zprev: OVector::zeros_generic(md, U1),
            dz: OVector::zeros_generic(md, U1),
        }
    }

    /// Eq. 4.15 with regulation: overwrite `s`, `z` (with `x`, `y` kept
    /// from the previous solution) for the new data. `qx_aty` must hold
    /// `Q x + q + A'y` for the new data.
    pub(crate) fn regulate<P: Dim>(
        &mut self,
        prob: &Problem<N, M, P>,
        rows: &mut Rows<N, M>,
        x: &OVector<f64, N>,
        qx_aty: &OVector<f64, N>,
        z: &mut OVector<f64, M>,
        s: &mut OVector<f64, M>,
    ) where
        DefaultAllocator: QpAllocator<N, M, P>,
    {
        let n = x.len();
        let m = s.len();
        if m == 0 {
            return;
        }
        self.sprev.copy_from(s);
        self.zprev.copy_from(z);
        // eq. 4.15: s = r_s + h - G x
        s.copy_from(&self.rz);
        *s += &prob.h;
        rows.mul(-1.0, x.as_slice(), 1.0, s.as_mut_slice());
        // eq. 4.15: z = z- - (G')^+ (r_z + q + Qx + G'z-), with our sign
        // convention r_x- = Qx + q + A'y + G'z on the old data.
        self.v.copy_from(qx_aty);
        rows.tmul_add(1.0, z.as_slice(), self.v.as_mut_slice());
        self.v -= &self.rx;
        // (G')^+ v = G (G'G + eps I)^-1 v.
        let g = self.gtg.as_mut_slice();
        g.fill(0.0);
        for (_, c, a) in rows.bounds() {
            g[c * n + c] += a * a;
        }
        let mg = rows.general_count();
        syrk_lower_t(rows.packed(), mg, mg, n, g, n);
        let diag = (0..n).fold(0.0f64, |v, j| v.max(g[j * n + j]));
        let eps = 1e-10 * (1.0 + diag);
        for j in 0..n {
            g[j * n + j] += eps;
        }
        if cholesky(g, n, n, eps).is_ok() {
            trsv_lower(g, n, n, self.v.as_mut_slice());
            trsv_lower_t(g, n, n, self.v.as_mut_slice());
            rows.mul(1.0, self.v.as_slice(), 0.0, self.dz.as_mut_slice());
            *z -= &self.dz;
        }
        // Regulation: strictly positive, centred pairs.
        let mut mu_w = 0.0;
        for i in 0..m {
            mu_w += (s[i] - self.sprev[i]).abs() * self.zprev[i]
                + (z[i] - self.zprev[i]).abs() * self.sprev[i];
        }
        mu_w = (mu_w / m as f64).max(self.mu);
        if !(mu_w > 0.0) || !mu_w.is_finite() {
            mu_w = 1.0;
        }
        let root = mu_w.sqrt();
        for i in 0..m {
            let (si, zi) = (s[i], z[i]);
            if !(si > 0.0) && !(zi > 0.0) {
                s[i] = root;
                z[i] = root;
            } else if si >= zi {
                // inactive side: keep s, give z its share of mu_w
                z[i] = zi.max(mu_w / si);
            } else {
                s[i] = si.max(mu_w / zi);
            }
        }
    }
}
