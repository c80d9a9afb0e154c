//! Row structure of `G`: rows with a single nonzero (bounds on one
//! variable, the bulk of MPC constraints: input limits, box bounds) are
//! applied as scalars; the other ("general") rows are packed into a dense
//! block. `Gx`, `G'z` and `G' W^-2 G` then cost `O(m_bounds)` for the
//! bounds. Checked once per solve, because callers overwrite `G` in place
//! between ticks: an unchanged `G` is left as it is, one with new values
//! in the same structure (zero pattern and mirrors) is only repacked.
//!
//! The general rows are packed in order of their number of nonzeros, and
//! each packed column keeps the range of packed rows between its first and
//! last nonzero. Condensed MPC constraints are lower block-triangular (the
//! row of horizon step `k` depends on the inputs before `k` only), so in
//! this order each input's column is nonzero on a suffix of the rows, and
//! `Gx`, `G'z` and `G' W^-2 G` restricted to the ranges skip the zero
//! blocks: about half the work for the products and two thirds for
//! `G' W^-2 G`. Any `G` gives the same results (ranges cover every nonzero);
//! only the work saved depends on the pattern.
//!
//! A general row that is the exact negation of another (a range
//! constraint `l <= g'x <= u` written as two rows, as in most MPC
//! formulations) is packed once, with its mirror remembered: `Gx` gives
//! the mirror `-g'x`, `G'z` uses `z_up - z_down`, and `G' D G` weights the
//! packed row by `d_up + d_down` — half the work for such pairs. A softened
//! range `-e <= g'x - l`, `-e <= -g'x + u` (both rows share the slack's
//! coefficient `c`, column `s`) is a mirror too: the packed row is `g`
//! without column `s`, and the shared column is added in `O(n)`.

#![allow(non_snake_case)]

use super::linalg::{PANEL, gemv_n_ranged, gemv_t_ranged, lower_col_update, lower_panel_update};
use super::problem::size;
use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// Marker in `col` for a general row; in `mirror`, for no mirror.
const GENERAL: usize = usize::MAX;

/// Candidates after a general row (in packed order, same number of
/// nonzeros, same first column and magnitude) compared when looking for
/// its mirror: keeps the search `O(m n)` whatever `G` is.
const MIRROR_CANDIDATES: usize = 8;

/// Is row `b` of `G` (`m x n`, column-major) row `a` negated, except
/// perhaps in one column where both have the same nonzero coefficient?
/// `Some(that column)` (`GENERAL` for none) or `None`.
#[inline(always)]
fn mirror_of(g: &[f64], m: usize, n: usize, a: usize, b: usize) -> Option<usize> {
    let mut common = GENERAL;
    for j in 0..n {
        let (va, vb) = (g[a + j * m], g[b + j * m]);
        if vb == -va {
            continue;
        }
        if vb == va && common == GENERAL {
            common = j;
        } else {
            return None;
        }
    }
    Some(common)
}

/// Bound and general rows of `G`, with the general rows packed.
#[derive(Clone, Debug)]
pub(crate) struct Rows<N: Dim, M: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<M, N> + Allocator<N> + Allocator<M>,
{
    n: usize,
    m: usize,
    /// Per row: the column of its only nonzero, or `GENERAL`.
    col: OVector<usize, M>,
    /// Per row: that nonzero (bound rows only).
    coef: OVector<f64, M>,
    /// Indices of the general rows in packed order, `mg` used.
    general: OVector<usize, M>,
    /// Per row: its number of nonzeros.
    nnz: OVector<usize, M>,
    /// Per column: first packed row with a nonzero.
    lo: OVector<usize, N>,
    /// Per column: one past the last packed row with a nonzero (`lo == hi`:
    /// none).
    hi: OVector<usize, N>,
    /// Per packed row: the index of the row that is its exact negation
    /// (not packed itself), or `GENERAL`.
    mirror: OVector<usize, M>,
    /// Per packed row with a mirror: the column both share (same nonzero
    /// coefficient, left out of the packed row), or `GENERAL`; and that
    /// coefficient.
    shared: OVector<usize, M>,
    shared_coef: OVector<f64, M>,
    /// Per row: its first nonzero column (`n` for an empty row).
    first: OVector<usize, M>,
    /// Number of packed general rows (mirrors not counted).
    mg: usize,
    /// Number of bound rows.
    mb: usize,
    /// Indices of the bound rows, `m - mg` used.
    bounds: OVector<usize, M>,
    /// General rows packed, `mg x n` column-major with leading dim `mg`.
    Gg: OMatrix<f64, M, N>,
    /// The same rows transposed, `n x mg` with leading dim `n` (row `k` of
    /// the packed `G` is column `k`; stored in an `m x n` buffer so no
    /// other allocator bound is needed).
    Ggt: OMatrix<f64, M, N>,
    /// `(D^1/2 G)'` of the packed rows for [`Self::gram_add`] (`n x mg`,
    /// leading dim `n`).
    Gs: OMatrix<f64, M, N>,
    /// Scratch of length `m` for gathers and scatters.
    tmp: OVector<f64, M>,
    /// The `G` last analysed, and how many different `G`s have been: an
    /// unchanged `G` (linear MPC with fixed constraints, the common case)
    /// skips the analysis, and the warm start keeps its `G'G` factor.
    seen: OMatrix<f64, M, N>,
    generation: u64,
}

impl<N: Dim, M: Dim> Rows<N, M>
where
    DefaultAllocator: Allocator<N, N> + Allocator<M, N> + Allocator<N> + Allocator<M>,
{
    pub(crate) fn new(nd: N, md: M) -> Self {
        Self {
            n: nd.value(),
            m: md.value(),
            col: OVector::from_element_generic(md, U1, GENERAL),
            coef: OVector::zeros_generic(md, U1),
            general: OVector::from_element_generic(md, U1, 0),
            nnz: OVector::from_element_generic(md, U1, 0),
            lo: OVector::from_element_generic(nd, U1, 0),
            hi: OVector::from_element_generic(nd, U1, md.value()),
            mirror: OVector::from_element_generic(md, U1, GENERAL),
            shared: OVector::from_element_generic(md, U1, GENERAL),
            shared_coef: OVector::zeros_generic(md, U1),
            first: OVector::from_element_generic(md, U1, 0),
            mg: md.value(),
            mb: 0,
            bounds: OVector::from_element_generic(md, U1, 0),
            Gg: OMatrix::zeros_generic(md, nd),
            Ggt: OMatrix::zeros_generic(md, nd),
            Gs: OMatrix::zeros_generic(md, nd),
            tmp: OVector::zeros_generic(md, U1),
            seen: OMatrix::zeros_generic(md, nd),
            generation: 0,
        }
    }

    /// Classify the rows of `G`, pack the general ones (fewest nonzeros
    /// first, a row's mirror not packed) and find each packed column's
    /// range of nonzero rows.
    #[inline(always)]
    pub(crate) fn analyse(&mut self, G: &OMatrix<f64, M, N>) {
        let (n, m) = (size::<N>(self.n), size::<M>(self.m));
        let g = G.as_slice();
        // Compared as bits: NaN is then a change like any other, and the
        // comparison vectorizes.
        let same = self.generation > 0
            && g.iter()
                .zip(self.seen.as_slice())
                .fold(true, |eq, (a, b)| eq & (a.to_bits() == b.to_bits()));
        if same {
            return;
        }
        // Values changed but not the structure (a condensed MPC whose
        // matrices follow the operating point, as the contour MPC's do every
        // tick): keep the classification, the order and the ranges, refresh
        // the values. Any order is exact, so only a mirror that no longer
        // holds forces the full analysis; one that newly appeared is just
        // not exploited until then.
        let keep = self.generation > 0 && self.same_structure(g);
        self.seen.as_mut_slice().copy_from_slice(g);
        self.generation += 1;
        if keep {
            for &i in &self.bounds.as_slice()[..self.mb] {
                self.coef[i] = g[i + self.col[i] * m];
            }
            self.pack(g, false);
            return;
        }
        // One pass down the columns (contiguous, branch-free, vectorized):
        // per row its number of nonzeros, its first and its last nonzero
        // column. A pass along the rows would stride by `m` through all of
        // `G` (larger than L1 for 100 x 50) with a data-dependent branch
        // per entry, which cost more than an interior-point iteration.
        let cnt = &mut self.nnz.as_mut_slice()[..m];
        let last = &mut self.col.as_mut_slice()[..m];
        let first = &mut self.first.as_mut_slice()[..m];
        cnt.fill(0);
        last.fill(0);
        first.fill(n);
        for j in (0..n).rev() {
            let gc = &g[j * m..(j + 1) * m];
            for (((c, l), f), &v) in cnt
                .iter_mut()
                .zip(last.iter_mut())
                .zip(first.iter_mut())
                .zip(gc)
            {
                let nz = v != 0.0;
                *c += usize::from(nz);
                *l = if nz && *l < j { j } else { *l };
                *f = if nz { j } else { *f };
            }
        }
        let mut mg = 0;
        let mut mb = 0;
        for i in 0..m {
            if self.nnz[i] == 1 {
                self.coef[i] = g[i + self.col[i] * m];
                self.bounds[mb] = i;
                mb += 1;
            } else {
                self.col[i] = GENERAL;
                self.coef[i] = 0.0;
                self.general[mg] = i;
                mg += 1;
            }
        }
        // Packed order: by number of nonzeros (the ranges' saving), then by
        // first nonzero column and its magnitude, which puts a row and its
        // negation next to each other; the index breaks ties
        // deterministically. In place, no allocation.
        let (nnz, first) = (&self.nnz, &self.first);
        let key = |i: usize| {
            let f = first[i];
            let lead = if f < n {
                g[i + f * m].abs().to_bits()
            } else {
                0
            };
            (nnz[i], f, lead, i)
        };
        self.general.as_mut_slice()[..mg].sort_unstable_by_key(|&i| key(i));
        // Mirrors: among the next few rows of the same key, one that is
        // this row negated, except perhaps in one shared column. `col`
        // (GENERAL for general rows) marks taken rows with `0` while
        // `mirror` is rebuilt in packed order.
        let general = self.general.as_mut_slice();
        let mirror = self.mirror.as_mut_slice();
        let shared = self.shared.as_mut_slice();
        let mut packed = 0;
        for a in 0..mg {
            let ra = general[a];
            if self.col[ra] != GENERAL {
                continue;
            }
            let ka = key(ra);
            let (mut partner, mut common) = (GENERAL, GENERAL);
            for &rb in general[a + 1..mg].iter().take(MIRROR_CANDIDATES) {
                let kb = key(rb);
                if (kb.0, kb.1, kb.2) != (ka.0, ka.1, ka.2) {
                    break;
                }
                if self.col[rb] != GENERAL {
                    continue;
                }
                if let Some(c) = mirror_of(g, m, n, ra, rb) {
                    (partner, common) = (rb, c);
                    break;
                }
            }
            if partner != GENERAL {
                self.col[partner] = 0;
            }
            general[packed] = ra;
            mirror[packed] = partner;
            shared[packed] = common;
            packed += 1;
        }
        // Packed rows kept `GENERAL`; only the taken mirrors were marked.
        for &i in &mirror[..packed] {
            if i != GENERAL {
                self.col[i] = GENERAL;
            }
        }
        self.mg = packed;
        self.mb = mb;
        self.pack(g, true);
    }

    /// Does `g` have the zero pattern of the `G` last analysed, and does
    /// every packed row's mirror still hold with the same shared column?
    #[inline(always)]
    fn same_structure(&self, g: &[f64]) -> bool {
        let (n, m) = (size::<N>(self.n), size::<M>(self.m));
        let pattern = g
            .iter()
            .zip(self.seen.as_slice())
            .fold(true, |eq, (a, b)| eq & ((*a == 0.0) == (*b == 0.0)));
        pattern
            && (0..self.mg).all(|k| {
                let b = self.mirror[k];
                b == GENERAL || mirror_of(g, m, n, self.general[k], b) == Some(self.shared[k])
            })
    }

    /// Copy the packed rows of `g` (in packed order, shared columns left
    /// out) into `Gg`, `Ggt`, and the shared coefficients; with `ranges`,
    /// also find each column's range of nonzero packed rows.
    #[inline(always)]
    fn pack(&mut self, g: &[f64], ranges: bool) {
        let (n, m, mg) = (size::<N>(self.n), size::<M>(self.m), self.mg);
        for k in 0..mg {
            if self.shared[k] != GENERAL {
                self.shared_coef[k] = g[self.general[k] + self.shared[k] * m];
            }
        }
        let gg = self.Gg.as_mut_slice();
        let ggt = self.Ggt.as_mut_slice();
        for j in 0..n {
            let (mut lo, mut hi) = (mg, 0);
            for (k, &i) in self.general.as_slice()[..mg].iter().enumerate() {
                let v = if self.shared[k] == j {
                    0.0
                } else {
                    g[i + j * m]
                };
                gg[k + j * mg] = v;
                ggt[j + k * n] = v;
                // Selects, not branches: the pattern is data.
                let nz = v != 0.0;
                lo = if nz && k < lo { k } else { lo };
                hi = if nz { k + 1 } else { hi };
            }
            if !ranges {
                continue;
            }
            if lo >= hi {
                (lo, hi) = (0, 0);
            }
            self.lo[j] = lo;
            self.hi[j] = hi;
        }
    }

    /// Changes whenever [`Self::analyse`] sees a different `G`.
    pub(crate) fn generation(&self) -> u64 {
        self.generation
    }

    /// Bound rows as `(row, column, coefficient)`.
    #[inline(always)]
    pub(crate) fn bounds(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.bounds.as_slice()[..self.mb]
            .iter()
            .map(|&i| (i, self.col[i], self.coef[i]))
    }

    /// The weight of packed row `k` in `G' D G`: `d` of the row plus `d` of
    /// its mirror.
    #[inline(always)]
    fn weight(&self, k: usize, d: impl Fn(usize) -> f64) -> f64 {
        let w = d(self.general[k]);
        match self.mirror[k] {
            GENERAL => w,
            i => w + d(i),
        }
    }

    /// Lower triangle of `L += G' diag(d) G` (`n x n`, leading dim `n`),
    /// `d(i)` the weight of row `i`, `d >= 0`: bounds on the diagonal, the
    /// packed rows by `L += Gs Gs'`, `Gs = (D^1/2 G)'`, column by column over
    /// the packed rows where `G`'s column is nonzero (outside them `Gs` is
    /// zero, so the sum is exact, and the lower block-triangular rows of a
    /// condensed MPC skip their zeros).
    #[inline(always)]
    pub(crate) fn gram_add(&mut self, d: impl Fn(usize) -> f64 + Copy, l: &mut [f64]) {
        let n = size::<N>(self.n);
        for (i, c, a) in self.bounds() {
            l[c * n + c] += d(i) * a * a;
        }
        let mg = self.mg;
        if mg == 0 {
            return;
        }
        for k in 0..mg {
            let r = self.weight(k, d).sqrt();
            let src = &self.Ggt.as_slice()[k * n..(k + 1) * n];
            for (o, v) in self.Gs.as_mut_slice()[k * n..(k + 1) * n]
                .iter_mut()
                .zip(src)
            {
                *o = v * r;
            }
        }
        // Four columns at a time over the union of their ranges (register
        // tiles, see `lower_panel_update`), the last few one by one.
        let gs = &self.Gs.as_slice()[..mg * n];
        let (lo, hi) = (self.lo.as_slice(), self.hi.as_slice());
        let mut j0 = 0;
        while j0 + PANEL <= n {
            let (mut k0, mut k1) = (usize::MAX, 0);
            for j in (j0..j0 + PANEL).filter(|&j| lo[j] < hi[j]) {
                (k0, k1) = (k0.min(lo[j]), k1.max(hi[j]));
            }
            if k0 < k1 {
                lower_panel_update(gs, n, n, j0, (k0, k1), 1.0, &mut l[j0 * n..], n);
            }
            j0 += PANEL;
        }
        for j in j0..n {
            let col = &mut l[j * n + j..(j + 1) * n];
            lower_col_update(gs, n, n, j, (lo[j], hi[j]), 1.0, col);
        }
        // Shared columns: (d_a + d_b) c^2 on the diagonal and the cross
        // terms (d_a - d_b) c (u e_s' + e_s u') in column and row s, formed
        // from the same rounded factors as the packed row's `Gs = r u`
        // (`r = sqrt(d_a + d_b)`, `w = r c`, `t = (d_a - d_b) / r^2`): when
        // one row's weight dominates (an active row, `z / s ~ 1 / gap`)
        // the term is then exactly the rank-one `(Gs + w e_s)(Gs + w e_s)'`
        // of rounded numbers, which the factorization removes cleanly;
        // split roundings would leave `eps z / s` behind.
        for k in 0..mg {
            let sc = self.shared[k];
            if sc == GENERAL {
                continue;
            }
            let (da, db) = (d(self.general[k]), d(self.mirror[k]));
            let sum = da + db;
            let w = sum.sqrt() * self.shared_coef[k];
            let t = if sum > 0.0 { (da - db) / sum } else { 0.0 };
            l[sc * n + sc] += w * w;
            let cross = t * w;
            let u = &self.Gs.as_slice()[k * n..(k + 1) * n];
            for (o, &v) in l[sc * n + sc + 1..(sc + 1) * n]
                .iter_mut()
                .zip(&u[sc + 1..])
            {
                *o += cross * v;
            }
            for (j, &v) in u[..sc].iter().enumerate() {
                l[sc + j * n] += cross * v;
            }
        }
    }

    /// `out = alpha G x + beta out`.
    #[inline(always)]
    pub(crate) fn mul(&mut self, alpha: f64, x: &[f64], beta: f64, out: &mut [f64]) {
        let mg = self.mg;
        let scaled = |o: f64| if beta == 0.0 { 0.0 } else { beta * o };
        for (i, c, a) in self.bounds() {
            out[i] = alpha * a * x[c] + scaled(out[i]);
        }
        if mg > 0 {
            let tmp = &mut self.tmp.as_mut_slice()[..mg];
            tmp.fill(0.0);
            let (lo, hi) = (self.lo.as_slice(), self.hi.as_slice());
            gemv_n_ranged(
                &self.Gg.as_slice()[..mg * size::<N>(self.n)],
                mg,
                lo,
                hi,
                x,
                tmp,
            );
            for k in 0..mg {
                let common = match self.shared[k] {
                    GENERAL => 0.0,
                    c => self.shared_coef[k] * x[c],
                };
                let i = self.general[k];
                out[i] = alpha * (tmp[k] + common) + scaled(out[i]);
                let i = self.mirror[k];
                if i != GENERAL {
                    out[i] = alpha * (common - tmp[k]) + scaled(out[i]);
                }
            }
        }
    }

    /// `out += alpha G' z`.
    #[inline(always)]
    pub(crate) fn tmul_add(&mut self, alpha: f64, z: &[f64], out: &mut [f64]) {
        let mg = self.mg;
        for (i, c, a) in self.bounds() {
            out[c] += alpha * a * z[i];
        }
        if mg > 0 {
            let tmp = &mut self.tmp.as_mut_slice()[..mg];
            for k in 0..mg {
                let down = match self.mirror[k] {
                    GENERAL => 0.0,
                    i => z[i],
                };
                tmp[k] = alpha * (z[self.general[k]] - down);
            }
            let (lo, hi) = (self.lo.as_slice(), self.hi.as_slice());
            gemv_t_ranged(
                &self.Gg.as_slice()[..mg * size::<N>(self.n)],
                mg,
                lo,
                hi,
                tmp,
                out,
            );
            for k in 0..mg {
                let c = self.shared[k];
                if c != GENERAL {
                    let zs = z[self.general[k]] + z[self.mirror[k]];
                    out[c] += alpha * self.shared_coef[k] * zs;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Dyn};

    /// Rows of a condensed MPC: row `k` uses inputs `0..k` and a slack;
    /// bound rows mixed in; an all-zero row; two rows with their exact
    /// negations (range constraints), one of them far from its mirror, a
    /// softened one (negation except for the shared slack) and a row that
    /// differs from a negation in two columns (not a mirror).
    fn example() -> DMatrix<f64> {
        let (m, n) = (14, 5);
        let mut g = DMatrix::zeros(m, n);
        for (i, k) in [(0, 3), (2, 1), (3, 4), (5, 2), (7, 4)] {
            for j in 0..k {
                g[(i, j)] = 1.0 + (i * n + j) as f64 * 0.1;
            }
            g[(i, n - 1)] = -1.0;
        }
        g[(1, 2)] = 2.0;
        g[(4, n - 1)] = -1.0;
        g[(6, 0)] = -3.0;
        for j in 0..n {
            g[(9, j)] = -g[(3, j)];
            g[(10, j)] = -g[(5, j)];
            g[(11, j)] = -g[(0, j)];
        }
        g[(11, n - 1)] = -1.0;
        g[(12, 1)] = 0.5;
        g[(12, 3)] = -0.25;
        for j in 0..n {
            g[(13, j)] = -g[(7, j)];
        }
        g[(13, 0)] = g[(7, 0)];
        g[(13, n - 1)] = -1.0;
        g
    }

    /// `Rows` with `g` analysed.
    fn analysed(g: &DMatrix<f64>) -> Rows<Dyn, Dyn> {
        let (m, n) = g.shape();
        let mut rows = Rows::<Dyn, Dyn>::new(Dyn(n), Dyn(m));
        rows.analyse(g);
        rows
    }

    #[test]
    fn packed_rows_order_by_nonzeros_and_pair_mirrors() {
        let g = example();
        let n = g.ncols();
        let rows = analysed(&g);
        assert_eq!(rows.bounds().count(), 3);
        let packed = &rows.general.as_slice()[..rows.mg];
        let mirror = &rows.mirror.as_slice()[..rows.mg];
        // 11 general rows, three of them mirrors: 8 packed, fewest nonzeros
        // first (the zero row 8 first), each with its mirror.
        assert_eq!(packed.len(), 8);
        assert_eq!(packed[0], 8);
        let nnz = |i: usize| (0..n).filter(|&j| g[(i, j)] != 0.0).count();
        assert!(packed.windows(2).all(|w| nnz(w[0]) <= nnz(w[1])));
        let pairs: Vec<(usize, usize)> = packed
            .iter()
            .zip(mirror)
            .filter(|(_, m)| **m != GENERAL)
            .map(|(&a, &b)| (a.min(b), a.max(b)))
            .collect();
        assert_eq!(pairs.len(), 3, "{pairs:?}");
        assert!(
            pairs.contains(&(3, 9)) && pairs.contains(&(5, 10)) && pairs.contains(&(0, 11)),
            "{pairs:?}"
        );
        let k = packed.iter().position(|&i| i == 0 || i == 11).unwrap();
        assert_eq!(rows.shared[k], n - 1);
        let (lo, hi) = (rows.lo.as_slice(), rows.hi.as_slice());
        for j in 0..n {
            for (k, &i) in packed.iter().enumerate() {
                if g[(i, j)] != 0.0 {
                    assert!(lo[j] <= k && k < hi[j], "column {j} row {i}");
                }
            }
        }
    }

    /// `Gx`, `G'z` and `G' D G` of `rows` equal the dense products of `g`.
    fn assert_products_match(rows: &mut Rows<Dyn, Dyn>, g: &DMatrix<f64>) {
        let (m, n) = g.shape();
        let x = DVector::from_fn(n, |j, _| 0.7 - j as f64 * 0.3);
        let mut gx = vec![0.25; m];
        rows.mul(-2.0, x.as_slice(), 0.5, &mut gx);
        let want = g * &x * -2.0 + DVector::from_element(m, 0.125);
        assert!(
            gx.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-14),
            "Gx"
        );
        let z = DVector::from_fn(m, |i, _| (i as f64).sin());
        let mut gtz = vec![0.5; n];
        rows.tmul_add(2.0, z.as_slice(), &mut gtz);
        let want = g.transpose() * &z * 2.0 + DVector::from_element(n, 0.5);
        assert!(
            gtz.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-13),
            "G'z"
        );
        let d = DVector::from_fn(m, |i, _| 0.5 + (i as f64 * 1.3).cos().abs());
        let mut l = DMatrix::from_element(n, n, 1.0);
        rows.gram_add(|i| d[i], l.as_mut_slice());
        let want = g.transpose() * DMatrix::from_diagonal(&d) * g;
        for j in 0..n {
            for i in j..n {
                assert!(
                    (l[(i, j)] - 1.0 - want[(i, j)]).abs() < 1e-12,
                    "G'DG ({i},{j})"
                );
            }
        }
    }

    #[test]
    fn products_and_gram_match_the_dense_ones() {
        let g = example();
        let mut rows = analysed(&g);
        assert_products_match(&mut rows, &g);
    }

    #[test]
    fn new_values_in_the_same_structure_are_picked_up() {
        // Every value changes, the zero pattern and the mirrors stay (the
        // contour MPC's G every tick): bound coefficients, the softened
        // pair's shared slack coefficient and the general rows.
        let g0 = example();
        let n = g0.ncols();
        let mut rows = analysed(&g0);
        let mg = rows.mg;
        let mut g = g0.map(|v| 1.75 * v);
        g[(0, n - 1)] = -2.5;
        g[(11, n - 1)] = -2.5;
        rows.analyse(&g);
        assert_eq!(rows.mg, mg, "the same rows stay packed");
        assert_products_match(&mut rows, &g);
        // The same pattern but a pair that is no longer a mirror.
        g[(11, 0)] *= 0.5;
        rows.analyse(&g);
        assert_eq!(rows.mg, mg + 1, "the broken pair is packed as two rows");
        assert_products_match(&mut rows, &g);
    }

    #[test]
    fn an_unchanged_g_is_not_analysed_again_and_a_changed_one_is() {
        let mut g = example();
        let (m, n) = g.shape();
        let mut rows = analysed(&g);
        let first = rows.generation();
        rows.analyse(&g);
        assert_eq!(rows.generation(), first);
        g[(3, 1)] += 0.5;
        rows.analyse(&g);
        assert_eq!(rows.generation(), first + 1);
        let x = DVector::from_fn(n, |j, _| 1.0 + j as f64);
        let mut gx = vec![0.0; m];
        rows.mul(1.0, x.as_slice(), 0.0, &mut gx);
        let want = &g * &x;
        assert!(
            gx.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-14)
        );
    }
}
