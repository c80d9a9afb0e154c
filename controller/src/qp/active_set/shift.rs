//! The receding-horizon shift of a working set: along a horizon, the
//! constraint that is active at stage `j + 1` of this tick is most likely
//! the one active at stage `j` of the next (the plan moves one step
//! forward), so the warm start moves each time series of rows up by one
//! and repeats the last stage. This is the "shifted" initial guess of
//! online active-set MPC (Ferreau, Bock, Diehl 2008, section 4; the
//! primal shift of section 4.7's warm start in the interior-point solver).

use thiserror::Error;

/// Which inequality rows form time series: the first `row_blocks` blocks
/// of `block_rows` consecutive rows each (e.g. an upper and a lower input
/// bound over a horizon of `block_rows` steps are two blocks). Shifting
/// moves row `j + 1`'s activity (and multiplier) to row `j` within each
/// block and keeps the block's last row as it was; rows after the blocks
/// are kept as they are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Shift {
    row_blocks: usize,
    block_rows: usize,
}

/// A [`Shift`] that does not fit the problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum ShiftError {
    /// A block must have at least one row.
    #[error("shift: block_rows must be at least 1 (got 0)")]
    EmptyBlock,
    /// The blocks cover more rows than the problem's `m` inequalities.
    #[error(
        "shift: {row_blocks} blocks of {block_rows} rows need {needed} inequality rows, \
         the problem has m = {m}"
    )]
    TooManyRows {
        /// Blocks asked for.
        row_blocks: usize,
        /// Rows per block.
        block_rows: usize,
        /// `row_blocks * block_rows`.
        needed: usize,
        /// Inequality rows available.
        m: usize,
    },
}

impl Shift {
    /// `row_blocks` blocks of `block_rows` rows, checked against the `m`
    /// inequality rows of the problem.
    pub fn new(row_blocks: usize, block_rows: usize, m: usize) -> Result<Self, ShiftError> {
        if block_rows == 0 {
            return Err(ShiftError::EmptyBlock);
        }
        let needed = row_blocks.saturating_mul(block_rows);
        if needed > m {
            return Err(ShiftError::TooManyRows {
                row_blocks,
                block_rows,
                needed,
                m,
            });
        }
        Ok(Self {
            row_blocks,
            block_rows,
        })
    }

    /// Rows covered by the blocks.
    pub fn rows(&self) -> usize {
        self.row_blocks * self.block_rows
    }

    /// Where row `i`'s new state comes from: `i + 1` inside a block except
    /// at its last row, `i` elsewhere.
    #[inline(always)]
    pub fn source(&self, i: usize) -> usize {
        if i < self.rows() && !(i + 1).is_multiple_of(self.block_rows) {
            i + 1
        } else {
            i
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_move_up_within_blocks_and_the_last_repeats() {
        let s = Shift::new(2, 3, 7).unwrap();
        let src: Vec<usize> = (0..7).map(|i| s.source(i)).collect();
        assert_eq!(src, vec![1, 2, 2, 4, 5, 5, 6]);
    }

    #[test]
    fn shifts_that_do_not_fit_are_refused_with_the_sizes() {
        assert_eq!(Shift::new(1, 0, 4), Err(ShiftError::EmptyBlock));
        let e = Shift::new(3, 2, 5).unwrap_err();
        assert!(e.to_string().contains("need 6") && e.to_string().contains("m = 5"));
    }
}
