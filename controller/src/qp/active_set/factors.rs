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
use super::combos::{Combinations, Combined};
use super::order::{Order, first_positions};
use crate::qp::convexity::{PSD_TOL, is_semidefinite};
use crate::qp::linalg::{
    all_finite, amax, axpy, cholesky_scaled, dot, trsm_right_lower_t, trsv_lower, trsv_lower_t,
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
    /// The variables' order (see [`Order`]): everything below is in it.
    order: Order<N, M, P>,
    /// Cholesky factor of `P H P'` for the order's permutation `P`
    /// (lower, inverted diagonal: see `linalg::cholesky`).
    L: OMatrix<f64, N, N>,
    /// Proximal weight (0: `Q` positive definite).
    rho: f64,
    /// Rows of `M` for `G`, row `i` contiguous (`n x m` column-major in
    /// an `m x n` buffer, so no further allocator bound is needed).
    Mg: OMatrix<f64, M, N>,
    /// The same rows column-major and sorted by their first column
    /// (entry `(srt[t], j)` at `t + j m`), for `M_g u`: `n` contiguous
    /// `axpy`s vectorize, where `m` dot products of length `n` each end
    /// in a horizontal sum (3x faster on the FF-MPC's 287 x 47), and
    /// column `j` is read only down the `cnt[j]` rows that have started.
    /// This product is most of a warm solve, and its cost is memory: the
    /// full-horizon contour MPC's 562 x 105 `M` is 472 KB, more than a
    /// core's L2 cache, and the rows of a condensed MPC start late (they
    /// are lower block triangular), so much of it is zeros never read.
    Mgc: OMatrix<f64, M, N>,
    /// Row of `G` at each sorted place, the place of each row, the first
    /// column each place was sorted by (never after the row's own first
    /// column, so the entries skipped are zeros), and how many places
    /// have started by each column.
    srt: OVector<usize, M>,
    place: OVector<usize, M>,
    key: OVector<usize, M>,
    cnt: OVector<usize, N>,
    /// Changed rows whose first column is still to be found.
    todo: OVector<usize, M>,
    /// `M_g u` in the sorted order.
    mus: OVector<f64, M>,
    /// Rows of `M` for `A`, row `i` contiguous.
    Ma: OMatrix<f64, P, N>,
    /// Which rows of `G` changed in the last update.
    changed: OVector<bool, M>,
    /// Rows being built, for `G` and `A`: their indices, their rows of
    /// `M` (column-major, leading dimension their count) and scales, and
    /// how many of them can be nonzero in each column.
    rows: OVector<usize, M>,
    W: OMatrix<f64, M, N>,
    ws: OVector<f64, M>,
    rows_a: OVector<usize, P>,
    Wa: OMatrix<f64, P, N>,
    wsa: OVector<f64, P>,
    count: OVector<usize, N>,
    /// `L'^-1 (u - v)` before it is put back in the problem's order.
    xs: OVector<f64, N>,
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
    /// Rows of `G` given as combinations of constant rows, if installed,
    /// and whether the factors were built with them (then `G_seen` is
    /// stale in their rows).
    comb: Option<Box<Combined>>,
    comb_live: bool,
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
            order: Order::new(nd, md, pd),
            L: OMatrix::zeros_generic(nd, nd),
            rho: 0.0,
            Mg: OMatrix::zeros_generic(md, nd),
            Mgc: OMatrix::zeros_generic(md, nd),
            srt: OVector::from_element_generic(md, U1, 0),
            place: OVector::from_element_generic(md, U1, 0),
            key: OVector::from_element_generic(md, U1, 0),
            cnt: OVector::from_element_generic(nd, U1, 0),
            todo: OVector::from_element_generic(md, U1, 0),
            mus: OVector::zeros_generic(md, U1),
            Ma: OMatrix::zeros_generic(pd, nd),
            changed: OVector::from_element_generic(md, U1, false),
            rows: OVector::from_element_generic(md, U1, 0),
            W: OMatrix::zeros_generic(md, nd),
            ws: OVector::zeros_generic(md, U1),
            rows_a: OVector::from_element_generic(pd, U1, 0),
            Wa: OMatrix::zeros_generic(pd, nd),
            wsa: OVector::zeros_generic(pd, U1),
            count: OVector::from_element_generic(nd, U1, 0),
            xs: OVector::zeros_generic(nd, U1),
            sg: OVector::zeros_generic(md, U1),
            sa: OVector::zeros_generic(pd, U1),
            fg: OVector::from_element_generic(md, U1, 0),
            fa: OVector::from_element_generic(pd, U1, 0),
            Q_seen: OMatrix::zeros_generic(nd, nd),
            G_seen: OMatrix::zeros_generic(md, nd),
            A_seen: OMatrix::zeros_generic(pd, nd),
            comb: None,
            comb_live: false,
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

    /// Take rows of `G` as `c` says from now on (see `combos.rs`); the
    /// next update rebuilds everything. Allocates.
    pub(crate) fn set_combinations(&mut self, c: Combinations) {
        self.comb = Some(Box::new(Combined::new(c)));
        self.comb_live = false;
        // Flags left by comparisons of `G` would mark rows the
        // combinations never report again.
        self.changed.fill(false);
        self.invalidate();
    }

    /// The installed combinations, to write this tick's terms.
    pub(crate) fn combinations_mut(&mut self) -> Option<&mut Combinations> {
        self.comb.as_deref_mut().map(|c| &mut c.c)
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
        let mut built = self.generation > 0;
        if built && settings.constant_matrices {
            return self.state.map(|_| Update::Same);
        }
        let (n, m, _) = self.sizes();
        // Combinations turned off by a refused row: their terms may be
        // stale, so may be the rows of `M` they gave, and `G_seen`, which
        // they do not keep; everything is rebuilt, then `G` is compared.
        let live = self.comb.as_deref().is_some_and(|c| !c.c.refused());
        if self.comb_live && !live {
            built = false;
        }
        if live && built && self.state.is_ok() {
            #[cfg(debug_assertions)]
            self.check_promise(prob);
            let cb = self.comb.as_deref_mut().expect("installed");
            let k = cb.changed(self.rows.as_mut_slice(), self.changed.as_mut_slice());
            if k == 0 {
                return Ok(Update::Same);
            }
            self.generation = self.generation.wrapping_add(1).max(1);
            self.state = self.combine_rows(k);
            return self.state.map(|_| Update::Rows);
        }
        if !live
            && built
            && same_bits(prob.Q.as_slice(), self.Q_seen.as_slice())
            && same_bits(prob.A.as_slice(), self.A_seen.as_slice())
        {
            // Row by row: which rows of G differ from the last solve's
            // (reads only: most rows do not, and need no copy).
            let g = prob.G.as_slice();
            let changed = self.changed.as_mut_slice();
            changed[..m].fill(false);
            for j in 0..n {
                let (gj, sj) = (
                    &g[j * m..(j + 1) * m],
                    &self.G_seen.as_slice()[j * m..(j + 1) * m],
                );
                for ((c, &x), &y) in changed[..m].iter_mut().zip(gj).zip(sj) {
                    *c |= x.to_bits() != y.to_bits();
                }
            }
            let mut k = 0;
            for i in 0..m {
                if changed[i] {
                    self.rows[k] = i;
                    self.todo[k] = i;
                    k += 1;
                }
            }
            if k == 0 {
                return self.state.map(|_| Update::Same);
            }
            // The changed rows' copies and first columns (the others keep
            // theirs): down the columns in the order, each row leaving the
            // list at its first nonzero.
            let (seen, rows) = (self.G_seen.as_mut_slice(), &self.rows.as_slice()[..k]);
            for j in 0..n {
                for &i in rows {
                    seen[i + j * m] = g[i + j * m];
                }
            }
            let (fg, todo, perm) = (
                self.fg.as_mut_slice(),
                self.todo.as_mut_slice(),
                self.order.perm(),
            );
            let mut left = k;
            for &i in rows {
                fg[i] = n;
            }
            for (a, &c) in perm[..n].iter().enumerate() {
                let col = &g[c * m..(c + 1) * m];
                let mut t = 0;
                while t < left {
                    let i = todo[t];
                    if col[i] != 0.0 {
                        fg[i] = a;
                        left -= 1;
                        todo[t] = todo[left];
                    } else {
                        t += 1;
                    }
                }
                if left == 0 {
                    break;
                }
            }
            if k < m && self.state.is_ok() {
                self.generation = self.generation.wrapping_add(1).max(1);
                self.state = self.build_rows(prob.G.as_slice(), k);
                return self.state.map(|_| Update::Rows);
            }
        }
        self.Q_seen.copy_from(&prob.Q);
        self.G_seen.copy_from(&prob.G);
        self.A_seen.copy_from(&prob.A);
        self.generation = self.generation.wrapping_add(1).max(1);
        self.comb_live = live;
        self.state = self.build(prob, settings).and_then(|_| self.build_basis());
        self.state.map(|_| Update::All)
    }

    /// The rows of `M` of the combinations' basis (if they are on), for
    /// the current `L` and order; their terms marked seen.
    fn build_basis(&mut self) -> Result<(), FactorError> {
        let Some(cb) = self.comb.as_deref_mut().filter(|_| self.comb_live) else {
            return Ok(());
        };
        let n = size::<N>(self.n);
        let (basis, pos) = (cb.c.basis().as_slice(), self.order.pos());
        let b = cb.first.len();
        cb.first.fill(n);
        for j in 0..n {
            first_positions(&basis[j * b..(j + 1) * b], pos[j], &mut cb.first);
        }
        for (t, r) in cb.brows.iter_mut().enumerate() {
            *r = t;
        }
        rows_of_M(
            (self.L.as_slice(), self.order.perm(), n),
            (basis, b),
            (&mut cb.brows, &mut cb.w, &mut cb.ws, &mut cb.count),
            (&mut cb.norm, &mut cb.first, &mut cb.bm),
        )?;
        // `rows_of_M` gave the scales `1 / norm`.
        for x in &mut cb.norm {
            *x = if *x > 0.0 { 1.0 / *x } else { 0.0 };
        }
        cb.mark_seen();
        Ok(())
    }

    /// The rows of `M` of the `k` combinations [`Combined::changed`] found
    /// (rows `rows[..k]`): combined, normalised, placed.
    #[inline(always)]
    fn combine_rows(&mut self, k: usize) -> Result<(), FactorError> {
        let (n, _, _) = self.sizes();
        let cb = self.comb.as_deref().expect("installed");
        let (mg, sg, fg) = (
            self.Mg.as_mut_slice(),
            self.sg.as_mut_slice(),
            self.fg.as_mut_slice(),
        );
        for t in 0..k {
            let i = self.rows[t];
            let row = &mut mg[i * n..(i + 1) * n];
            let f = cb.combine(cb.slot(t), row);
            let ss = dot(&row[f..], &row[f..]);
            if !ss.is_finite() {
                return Err(FactorError::NotFinite);
            }
            let s = if ss > 0.0 { 1.0 / ss.sqrt() } else { 0.0 };
            for x in &mut row[f..] {
                *x *= s;
            }
            sg[i] = s;
            fg[i] = if s > 0.0 { f } else { n };
        }
        self.place_rows(k);
        Ok(())
    }

    /// Debug builds: what installed combinations promise (see
    /// `combos.rs`): `Q`, `A` and the other rows of `G` as at the last
    /// build, the combined rows equal to theirs of `G`.
    #[cfg(debug_assertions)]
    fn check_promise(&self, prob: &Problem<N, M, P>) {
        let (n, m, _) = self.sizes();
        let cb = self.comb.as_deref().expect("installed");
        assert!(
            same_bits(prob.Q.as_slice(), self.Q_seen.as_slice())
                && same_bits(prob.A.as_slice(), self.A_seen.as_slice()),
            "Q or A changed with combinations installed (reset the solver after changing them)"
        );
        let (g, seen) = (prob.G.as_slice(), self.G_seen.as_slice());
        let mut combined = cb.c.rows().iter().peekable();
        for i in 0..m {
            if combined.next_if_eq(&&i).is_none() {
                assert!(
                    (0..n).all(|j| g[i + j * m].to_bits() == seen[i + j * m].to_bits()),
                    "row {i} of G changed, but it is not a combination"
                );
            }
        }
        let worst = cb.c.mismatch(g, m);
        assert!(
            worst <= 1e-12,
            "a combination differs from its row of G by {worst:e}"
        );
    }

    /// Did row `i` of `G` change in the last [`Update::Rows`] update?
    #[inline(always)]
    pub(crate) fn changed(&self, i: usize) -> bool {
        self.changed[i]
    }

    /// Rows `rows[..k]` of `M` from those of `g` (`m x n` column-major),
    /// for the current `L` and order, their first columns in `fg`; then
    /// their entries of the sorted copy (all of it, sorted anew, when a
    /// row now starts before the place it was sorted to).
    #[inline(always)]
    fn build_rows(&mut self, g: &[f64], k: usize) -> Result<(), FactorError> {
        let (n, m, _) = self.sizes();
        rows_of_M(
            (self.L.as_slice(), self.order.perm(), n),
            (g, m),
            (
                &mut self.rows.as_mut_slice()[..k],
                self.W.as_mut_slice(),
                self.ws.as_mut_slice(),
                self.count.as_mut_slice(),
            ),
            (
                self.sg.as_mut_slice(),
                self.fg.as_mut_slice(),
                self.Mg.as_mut_slice(),
            ),
        )?;
        self.place_rows(k);
        Ok(())
    }

    /// Rows `rows[..k]` of `M_g` into the sorted copy (all of it, sorted
    /// anew, when a row now starts before the place it was sorted to).
    #[inline(always)]
    fn place_rows(&mut self, k: usize) {
        let (n, m, _) = self.sizes();
        let (rows, fg) = (&self.rows.as_slice()[..k], self.fg.as_slice());
        if k == m || rows.iter().any(|&i| fg[i] < self.key[self.place[i]]) {
            self.sort_rows();
            return;
        }
        let (mgc, mg) = (self.Mgc.as_mut_slice(), self.Mg.as_slice());
        for &i in &self.rows.as_slice()[..k] {
            let t = self.place[i];
            for j in self.key[t]..n {
                mgc[t + j * m] = mg[i * n + j];
            }
        }
    }

    /// Sort the rows of `M_g` by their first columns (ties by row) into
    /// the column-major copy.
    #[inline(always)]
    fn sort_rows(&mut self) {
        let (n, m, _) = self.sizes();
        let (srt, fg) = (&mut self.srt.as_mut_slice()[..m], self.fg.as_slice());
        for (t, r) in srt.iter_mut().enumerate() {
            *r = t;
        }
        srt.sort_unstable_by_key(|&i| (fg[i], i));
        for (t, &i) in srt.iter().enumerate() {
            self.place[i] = t;
            self.key[t] = fg[i];
        }
        let mut c = 0;
        for j in 0..n {
            while c < m && self.key[c] <= j {
                c += 1;
            }
            self.cnt[j] = c;
        }
        let (mgc, mg) = (self.Mgc.as_mut_slice(), self.Mg.as_slice());
        for j in 0..n {
            for (t, &i) in srt[..self.cnt[j]].iter().enumerate() {
                mgc[t + j * m] = mg[i * n + j];
            }
        }
    }

    #[inline(always)]
    fn build(&mut self, prob: &Problem<N, M, P>, settings: &Settings) -> Result<(), FactorError> {
        let (n, m, p) = self.sizes();
        let q = prob.Q.as_slice();
        // Cholesky reads one triangle of Q; the objective all of it.
        if !(all_finite(q) & all_finite(prob.G.as_slice()) & all_finite(prob.A.as_slice())) {
            return Err(FactorError::NotFinite);
        }
        self.order.choose(prob, n, m, p);
        let perm = self.order.perm();
        let l = self.L.as_mut_slice();
        let permuted = |l: &mut [f64]| {
            for b in 0..n {
                for a in 0..n {
                    l[a + b * n] = q[perm[a] + perm[b] * n];
                }
            }
        };
        // Plain Cholesky of Q first: positive definite is the common case.
        permuted(l);
        let bumped = cholesky_scaled(l, n, n, SINGULAR_PIVOT, f64::MIN_POSITIVE)
            .map_err(|_| FactorError::NotFinite)?;
        self.rho = 0.0;
        if bumped > 0 {
            // Singular or indefinite: only a semidefinite Q is convex.
            permuted(l);
            if !is_semidefinite(l, n, PSD_TOL * amax(q).max(f64::MIN_POSITIVE)) {
                return Err(FactorError::NonConvex);
            }
            let dmax = (0..n).fold(0.0f64, |a, j| a.max(q[j + j * n]));
            self.rho = settings.prox_eps * if dmax > 0.0 { dmax } else { 1.0 };
            permuted(l);
            for j in 0..n {
                l[j + j * n] += self.rho;
            }
            let bumped = cholesky_scaled(l, n, n, SINGULAR_PIVOT, f64::MIN_POSITIVE)
                .map_err(|_| FactorError::NotFinite)?;
            if bumped > 0 {
                return Err(FactorError::NotFinite);
            }
        }
        let pos = self.order.pos();
        let (fg, fa) = (self.fg.as_mut_slice(), self.fa.as_mut_slice());
        fg[..m].fill(n);
        fa[..p].fill(n);
        for j in 0..n {
            first_positions(&prob.G.as_slice()[j * m..(j + 1) * m], pos[j], &mut fg[..m]);
            first_positions(&prob.A.as_slice()[j * p..(j + 1) * p], pos[j], &mut fa[..p]);
        }
        for (t, r) in self.rows.as_mut_slice()[..m].iter_mut().enumerate() {
            *r = t;
        }
        for (t, r) in self.rows_a.as_mut_slice()[..p].iter_mut().enumerate() {
            *r = t;
        }
        self.build_rows(prob.G.as_slice(), m)?;
        rows_of_M(
            (self.L.as_slice(), self.order.perm(), n),
            (prob.A.as_slice(), p),
            (
                &mut self.rows_a.as_mut_slice()[..p],
                self.Wa.as_mut_slice(),
                self.wsa.as_mut_slice(),
                self.count.as_mut_slice(),
            ),
            (
                self.sa.as_mut_slice(),
                self.fa.as_mut_slice(),
                self.Ma.as_mut_slice(),
            ),
        )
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

    /// For the linear term `f`: `v = L^-1 P f`, `dg`, `da` the normalised
    /// right-hand sides `s (h + M_raw v)` of inequalities and equalities.
    #[inline(always)]
    pub(crate) fn linear(
        &mut self,
        f: &[f64],
        h: &[f64],
        b: &[f64],
        v: &mut [f64],
        dg: &mut [f64],
        da: &mut [f64],
    ) {
        let (n, m, p) = self.sizes();
        let perm = self.order.perm();
        for j in 0..n {
            v[j] = f[perm[j]];
        }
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
    pub(crate) fn mul_g(&mut self, u: &[f64], out: &mut [f64]) {
        let (n, m, _) = self.sizes();
        let (mgc, cnt, mus) = (
            self.Mgc.as_slice(),
            self.cnt.as_slice(),
            self.mus.as_mut_slice(),
        );
        let started = if n > 0 { cnt[n - 1] } else { 0 };
        mus[..started].fill(0.0);
        for j in 0..n {
            let (c, uj) = (cnt[j], u[j]);
            if uj != 0.0 && c > 0 {
                axpy(uj, &mgc[j * m..j * m + c], &mut mus[..c]);
            }
        }
        for (t, &i) in self.srt.as_slice()[..m].iter().enumerate() {
            out[i] = if t < started { mus[t] } else { 0.0 };
        }
    }

    /// `x = P' L'^-1 (u - v)`, the QP's point for the LDP's `u`.
    #[inline(always)]
    pub(crate) fn x_of(&mut self, u: &[f64], v: &[f64], x: &mut [f64]) {
        let n = size::<N>(self.n);
        let xs = self.xs.as_mut_slice();
        for j in 0..n {
            xs[j] = u[j] - v[j];
        }
        trsv_lower_t(self.L.as_slice(), n, n, xs);
        let perm = self.order.perm();
        for j in 0..n {
            x[perm[j]] = xs[j];
        }
    }

    /// Entries of `M_g` that [`Self::mul_g`] reads (those of the rows that
    /// have started, from their first columns).
    #[inline(always)]
    pub(crate) fn work_g(&self) -> usize {
        let n = size::<N>(self.n);
        self.cnt.as_slice()[..n].iter().sum()
    }

    /// `M_i u` for constraint `i` (as [`Self::row`]).
    #[inline(always)]
    pub(crate) fn dot_row(&self, i: usize, u: &[f64]) -> f64 {
        let f = self.first(i);
        dot(&self.row(i)[f..], &u[f..])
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

/// The rows `rows` of `M` for those of `a` (`r x n` column-major, `G`
/// or `A`), with `L`, `perm` and `n` of the factors. `first[i]` holds
/// each row's first nonzero column (in the order; `n` for a zero row);
/// the rows, sorted by it, are gathered into `w`
/// (column-major, leading dimension their count `k`) and solved all at
/// once, `w := w L'^-1` (each step an `axpy` down the rows that have
/// started, the zeros before a row's first column staying zero), scaled
/// to unit length (`s[i]` is `1 / norm`, 0 for a zero row) and scattered
/// into `rm` (row `i` contiguous). `ws` and `count` are workspace.
#[allow(clippy::type_complexity)]
#[inline(always)]
fn rows_of_M(
    (l, perm, n): (&[f64], &[usize], usize),
    (a, r): (&[f64], usize),
    (rows, w, ws, count): (&mut [usize], &mut [f64], &mut [f64], &mut [usize]),
    (s, first, rm): (&mut [f64], &mut [usize], &mut [f64]),
) -> Result<(), FactorError> {
    let k = rows.len();
    rows.sort_unstable_by_key(|&i| first[i]);
    let mut c = 0;
    for j in 0..n {
        while c < k && first[rows[c]] <= j {
            c += 1;
        }
        count[j] = c;
    }

    // The rows that have started; zeros below them.
    for j in 0..n {
        let (col, wj, c) = (&a[perm[j] * r..], &mut w[j * k..(j + 1) * k], count[j]);
        for (x, &i) in wj[..c].iter_mut().zip(&rows[..c]) {
            *x = col[i];
        }
        wj[c..].fill(0.0);
    }
    let w = &mut w[..k * n];
    if !all_finite(w) {
        return Err(FactorError::NotFinite);
    }

    trsm_right_lower_t(l, n, n, w, k, |j| count[j]);

    let ws = &mut ws[..k];
    ws.fill(0.0);
    for j in 0..n {
        for (x, &v) in ws.iter_mut().zip(&w[j * k..j * k + count[j]]) {
            *x += v * v;
        }
    }
    for v in ws.iter_mut() {
        if !v.is_finite() {
            return Err(FactorError::NotFinite);
        }
        *v = if *v > 0.0 { 1.0 / v.sqrt() } else { 0.0 };
    }
    for j in 0..n {
        for (v, &x) in w[j * k..j * k + count[j]].iter_mut().zip(ws.iter()) {
            *v *= x;
        }
    }

    for (t, &i) in rows.iter().enumerate() {
        s[i] = ws[t];
        let (f, row) = (first[i], &mut rm[i * n..(i + 1) * n]);
        row[..f].fill(0.0);
        for (j, x) in row.iter_mut().enumerate().skip(f) {
            *x = w[t + j * k];
        }
    }
    Ok(())
}
