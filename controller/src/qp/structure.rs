//! Row structure of `G`: rows with a single nonzero (bounds on one
//! variable, the bulk of MPC constraints: input limits, box bounds) are
//! applied as scalars; the other ("general") rows are packed into a dense
//! block. `Gx`, `G'z` and `G' W^-2 G` then cost `O(m_bounds)` for the
//! bounds. Analysed once per solve, because callers overwrite `G` in place
//! between ticks.

#![allow(non_snake_case)]

use super::linalg::gemv_n;
use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// Marker in `col` for a general row.
const GENERAL: usize = usize::MAX;

/// Bound and general rows of `G`, with the general rows packed.
#[derive(Clone, Debug)]
pub(crate) struct Rows<N: Dim, M: Dim>
where
    DefaultAllocator: Allocator<N, N> + Allocator<M, N> + Allocator<N, M> + Allocator<N> + Allocator<M>,
{
    n: usize,
    m: usize,
    /// Per row: the column of its only nonzero, or `GENERAL`.
    col: OVector<usize, M>,
    /// Per row: that nonzero (bound rows only).
    coef: OVector<f64, M>,
    /// Indices of the general rows, `mg` used.
    general: OVector<usize, M>,
    /// Number of general rows.
    mg: usize,
    /// Indices of the bound rows, `m - mg` used.
    bounds: OVector<usize, M>,
    /// General rows packed, `mg x n` column-major with leading dim `mg`.
    Gg: OMatrix<f64, M, N>,
    /// The same rows transposed, `n x mg`: row `k` is column `k`.
    Ggt: OMatrix<f64, N, M>,
    /// Scratch of length `m` for gathers and scatters.
    tmp: OVector<f64, M>,
}

impl<N: Dim, M: Dim> Rows<N, M>
where
    DefaultAllocator: Allocator<N, N> + Allocator<M, N> + Allocator<N, M> + Allocator<N> + Allocator<M>,
{
    pub(crate) fn new(nd: N, md: M) -> Self {
        Self {
            n: nd.value(),
            m: md.value(),
            col: OVector::from_element_generic(md, U1, GENERAL),
            coef: OVector::zeros_generic(md, U1),
            general: OVector::from_element_generic(md, U1, 0),
            mg: md.value(),
            bounds: OVector::from_element_generic(md, U1, 0),
            Gg: OMatrix::zeros_generic(md, nd),
            Ggt: OMatrix::zeros_generic(nd, md),
            tmp: OVector::zeros_generic(md, U1),
        }
    }

    /// Classify the rows of `G` and pack the general ones. One pass down
    /// the columns (contiguous), counting each row's nonzeros with selects.
    #[inline(always)]
    pub(crate) fn analyse(&mut self, G: &OMatrix<f64, M, N>) {
        let (n, m) = (self.n, self.m);
        let g = G.as_slice();
        // `general` counts nonzeros per row, `col` remembers the last one.
        let cnt = &mut self.general.as_mut_slice()[..m];
        let last = &mut self.col.as_mut_slice()[..m];
        cnt.fill(0);
        last.fill(0);
        for j in 0..n {
            let gc = &g[j * m..(j + 1) * m];
            for i in 0..m {
                let nz = gc[i] != 0.0;
                cnt[i] += usize::from(nz);
                last[i] = if nz { j } else { last[i] };
            }
        }
        let mut mg = 0;
        let mut mb = 0;
        for i in 0..m {
            if self.general[i] == 1 {
                let c = self.col[i];
                self.coef[i] = g[i + c * m];
                self.bounds[mb] = i;
                mb += 1;
            } else {
                self.col[i] = GENERAL;
                self.coef[i] = 0.0;
                // Safe to overwrite: entry mg <= i was already read.
                self.general[mg] = i;
                mg += 1;
            }
        }
        self.mg = mg;
        let gg = self.Gg.as_mut_slice();
        let ggt = self.Ggt.as_mut_slice();
        for j in 0..n {
            for (k, &i) in self.general.as_slice()[..mg].iter().enumerate() {
                let v = g[i + j * m];
                gg[k + j * mg] = v;
                ggt[j + k * n] = v;
            }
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
        self.bounds.as_slice()[..self.m - self.mg]
            .iter()
            .map(|&i| (i, self.col[i], self.coef[i]))
    }

    /// The packed general rows (`mg x n`, leading dimension `mg`).
    pub(crate) fn packed(&self) -> &[f64] {
        &self.Gg.as_slice()[..self.mg * self.n]
    }

    /// The packed general rows transposed (`n x mg`, leading dimension `n`).
    pub(crate) fn packed_t(&self) -> &[f64] {
        &self.Ggt.as_slice()[..self.mg * self.n]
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
            gemv_n(&self.Gg.as_slice()[..mg * self.n], mg, mg, self.n, x, tmp);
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
            gemv_n(&self.Ggt.as_slice()[..mg * self.n], self.n, self.n, mg, tmp, out);
        }
    }
}
