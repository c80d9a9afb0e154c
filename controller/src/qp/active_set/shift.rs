//! The receding-horizon shift of a working set: along a horizon, the
//! constraint that is active at stage `j + 1` of this tick is most likely
//! the one active at stage `j` of the next (the plan moves one step
//! forward), so the warm start moves each time series of rows up by one
//! and repeats the last stage. This is the "shifted" initial guess of
//! online active-set MPC (Ferreau, Bock, Diehl 2008, section 4; the
//! primal shift of section 4.7's warm start in the interior-point solver).

use thiserror::Error;

/// Most [`Series`] one [`Shift`] holds (it stays `Copy` and allocation-free).
pub const MAX_SERIES: usize = 8;

/// One family of time series among a problem's rows (or variables):
/// `blocks` consecutive blocks from `start`, each of `stages` stages of
/// `stride` entries. Entry `r` of stage `k` of a block is
/// `start + (b stages + k) stride + r`.
///
/// An upper and a lower input bound over a horizon of `T` steps are
/// `Series { start: 0, stride: 1, stages: T, blocks: 2 }`; a horizon whose
/// rows come point by point, four per point (two axes, two signs), is
/// `Series { start, stride: 4, stages: points, blocks: 1 }`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Series {
    /// First entry.
    pub start: usize,
    /// Entries per stage.
    pub stride: usize,
    /// Stages per block.
    pub stages: usize,
    /// Blocks, one after the other.
    pub blocks: usize,
}

impl Series {
    /// One past the last entry (saturating: a series too long for any
    /// problem is refused by [`Shift::check`], not wrapped round).
    pub fn end(&self) -> usize {
        self.stages
            .saturating_mul(self.stride)
            .saturating_mul(self.blocks)
            .saturating_add(self.start)
    }
}

/// Which entries form time series. Shifting moves stage `k + 1`'s state
/// (a row's activity and multiplier, or a variable's value) to stage `k`
/// within each block and keeps each block's last stage as it was; entries
/// in no series are kept as they are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Shift {
    series: [Series; MAX_SERIES],
    len: usize,
}

/// A [`Shift`] that does not fit the problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum ShiftError {
    /// A series must have at least one stage of one entry.
    #[error(
        "shift: a series needs stride and stages of at least 1 (got stride {stride}, {stages} stages)"
    )]
    EmptyBlock {
        /// Entries per stage asked for.
        stride: usize,
        /// Stages asked for.
        stages: usize,
    },
    /// The series cover more entries than the problem has.
    #[error("shift: the series need {needed} entries, the problem has m = {m}")]
    TooManyRows {
        /// One past the last entry of the series.
        needed: usize,
        /// Entries available.
        m: usize,
    },
    /// Two series share entries, or are not in ascending order.
    #[error(
        "shift: series {index} starts at {start}, inside or before the previous one (ends at {previous_end}); give them in ascending order, apart"
    )]
    Overlap {
        /// Which series.
        index: usize,
        /// Its first entry.
        start: usize,
        /// One past the previous series' last entry.
        previous_end: usize,
    },
    /// More series than a shift holds.
    #[error("shift: {got} series, at most {MAX_SERIES}")]
    TooManySeries {
        /// Series given.
        got: usize,
    },
}

impl Default for Shift {
    /// Shifts nothing.
    fn default() -> Self {
        Self {
            series: [Series::default(); MAX_SERIES],
            len: 0,
        }
    }
}

impl Shift {
    /// The first `row_blocks` blocks of `block_rows` consecutive rows, one
    /// row per stage, checked against the `m` rows of the problem.
    pub fn new(row_blocks: usize, block_rows: usize, m: usize) -> Result<Self, ShiftError> {
        Self::of(
            &[Series {
                start: 0,
                stride: 1,
                stages: block_rows,
                blocks: row_blocks,
            }],
            m,
        )
    }

    /// The first `blocks` blocks of `stages` consecutive entries, one per
    /// stage, with no size to check yet ([`Shift::check`]); nothing if
    /// either is 0.
    pub fn blocks(blocks: usize, stages: usize) -> Self {
        let mut out = Self::default();
        if blocks > 0 && stages > 0 {
            out.series[0] = Series {
                start: 0,
                stride: 1,
                stages,
                blocks,
            };
            out.len = 1;
        }
        out
    }

    /// A shift made of `series` (ascending, disjoint), checked against the
    /// `m` entries of the problem. An empty list shifts nothing.
    pub fn of(series: &[Series], m: usize) -> Result<Self, ShiftError> {
        let out = Self::series(series)?;
        out.check(m)?;
        Ok(out)
    }

    /// A shift made of `series` (ascending, disjoint), with no size to
    /// check yet ([`Shift::check`]).
    pub fn series(series: &[Series]) -> Result<Self, ShiftError> {
        if series.len() > MAX_SERIES {
            return Err(ShiftError::TooManySeries { got: series.len() });
        }
        let mut previous_end = 0;
        for (index, s) in series.iter().enumerate() {
            if s.stride == 0 || s.stages == 0 {
                return Err(ShiftError::EmptyBlock {
                    stride: s.stride,
                    stages: s.stages,
                });
            }
            if index > 0 && s.start < previous_end {
                return Err(ShiftError::Overlap {
                    index,
                    start: s.start,
                    previous_end,
                });
            }
            previous_end = s.end();
        }
        let mut out = Self::default();
        out.series[..series.len()].copy_from_slice(series);
        out.len = series.len();
        Ok(out)
    }

    /// Do the series fit a problem of `m` entries?
    pub fn check(&self, m: usize) -> Result<(), ShiftError> {
        let needed = self.rows();
        if needed > m {
            return Err(ShiftError::TooManyRows { needed, m });
        }
        Ok(())
    }

    /// One past the last entry any series covers (0 if none).
    pub fn rows(&self) -> usize {
        self.series[..self.len]
            .iter()
            .map(Series::end)
            .max()
            .unwrap_or(0)
    }

    /// Shift `v` in place: every stage but a block's last takes the next
    /// stage's entries. `v` must hold [`Shift::rows`] entries at least.
    /// Ascending: each entry is read before it is written.
    #[inline]
    pub fn apply<T: Copy>(&self, v: &mut [T]) {
        for s in &self.series[..self.len] {
            let block = s.stages * s.stride;
            for b in 0..s.blocks {
                let first = s.start + b * block;
                v.copy_within(first + s.stride..first + block, first);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shifted(s: &Shift, m: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..m).collect();
        s.apply(&mut v);
        v
    }

    #[test]
    fn rows_move_up_within_blocks_and_the_last_repeats() {
        let s = Shift::new(2, 3, 7).unwrap();
        assert_eq!(shifted(&s, 7), vec![1, 2, 2, 4, 5, 5, 6]);
        assert_eq!(s.rows(), 6);
    }

    #[test]
    fn strided_series_move_whole_stages_and_gaps_stay() {
        // Row 0 alone, then 3 stages of 2 rows, then 1 kept row, then 2
        // stages of 1 row.
        let s = Shift::of(
            &[
                Series {
                    start: 1,
                    stride: 2,
                    stages: 3,
                    blocks: 1,
                },
                Series {
                    start: 8,
                    stride: 1,
                    stages: 2,
                    blocks: 1,
                },
            ],
            11,
        )
        .unwrap();
        assert_eq!(shifted(&s, 11), vec![0, 3, 4, 5, 6, 5, 6, 7, 9, 9, 10]);
        assert_eq!(s.rows(), 10);
        assert_eq!(shifted(&Shift::of(&[], 3).unwrap(), 3), vec![0, 1, 2]);
    }

    #[test]
    fn shifts_that_do_not_fit_are_refused_with_the_sizes() {
        assert!(matches!(
            Shift::new(1, 0, 4),
            Err(ShiftError::EmptyBlock { .. })
        ));
        let e = Shift::new(3, 2, 5).unwrap_err();
        assert!(e.to_string().contains("need 6") && e.to_string().contains("m = 5"));
        let a = Series {
            start: 0,
            stride: 2,
            stages: 2,
            blocks: 1,
        };
        let b = Series { start: 3, ..a };
        let e = Shift::of(&[a, b], 10).unwrap_err();
        assert!(e.to_string().contains("series 1 starts at 3"), "{e}");
        assert!(matches!(
            Shift::of(&[a; MAX_SERIES + 1], 100),
            Err(ShiftError::TooManySeries { got: 9 })
        ));
    }
}
