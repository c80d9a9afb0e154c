//! Quadrature encoder emulation: every crossing of a count level by the
//! measured position becomes an edge with its exact crossing time.
//!
//! Convention: the count of a position `y` is `floor(y / res)`, so the count
//! is `k` on `[k res, (k + 1) res)`. Moving up through `k res` the count
//! becomes `k` at the instant `y` reaches `k res`; moving down it becomes
//! `k - 1` at the instant `y` drops below `k res`.
//!
//! Over one propagation chunk, between two noise grid points, the measured
//! position in counts is a smooth function of the normalised time `sigma`
//! in `[0, 1]`: the Taylor polynomial of the noise-free output
//! ([`crate::dynamics::output_series`]) plus the linear interpolation of the
//! band-limited noise. The search ([`AxisEncoder::scan`]) certifies on each
//! sub-interval either monotonicity (then every level between the end
//! values is crossed exactly once) or that no level lies in the range the
//! function can reach (then there is no edge); otherwise it halves the
//! interval. The certificates use the end values and slopes and a bound on
//! the second derivative from the end curvatures and a bound on the third,
//! so no pair of crossings (a reversal inside a step) is missed, however
//! many edges fall into one step. Each crossing is then root-found by
//! safeguarded Newton to 1 ps ([`AxisEncoder::finish`], only for the edges
//! the frame keeps). Counts come from the cell sequence of the end values,
//! which are exact (from the exact chunk end states), so they always move by
//! exactly one per edge and end at the count of the exact final position.

use std::collections::VecDeque;

use shared_msgs::{AxisFrame, Edge, MAX_EDGES};

use crate::dynamics::ORDER;
use crate::rng::Rng;

/// Shortest interval (ns) the search splits: a level touched tangentially
/// (a reversal exactly at a level) would otherwise be halved forever. Two
/// crossings closer than this are reported with one timestamp.
const MIN_SPLIT_NS: f64 = 0.01;

/// Root tolerance, ns.
const ROOT_TOL_NS: f64 = 1.0e-3;

/// The count of a position given in counts.
#[inline]
pub(crate) fn cell(f: f64) -> i64 {
    f.floor() as i64
}

/// The measured position of one axis over one chunk, in counts, as a
/// function of `sigma` in `[0, 1]`: `sum_k c[k] sigma^k + n0 + n1 sigma`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Segment {
    /// Taylor coefficients of the noise-free output.
    pub c: [f64; ORDER + 1],
    /// Bound on `|d^3/dsigma^3|` of the polynomial over `[0, 1]`.
    pub m3: f64,
    /// Noise, constant part.
    pub n0: f64,
    /// Noise, slope in `sigma`.
    pub n1: f64,
    /// Start time of the chunk, ns.
    pub t0_ns: u64,
    /// Chunk length, ns.
    pub len_ns: u64,
}

impl Default for Segment {
    fn default() -> Self {
        Self {
            c: [0.0; ORDER + 1],
            m3: 0.0,
            n0: 0.0,
            n1: 0.0,
            t0_ns: 0,
            len_ns: 1,
        }
    }
}

/// `sum_{k >= 3} |c_k| k (k-1) (k-2)`: bounds the third derivative of the
/// polynomial on `[0, 1]`.
pub(crate) fn third_derivative_bound(c: &[f64; ORDER + 1]) -> f64 {
    (3..=ORDER)
        .map(|k| c[k].abs() * (k * (k - 1) * (k - 2)) as f64)
        .sum()
}

impl Segment {
    /// Value, first and second derivative at `s`.
    #[inline]
    fn eval(&self, s: f64) -> (f64, f64, f64) {
        let (mut f, mut d1, mut d2) = (self.c[ORDER], 0.0, 0.0);
        for k in (0..ORDER).rev() {
            d2 = d2 * s + 2.0 * d1;
            d1 = d1 * s + f;
            f = f * s + self.c[k];
        }
        (f + self.n0 + self.n1 * s, d1 + self.n1, d2)
    }

    /// The polynomial (noise-free) part alone at `s`.
    #[inline]
    pub fn poly(&self, s: f64) -> f64 {
        self.c.iter().rev().fold(0.0, |acc, &c| acc * s + c)
    }
}

/// One interval end point of the search.
#[derive(Clone, Copy, Debug)]
struct Point {
    s: f64,
    f: f64,
    d1: f64,
    d2: f64,
}

/// Timestamp jitter of one axis: its own random stream so that the numbers
/// an edge gets do not depend on how the run is cut into steps.
#[derive(Clone, Debug)]
pub(crate) struct Jitter {
    pub rng: Rng,
    pub std_ns: f64,
}

/// A run of consecutive edges found but not yet timed: the count moves from
/// `from` to `to` one level at a time, monotonically, either inside
/// `[sa, sb]` of `seg` or all at `at_ns` (a jump of `D u`).
#[derive(Clone, Copy, Debug)]
struct Run {
    seg: Segment,
    sa: f64,
    sb: f64,
    at_ns: Option<u64>,
    from: i64,
    to: i64,
}

impl Run {
    fn edges(&self) -> u64 {
        self.from.abs_diff(self.to)
    }
}

/// Count state of one axis.
///
/// Edges are found during the propagation ([`AxisEncoder::scan`]) but
/// timed only at the end of each `advance_to` ([`AxisEncoder::finish`]):
/// a frame keeps only the newest [`MAX_EDGES`] edges, so only those are
/// root-found, and a fast move (millions of counts per second) costs no more
/// than a slow one. The pending runs sit in a ring of [`MAX_EDGES`] (every
/// run has at least one edge, so that many always cover the newest edges).
#[derive(Clone, Debug)]
pub(crate) struct AxisEncoder {
    /// Current count.
    pub count: i64,
    /// Edges since the start.
    pub edge_total: u64,
    /// Timestamp of the newest reported edge: reported times never decrease.
    pub last_t_ns: u64,
    /// Reported times are clamped into the window of the current
    /// `advance_to` call so an edge is always in the frame it happened in.
    pub window: (u64, u64),
    pub jitter: Option<Jitter>,
    /// Pending runs, oldest first, and the number of their edges.
    runs: RunRing,
    /// Edges dropped from `runs` this call (counted, never timed).
    dropped: u64,
}

/// Fixed-capacity ring of runs (allocated once).
#[derive(Clone, Debug)]
struct RunRing {
    buf: VecDeque<Run>,
    edges: u64,
}

impl AxisEncoder {
    pub fn new(count: i64, jitter: Option<Jitter>) -> Self {
        Self {
            count,
            edge_total: 0,
            last_t_ns: 0,
            window: (0, 0),
            jitter,
            runs: RunRing {
                buf: VecDeque::with_capacity(MAX_EDGES),
                edges: 0,
            },
            dropped: 0,
        }
    }

    /// Start an `advance_to` call over `[t_begin, t_end]`.
    pub fn begin(&mut self, t_begin: u64, t_end: u64) {
        self.window = (t_begin, t_end.max(t_begin));
        self.dropped = 0;
    }

    /// The count moves to `to` by a monotone run (see [`Run`]).
    fn record(&mut self, run: Run) {
        let n = run.edges();
        if n == 0 {
            return;
        }
        self.count = run.to;
        self.edge_total += n;
        let r = &mut self.runs;
        // Drop the oldest runs once the newer ones hold MAX_EDGES edges.
        while let Some(old) = r.buf.front() {
            let rest = r.edges - old.edges();
            if rest + n >= MAX_EDGES as u64 || r.buf.len() == MAX_EDGES {
                self.dropped += old.edges();
                r.edges = rest;
                r.buf.pop_front();
            } else {
                break;
            }
        }
        r.edges += n;
        r.buf.push_back(run);
    }

    /// Time and report the pending edges (the newest [`MAX_EDGES`] of the
    /// call; older ones are counted in `edge_total` but not reported).
    /// Returns true if edges were dropped.
    pub fn finish(&mut self, out: &mut AxisFrame) -> bool {
        let mut skip = self.runs.edges.saturating_sub(MAX_EDGES as u64);
        let dropped = self.dropped + skip;
        while let Some(run) = self.runs.buf.pop_front() {
            let n = run.edges();
            if skip >= n {
                skip -= n;
                continue;
            }
            let up = run.to > run.from;
            let step = if up { 1 } else { -1 };
            let mut count = run.from + step * skip as i64;
            skip = 0;
            let tol = ROOT_TOL_NS / run.seg.len_ns as f64;
            let mut lo = run.sa;
            while count != run.to {
                let (level, after) = if up {
                    (count + 1, count + 1)
                } else {
                    (count, count - 1)
                };
                let t = match run.at_ns {
                    Some(t) => t,
                    None => {
                        let s = root(&run.seg, level as f64, up, lo, run.sb, tol);
                        lo = s;
                        let off = (s * run.seg.len_ns as f64).round().max(0.0) as u64;
                        run.seg.t0_ns.saturating_add(off)
                    }
                };
                self.emit(t, after, out);
                count = after;
            }
        }
        self.runs.edges = 0;
        dropped > 0
    }

    /// Report one edge at the true time `t_ns` with `count` after it.
    fn emit(&mut self, mut t: u64, count: i64, out: &mut AxisFrame) {
        if let Some(j) = &mut self.jitter {
            let dt = (j.std_ns * j.rng.normal()).round();
            t = if dt >= 0.0 {
                t.saturating_add(dt as u64)
            } else {
                t.saturating_sub((-dt) as u64)
            };
        }
        t = t.clamp(
            self.window.0.max(self.last_t_ns),
            self.window.1.max(self.last_t_ns),
        );
        self.last_t_ns = t;
        out.push_edge(Edge { t_ns: t, count });
    }

    /// Count changes by a jump of the output (a step of `D u`) at `t_ns`.
    pub fn jump(&mut self, f: f64, t_ns: u64) {
        if !f.is_finite() {
            return;
        }
        self.record(Run {
            seg: Segment::default(),
            sa: 0.0,
            sb: 0.0,
            at_ns: Some(t_ns),
            from: self.count,
            to: cell(f),
        });
    }

    /// Find every edge of `seg` between `sa` and `sb` (`0 <= sa < sb <= 1`),
    /// given the end values `fa` (whose cell is the current count) and `fb`.
    pub fn scan(&mut self, seg: &Segment, sa: f64, fa: f64, sb: f64, fb: f64) {
        if !(fa.is_finite() && fb.is_finite()) {
            // A diverged state (an unstable plant left running open loop):
            // nothing meaningful to count.
            return;
        }
        let (_, d1a, d2a) = seg.eval(sa);
        let (_, d1b, d2b) = seg.eval(sb);
        let a = Point {
            s: sa,
            f: fa,
            d1: d1a,
            d2: d2a,
        };
        let b = Point {
            s: sb,
            f: fb,
            d1: d1b,
            d2: d2b,
        };
        let min_len = MIN_SPLIT_NS / seg.len_ns as f64;
        self.search(seg, a, b, min_len);
    }

    fn search(&mut self, seg: &Segment, a: Point, b: Point, min_len: f64) {
        let len = b.s - a.s;
        // |f''| <= m2 on [a, b]: from either end, |f''| grows at most m3 per unit.
        let m2 = 0.5 * (a.d2.abs() + b.d2.abs() + seg.m3 * len);
        // f' >= (f'(a) + f'(b) - m2 len) / 2 everywhere on [a, b] (the two
        // linear lower bounds from the ends meet there), likewise for f' < 0.
        let slope = a.d1 + b.d1;
        if slope.abs() > m2 * len || len <= min_len {
            // Monotone (or too short to matter): every level between the end
            // cells is crossed once, in order.
            self.record(Run {
                seg: *seg,
                sa: a.s,
                sb: b.s,
                at_ns: None,
                from: self.count,
                to: cell(b.f),
            });
            return;
        }
        // |f - linear interpolation| <= m2 len^2 / 8.
        let half = m2 * len * len / 8.0;
        let (lo, hi) = (a.f.min(b.f) - half, a.f.max(b.f) + half);
        if cell(lo) == cell(hi) {
            return; // no level reachable: no edge, and cell(a) == cell(b)
        }
        let s = 0.5 * (a.s + b.s);
        let (f, d1, d2) = seg.eval(s);
        let m = Point { s, f, d1, d2 };
        self.search(seg, a, m, min_len);
        self.search(seg, m, b, min_len);
    }
}

/// Root of `f(s) = level` on `[lo, hi]` where `f` crosses `level` upward
/// (`up`) or downward once: safeguarded Newton (`rtsafe` of Numerical
/// Recipes: bisection whenever a Newton step would leave the bracket or not
/// shrink fast enough), to `tol`.
fn root(seg: &Segment, level: f64, up: bool, mut lo: f64, mut hi: f64, tol: f64) -> f64 {
    // Orientation: g(s) = +-(f(s) - level) is < 0 before the crossing and
    // >= 0 after it, matching the floor convention in both directions.
    let sign = if up { 1.0 } else { -1.0 };
    let g = |s: f64| {
        let (f, d1, _) = seg.eval(s);
        (sign * (f - level), sign * d1)
    };
    let mut s = 0.5 * (lo + hi);
    let mut dx_old = hi - lo;
    let mut dx = dx_old;
    let (mut v, mut dv) = g(s);
    // Bisection alone needs at most log2(1 / tol) < 64 steps for tol >= 1e-19.
    for _ in 0..100 {
        if v == 0.0 {
            return s;
        }
        if v < 0.0 {
            lo = s;
        } else {
            hi = s;
        }
        let newton_leaves = ((s - hi) * dv - v) * ((s - lo) * dv - v) > 0.0;
        if newton_leaves || (2.0 * v).abs() > (dx_old * dv).abs() {
            dx_old = dx;
            dx = 0.5 * (hi - lo);
            s = lo + dx;
        } else {
            dx_old = dx;
            dx = v / dv;
            s -= dx;
        }
        if dx.abs() < tol {
            return s;
        }
        (v, dv) = g(s);
    }
    s
}
