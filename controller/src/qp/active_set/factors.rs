//! The QP as a least-distance problem (DAQP section 3): with
//! `H = Q + rho I = L L'` (Cholesky; `rho = 0` unless `Q` is singular),
//! `u = L'x + L^-1 f` turns `min 1/2 x'Hx + f'x` into `min 1/2 |u|^2`
//! subject to
//!
//! ```text
//! M u <= d,   M = G L'^-1,   d = h + M v,   v = L^-1 f      (DAQP eq. 6)
//! ```
//!
//! and the equalities alike. Each row of `M` is scaled to unit length
//! (its `d` with it), so the tolerances mean the same for every row and the
//! Gram matrix of the working set has a unit diagonal.
//!
//! `L` and `M` depend on `Q`, `G`, `A` only: they are computed when those
//! change (compared bit for bit with the last solve's copies, or promised
//! constant by `Settings::constant_matrices`) and reused otherwise, so a
//! tick whose only new data are `q`, `h`, `b` costs `O(n^2 + m n)` for
//! `v` and `d` before the first iteration. When only some rows of `G`
//! change (the contour MPC: its feed and contour rows turn with the path,
//! its drive and velocity rows stay), only those rows of `M` are solved
//! again, `O(k n^2)` for `k` rows instead of `O(m n^2)`, and the solver
//! keeps the factors of a working set none of whose rows changed.

#![allow(non_snake_case)]

use super::Settings;
use crate::qp::convexity::{PSD_TOL, is_semidefinite};
use crate::qp::linalg::{
    all_finite, amax, axpy, cholesky_scaled, dot, gemv_n, trsm_right_lower_t, trsv_lower,
    trsv_lower_t,
};
use crate::qp::problem::size;
use crate::qp::{Problem, QpAllocator};
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// A pivot of the plain Cholesky of `Q` at most this times its own
/// diagonal (or zero) means `Q` is singular to working precision
/// (condition beyond ~1e12): the proximal loop takes over.
const SINGULAR_PIVOT: f64 = 1e-12;

/// Why the factors could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum FactorError {
    /// `Q` has a direction of negative curvature.
    NonConvex,
    /// A non-finite number in `Q`, `G` or `A`, or a failed factorisation.
    NotFinite,
}

/// What [`Factors::update`] changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Update {
    /// Nothing: the matrices are those of the last solve.
    Same,
    /// Only the rows of `G` that [`Factors::changed`] reports (`L` and the
    /// rows of `A` and of the other inequalities are as before).
    Rows,
    /// Everything was built anew.
    All,
}

/// `L`, the normalised `M` of inequalities and equalities, and the copies
/// of `Q`, `G`, `A` they belong to.
#[derive(Clone, Debug)]
pub(crate) struct Factors<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    n: usize,
    m: usize,
    p: usize,
    /// Cholesky factor of `H` (lower, inverted diagonal: see `linalg::cholesky`).
    L: OMatrix<f64, N, N>,
    /// Proximal weight (0: `Q` positive definite).
    rho: f64,
    /// Rows of `M` for `G`, row `i` contiguous (`n x m` column-major in
    /// an `m x n` buffer, so no further allocator bound is needed).
    Mg: OMatrix<f64, M, N>,
    /// The same rows column-major (entry `(i, j)` at `i + j m`), for
    /// `M_g u`: `n` contiguous `axpy`s over all `m` rows vectorize, where
    /// `m` dot products of length `n` each end in a horizontal sum (3x
    /// faster on the FF-MPC's 287 x 47, and this product is most of a
    /// warm solve).
    Mgc: OMatrix<f64, M, N>,
    /// Rows of `M` for `A`, likewise (the column-major copy is the
    /// build's workspace).
    Ma: OMatrix<f64, P, N>,
    Mac: OMatrix<f64, P, N>,
    /// Row-wise update: which rows of `G` changed in the last update, their
    /// indices, and their new rows of `M` (column-major, leading dimension
    /// their count) with scales and first columns.
    changed: OVector<bool, M>,
    rows: OVector<usize, M>,
    W: OMatrix<f64, M, N>,
    ws: OVector<f64, M>,
    wf: OVector<usize, M>,
    /// `1 / |row of G L'^-1|` (0 for a zero row of `G`).
    sg: OVector<f64, M>,
    /// First nonzero column of each row of `G`, `A` (`n`: a zero row).
    fg: OVector<usize, M>,
    fa: OVector<usize, P>,
    /// Likewise for `A`.
    sa: OVector<f64, P>,
    /// The matrices the factors were built from.
    Q_seen: OMatrix<f64, N, N>,
    G_seen: OMatrix<f64, M, N>,
    A_seen: OMatrix<f64, P, N>,
    /// Bumped at every rebuild (0: never built).
    generation: u64,
    /// Outcome of the last build, returned again while the matrices stay.
    state: Result<(), FactorError>,
}

/// Bit-for-bit equality (NaN is then a change like any other value, and
/// the comparison vectorizes).
#[inline(always)]
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.iter()
        .zip(b)
        .fold(true, |eq, (x, y)| eq & (x.to_bits() == y.to_bits()))
}

impl<N: Dim, M: Dim, P: Dim> Factors<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) fn new(nd: N, md: M, pd: P) -> Self {
        Self {
            n: nd.value(),
            m: md.value(),
            p: pd.value(),
            L: OMatrix::zeros_generic(nd, nd),
            rho: 0.0,
            Mg: OMatrix::zeros_generic(md, nd),
            Mgc: OMatrix::zeros_generic(md, nd),
            Ma: OMatrix::zeros_generic(pd, nd),
            Mac: OMatrix::zeros_generic(pd, nd),
            changed: OVector::from_element_generic(md, U1, false),
            rows: OVector::from_element_generic(md, U1, 0),
            W: OMatrix::zeros_generic(md, nd),
            ws: OVector::zeros_generic(md, U1),
            wf: OVector::from_element_generic(md, U1, 0),
            sg: OVector::zeros_generic(md, U1),
            sa: OVector::zeros_generic(pd, U1),
            fg: OVector::from_element_generic(md, U1, 0),
            fa: OVector::from_element_generic(pd, U1, 0),
            Q_seen: OMatrix::zeros_generic(nd, nd),
            G_seen: OMatrix::zeros_generic(md, nd),
            A_seen: OMatrix::zeros_generic(pd, nd),
            generation: 0,
            state: Err(FactorError::NotFinite),
        }
    }

    #[inline(always)]
    fn sizes(&self) -> (usize, usize, usize) {
        (size::<N>(self.n), size::<M>(self.m), size::<P>(self.p))
    }

    /// Changes whenever the factors are rebuilt (0: never built).
    #[inline(always)]
    pub(crate) fn generation(&self) -> u64 {
        self.generation
    }

    /// Forget the factors: the next [`Self::update`] rebuilds them.
    pub(crate) fn invalidate(&mut self) {
        self.generation = 0;
    }

    /// Proximal weight in use (0 when `Q` is positive definite).
    #[inline(always)]
    pub(crate) fn rho(&self) -> f64 {
        self.rho
    }

    /// Bring the factors up to date with `prob`'s matrices.
    #[inline(always)]
    pub(crate) fn update(
        &mut self,
        prob: &Problem<N, M, P>,
        settings: &Settings,
    ) -> Result<Update, FactorError> {
        let built = self.generation > 0;
        if built && settings.constant_matrices {
            return self.state.map(|_| Update::Same);
        }
        let (n, m, _) = self.sizes();
        if built
            && same_bits(prob.Q.as_slice(), self.Q_seen.as_slice())
            && same_bits(prob.A.as_slice(), self.A_seen.as_slice())
        {
            // Row by row: which rows of G differ from the last solve's.
            let (g, seen) = (prob.G.as_slice(), self.G_seen.as_slice());
            let changed = self.changed.as_mut_slice();
            changed[..m].fill(false);
            for j in 0..n {
                for i in 0..m {
                    changed[i] |= g[i + j * m].to_bits() != seen[i + j * m].to_bits();
                }
            }
            let mut k = 0;
            for i in 0..m {
                if changed[i] {
                    self.rows[k] = i;
                    k += 1;
                }
            }
            if k == 0 {
                return self.state.map(|_| Update::Same);
            }
            if k < m && self.state.is_ok() {
                self.G_seen.copy_from(&prob.G);
                self.generation = self.generation.wrapping_add(1).max(1);
                self.state = self.build_rows(g, k);
                return self.state.map(|_| Update::Rows);
            }
        }
        self.Q_seen.copy_from(&prob.Q);
        self.G_seen.copy_from(&prob.G);
        self.A_seen.copy_from(&prob.A);
        self.generation = self.generation.wrapping_add(1).max(1);
        self.state = self.build(prob, settings);
        self.state.map(|_| Update::All)
    }

    /// Did row `i` of `G` change in the last [`Update::Rows`] update?
    #[inline(always)]
    pub(crate) fn changed(&self, i: usize) -> bool {
        self.changed[i]
    }

    /// Rows `rows[..k]` of `M` anew from those of `g` (`m x n`
    /// column-major), `L` unchanged.
    #[inline(always)]
    fn build_rows(&mut self, g: &[f64], k: usize) -> Result<(), FactorError> {
        let (n, m, _) = self.sizes();
        let (w, rows) = (self.W.as_mut_slice(), self.rows.as_slice());
        for j in 0..n {
            for t in 0..k {
                w[t + j * k] = g[rows[t] + j * m];
            }
        }
        if !all_finite(&w[..k * n]) {
            return Err(FactorError::NotFinite);
        }
        rows_of_M(
            self.L.as_slice(),
            n,
            k,
            w,
            self.ws.as_mut_slice(),
            self.wf.as_mut_slice(),
        )?;
        let (mgc, mg) = (self.Mgc.as_mut_slice(), self.Mg.as_mut_slice());
        for t in 0..k {
            let i = rows[t];
            self.sg[i] = self.ws[t];
            self.fg[i] = self.wf[t];
        }
        for j in 0..n {
            for t in 0..k {
                let (i, v) = (rows[t], w[t + j * k]);
                mgc[i + j * m] = v;
                mg[i * n + j] = v;
            }
        }
        Ok(())
    }

    #[inline(always)]
    fn build(&mut self, prob: &Problem<N, M, P>, settings: &Settings) -> Result<(), FactorError> {
        let (n, m, p) = self.sizes();
        let q = prob.Q.as_slice();
        // Cholesky reads one triangle of Q; the objective all of it.
        if !(all_finite(q) & all_finite(prob.G.as_slice()) & all_finite(prob.A.as_slice())) {
            return Err(FactorError::NotFinite);
        }
        let l = self.L.as_mut_slice();
        // Plain Cholesky of Q first: positive definite is the common case.
        l.copy_from_slice(q);
        let bumped = cholesky_scaled(l, n, n, SINGULAR_PIVOT, f64::MIN_POSITIVE)
            .map_err(|_| FactorError::NotFinite)?;
        self.rho = 0.0;
        if bumped > 0 {
            // Singular or indefinite: only a semidefinite Q is convex.
            l.copy_from_slice(q);
            if !is_semidefinite(l, n, PSD_TOL * amax(q).max(f64::MIN_POSITIVE)) {
                return Err(FactorError::NonConvex);
            }
            let dmax = (0..n).fold(0.0f64, |a, j| a.max(q[j + j * n]));
            self.rho = settings.prox_eps * if dmax > 0.0 { dmax } else { 1.0 };
            l.copy_from_slice(q);
            for j in 0..n {
                l[j + j * n] += self.rho;
            }
            let bumped = cholesky_scaled(l, n, n, SINGULAR_PIVOT, f64::MIN_POSITIVE)
                .map_err(|_| FactorError::NotFinite)?;
            if bumped > 0 {
                return Err(FactorError::NotFinite);
            }
        }
        let l = self.L.as_slice();
        let (mgc, mac) = (self.Mgc.as_mut_slice(), self.Mac.as_mut_slice());
        mgc[..m * n].copy_from_slice(&prob.G.as_slice()[..m * n]);
        mac[..p * n].copy_from_slice(&prob.A.as_slice()[..p * n]);
        rows_of_M(l, n, m, mgc, self.sg.as_mut_slice(), self.fg.as_mut_slice())?;
        rows_of_M(l, n, p, mac, self.sa.as_mut_slice(), self.fa.as_mut_slice())?;
        transpose(mgc, m, n, self.Mg.as_mut_slice());
        transpose(mac, p, n, self.Ma.as_mut_slice());
        Ok(())
    }

    /// Normalised row `i` of `M` for inequality `i < m`, equality `i - m`
    /// otherwise.
    #[inline(always)]
    pub(crate) fn row(&self, i: usize) -> &[f64] {
        let (n, m, _) = self.sizes();
        if i < m {
            &self.Mg.as_slice()[i * n..(i + 1) * n]
        } else {
            let e = i - m;
            &self.Ma.as_slice()[e * n..(e + 1) * n]
        }
    }

    /// First column where row `i` of `M` (as [`Self::row`]) can be
    /// nonzero: that of its row of `G` or `A`, since `L^-1` is lower
    /// triangular. Bounds on late variables and lower block-triangular
    /// (condensed MPC) rows then cost only their tails in every product.
    #[inline(always)]
    pub(crate) fn first(&self, i: usize) -> usize {
        let m = size::<M>(self.m);
        if i < m { self.fg[i] } else { self.fa[i - m] }
    }

    /// Row scale of constraint `i` (as [`Self::row`]; 0 for a zero row):
    /// the multiplier of the QP is the LDP's times this.
    #[inline(always)]
    pub(crate) fn scale(&self, i: usize) -> f64 {
        let m = size::<M>(self.m);
        if i < m { self.sg[i] } else { self.sa[i - m] }
    }

    /// For the linear term `f`: `v = L^-1 f`, `dg`, `da` the normalised
    /// right-hand sides `s (h + M_raw v)` of inequalities and equalities.
    #[inline(always)]
    pub(crate) fn linear(
        &self,
        f: &[f64],
        h: &[f64],
        b: &[f64],
        v: &mut [f64],
        dg: &mut [f64],
        da: &mut [f64],
    ) {
        let (n, m, p) = self.sizes();
        v[..n].copy_from_slice(&f[..n]);
        trsv_lower(self.L.as_slice(), n, n, v);
        self.mul_g(v, dg);
        for i in 0..m {
            dg[i] += self.sg[i] * h[i];
        }
        for e in 0..p {
            da[e] = self.sa[e] * b[e] + dot(self.row(m + e), v);
        }
    }

    /// `out = M_g u` (every inequality row).
    #[inline(always)]
    pub(crate) fn mul_g(&self, u: &[f64], out: &mut [f64]) {
        let (n, m, _) = self.sizes();
        out[..m].fill(0.0);
        gemv_n(self.Mgc.as_slice(), m, m, n, u, out);
    }

    /// `x = L'^-1 (u - v)`, the QP's point for the LDP's `u`.
    #[inline(always)]
    pub(crate) fn to_x(&self, u: &[f64], v: &[f64], x: &mut [f64]) {
        let n = size::<N>(self.n);
        for j in 0..n {
            x[j] = u[j] - v[j];
        }
        trsv_lower_t(self.L.as_slice(), n, n, x);
    }

    /// Gram entry of constraints `i` and `j`.
    #[inline(always)]
    pub(crate) fn gram(&self, i: usize, j: usize) -> f64 {
        let f = self.first(i).max(self.first(j));
        dot(&self.row(i)[f..], &self.row(j)[f..])
    }

    /// `u += alpha M_i'`.
    #[inline(always)]
    pub(crate) fn axpy_row(&self, alpha: f64, i: usize, u: &mut [f64]) {
        let f = self.first(i);
        axpy(alpha, &self.row(i)[f..], &mut u[f..]);
    }
}

/// The `k` rows of `M` for the `k x n` matrix of rows of `G` or `A` in
/// `cm` (column-major, leading dimension `k`), all at once and in place:
/// `cm` becomes `g L'^-1` with each row scaled to unit length; `s[i]` is
/// `1 / norm` (0 for a zero row, which stays zero) and `first[i]` the
/// row's first nonzero column (`n` for a zero row; `L^-1` is lower
/// triangular, so it is that of the row of `g`). Each step of the
/// triangular solve is an `axpy` down all `k` rows.
#[inline(always)]
fn rows_of_M(
    l: &[f64],
    n: usize,
    k: usize,
    cm: &mut [f64],
    s: &mut [f64],
    first: &mut [usize],
) -> Result<(), FactorError> {
    trsm_right_lower_t(l, n, n, cm, k, k);
    s[..k].fill(0.0);
    first[..k].fill(n);
    for j in (0..n).rev() {
        for i in 0..k {
            let v = cm[i + j * k];
            s[i] += v * v;
            first[i] = if v != 0.0 { j } else { first[i] };
        }
    }
    for v in s[..k].iter_mut() {
        if !v.is_finite() {
            return Err(FactorError::NotFinite);
        }
        *v = if *v > 0.0 { 1.0 / v.sqrt() } else { 0.0 };
    }
    for j in 0..n {
        for i in 0..k {
            cm[i + j * k] *= s[i];
        }
    }
    Ok(())
}

/// `rm` (row `i` contiguous at `i n`) from the `k x n` column-major `cm`.
#[inline(always)]
fn transpose(cm: &[f64], k: usize, n: usize, rm: &mut [f64]) {
    for j in 0..n {
        for i in 0..k {
            rm[i * n + j] = cm[i + j * k];
        }
    }
}
