//! `K = L D L'` of the working set's Gram matrix `K = M_W M_W'` (the
//! normal matrix of the least-distance problem, DAQP eq. (9)), kept up to
//! date in place: adding a constraint appends one row (`O(k^2)` after its
//! Gram row), removing one deletes its row and column and repairs the
//! trailing block by a rank-one update (`O((k - r)^2)`). The solver never
//! refactors `K` inside a solve; it rebuilds it only when a warm start
//! brings a working set the factor does not describe.
//!
//! `L` is unit lower triangular, stored by rows (row `i` is contiguous:
//! `l[i * n .. i * n + i]`, diagonal implied), so the forward solve and a
//! new row are dot products and the back solve is `axpy`s over rows.

use crate::qp::linalg::{axpy, dot};
use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// `L D L'` of up to `n` rows (the working set of an `n`-variable QP has at
/// most `n` linearly independent rows).
#[derive(Clone, Debug)]
pub(crate) struct Ldl<N: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    /// Capacity and leading dimension (number of variables).
    n: usize,
    /// Rows in use.
    k: usize,
    l: OMatrix<f64, N, N>,
    d: OVector<f64, N>,
    /// The row [`Self::prepare`] computed: `D^-1 L^-1 g` in `row`, its
    /// pivot in `pivot`.
    row: OVector<f64, N>,
    pivot: f64,
    /// Scratch of the rank-one update.
    w: OVector<f64, N>,
}

impl<N: Dim> Ldl<N>
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    pub(crate) fn new(nd: N) -> Self {
        Self {
            n: nd.value(),
            k: 0,
            l: OMatrix::zeros_generic(nd, nd),
            d: OVector::zeros_generic(nd, U1),
            row: OVector::zeros_generic(nd, U1),
            pivot: 0.0,
            w: OVector::zeros_generic(nd, U1),
        }
    }

    /// Rows in use.
    #[inline(always)]
    pub(crate) fn len(&self) -> usize {
        self.k
    }

    /// Forget every row.
    #[inline(always)]
    pub(crate) fn clear(&mut self) {
        self.k = 0;
    }

    /// Can a row still be appended?
    #[inline(always)]
    pub(crate) fn has_room(&self) -> bool {
        self.k < self.n
    }

    /// The new row for a constraint whose Gram entries with the current
    /// rows are `g` (`len()` of them) and with itself `gjj`: solves
    /// `L D r = g`, returns the pivot `gjj - r' D r` (the squared distance
    /// of the new row of `M` from the span of the others). Nothing is
    /// changed until [`Self::commit`].
    #[inline(always)]
    pub(crate) fn prepare(&mut self, g: &[f64], gjj: f64) -> f64 {
        let (n, k) = (self.n, self.k);
        let l = self.l.as_slice();
        let y = self.w.as_mut_slice();
        let r = self.row.as_mut_slice();
        let mut s = 0.0;
        for i in 0..k {
            let yi = g[i] - dot(&l[i * n..i * n + i], &y[..i]);
            y[i] = yi;
            let ri = yi / self.d[i];
            r[i] = ri;
            s += yi * ri;
        }
        self.pivot = gjj - s;
        self.pivot
    }

    /// Append the row [`Self::prepare`] computed. The caller checks the
    /// pivot and [`Self::has_room`].
    #[inline(always)]
    pub(crate) fn commit(&mut self) {
        let (n, k) = (self.n, self.k);
        self.l.as_mut_slice()[k * n..k * n + k].copy_from_slice(&self.row.as_slice()[..k]);
        self.d[k] = self.pivot;
        self.k += 1;
    }

    /// For a prepared row with zero pivot (the new row of `M` is
    /// `sum_i c_i M_i` over the current rows): write `c = L'^-1 r` into
    /// `c[..len()]`.
    #[inline(always)]
    pub(crate) fn dependency(&self, c: &mut [f64]) {
        let (n, k) = (self.n, self.k);
        let c = &mut c[..k];
        c.copy_from_slice(&self.row.as_slice()[..k]);
        let l = self.l.as_slice();
        for j in (0..k).rev() {
            let cj = c[j];
            if cj != 0.0 {
                axpy(-cj, &l[j * n..j * n + j], &mut c[..j]);
            }
        }
    }

    /// Solve `L D L' x = b` in place (`b` has `len()` entries).
    #[inline(always)]
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let (n, k) = (self.n, self.k);
        let b = &mut b[..k];
        let l = self.l.as_slice();
        for i in 0..k {
            b[i] -= dot(&l[i * n..i * n + i], &b[..i]);
        }
        for i in 0..k {
            b[i] /= self.d[i];
        }
        for j in (0..k).rev() {
            let bj = b[j];
            if bj != 0.0 {
                axpy(-bj, &l[j * n..j * n + j], &mut b[..j]);
            }
        }
    }

    /// Delete row and column `r`. With `L = [L11 0 0; l' 1 0; L31 w L33]`
    /// the trailing block becomes `L33 D3 L33' + d_r w w'`: a rank-one
    /// update with a positive weight, done by Gill, Golub, Murray and
    /// Saunders' method C1 (Math. Comp. 28, 1974), `O((k - r)^2)`.
    #[inline(always)]
    pub(crate) fn remove(&mut self, r: usize) {
        let (n, k) = (self.n, self.k);
        debug_assert!(r < k);
        let t = k - r - 1;
        let l = self.l.as_mut_slice();
        let w = self.w.as_mut_slice();
        for (i, wi) in w.iter_mut().enumerate().take(t) {
            *wi = l[(r + 1 + i) * n + r];
        }
        let mut a = self.d[r];
        // Row i (> r) moves to row i - 1 without its entry r.
        for i in r + 1..k {
            let (src, dst) = (i * n, (i - 1) * n);
            l.copy_within(src..src + r, dst);
            l.copy_within(src + r + 1..src + i, dst + r);
        }
        let d = self.d.as_mut_slice();
        d.copy_within(r + 1..k, r);
        self.k -= 1;
        for jj in 0..t {
            let j = r + jj;
            let p = w[jj];
            if p == 0.0 {
                continue;
            }
            let dj = d[j];
            let dbar = dj + a * p * p;
            let beta = p * a / dbar;
            a *= dj / dbar;
            d[j] = dbar;
            for ii in jj + 1..t {
                let e = &mut l[(r + ii) * n + j];
                w[ii] -= p * *e;
                *e += beta * w[ii];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Dyn};

    /// Rows of a random-looking `k x n` matrix.
    fn rows(k: usize, n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(k, n, |i, j| ((i * 13 + j * 7 + 3) % 17) as f64 / 8.0 - 1.0)
    }

    fn build(m: &DMatrix<f64>, ids: &[usize]) -> Ldl<Dyn> {
        let n = m.ncols();
        let mut f = Ldl::new(Dyn(n));
        for (t, &i) in ids.iter().enumerate() {
            let g: Vec<f64> = ids[..t].iter().map(|&j| m.row(j).dot(&m.row(i))).collect();
            let piv = f.prepare(&g, m.row(i).dot(&m.row(i)));
            assert!(piv > 1e-8, "row {i} dependent");
            f.commit();
        }
        f
    }

    fn check_solves(f: &Ldl<Dyn>, m: &DMatrix<f64>, ids: &[usize]) {
        let k = ids.len();
        assert_eq!(f.len(), k);
        let mw = DMatrix::from_fn(k, m.ncols(), |i, j| m[(ids[i], j)]);
        let kmat = &mw * mw.transpose();
        let b: Vec<f64> = (0..k).map(|i| (i as f64 * 0.7).sin() + 0.1).collect();
        let mut x = b.clone();
        f.solve(&mut x);
        let r = &kmat * DVector::from_vec(x) - DVector::from_vec(b);
        assert!(r.amax() < 1e-9, "residual {}", r.amax());
    }

    #[test]
    fn append_and_remove_keep_the_factor_of_the_gram_matrix() {
        let m = rows(9, 8);
        let mut ids = vec![0, 1, 2, 3, 4, 5];
        let mut f = build(&m, &ids);
        check_solves(&f, &m, &ids);
        for r in [2, 0, 3] {
            f.remove(r);
            ids.remove(r);
            check_solves(&f, &m, &ids);
        }
        // Append after removals: the factor stays consistent.
        let g: Vec<f64> = ids.iter().map(|&j| m.row(j).dot(&m.row(7))).collect();
        assert!(f.prepare(&g, m.row(7).dot(&m.row(7))) > 1e-8);
        f.commit();
        ids.push(7);
        check_solves(&f, &m, &ids);
        f.remove(ids.len() - 1);
        ids.pop();
        check_solves(&f, &m, &ids);
    }

    #[test]
    fn a_dependent_row_has_a_zero_pivot_and_its_combination() {
        let m = rows(4, 6);
        let ids = [0, 1, 2, 3];
        let mut f = build(&m, &ids);
        // 2 row0 - 0.5 row2 + row3
        let c_true = [2.0, 0.0, -0.5, 1.0];
        let new = (0..4).fold(DVector::zeros(6).transpose(), |acc, i| {
            acc + m.row(i) * c_true[i]
        });
        let g: Vec<f64> = ids.iter().map(|&j| m.row(j).dot(&new)).collect();
        let piv = f.prepare(&g, new.dot(&new));
        assert!(piv.abs() < 1e-9 * new.dot(&new), "pivot {piv}");
        let mut c = [0.0; 4];
        f.dependency(&mut c);
        for i in 0..4 {
            assert!((c[i] - c_true[i]).abs() < 1e-8, "{c:?}");
        }
    }
}
