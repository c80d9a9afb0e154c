//! Rows of `G` given as combinations of a few constant rows.
//!
//! A condensed MPC's constraints that turn with a path are combinations of
//! the predicted outputs: the contour MPC's feed row `i` is
//! `sigma_i (g_(i-1)' Y_(i-1) - g_i' Y_i)` minus a slack, its contour rows
//! `-/+ n_i' Y_i / b_i` minus a slack, with `Y_i` the two constant rows of
//! the position prediction at node `i`. Since `M = G L'^-1` is linear in
//! `G`, row `i` of `M` is then the same combination of the basis rows'
//! own rows of `M`, which the factors solve once with `L`: a changed row
//! costs `O(t n)` for `t` terms instead of the `O(n^2)` triangular solve,
//! and which rows changed is read from the coefficients, not from a
//! comparison of all of `G` (on the full-horizon contour MPC these two
//! were 46 % of a warm solve).
//!
//! The caller still writes `G` itself (the interior point and the checks
//! read it). With combinations installed it promises what
//! [`super::Settings::constant_matrices`] promises for the other rows: `Q`
//! and the rows of `G` that are not combinations do not change between
//! [`super::ActiveSetSolver::reset`]s. Builds with debug assertions check
//! both promises on every solve; [`Combinations::set`] refuses a
//! malformed row, and one refused row turns the combinations off until
//! they are installed again (the solves compare `G` instead), so a
//! mistake costs time, never a wrong row.

use nalgebra::DMatrix;

use crate::validate::Invalid;

/// Rows `rows()` of `G`, each `sum_t coef_t basis[index_t, :]` with at most
/// `terms()` terms; see the module docs.
#[derive(Clone, Debug, PartialEq)]
pub struct Combinations {
    /// `b x n`, one constant row per basis vector.
    basis: DMatrix<f64>,
    /// The rows of `G` that are combinations, ascending.
    rows: Vec<usize>,
    terms: usize,
    /// Per row, `terms` basis indices and coefficients (unused terms: 0).
    index: Vec<usize>,
    coef: Vec<f64>,
    /// A row was refused: the combinations are off.
    refused: bool,
}

impl Combinations {
    /// Combinations of the rows of `basis` (`b x n`, `b >= 1`) for the
    /// rows `rows` of `G` (ascending, distinct), each with at most
    /// `terms >= 1` terms, all zero until [`Self::set`].
    pub fn new(basis: DMatrix<f64>, rows: Vec<usize>, terms: usize) -> Result<Self, Invalid> {
        crate::validate::check(
            basis.nrows() > 0,
            "combinations.basis",
            "0 rows",
            "at least 1 row",
        )?;
        crate::validate::check(
            basis.iter().all(|v| v.is_finite()),
            "combinations.basis",
            "a non-finite entry",
            "finite entries",
        )?;
        crate::validate::check(terms > 0, "combinations.terms", terms, "at least 1")?;
        let bad = rows.windows(2).find(|w| w[0] >= w[1]);
        crate::validate::check(
            bad.is_none(),
            "combinations.rows",
            bad.map_or(String::new(), |w| {
                format!("row {} before row {}", w[0], w[1])
            }),
            "ascending distinct rows",
        )?;
        let k = rows.len() * terms;
        Ok(Self {
            basis,
            rows,
            terms,
            index: vec![0; k],
            coef: vec![0.0; k],
            refused: false,
        })
    }

    /// The basis (`b x n`).
    pub fn basis(&self) -> &DMatrix<f64> {
        &self.basis
    }

    /// The rows of `G` that are combinations, ascending.
    pub fn rows(&self) -> &[usize] {
        &self.rows
    }

    /// Terms per row at most.
    pub fn terms(&self) -> usize {
        self.terms
    }

    /// Row `rows()[k]` of `G` is `sum coef * basis[index, :]` over
    /// `terms` (`(index, coef)` pairs). Refused (`false`, nothing
    /// written, and the next solve compares `G` instead) if `k` is out of
    /// range, there are more pairs than `terms()`, an index is not a basis
    /// row or a coefficient is not finite; the combinations are then off
    /// until they are installed again (see the module docs). Allocates
    /// nothing.
    pub fn set(&mut self, k: usize, terms: &[(usize, f64)]) -> bool {
        let b = self.basis.nrows();
        let ok = k < self.rows.len()
            && terms.len() <= self.terms
            && terms.iter().all(|&(i, c)| i < b && c.is_finite());
        if !ok {
            self.refused = true;
            return false;
        }
        let at = k * self.terms;
        for t in 0..self.terms {
            let (i, c) = terms.get(t).copied().unwrap_or((0, 0.0));
            self.index[at + t] = i;
            self.coef[at + t] = c;
        }
        true
    }

    /// Row `k`'s basis indices and coefficients.
    pub(crate) fn terms_of(&self, k: usize) -> (&[usize], &[f64]) {
        let r = k * self.terms..(k + 1) * self.terms;
        (&self.index[r.clone()], &self.coef[r])
    }

    /// Was a row refused (the combinations are off)?
    pub fn refused(&self) -> bool {
        self.refused
    }

    /// The largest difference between a combination and its row of `g`
    /// (`m x n` column-major), relative to the size of the terms.
    #[cfg(any(test, debug_assertions))]
    pub(crate) fn mismatch(&self, g: &[f64], m: usize) -> f64 {
        let n = self.basis.ncols();
        let mut worst = 0.0f64;
        for (k, &i) in self.rows.iter().enumerate() {
            let (idx, coef) = self.terms_of(k);
            for j in 0..n {
                let (mut s, mut a) = (0.0, 0.0);
                for (&b, &c) in idx.iter().zip(coef) {
                    s += c * self.basis[(b, j)];
                    a += (c * self.basis[(b, j)]).abs();
                }
                worst = worst.max((s - g[i + j * m]).abs() / a.max(f64::MIN_POSITIVE));
            }
        }
        worst
    }
}

/// What the factors keep of installed [`Combinations`]: the terms of the
/// last solve, and the basis rows' normalised rows of `M` (in the
/// factors' variable order), their norms and first columns.
#[derive(Clone, Debug)]
pub(crate) struct Combined {
    pub(crate) c: Combinations,
    index_seen: Vec<usize>,
    coef_seen: Vec<f64>,
    /// Basis row `k`'s row of `M` at `k n .. (k + 1) n`, unit length,
    /// the norm it had (0: a zero row) and its first column.
    pub(crate) bm: Vec<f64>,
    pub(crate) norm: Vec<f64>,
    pub(crate) first: Vec<usize>,
    /// Workspace for solving the basis rows (see `factors::rows_of_M`).
    pub(crate) w: Vec<f64>,
    pub(crate) ws: Vec<f64>,
    pub(crate) count: Vec<usize>,
    pub(crate) brows: Vec<usize>,
    /// The combinations whose terms changed in the last update.
    slots: Vec<usize>,
}

impl Combined {
    pub(crate) fn new(c: Combinations) -> Self {
        let (b, n, k) = (c.basis.nrows(), c.basis.ncols(), c.index.len());
        Self {
            index_seen: vec![usize::MAX; k],
            coef_seen: vec![0.0; k],
            bm: vec![0.0; b * n],
            norm: vec![0.0; b],
            first: vec![n; b],
            w: vec![0.0; b * n],
            ws: vec![0.0; b],
            count: vec![0; n],
            brows: (0..b).collect(),
            slots: vec![0; c.rows.len()],
            c,
        }
    }

    /// The terms as they are now are those the factors hold.
    pub(crate) fn mark_seen(&mut self) {
        self.index_seen.copy_from_slice(&self.c.index);
        self.coef_seen.copy_from_slice(&self.c.coef);
    }

    /// Which combinations changed since the last update (bit for bit):
    /// their rows of `G` into `rows` and `changed`, their count returned;
    /// the terms are then marked seen.
    pub(crate) fn changed(&mut self, rows: &mut [usize], changed: &mut [bool]) -> usize {
        let t = self.c.terms;
        let mut k = 0;
        for (s, &i) in self.c.rows.iter().enumerate() {
            let r = s * t..(s + 1) * t;
            let same = self.c.index[r.clone()] == self.index_seen[r.clone()]
                && self.c.coef[r.clone()]
                    .iter()
                    .zip(&self.coef_seen[r.clone()])
                    .all(|(a, b)| a.to_bits() == b.to_bits());
            changed[i] = !same;
            if !same {
                self.index_seen[r.clone()].copy_from_slice(&self.c.index[r.clone()]);
                self.coef_seen[r.clone()].copy_from_slice(&self.c.coef[r]);
                rows[k] = i;
                self.slots[k] = s;
                k += 1;
            }
        }
        k
    }

    /// Slot (in `rows()`) of the `t`-th changed combination of the last
    /// [`Self::changed`].
    pub(crate) fn slot(&self, t: usize) -> usize {
        self.slots[t]
    }

    /// Combination `slot` of the basis rows of `M` into `row` (length
    /// `n`, unnormalised); returns the first column that can be nonzero
    /// (`n`: none).
    #[inline(always)]
    pub(crate) fn combine(&self, slot: usize, row: &mut [f64]) -> usize {
        let n = row.len();
        let (idx, coef) = self.c.terms_of(slot);
        let mut first = n;
        row.fill(0.0);
        for (&b, &c) in idx.iter().zip(coef) {
            // A zero basis row has norm 0 (and first column `n`).
            let (a, f) = (c * self.norm[b], self.first[b]);
            if a != 0.0 {
                first = first.min(f);
                crate::qp::linalg::axpy(a, &self.bm[b * n + f..(b + 1) * n], &mut row[f..]);
            }
        }
        first
    }
}
