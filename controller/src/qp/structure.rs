//! Row structure of `G`: rows with a single nonzero (bounds on one
//! variable, the bulk of MPC constraints: input limits, box bounds) are
//! applied as scalars; the other ("general") rows are packed into a dense
//! block. `Gx`, `G'z` and `G' W^-2 G` then cost `O(m_bounds)` for the
//! bounds. Analysed once per solve, because callers overwrite `G` in place
//! between ticks.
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

#![allow(non_snake_case)]

use super::linalg::{gemv_n_ranged, gemv_t_ranged};
use super::problem::size;
use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// Marker in `col` for a general row.
const GENERAL: usize = usize::MAX;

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
    /// Number of general rows.
    mg: usize,
    /// Indices of the bound rows, `m - mg` used.
    bounds: OVector<usize, M>,
    /// General rows packed, `mg x n` column-major with leading dim `mg`.
    Gg: OMatrix<f64, M, N>,
    /// The same rows transposed, `n x mg` with leading dim `n` (row `k` of
    /// the packed `G` is column `k`; stored in an `m x n` buffer so no
    /// other allocator bound is needed).
    Ggt: OMatrix<f64, M, N>,
    /// Scratch of length `m` for gathers and scatters.
    tmp: OVector<f64, M>,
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
            mg: md.value(),
            bounds: OVector::from_element_generic(md, U1, 0),
            Gg: OMatrix::zeros_generic(md, nd),
            Ggt: OMatrix::zeros_generic(md, nd),
            tmp: OVector::zeros_generic(md, U1),
        }
    }

    /// Classify the rows of `G`, pack the general ones (fewest nonzeros
    /// first) and find each packed column's range of nonzero rows.
    #[inline(always)]
    pub(crate) fn analyse(&mut self, G: &OMatrix<f64, M, N>) {
        let (n, m) = (size::<N>(self.n), size::<M>(self.m));
        let g = G.as_slice();
        // One pass down the columns (contiguous, branch-free, vectorized):
        // per row its number of nonzeros and its last nonzero column. A
        // pass along the rows would stride by `m` through all of `G`
        // (larger than L1 for 100 x 50) with a data-dependent branch per
        // entry, which cost more than an interior-point iteration.
        let cnt = &mut self.nnz.as_mut_slice()[..m];
        let last = &mut self.col.as_mut_slice()[..m];
        cnt.fill(0);
        last.fill(0);
        for j in 0..n {
            let gc = &g[j * m..(j + 1) * m];
            for ((c, l), &v) in cnt.iter_mut().zip(last.iter_mut()).zip(gc) {
                let nz = v != 0.0;
                *c += usize::from(nz);
                *l = if nz { j } else { *l };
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
        self.mg = mg;
        // In place, no allocation; the index breaks ties deterministically.
        let nnz = &self.nnz;
        self.general.as_mut_slice()[..mg].sort_unstable_by_key(|&i| (nnz[i], i));
        let gg = self.Gg.as_mut_slice();
        let ggt = self.Ggt.as_mut_slice();
        for j in 0..n {
            let (mut lo, mut hi) = (mg, 0);
            for (k, &i) in self.general.as_slice()[..mg].iter().enumerate() {
                let v = g[i + j * m];
                gg[k + j * mg] = v;
                ggt[j + k * n] = v;
                // Selects, not branches: the pattern is data.
                let nz = v != 0.0;
                lo = if nz && k < lo { k } else { lo };
                hi = if nz { k + 1 } else { hi };
            }
            if lo >= hi {
                (lo, hi) = (0, 0);
            }
            self.lo[j] = lo;
            self.hi[j] = hi;
        }
    }

    /// Number of general (packed) rows.
    pub(crate) fn general_count(&self) -> usize {
        self.mg
    }

    /// Indices of the general rows.
    pub(crate) fn general(&self) -> &[usize] {
        &self.general.as_slice()[..self.mg]
    }

    /// Bound rows as `(row, column, coefficient)`.
    #[inline(always)]
    pub(crate) fn bounds(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.bounds.as_slice()[..size::<M>(self.m) - self.mg]
            .iter()
            .map(|&i| (i, self.col[i], self.coef[i]))
    }

    /// The packed general rows (`mg x n`, leading dimension `mg`).
    pub(crate) fn packed(&self) -> &[f64] {
        &self.Gg.as_slice()[..self.mg * size::<N>(self.n)]
    }

    /// [`Self::packed`] transposed: `n x mg`, leading dimension `n`.
    pub(crate) fn packed_t(&self) -> &[f64] {
        &self.Ggt.as_slice()[..self.mg * size::<N>(self.n)]
    }

    /// Per packed column, the packed rows `lo[j]..hi[j]` outside which it
    /// is zero.
    pub(crate) fn ranges(&self) -> (&[usize], &[usize]) {
        (self.lo.as_slice(), self.hi.as_slice())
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
            gemv_n_ranged(&self.Gg.as_slice()[..mg * size::<N>(self.n)], mg, lo, hi, x, tmp);
            for (k, &i) in self.general.as_slice()[..mg].iter().enumerate() {
                out[i] = alpha * tmp[k] + scaled(out[i]);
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
            for (k, &i) in self.general.as_slice()[..mg].iter().enumerate() {
                tmp[k] = alpha * z[i];
            }
            let (lo, hi) = (self.lo.as_slice(), self.hi.as_slice());
            gemv_t_ranged(&self.Gg.as_slice()[..mg * size::<N>(self.n)], mg, lo, hi, tmp, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Dyn};

    #[test]
    fn packed_rows_reproduce_g_and_order_by_nonzeros() {
        // Rows of a condensed MPC: row k uses inputs 0..k and a slack;
        // bound rows mixed in; one all-zero row.
        let (m, n) = (9, 5);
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
        let mut rows = Rows::<Dyn, Dyn>::new(Dyn(n), Dyn(m));
        rows.analyse(&g);
        assert_eq!(rows.bounds().count(), 3);
        // Fewest nonzeros first: rows 2 (2), 5 (3), 0 (4), 3 and 7 (5),
        // then the zero row 8 classed general with 0 nonzeros goes first.
        assert_eq!(rows.general(), &[8, 2, 5, 0, 3, 7]);
        let (pk, pt, mg) = (rows.packed(), rows.packed_t(), rows.general_count());
        for j in 0..n {
            for k in 0..mg {
                assert_eq!(pt[j + k * n], pk[k + j * mg]);
            }
        }
        let (lo, hi) = rows.ranges();
        assert_eq!((lo[0], hi[0]), (1, 6));
        assert_eq!((lo[3], hi[3]), (4, 6));
        let x = DVector::from_fn(n, |j, _| 0.7 - j as f64 * 0.3);
        let mut gx = vec![0.0; m];
        rows.mul(1.0, x.as_slice(), 0.0, &mut gx);
        let want = &g * &x;
        assert!(
            gx.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-14)
        );
        let z = DVector::from_fn(m, |i, _| (i as f64).sin());
        let mut gtz = vec![0.5; n];
        rows.tmul_add(2.0, z.as_slice(), &mut gtz);
        let want = g.transpose() * &z * 2.0 + DVector::from_element(n, 0.5);
        assert!(
            gtz.iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-14)
        );
    }
}
