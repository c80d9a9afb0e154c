//! A column order for the least-distance form. Row `i` of `M = G L'^-1`
//! is zero before the first nonzero column of row `i` of `G` (`L^-1` is
//! lower triangular), and the solve that builds it, its Gram entries and
//! its `axpy`s cost about `(n - first)^2 / 2`, `n - first` and `n - first`.
//! So the variables are put in the order that makes the rows of `G` and
//! `A` start late: a condensed MPC's rows of stage `k` depend on the
//! inputs of stages `0..=k` (and on a few variables shared by all
//! stages), and with the stages reversed and the shared variables last,
//! every row starts at its own stage. The order is the greedy one that
//! fills the positions from the last: the column that completes most rows
//! (all their other columns already placed), then the one used by most
//! rows. On the contour MPC's 50-step QP it cuts the work of the rows of
//! `M` to 0.35 of the natural order's. It is kept only when it is cheaper
//! than the problem's own order by that measure, so a dense problem keeps
//! its order (the greedy ties to the last column and reproduces it
//! anyway).

use crate::qp::{Problem, QpAllocator};
use nalgebra::{DefaultAllocator, Dim, OVector, U1};

/// The column order and its workspace.
#[derive(Clone, Debug)]
pub(crate) struct Order<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    /// Column of the problem at each position, and the position of each
    /// column.
    perm: OVector<usize, N>,
    pos: OVector<usize, N>,
    /// Rows (of `G` and of `A`) using each column; rows waiting only for
    /// that column; columns placed.
    used: OVector<usize, N>,
    completes: OVector<usize, N>,
    placed: OVector<bool, N>,
    /// Columns of each row not yet placed; then the row's first position.
    left_g: OVector<usize, M>,
    left_a: OVector<usize, P>,
}

/// `(matrix, rows)` of `G` and of `A`, column-major.
type Mats<'a> = [(&'a [f64], usize); 2];

impl<N: Dim, M: Dim, P: Dim> Order<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    pub(crate) fn new(nd: N, md: M, pd: P) -> Self {
        Self {
            perm: OVector::from_fn_generic(nd, U1, |j, _| j),
            pos: OVector::from_fn_generic(nd, U1, |j, _| j),
            used: OVector::from_element_generic(nd, U1, 0),
            completes: OVector::from_element_generic(nd, U1, 0),
            placed: OVector::from_element_generic(nd, U1, false),
            left_g: OVector::from_element_generic(md, U1, 0),
            left_a: OVector::from_element_generic(pd, U1, 0),
        }
    }

    /// Column of the problem at position `j`.
    #[inline(always)]
    pub(crate) fn perm(&self) -> &[usize] {
        self.perm.as_slice()
    }

    /// Position of each column of the problem.
    #[inline(always)]
    pub(crate) fn pos(&self) -> &[usize] {
        self.pos.as_slice()
    }

    /// Choose the order for `prob`'s `G` and `A` (`n` columns, `m` and
    /// `p` rows).
    #[inline(always)]
    pub(crate) fn choose(&mut self, prob: &Problem<N, M, P>, n: usize, m: usize, p: usize) {
        let mats: Mats = [(prob.G.as_slice(), m), (prob.A.as_slice(), p)];
        self.greedy(n, mats);
        let (perm, pos) = (self.perm.as_slice(), self.pos.as_mut_slice());
        for j in 0..n {
            pos[perm[j]] = j;
        }
        let pos = self.pos.as_slice();
        let greedy = cost(n, mats[0], &mut self.left_g.as_mut_slice()[..m], |c| pos[c])
            + cost(n, mats[1], &mut self.left_a.as_mut_slice()[..p], |c| pos[c]);
        let natural = cost(n, mats[0], &mut self.left_g.as_mut_slice()[..m], |c| c)
            + cost(n, mats[1], &mut self.left_a.as_mut_slice()[..p], |c| c);
        if greedy >= natural {
            for j in 0..n {
                self.perm[j] = j;
                self.pos[j] = j;
            }
        }
    }

    /// The greedy order into `perm`, filled from the last position.
    #[inline(always)]
    fn greedy(&mut self, n: usize, mats: Mats) {
        let (used, completes) = (self.used.as_mut_slice(), self.completes.as_mut_slice());
        let placed = self.placed.as_mut_slice();
        used[..n].fill(0);
        completes[..n].fill(0);
        placed[..n].fill(false);
        let mut lefts = [self.left_g.as_mut_slice(), self.left_a.as_mut_slice()];
        for (&(a, r), left) in mats.iter().zip(lefts.iter_mut()) {
            let left = &mut left[..r];
            left.fill(0);
            for c in 0..n {
                for i in 0..r {
                    if a[i + c * r] != 0.0 {
                        left[i] += 1;
                        used[c] += 1;
                    }
                }
            }
            for i in 0..r {
                if left[i] == 1
                    && let Some(c) = (0..n).find(|&c| a[i + c * r] != 0.0)
                {
                    completes[c] += 1;
                }
            }
        }
        let perm = self.perm.as_mut_slice();
        for at in (0..n).rev() {
            // Ties to the last column: a problem without structure keeps
            // its order.
            let mut best = n;
            for c in (0..n).rev() {
                if !placed[c]
                    && (best == n || (completes[c], used[c]) > (completes[best], used[best]))
                {
                    best = c;
                }
            }
            perm[at] = best;
            placed[best] = true;
            for (&(a, r), left) in mats.iter().zip(lefts.iter_mut()) {
                for i in 0..r {
                    if a[i + best * r] != 0.0 && left[i] > 0 {
                        left[i] -= 1;
                        if left[i] == 1
                            && let Some(c) = (0..n).find(|&c| !placed[c] && a[i + c * r] != 0.0)
                        {
                            completes[c] += 1;
                        }
                    }
                }
            }
        }
    }
}

/// Work of the rows of `a` (`r` rows, column-major) under the order that
/// puts column `c` at `pos(c)`: the sum of `(n - first)^2`. `first` is
/// workspace of `r` entries.
#[inline(always)]
fn cost(
    n: usize,
    (a, r): (&[f64], usize),
    first: &mut [usize],
    pos: impl Fn(usize) -> usize,
) -> u64 {
    first.fill(n);
    for c in 0..n {
        first_positions(&a[c * r..(c + 1) * r], pos(c), first);
    }
    first.iter().map(|&f| ((n - f) * (n - f)) as u64).sum()
}

/// One column of a column-major matrix, at position `at`, into the first
/// positions of its rows' nonzeros (`first` starts at `n`).
#[inline(always)]
pub(crate) fn first_positions(col: &[f64], at: usize, first: &mut [usize]) {
    for (f, &x) in first.iter_mut().zip(col) {
        *f = if x != 0.0 && at < *f { at } else { *f };
    }
}

#[cfg(test)]
#[allow(non_snake_case)]
mod tests {
    use super::*;
    use crate::qp::DynProblem;
    use nalgebra::{DMatrix, DVector, Dyn};

    fn order_of(G: DMatrix<f64>, A: DMatrix<f64>) -> Vec<usize> {
        let (n, m, p) = (G.ncols(), G.nrows(), A.nrows());
        let prob = DynProblem {
            Q: DMatrix::identity(n, n),
            q: DVector::zeros(n),
            G,
            h: DVector::zeros(m),
            A,
            b: DVector::zeros(p),
            r: 0.0,
        };
        let mut o = Order::new(Dyn(n), Dyn(m), Dyn(p));
        o.choose(&prob, n, m, p);
        for j in 0..n {
            assert_eq!(o.pos()[o.perm()[j]], j, "pos inverts perm");
        }
        o.pos().to_vec()
    }

    /// Rows of a condensed MPC: stage `k`'s three rows use the two inputs
    /// of stages `0..=k`, and, with `shared`, the last two columns too in
    /// the odd stages (a path parameter, a slack).
    fn horizon(stages: usize, shared: bool) -> DMatrix<f64> {
        DMatrix::from_fn(3 * stages, 2 * stages + 2, |i, j| {
            let k = i / 3;
            let uses = j < 2 * (k + 1) || (shared && j >= 2 * stages && k % 2 == 1);
            if uses {
                1.0 + ((i * 7 + j * 3) % 5) as f64
            } else {
                0.0
            }
        })
    }

    fn work(G: &DMatrix<f64>, pos: &[usize]) -> u64 {
        let mut first = vec![0; G.nrows()];
        cost(G.ncols(), (G.as_slice(), G.nrows()), &mut first, |c| pos[c])
    }

    #[test]
    fn a_condensed_horizon_is_put_in_reverse_so_each_row_starts_at_its_stage() {
        let stages = 12;
        let G = horizon(stages, false);
        let n = G.ncols();
        let pos = order_of(G.clone(), DMatrix::zeros(0, n));
        for i in 0..G.nrows() {
            let k = i / 3;
            let first = (0..n).filter(|&j| G[(i, j)] != 0.0).map(|j| pos[j]).min();
            // Its 2 (k + 1) columns are the last ones (the unused shared
            // columns come first).
            assert_eq!(first, Some(n - 2 * (k + 1)), "row {i} (stage {k})");
        }
        // Columns shared by half the rows: within 10 % of the order made
        // by hand (stages reversed, shared columns last), and less than
        // half the natural order's work.
        let G = horizon(stages, true);
        let pos = order_of(G.clone(), DMatrix::zeros(0, n));
        let mut hand = vec![0; n];
        for k in 0..stages {
            hand[2 * k] = 2 * (stages - 1 - k);
            hand[2 * k + 1] = 2 * (stages - 1 - k) + 1;
        }
        hand[n - 2] = n - 2;
        hand[n - 1] = n - 1;
        let natural: Vec<usize> = (0..n).collect();
        let (got, hand, natural) = (work(&G, &pos), work(&G, &hand), work(&G, &natural));
        assert!(
            got as f64 <= 1.1 * hand as f64,
            "work {got} against {hand} by hand"
        );
        assert!(
            2 * got < natural,
            "work {got} against {natural} in the natural order"
        );
    }

    #[test]
    fn a_dense_problem_and_an_order_no_better_keep_their_own() {
        let n = 7;
        let dense = DMatrix::from_fn(9, n, |i, j| 1.0 + ((i + 2 * j) % 3) as f64);
        assert_eq!(
            order_of(dense, DMatrix::zeros(0, n)),
            (0..n).collect::<Vec<_>>()
        );
        // Already lower block-triangular the other way round (rows start
        // late): nothing to gain.
        let late = DMatrix::from_fn(n, n, |i, j| if j >= i { 1.0 } else { 0.0 });
        let eq = DMatrix::from_fn(2, n, |i, j| if j >= n - 1 - i { 2.0 } else { 0.0 });
        assert_eq!(order_of(late, eq), (0..n).collect::<Vec<_>>());
    }

    #[test]
    fn equality_rows_count_like_inequality_rows() {
        // Only A has structure: each of its rows uses columns 0..=e.
        let n = 6;
        let A = DMatrix::from_fn(n, n, |e, j| if j <= e { 1.0 } else { 0.0 });
        let pos = order_of(DMatrix::zeros(0, n), A.clone());
        for e in 0..n {
            let first = (0..n).filter(|&j| A[(e, j)] != 0.0).map(|j| pos[j]).min();
            assert_eq!(first, Some(n - 1 - e), "row {e}");
        }
    }
}
