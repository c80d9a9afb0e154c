//! Quadrature encoder emulation: every crossing of a count level by the
//! measured position becomes an edge with its exact crossing time.
//!
//! Convention: the count of a position `y` is `floor(y / res)`, so the count
//! is `k` on `[k res, (k + 1) res)`. Moving up through `k res` the count
//! becomes `k` at the instant `y` reaches `k res`; moving down it becomes
//! `k - 1` at the instant `y` drops below `k res`.
//!
//! Over one propagation piece the measured position in counts is a smooth
//! function of the normalised time `sigma` in `[0, 1]`: the Taylor
//! polynomial of the noise-free output ([`crate::dynamics::output_series`])
//! plus the linear interpolation of the band-limited noise. The search
//! ([`AxisEncoder::scan`]) certifies on each sub-interval either
//! monotonicity (then every level between the end values is crossed exactly
//! once and is root-found by safeguarded Newton to 1 ps) or that no level
//! lies in the range the function can reach (then there is no edge);
//! otherwise it halves the interval. The certificates use the exact end
//! values and slopes and a bound on `|f''|` from the end curvatures and a
//! bound on `|f'''|`, so no pair of crossings (a reversal) is missed, however
//! many edges fall into one step. Counts come from the cell sequence of the
//! end values, so they always move by exactly one per edge and end at the
//! count of the exact final position.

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

/// The measured position of one axis over one piece, in counts, as a
/// function of `sigma` in `[0, 1]`: `sum_k c[k] sigma^k + n0 + n1 sigma`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Segment<'a> {
    /// Taylor coefficients of the noise-free output.
    pub c: &'a [f64; ORDER + 1],
    /// Bound on `|d^3/dsigma^3|` of the polynomial over `[0, 1]`.
    pub m3: f64,
    /// Noise, constant part.
    pub n0: f64,
    /// Noise, slope in `sigma`.
    pub n1: f64,
    /// Start time of the piece, ns.
    pub t0_ns: u64,
    /// Piece length, ns.
    pub len_ns: u64,
}

/// `sum_{k >= 3} |c_k| k (k-1) (k-2)`: bounds the third derivative of the
/// polynomial on `[0, 1]`.
pub(crate) fn third_derivative_bound(c: &[f64; ORDER + 1]) -> f64 {
    (3..=ORDER)
        .map(|k| c[k].abs() * (k * (k - 1) * (k - 2)) as f64)
        .sum()
}

impl Segment<'_> {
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

/// Count state of one axis.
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
    /// Edges counted without a timestamp this call because more than
    /// [`MAX_EDGES`] newer edges followed them in one monotone run.
    pub skipped: bool,
    pub jitter: Option<Jitter>,
}

impl AxisEncoder {
    pub fn new(count: i64, jitter: Option<Jitter>) -> Self {
        Self {
            count,
            edge_total: 0,
            last_t_ns: 0,
            window: (0, 0),
            skipped: false,
            jitter,
        }
    }

    /// Report one edge at the true time `t0_ns + off_ns` with `count` after it.
    fn emit(&mut self, t0_ns: u64, off_ns: f64, count: i64, out: &mut AxisFrame) {
        let mut t = t0_ns.saturating_add(off_ns.max(0.0).round() as u64);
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
        self.count = count;
        self.edge_total += 1;
        out.push_edge(Edge { t_ns: t, count });
    }

    /// Count changes by a jump of the output (a step of `D u`) at `t_ns`.
    pub fn jump(&mut self, f: f64, t_ns: u64, out: &mut AxisFrame) {
        if !f.is_finite() {
            return;
        }
        let target = cell(f);
        self.run(target, out, |_, _| (t_ns, 0.0));
    }

    /// Move the count to `target` one edge at a time; `time(k, up)` gives the
    /// edge time of the crossing of level `k` (`up`: upward) as
    /// `(base ns, offset ns)`. When more than [`MAX_EDGES`] edges come in one
    /// run only the newest are timed (the frame drops older ones anyway).
    fn run(
        &mut self,
        target: i64,
        out: &mut AxisFrame,
        mut time: impl FnMut(i64, bool) -> (u64, f64),
    ) {
        let n = target.abs_diff(self.count);
        if n == 0 {
            return;
        }
        let up = target > self.count;
        if n > MAX_EDGES as u64 {
            let skip = n - MAX_EDGES as u64;
            self.count = if up {
                self.count + skip as i64
            } else {
                self.count - skip as i64
            };
            self.edge_total += skip;
            self.skipped = true;
        }
        while self.count != target {
            let (level, after) = if up {
                (self.count + 1, self.count + 1)
            } else {
                (self.count, self.count - 1)
            };
            let (t0, off) = time(level, up);
            self.emit(t0, off, after, out);
        }
    }

    /// Find and report every edge of `seg` between `a` and `b`
    /// (`0 <= sa < sb <= 1`), given the end values `fa` (whose cell is the
    /// current count) and `fb`.
    pub fn scan(&mut self, seg: &Segment, sa: f64, fa: f64, sb: f64, fb: f64, out: &mut AxisFrame) {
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
        self.search(seg, a, b, min_len, out);
    }

    fn search(&mut self, seg: &Segment, a: Point, b: Point, min_len: f64, out: &mut AxisFrame) {
        let len = b.s - a.s;
        // |f''| <= m2 on [a, b]: from either end, |f''| grows at most m3 per unit.
        let m2 = 0.5 * (a.d2.abs() + b.d2.abs() + seg.m3 * len);
        // f' >= (f'(a) + f'(b) - m2 len) / 2 everywhere on [a, b] (the two
        // linear lower bounds from the ends meet there), likewise for f' < 0.
        let slope = a.d1 + b.d1;
        if slope.abs() > m2 * len || len <= min_len {
            self.monotone(seg, a, b, out);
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
        self.search(seg, a, m, min_len, out);
        self.search(seg, m, b, min_len, out);
    }

    /// Every level between `cell(a.f)` (the current count) and `cell(b.f)`
    /// is crossed once on `[a, b]`: root-find each in order.
    fn monotone(&mut self, seg: &Segment, a: Point, b: Point, out: &mut AxisFrame) {
        let tol = ROOT_TOL_NS / seg.len_ns as f64;
        let mut lo = a.s;
        let len_ns = seg.len_ns as f64;
        let t0 = seg.t0_ns;
        self.run(cell(b.f), out, |level, up| {
            let s = root(seg, level as f64, up, lo, b.s, tol);
            lo = s;
            (t0, s * len_ns)
        });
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
