//! The working set of [`ActiveSetSolver`]: supplied from outside, moved
//! along the horizon, factored anew, and grown or shrunk by one row (its
//! Gram row against the working set into [`super::Ldl`]).

use super::{ActiveSetSolver, WorkingSetError};
use crate::qp::QpAllocator;
use crate::qp::active_set::shift::Shift;
use crate::qp::problem::size;
use nalgebra::{DefaultAllocator, Dim};

impl<N: Dim, M: Dim, P: Dim> ActiveSetSolver<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    /// Inequality rows of the working set the next
    /// [`Start::Warm`](crate::qp::Start::Warm) starts from (after a solve:
    /// the rows active at its solution).
    pub fn working_set(&self) -> impl Iterator<Item = usize> + '_ {
        let m = self.m;
        self.ws.as_slice()[..self.nws]
            .iter()
            .copied()
            .filter(move |&i| i < m)
    }

    /// Supply the inequality rows the next
    /// [`Start::Warm`](crate::qp::Start::Warm) starts from
    /// (e.g. a stored working set of a similar problem). Rows that turn out
    /// linearly dependent on the others are left out when the solve
    /// factors them. Allocates nothing.
    pub fn set_working_set(&mut self, rows: &[usize]) -> Result<(), WorkingSetError> {
        let (n, m) = (self.n, self.m);
        if rows.len() > n {
            return Err(WorkingSetError::TooMany {
                given: rows.len(),
                n,
            });
        }
        self.active.fill(false);
        for &r in rows {
            if r >= m {
                return Err(WorkingSetError::RowOutOfRange { row: r, m });
            }
            if self.active[r] {
                self.active.fill(false);
                return Err(WorkingSetError::Duplicate(r));
            }
            self.active[r] = true;
        }
        self.active.fill(false);
        self.ws.as_mut_slice()[..rows.len()].copy_from_slice(rows);
        self.lam.as_mut_slice()[..rows.len()].fill(0.0);
        self.nws = rows.len();
        self.warm = true;
        self.shifted = false;
        self.ldl_for = 0;
        Ok(())
    }

    /// Move the working set one stage along the horizon (see [`Shift`]):
    /// the next [`Start::Warm`](crate::qp::Start::Warm) starts from the
    /// shifted set, with the multipliers moved alike. A shift made for
    /// another `m` is refused.
    pub fn shift_working_set(&mut self, shift: &Shift) -> Result<(), WorkingSetError> {
        let (n, m) = (self.n, self.m);
        if shift.rows() > m {
            return Err(WorkingSetError::RowOutOfRange {
                row: shift.rows() - 1,
                m,
            });
        }
        if !self.warm {
            return Ok(());
        }
        // Per-row activity and multiplier, shifted in place.
        let lam_row = self.tm.as_mut_slice();
        lam_row.fill(0.0);
        let flags = self.active.as_mut_slice();
        flags.fill(false);
        let mut neq = 0;
        for t in 0..self.nws {
            let id = self.ws[t];
            if id < m {
                flags[id] = true;
                lam_row[id] = self.lam[t];
            } else {
                self.ws_old[neq] = id;
                neq += 1;
            }
        }
        shift.apply(flags);
        shift.apply(lam_row);
        // Equalities first, then the shifted rows in row order.
        self.ws.as_mut_slice()[..neq].copy_from_slice(&self.ws_old.as_slice()[..neq]);
        self.lam.as_mut_slice()[..neq].fill(0.0);
        let mut k = neq;
        for i in 0..m {
            if flags[i] && k < n {
                self.ws[k] = i;
                self.lam[k] = lam_row[i];
                k += 1;
            }
        }
        self.nws = k;
        self.ldl_for = 0;
        self.shifted = true;
        Ok(())
    }

    /// Factor the working set `ws[..nws]` anew: the equalities first (in
    /// order; one dependent on those before is redundant), then the listed
    /// inequalities, each skipped if dependent on those before it.
    #[inline(always)]
    pub(super) fn refactor(&mut self) {
        let (_, m, p) = self.sizes();
        let old = self.nws;
        self.ws_old.as_mut_slice()[..old].copy_from_slice(&self.ws.as_slice()[..old]);
        self.tn.as_mut_slice()[..old].copy_from_slice(&self.lam.as_slice()[..old]);
        self.ldl.clear();
        self.nws = 0;
        self.active.fill(false);
        for e in 0..p {
            self.redundant[e] = !(self.fac.scale(m + e) > 0.0 && self.try_add(m + e, 0.0));
        }
        for t in 0..old {
            let id = self.ws_old[t];
            if id < m && !self.active[id] && self.fac.scale(id) > 0.0 {
                let lam = self.tn[t].max(0.0);
                self.try_add(id, lam);
            }
        }
        self.ldl_for = self.fac.generation();
    }

    /// Prepare the `ldl` row of constraint `id` against the working set;
    /// returns its pivot.
    #[inline(always)]
    pub(super) fn prepare(&mut self, id: usize) -> f64 {
        let k = self.ldl.len();
        for i in 0..k {
            self.gram[i] = self.fac.gram(self.ws[i], id);
        }
        let gjj = self.fac.gram(id, id);
        self.ldl.prepare(&self.gram.as_slice()[..k], gjj)
    }

    /// Append the prepared constraint `id` with multiplier `lam` if it is
    /// independent of the working set.
    #[inline(always)]
    pub(super) fn commit_if_independent(&mut self, id: usize, pivot: f64, lam: f64) -> bool {
        if !(pivot > self.settings.sing_tol) || !self.ldl.has_room() {
            return false;
        }
        let k = self.ldl.len();
        self.ldl.commit();
        self.ws[k] = id;
        self.lam[k] = lam;
        self.nws = k + 1;
        if id < size::<M>(self.m) {
            self.active[id] = true;
        }
        true
    }

    #[inline(always)]
    pub(super) fn try_add(&mut self, id: usize, lam: f64) -> bool {
        let pivot = self.prepare(id);
        self.commit_if_independent(id, pivot, lam)
    }

    /// Remove working-set entry `r`.
    #[inline(always)]
    pub(super) fn drop_entry(&mut self, r: usize) {
        let k = self.ldl.len();
        let id = self.ws[r];
        if id < size::<M>(self.m) {
            self.active[id] = false;
        }
        self.ldl.remove(r);
        self.ws.as_mut_slice().copy_within(r + 1..k, r);
        self.lam.as_mut_slice().copy_within(r + 1..k, r);
        self.nws = k - 1;
    }
}
