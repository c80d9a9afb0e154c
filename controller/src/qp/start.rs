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
//! centred with `s_i z_i >= mu_w`, where `mu_w` is the complementarity the
//! data change disturbs (`mean` over pairs of the change of the small
//! member times the large one, and at least the previous final `mu`):
//!
//! * a constraint active at the previous solution (`z- > s-`) keeps its
//!   multiplier and gets the slack `max(s, mu_w / z)`;
//! * an inactive one still clear of its bound keeps its slack and gets
//!   the multiplier `max(z, mu_w / s)`;
//! * an inactive one the new data violate gets the moderate pair
//!   `s = sqrt(mu_w)`, `z = max(z, sqrt(mu_w))`.
//!
//! The primal residual this adds is bounded by `mu_w / z_i` on the active
//! rows and `sqrt(mu_w)` plus the violation on the newly violated ones —
//! the "regulated" residual of figure 4.4. A regulated point whose
//! relative residual still exceeds 1 belongs to a different problem (the
//! previous solution is no nearer than the cold start), and the solver
//! starts cold. The naive warm start keeps the old point as it is: on the
//! boundary its products `s_i z_i` are ~1e-10, the first steps are blocked
//! and it stalls (see `tests/qp_warm.rs`).
//!
//! The pseudo-inverse `(G')^+ v = G (G'G + eps I)^-1 v` is one `n x n`
//! Cholesky per warm start; with bound rows `G'G` is built in `O(m)`.

#![allow(non_snake_case)]

use super::linalg::{cholesky, trsv_lower, trsv_lower_t};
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
    /// From this solver's previous solution (or the point given to
    /// `Solver::set_warm_start`) with residual regulation (eq. 4.15). Falls
    /// back to `Cold` when there is no usable previous solution (first
    /// solve, or the previous one failed) or it is farther than the cold
    /// start.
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
    /// The factor of `G'G + eps I`, for the `G` of [`Rows::generation`]
    /// `gtg_for` (0: none).
    gtg: OMatrix<f64, N, N>,
    gtg_for: u64,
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
            gtg_for: 0,
            v: OVector::zeros_generic(nd, U1),
            sprev: OVector::zeros_generic(md, U1),
            zprev: OVector::zeros_generic(md, U1),
            dz: OVector::zeros_generic(md, U1),
        }
    }

    /// Eq. 4.15 with regulation: overwrite `s`, `z` (with `x`, `y` kept
    /// from the previous solution) for the new data. `qx_aty` must hold
    /// `Q x + q + A'y` for the new data.
    #[inline(always)]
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
        // (G')^+ v = G (G'G + eps I)^-1 v; the factor is kept while G is.
        let g = self.gtg.as_mut_slice();
        if self.gtg_for != rows.generation() {
            g.fill(0.0);
            rows.gram_add(|_| 1.0, g);
            let diag = (0..n).fold(0.0f64, |v, j| v.max(g[j * n + j]));
            let eps = 1e-10 * (1.0 + diag);
            for j in 0..n {
                g[j * n + j] += eps;
            }
            let ok = cholesky(g, n, n, eps).is_ok();
            self.gtg_for = if ok { rows.generation() } else { 0 };
        }
        if self.gtg_for == rows.generation() {
            trsv_lower(g, n, n, self.v.as_mut_slice());
            trsv_lower_t(g, n, n, self.v.as_mut_slice());
            rows.mul(1.0, self.v.as_slice(), 0.0, self.dz.as_mut_slice());
            *z -= &self.dz;
        }
        // Regulation: strictly positive, centred pairs. mu_w is the
        // complementarity the data change disturbs: on each pair, the change
        // of its small member times its large member.
        let mut mu_w = 0.0;
        for i in 0..m {
            mu_w += if self.zprev[i] > self.sprev[i] {
                (s[i] - self.sprev[i]).abs() * self.zprev[i]
            } else {
                (z[i] - self.zprev[i]).abs() * self.sprev[i]
            };
        }
        mu_w = (mu_w / m as f64).max(self.mu);
        if !(mu_w > 0.0) || !mu_w.is_finite() {
            mu_w = 1.0;
        }
        let root = mu_w.sqrt();
        for i in 0..m {
            let (si, zi) = (s[i], z[i]);
            if self.zprev[i] > self.sprev[i] {
                // Was active: keep its multiplier, give the slack its share.
                let zi = if zi > 0.0 { zi } else { self.zprev[i] };
                let zi = zi.max(root * 1e-3);
                z[i] = zi;
                s[i] = si.max(mu_w / zi);
            } else if si >= root {
                // Inactive and still clear of the bound.
                z[i] = zi.max(mu_w / si);
            } else {
                // Was inactive, now (nearly) violated: a moderate pair.
                s[i] = root;
                z[i] = zi.max(root);
            }
        }
    }
}
