//! Subspace system identification for motion-control plants.
//!
//! All functions are pure and work on [`nalgebra::DMatrix<f64>`]; samples are
//! **rows**: an input record `u` is `N x m`, an output record `y` is `N x p`.
//!
//! Contents:
//!
//! * [`Discrete`]: a discrete-time state-space model `x+ = A x + B u`,
//!   `y = C x + D u` with simulation and frequency response.
//! * [`moesp`]: PO-MOESP (past-output instrumented MOESP, Verhaegen 1994).
//!   The block-Hankel stack `[U_f; U_p; Y_p; Y_f]` is factorised by an LQ
//!   decomposition, computed as a (chunked, "tall-skinny") QR of its
//!   transpose. `C` and `A` come from the extended observability matrix
//!   (left singular vectors of `L32` weighted by the square roots of the
//!   singular values; `A` by least-squares shift invariance). `B`, `D` and
//!   the initial state are then a linear least-squares fit to the data given
//!   `A` and `C`. Inputs and outputs are internally scaled to unit RMS per
//!   channel; the returned model is in the original units.
//! * [`select_order`]: order selection by validation fit. The rule is: take
//!   the **smallest** order whose mean validation fit is within
//!   [`ORDER_TOLERANCE_PP`] (0.5) percentage points of the best one.
//! * [`fit_percent`]: the normalised-RMS fit of MATLAB's `compare`.
//! * [`closed_loop`] / [`closed_loop_select`]: the joint input-output method
//!   for data recorded in closed loop, with the excitation `r` added at the
//!   plant input. The joint model `r -> [y; u]` is identified open loop, the
//!   plant `u -> y` is recovered algebraically and reduced to the plant order
//!   by balanced truncation **of its stable part only**: the realisation is
//!   first block-diagonalised into stable (`|z| < 1`) and unstable (`|z| > 1`)
//!   parts with a spectral projector (matrix sign function of the Cayley
//!   transform `(A - I)^-1 (A + I)`, Newton iteration), all unstable modes are
//!   kept, and the stable part is reduced by square-root balanced truncation
//!   (Gramians from the Smith doubling iteration).
//! * [`d2c`] / [`c2d`] / [`freq_response_c`]: continuous-time conversion via
//!   the real matrix logarithm / exponential of the ZOH block matrix.
//!
//! Errors are reported as [`FitError`] with a message that says what was
//! wrong with the data or the request.

use std::fmt;
use std::ops::RangeInclusive;

use nalgebra::{Complex, DMatrix, DVector, SVD, SymmetricEigen};

/// Tolerance (percentage points of mean fit) used by the order-selection
/// rule: the smallest order whose mean validation fit is within this of the
/// best one is chosen.
pub const ORDER_TOLERANCE_PP: f64 = 0.5;

/// Error returned by the identification functions; every variant carries a
/// human-readable message naming the problem.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FitError {
    /// Shapes of the supplied matrices are inconsistent (or a record is empty).
    Dimension(String),
    /// The record is too short for the requested horizon / validation window.
    TooFewSamples(String),
    /// The requested order cannot be identified (zero, larger than the
    /// horizon allows, or larger than the model it is reduced from).
    Order(String),
    /// The data contain NaN or infinite values.
    NonFinite(String),
    /// A numerical procedure failed (singular matrix, no convergence, no real
    /// matrix logarithm, ...).
    Numerical(String),
}

impl FitError {
    /// The human-readable message.
    pub fn message(&self) -> &str {
        match self {
            FitError::Dimension(s)
            | FitError::TooFewSamples(s)
            | FitError::Order(s)
            | FitError::NonFinite(s)
            | FitError::Numerical(s) => s,
        }
    }
}

impl fmt::Display for FitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.message())
    }
}

impl std::error::Error for FitError {}

type Res<T> = Result<T, FitError>;

/// Discrete-time state-space model `x[k+1] = A x[k] + B u[k]`,
/// `y[k] = C x[k] + D u[k]` with sample time `dt` (seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct Discrete {
    /// State matrix (n x n).
    pub a: DMatrix<f64>,
    /// Input matrix (n x m).
    pub b: DMatrix<f64>,
    /// Output matrix (p x n).
    pub c: DMatrix<f64>,
    /// Feedthrough matrix (p x m).
    pub d: DMatrix<f64>,
    /// Sample time in seconds.
    pub dt: f64,
}

impl Discrete {
    /// Model order (number of states).
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// Simulate from initial state `x0` with the input record `u` (N x m,
    /// samples as rows); returns the output record (N x p).
    ///
    /// # Panics
    ///
    /// Panics if `u` does not have `m` columns or `x0` does not have `n`
    /// entries (a programming error, not a data error).
    pub fn simulate(&self, u: &DMatrix<f64>, x0: &DVector<f64>) -> DMatrix<f64> {
        let (n_s, m, p) = (u.nrows(), self.b.ncols(), self.c.nrows());
        assert_eq!(u.ncols(), m, "simulate: u has wrong number of columns");
        assert_eq!(x0.len(), self.order(), "simulate: x0 has wrong length");
        let mut y = DMatrix::zeros(n_s, p);
        let mut x = x0.clone();
        let mut uk = DVector::zeros(m);
        for k in 0..n_s {
            for q in 0..m {
                uk[q] = u[(k, q)];
            }
            let yk = &self.c * &x + &self.d * &uk;
            for i in 0..p {
                y[(k, i)] = yk[i];
            }
            x = &self.a * &x + &self.b * &uk;
        }
        y
    }

    /// Frequency response `G(e^{j w dt}) = C (zI - A)^-1 B + D` at angular
    /// frequency `w_rad_s` (rad/s). If `z` is exactly an eigenvalue of `A`
    /// the entries are infinite.
    pub fn freq_response(&self, w_rad_s: f64) -> DMatrix<Complex<f64>> {
        let z = Complex::from_polar(1.0, w_rad_s * self.dt);
        resolvent_response(&self.a, &self.b, &self.c, &self.d, z)
    }

    /// Poles of the model (eigenvalues of `A`).
    pub fn poles(&self) -> Result<Vec<Complex<f64>>, FitError> {
        eigenvalues(&self.a)
    }
}

/// Score of one candidate order during order selection.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderScore {
    /// Candidate model order.
    pub order: usize,
    /// Validation fit (percent, see [`fit_percent`]) per output.
    pub fit_percent: Vec<f64>,
    /// Mean of `fit_percent` over the outputs (`-inf` if the model could not
    /// be evaluated, e.g. it diverged).
    pub mean_fit: f64,
}

// ---------------------------------------------------------------------------
// small numerical helpers
// ---------------------------------------------------------------------------

fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

fn check_finite(name: &str, m: &DMatrix<f64>) -> Res<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(FitError::NonFinite(format!(
                    "non-finite data: {name}[{i}, {j}] = {v} (sample {i}, column {j})"
                )));
            }
        }
    }
    Ok(())
}

fn svd(m: DMatrix<f64>, vecs: bool) -> Res<SVD<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if !all_finite(&m) {
        return Err(FitError::Numerical(
            "SVD of a matrix with non-finite entries (a model diverged?)".into(),
        ));
    }
    let iters = 1000 + 200 * m.nrows().min(m.ncols());
    SVD::try_new(m, vecs, vecs, f64::EPSILON, iters)
        .ok_or_else(|| FitError::Numerical("SVD did not converge".into()))
}

/// Parlett-Reinsch diagonal balancing (radix 2), a similarity transform:
/// the eigenvalues of a model in physical units (entries from 1 to 1e5)
/// converge where the plain QR iteration loses digits.
fn balance(mut a: DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    for _ in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in (0..n).filter(|j| *j != i) {
                c += a[(j, i)].abs();
                r += a[(i, j)].abs();
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            while c < r / 2.0 {
                f *= 2.0;
                c *= 4.0;
            }
            while c >= r * 2.0 {
                f /= 2.0;
                c /= 4.0;
            }
            if (c + r) / f < 0.95 * s {
                done = false;
                for j in 0..n {
                    a[(i, j)] /= f;
                    a[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
    a
}

/// Eigenvalues of `a` (balanced, then the real Schur form).
pub(crate) fn eigenvalues(a: &DMatrix<f64>) -> Res<Vec<Complex<f64>>> {
    if a.nrows() == 0 {
        return Ok(Vec::new());
    }
    if !all_finite(a) {
        return Err(FitError::NonFinite(
            "eigenvalues of a matrix with non-finite entries".into(),
        ));
    }
    let schur = nalgebra::Schur::try_new(balance(a.clone()), f64::EPSILON, 100_000)
        .ok_or_else(|| FitError::Numerical("the eigenvalue iteration did not converge".into()))?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

fn spectral_radius(a: &DMatrix<f64>) -> Res<f64> {
    Ok(eigenvalues(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

fn norm1(m: &DMatrix<f64>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

fn inverse(m: &DMatrix<f64>, what: &str) -> Res<DMatrix<f64>> {
    let inv = m
        .clone()
        .try_inverse()
        .ok_or_else(|| FitError::Numerical(format!("{what} is singular")))?;
    if all_finite(&inv) {
        Ok(inv)
    } else {
        Err(FitError::Numerical(format!(
            "{what} is numerically singular"
        )))
    }
}

/// Least squares `min ||a x - b||` with column scaling and an SVD
/// (singular values below `1e-12 * s_max` are discarded).
fn lstsq(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Res<DMatrix<f64>> {
    if !all_finite(a) || !all_finite(b) {
        return Err(FitError::Numerical(
            "least squares with non-finite regressor (model diverged?)".into(),
        ));
    }
    let scale: Vec<f64> = a
        .column_iter()
        .map(|c| {
            let n = c.norm();
            if n > 0.0 { n } else { 1.0 }
        })
        .collect();
    let mut asc = a.clone();
    for (j, s) in scale.iter().enumerate() {
        asc.column_mut(j).unscale_mut(*s);
    }
    let dec = svd(asc, true)?;
    let smax = dec.singular_values.iter().copied().fold(0.0, f64::max);
    let mut x = dec
        .solve(b, smax * 1e-12)
        .map_err(|e| FitError::Numerical(format!("least squares failed: {e}")))?;
    for (i, s) in scale.iter().enumerate() {
        x.row_mut(i).unscale_mut(*s);
    }
    Ok(x)
}

fn col_rms(m: &DMatrix<f64>, name: &str) -> Res<Vec<f64>> {
    let n = m.nrows().max(1) as f64;
    m.column_iter()
        .enumerate()
        .map(|(j, c)| {
            let r = (c.norm_squared() / n).sqrt();
            if r > 0.0 {
                Ok(r)
            } else {
                Err(FitError::Dimension(format!(
                    "{name} column {j} is identically zero (no information)"
                )))
            }
        })
        .collect()
}

fn scale_cols(m: &DMatrix<f64>, s: &[f64]) -> DMatrix<f64> {
    let mut out = m.clone();
    for (j, sj) in s.iter().enumerate() {
        out.column_mut(j).unscale_mut(*sj);
    }
    out
}

fn resolvent_response(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    z: Complex<f64>,
) -> DMatrix<Complex<f64>> {
    let n = a.nrows();
    let cplx = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
    let mut zi_a = -cplx(a);
    for i in 0..n {
        zi_a[(i, i)] += z;
    }
    let bc = cplx(b);
    match zi_a.lu().solve(&bc) {
        Some(x) => cplx(c) * x + cplx(d),
        None => DMatrix::from_element(
            c.nrows(),
            b.ncols(),
            Complex::new(f64::INFINITY, f64::INFINITY),
        ),
    }
}

// ---------------------------------------------------------------------------
// data checks
// ---------------------------------------------------------------------------

/// Minimum record length for PO-MOESP with `horizon` block rows: the Hankel
/// stack must have at least as many columns as rows.
fn min_samples(horizon: usize, m: usize, p: usize) -> usize {
    2 * horizon * (m + p) + 2 * horizon - 1
}

fn check_io(u: &DMatrix<f64>, un: &str, y: &DMatrix<f64>, yn: &str, horizon: usize) -> Res<()> {
    if u.nrows() != y.nrows() {
        return Err(FitError::Dimension(format!(
            "{un} has {} samples (rows) but {yn} has {}",
            u.nrows(),
            y.nrows()
        )));
    }
    if u.ncols() == 0 || y.ncols() == 0 {
        return Err(FitError::Dimension(format!(
            "{un} ({} columns) and {yn} ({} columns) must both have at least one column",
            u.ncols(),
            y.ncols()
        )));
    }
    check_finite(un, u)?;
    check_finite(yn, y)?;
    if horizon < 2 {
        return Err(FitError::Order(format!(
            "horizon {horizon} is too small: at least 2 block rows are needed"
        )));
    }
    let need = min_samples(horizon, u.ncols(), y.ncols());
    if u.nrows() < need {
        return Err(FitError::TooFewSamples(format!(
            "too few samples for the horizon: {} samples, but horizon {horizon} with {} inputs \
             and {} outputs needs at least {need}",
            u.nrows(),
            u.ncols(),
            y.ncols()
        )));
    }
    Ok(())
}

fn check_order(order: usize, horizon: usize, p: usize) -> Res<()> {
    if order == 0 {
        return Err(FitError::Order("model order must be at least 1".into()));
    }
    let max = (horizon - 1) * p;
    if order > max {
        return Err(FitError::Order(format!(
            "order {order} larger than the horizon allows: horizon {horizon} with {p} outputs \
             supports at most order {max} = (horizon - 1) * outputs"
        )));
    }
    Ok(())
}

fn check_dt(dt: f64) -> Res<()> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(FitError::Dimension(format!(
            "sample time dt = {dt} must be positive and finite"
        )))
    }
}

fn check_val(u: &DMatrix<f64>, y: &DMatrix<f64>, m: usize, p: usize) -> Res<()> {
    if u.ncols() != m || y.ncols() != p || u.nrows() != y.nrows() || u.nrows() == 0 {
        return Err(FitError::Dimension(format!(
            "validation data are {} x {} (u) and {} x {} (y); expected N x {m} and N x {p} \
             with N > 0",
            u.nrows(),
            u.ncols(),
            y.nrows(),
            y.ncols()
        )));
    }
    check_finite("u_val", u)?;
    check_finite("y_val", y)
}

// ---------------------------------------------------------------------------
// PO-MOESP
// ---------------------------------------------------------------------------

/// Lower-triangular factor `L` of the LQ decomposition of the block-Hankel
/// stack `[U_f; U_p; Y_p; Y_f]`, computed as a chunked QR of the transpose.
fn lq_factor(u: &DMatrix<f64>, y: &DMatrix<f64>, s: usize) -> DMatrix<f64> {
    let (n, m, p) = (u.nrows(), u.ncols(), y.ncols());
    let rows = 2 * s * (m + p);
    let j = n + 1 - 2 * s;
    let chunk = rows.max(1024);
    let mut r: DMatrix<f64> = DMatrix::zeros(0, rows);
    let mut k0 = 0;
    while k0 < j {
        let kc = chunk.min(j - k0);
        let r0 = r.nrows();
        let mut blk = DMatrix::zeros(r0 + kc, rows);
        blk.view_mut((0, 0), (r0, rows)).copy_from(&r);
        for t in 0..kc {
            let k = k0 + t;
            let row = r0 + t;
            let mut col = 0;
            for (src, off, w) in [(u, s, m), (u, 0, m), (y, 0, p), (y, s, p)] {
                for i in 0..s {
                    for q in 0..w {
                        blk[(row, col)] = src[(k + off + i, q)];
                        col += 1;
                    }
                }
            }
        }
        r = blk.qr().r();
        k0 += kc;
    }
    r.transpose()
}

/// Result of the LQ + SVD step (in scaled units).
struct Subspace {
    /// Left singular vectors of L32 (sp x k), sorted by singular value.
    u1: DMatrix<f64>,
    /// Singular values of L32, descending.
    sv: Vec<f64>,
    s: usize,
    p: usize,
}

fn subspace(u: &DMatrix<f64>, y: &DMatrix<f64>, s: usize) -> Res<Subspace> {
    let (m, p) = (u.ncols(), y.ncols());
    let l = lq_factor(u, y, s);
    let r1 = s * m;
    let r2 = s * (m + p);
    let l32 = l.view((r1 + r2, r1), (s * p, r2)).into_owned();
    let dec = svd(l32, true)?;
    let u1 = dec
        .u
        .ok_or_else(|| FitError::Numerical("SVD returned no singular vectors".into()))?;
    Ok(Subspace {
        u1,
        sv: dec.singular_values.iter().copied().collect(),
        s,
        p,
    })
}

fn ac_from(sub: &Subspace, n: usize) -> Res<(DMatrix<f64>, DMatrix<f64>)> {
    let (s, p) = (sub.s, sub.p);
    let sp = s * p;
    if n > sub.sv.len() || sub.sv[n - 1] <= 0.0 {
        return Err(FitError::Order(format!(
            "order {n} exceeds the rank of the data (only {} non-zero singular values)",
            sub.sv.iter().filter(|v| **v > 0.0).count()
        )));
    }
    let gam = DMatrix::from_fn(sp, n, |i, j| sub.u1[(i, j)] * sub.sv[j].sqrt());
    let c = gam.rows(0, p).into_owned();
    let g1 = gam.rows(0, sp - p).into_owned();
    let g2 = gam.rows(p, sp - p).into_owned();
    let a = lstsq(&g1, &g2)?;
    Ok((a, c))
}

/// Segment length for the B/D least squares: for an unstable `A` the record
/// is cut into segments with their own initial state, so that the free
/// response grows by at most 1e4 within a segment.
fn segment_len(a: &DMatrix<f64>, n_samples: usize) -> Res<usize> {
    let rho = spectral_radius(a)?;
    if rho <= 1.0 + 1e-9 {
        return Ok(n_samples);
    }
    let l = (1e4f64.ln() / rho.ln()).ceil();
    let l = if l.is_finite() { l as usize } else { n_samples };
    Ok(l.max(10 * a.nrows().max(1)).min(n_samples))
}

/// Least squares for `B`, `D` (rows with `d_free[i] == false` forced to zero)
/// and the initial state, given `A` and `C`.
fn fit_bd(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    d_free: &[bool],
) -> Res<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)> {
    let (n_s, m, p, n) = (u.nrows(), u.ncols(), y.ncols(), a.nrows());
    let seg = segment_len(a, n_s)?;
    let nseg = n_s.div_ceil(seg);
    let n_dfree = d_free.iter().filter(|f| **f).count();
    let nth = nseg * n + n * m + n_dfree * m;
    let mut phi = DMatrix::zeros(n_s * p, nth);
    let mut rhs = DMatrix::zeros(n_s * p, 1);
    let mut o = c.clone();
    let mut z: Vec<DMatrix<f64>> = vec![DMatrix::zeros(n, n); m];
    for k in 0..n_s {
        let sg = k / seg;
        if k % seg == 0 {
            o = c.clone();
            z.iter_mut().for_each(|zc| zc.fill(0.0));
        }
        let cz: Vec<DMatrix<f64>> = z.iter().map(|zc| c * zc).collect();
        for i in 0..p {
            let row = k * p + i;
            rhs[(row, 0)] = y[(k, i)];
            for j in 0..n {
                phi[(row, sg * n + j)] = o[(i, j)];
            }
            for (q, czq) in cz.iter().enumerate() {
                for r in 0..n {
                    phi[(row, nseg * n + q * n + r)] = czq[(i, r)];
                }
            }
            let mut col = nseg * n + n * m;
            for (ii, free) in d_free.iter().enumerate() {
                if *free {
                    for q in 0..m {
                        if ii == i {
                            phi[(row, col)] = u[(k, q)];
                        }
                        col += 1;
                    }
                }
            }
        }
        o = &o * a;
        for (q, zq) in z.iter_mut().enumerate() {
            let mut next = a * &*zq;
            for r in 0..n {
                next[(r, r)] += u[(k, q)];
            }
            *zq = next;
        }
    }
    let th = lstsq(&phi, &rhs)?;
    let x0 = DVector::from_fn(n, |j, _| th[(j, 0)]);
    let b = DMatrix::from_fn(n, m, |r, q| th[(nseg * n + q * n + r, 0)]);
    let mut d = DMatrix::zeros(p, m);
    let mut col = nseg * n + n * m;
    for (ii, free) in d_free.iter().enumerate() {
        if *free {
            for q in 0..m {
                d[(ii, q)] = th[(col, 0)];
                col += 1;
            }
        }
    }
    Ok((b, d, x0))
}

/// Scaled data and the scales (RMS per column).
struct Scaled {
    u: DMatrix<f64>,
    y: DMatrix<f64>,
    su: Vec<f64>,
    sy: Vec<f64>,
}

fn scaled(u: &DMatrix<f64>, un: &str, y: &DMatrix<f64>, yn: &str) -> Res<Scaled> {
    let su = col_rms(u, un)?;
    let sy = col_rms(y, yn)?;
    Ok(Scaled {
        u: scale_cols(u, &su),
        y: scale_cols(y, &sy),
        su,
        sy,
    })
}

/// Model of order `n` from a subspace (scaled data), returned in original units.
fn model_from(sub: &Subspace, data: &Scaled, n: usize, d_free: &[bool], dt: f64) -> Res<Discrete> {
    let (a, c) = ac_from(sub, n)?;
    let (mut b, mut d, _) = fit_bd(&a, &c, &data.u, &data.y, d_free)?;
    let mut c = c;
    for (q, s) in data.su.iter().enumerate() {
        b.column_mut(q).unscale_mut(*s);
        d.column_mut(q).unscale_mut(*s);
    }
    for (i, s) in data.sy.iter().enumerate() {
        c.row_mut(i).scale_mut(*s);
        d.row_mut(i).scale_mut(*s);
    }
    Ok(Discrete { a, b, c, d, dt })
}

/// `names` are the names of `u` and `y` used in error messages.
fn moesp_core(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    names: (&str, &str),
    order: usize,
    horizon: usize,
    dt: f64,
    d_free: &[bool],
) -> Res<Discrete> {
    let (un, yn) = names;
    check_io(u, un, y, yn, horizon)?;
    check_order(order, horizon, y.ncols())?;
    check_dt(dt)?;
    let data = scaled(u, un, y, yn)?;
    let sub = subspace(&data.u, &data.y, horizon)?;
    model_from(&sub, &data, order, d_free, dt)
}

/// PO-MOESP identification of a discrete model of order `order` from input
/// `u` (N x m) and output `y` (N x p) with `horizon` block rows (past and
/// future) and sample time `dt`.
///
/// With `strictly_proper` the feedthrough is forced to `D = 0` (the command
/// computed at tick `k` acts after tick `k`, so `y[k]` does not depend on
/// `u[k]`). Requirements: `N >= 2 horizon (m + p) + 2 horizon - 1` and
/// `1 <= order <= (horizon - 1) p`.
pub fn moesp(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    order: usize,
    horizon: usize,
    dt: f64,
    strictly_proper: bool,
) -> Result<Discrete, FitError> {
    let d_free = vec![!strictly_proper; y.ncols()];
    moesp_core(u, y, ("u", "y"), order, horizon, dt, &d_free)
}

/// Singular values (descending) of the PO-MOESP matrix `L32` for the given
/// horizon; a gap after the `n`-th value suggests order `n`. Computed on data
/// scaled to unit RMS per channel.
pub fn singular_values(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    horizon: usize,
) -> Result<Vec<f64>, FitError> {
    check_io(u, "u", y, "y", horizon)?;
    let data = scaled(u, "u", y, "y")?;
    Ok(subspace(&data.u, &data.y, horizon)?.sv)
}

// ---------------------------------------------------------------------------
// validation
// ---------------------------------------------------------------------------

/// Normalised-RMS fit per output column, in percent:
/// `100 (1 - ||y - yhat|| / ||y - mean(y)||)` (as MATLAB's `compare`).
/// 100 is a perfect fit; values can be negative. A constant column gives 100
/// if matched exactly and `-inf` otherwise; non-finite predictions give
/// `-inf`.
///
/// # Panics
///
/// Panics if `y` and `yhat` differ in shape.
pub fn fit_percent(y: &DMatrix<f64>, yhat: &DMatrix<f64>) -> Vec<f64> {
    assert_eq!(y.shape(), yhat.shape(), "fit_percent: shape mismatch");
    let n = y.nrows().max(1) as f64;
    (0..y.ncols())
        .map(|j| {
            let yc = y.column(j);
            let mean = yc.sum() / n;
            let num = (yc - yhat.column(j)).norm();
            let den = yc.map(|v| v - mean).norm();
            let f = if den > 0.0 {
                100.0 * (1.0 - num / den)
            } else if num == 0.0 {
                100.0
            } else {
                f64::NEG_INFINITY
            };
            if f.is_nan() { f64::NEG_INFINITY } else { f }
        })
        .collect()
}

/// Least-squares estimate of the initial state of `model` on the record
/// (`u`, `y`): minimises `||y - simulate(u, x0)||`.
pub fn estimate_x0(
    model: &Discrete,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
) -> Result<DVector<f64>, FitError> {
    let (n_s, p, n) = (u.nrows(), model.c.nrows(), model.order());
    if y.nrows() != n_s || y.ncols() != p || u.ncols() != model.b.ncols() {
        return Err(FitError::Dimension(format!(
            "estimate_x0: u is {} x {}, y is {} x {}, model has {} inputs and {p} outputs",
            u.nrows(),
            u.ncols(),
            y.nrows(),
            y.ncols(),
            model.b.ncols()
        )));
    }
    let forced = model.simulate(u, &DVector::zeros(n));
    let mut obs = DMatrix::zeros(n_s * p, n);
    let mut rhs = DMatrix::zeros(n_s * p, 1);
    let mut o = model.c.clone();
    for k in 0..n_s {
        for i in 0..p {
            rhs[(k * p + i, 0)] = y[(k, i)] - forced[(k, i)];
            for j in 0..n {
                obs[(k * p + i, j)] = o[(i, j)];
            }
        }
        o = &o * &model.a;
    }
    let x = lstsq(&obs, &rhs)?;
    Ok(x.column(0).into_owned())
}

/// Open-loop validation: initial state by least squares on the validation
/// record, then open simulation; fit per output (`-inf` if it fails).
fn validate_open(model: &Discrete, u: &DMatrix<f64>, y: &DMatrix<f64>) -> Vec<f64> {
    match estimate_x0(model, u, y) {
        Ok(x0) => fit_percent(y, &model.simulate(u, &x0)),
        Err(_) => vec![f64::NEG_INFINITY; y.ncols()],
    }
}

/// k-step-ahead prediction fit: the record is cut into consecutive windows of
/// `past + ahead` samples; in each window the state at its start is
/// estimated by least squares from the first `past` samples only, the model
/// is simulated with the recorded input, and only the following `ahead`
/// predicted samples are scored (all windows pooled, per output, with
/// [`fit_percent`]). Works for unstable models, whose open simulation
/// diverges.
pub fn kstep_fit(
    model: &Discrete,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    past: usize,
    ahead: usize,
) -> Result<Vec<f64>, FitError> {
    let (n_s, p) = (u.nrows(), model.c.nrows());
    let win = past + ahead;
    if past == 0 || ahead == 0 || n_s < win {
        return Err(FitError::TooFewSamples(format!(
            "k-step validation needs past > 0, ahead > 0 and at least past + ahead = {win} \
             samples; got past = {past}, ahead = {ahead}, {n_s} samples"
        )));
    }
    let nw = n_s / win;
    let mut yt = DMatrix::zeros(nw * ahead, p);
    let mut yp = DMatrix::zeros(nw * ahead, p);
    for w in 0..nw {
        let t = w * win;
        let uw = u.rows(t, win).into_owned();
        let yw = y.rows(t, win).into_owned();
        let x0 = estimate_x0(
            model,
            &uw.rows(0, past).into_owned(),
            &yw.rows(0, past).into_owned(),
        )?;
        let sim = model.simulate(&uw, &x0);
        yt.rows_mut(w * ahead, ahead)
            .copy_from(&yw.rows(past, ahead));
        yp.rows_mut(w * ahead, ahead)
            .copy_from(&sim.rows(past, ahead));
    }
    Ok(fit_percent(&yt, &yp))
}

fn score(order: usize, fit: Vec<f64>) -> OrderScore {
    let mean = if fit.is_empty() {
        f64::NEG_INFINITY
    } else {
        fit.iter().sum::<f64>() / fit.len() as f64
    };
    OrderScore {
        order,
        fit_percent: fit,
        mean_fit: if mean.is_nan() {
            f64::NEG_INFINITY
        } else {
            mean
        },
    }
}

/// Index of the smallest order within `ORDER_TOLERANCE_PP` of the best.
fn choose(scores: &[OrderScore]) -> Res<usize> {
    let best = scores
        .iter()
        .map(|s| s.mean_fit)
        .fold(f64::NEG_INFINITY, f64::max);
    if !best.is_finite() {
        return Err(FitError::Numerical(
            "no candidate order produced a finite validation fit".into(),
        ));
    }
    scores
        .iter()
        .enumerate()
        .filter(|(_, s)| s.mean_fit >= best - ORDER_TOLERANCE_PP)
        .min_by_key(|(_, s)| s.order)
        .map(|(i, _)| i)
        .ok_or_else(|| FitError::Numerical("order selection failed".into()))
}

/// Order selection for [`moesp`]: identify every order in `orders` on
/// (`u_fit`, `y_fit`) (one LQ/SVD shared by all orders), validate each on
/// (`u_val`, `y_val`) by estimating the unknown initial state by least
/// squares and simulating open loop, and score with [`fit_percent`].
///
/// Rule (against overfitting): the chosen order is the **smallest** one
/// whose mean validation fit is within [`ORDER_TOLERANCE_PP`] = 0.5
/// percentage points of the best mean fit. Returns the chosen model and the
/// scores of all candidates (in increasing order). Intended for stable
/// plants (an open simulation of an unstable model diverges; such candidates
/// score `-inf`).
#[allow(clippy::too_many_arguments)]
pub fn select_order(
    u_fit: &DMatrix<f64>,
    y_fit: &DMatrix<f64>,
    u_val: &DMatrix<f64>,
    y_val: &DMatrix<f64>,
    orders: RangeInclusive<usize>,
    horizon: usize,
    dt: f64,
    strictly_proper: bool,
) -> Result<(Discrete, Vec<OrderScore>), FitError> {
    check_io(u_fit, "u_fit", y_fit, "y_fit", horizon)?;
    check_dt(dt)?;
    let (m, p) = (u_fit.ncols(), y_fit.ncols());
    check_val(u_val, y_val, m, p)?;
    if orders.is_empty() {
        return Err(FitError::Order(format!("empty order range {orders:?}")));
    }
    check_order(*orders.start(), horizon, p)?;
    check_order(*orders.end(), horizon, p)?;
    let data = scaled(u_fit, "u_fit", y_fit, "y_fit")?;
    let sub = subspace(&data.u, &data.y, horizon)?;
    let d_free = vec![!strictly_proper; p];
    let mut models = Vec::new();
    let mut scores = Vec::new();
    for n in orders {
        let model = model_from(&sub, &data, n, &d_free, dt)?;
        scores.push(score(n, validate_open(&model, u_val, y_val)));
        models.push(model);
    }
    let i = choose(&scores)?;
    Ok((models.swap_remove(i), scores))
}

// ---------------------------------------------------------------------------
// closed loop: joint input-output method
// ---------------------------------------------------------------------------

/// Full-order plant realisation from the joint model r -> [y; u].
fn closed_loop_full(
    r: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    order_joint: usize,
    horizon: usize,
    dt: f64,
) -> Res<Discrete> {
    if r.nrows() != u.nrows() || r.nrows() != y.nrows() {
        return Err(FitError::Dimension(format!(
            "r, u, y have {}, {}, {} samples; they must be equal",
            r.nrows(),
            u.nrows(),
            y.nrows()
        )));
    }
    if r.ncols() != u.ncols() {
        return Err(FitError::Dimension(format!(
            "r has {} columns but u has {}: the excitation must be added at every plant input",
            r.ncols(),
            u.ncols()
        )));
    }
    check_finite("r", r)?;
    check_finite("u", u)?;
    check_finite("y", y)?;
    let (m, p) = (u.ncols(), y.ncols());
    let mut z = DMatrix::zeros(y.nrows(), p + m);
    z.columns_mut(0, p).copy_from(y);
    z.columns_mut(p, m).copy_from(u);
    let mut d_free = vec![false; p];
    d_free.extend(std::iter::repeat_n(true, m));
    let joint = moesp_core(r, &z, ("r", "[y u]"), order_joint, horizon, dt, &d_free)?;
    let cy = joint.c.rows(0, p).into_owned();
    let cu = joint.c.rows(p, m).into_owned();
    let dy = joint.d.rows(0, p).into_owned();
    let du = joint.d.rows(p, m).into_owned();
    let sv = svd(du.clone(), false)?.singular_values;
    let (smax, smin) = (sv.max(), sv.min());
    if smin <= 1e-8 * smax.max(f64::MIN_POSITIVE) {
        return Err(FitError::Numerical(format!(
            "identified feedthrough r -> u (Du) is singular (singular values {smax:.3e} .. \
             {smin:.3e}): the excitation r does not reach u directly"
        )));
    }
    let du_inv = inverse(&du, "Du")?;
    let bdu = &joint.b * &du_inv;
    Ok(Discrete {
        a: &joint.a - &bdu * &cu,
        c: &cy - &dy * &du_inv * &cu,
        d: &dy * &du_inv,
        b: bdu,
        dt,
    })
}

/// Closed-loop identification by the joint input-output method.
///
/// `r` (N x m) is the excitation added at the plant input by the controller
/// (`u = r + feedback(y)`), uncorrelated with the noise; `u` (N x m) is the
/// recorded plant input and `y` (N x p) the recorded output. The open-loop
/// map `r -> [y; u]` is identified with PO-MOESP of order `order_joint`
/// (plant + controller order, plus noise-model states if the noise is
/// coloured and strong) with the `D` rows of `y` forced to zero and those of
/// `u` free (`Du`, expected near identity). With `x+ = A x + B r`,
/// `y = Cy x`, `u = Cu x + Du r`, substituting `r = Du^-1 (u - Cu x)` gives
/// the plant `A - B Du^-1 Cu`, `B Du^-1`, `Cy - Dy Du^-1 Cu`, `Dy Du^-1`
/// (= 0). This realisation still carries the controller's modes
/// (unobservable from `y`); it is reduced to `plant_order` by
/// [`reduce_order`]: stable/unstable separation, all unstable modes kept,
/// balanced truncation of the stable part.
pub fn closed_loop(
    r: &DMatrix<f64>,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    order_joint: usize,
    plant_order: usize,
    horizon: usize,
    dt: f64,
) -> Result<Discrete, FitError> {
    let full = closed_loop_full(r, u, y, order_joint, horizon, dt)?;
    reduce_order(&full, plant_order)
}

/// [`closed_loop`] with the plant order chosen by validation fit, with the
/// same rule as [`select_order`] (smallest order within 0.5 percentage
/// points of the best mean fit).
///
/// Validation uses the recorded `u_val` and `y_val` (no `r` needed) and a
/// **k-step-ahead prediction** ([`kstep_fit`]) rather than an open
/// simulation, because an open simulation of an unstable plant diverges:
/// the state is estimated by least squares from `2 horizon` samples and the
/// next `horizon` samples are predicted open loop from it (with the recorded
/// input); all windows of the validation record are pooled. The prediction
/// length is kept short because the error of the estimated initial state
/// grows with the unstable modes.
#[allow(clippy::too_many_arguments)]
pub fn closed_loop_select(
    r_fit: &DMatrix<f64>,
    u_fit: &DMatrix<f64>,
    y_fit: &DMatrix<f64>,
    u_val: &DMatrix<f64>,
    y_val: &DMatrix<f64>,
    order_joint: usize,
    plant_orders: RangeInclusive<usize>,
    horizon: usize,
    dt: f64,
) -> Result<(Discrete, Vec<OrderScore>), FitError> {
    check_val(u_val, y_val, u_fit.ncols(), y_fit.ncols())?;
    if plant_orders.is_empty() {
        return Err(FitError::Order(format!(
            "empty plant order range {plant_orders:?}"
        )));
    }
    let full = closed_loop_full(r_fit, u_fit, y_fit, order_joint, horizon, dt)?;
    let (past, ahead) = (2 * horizon, horizon);
    if u_val.nrows() < past + ahead {
        return Err(FitError::TooFewSamples(format!(
            "too few validation samples: {} < 3 * horizon = {}",
            u_val.nrows(),
            past + ahead
        )));
    }
    let mut models = Vec::new();
    let mut scores = Vec::new();
    for n in plant_orders {
        let model = match reduce_order(&full, n) {
            Ok(m) => m,
            // e.g. fewer states than unstable modes: not a candidate
            Err(FitError::Order(_)) => {
                scores.push(score(n, vec![f64::NEG_INFINITY; y_val.ncols()]));
                models.push(None);
                continue;
            }
            Err(e) => return Err(e),
        };
        let fit = kstep_fit(&model, u_val, y_val, past, ahead)
            .unwrap_or_else(|_| vec![f64::NEG_INFINITY; y_val.ncols()]);
        scores.push(score(n, fit));
        models.push(Some(model));
    }
    let i = choose(&scores)?;
    models
        .swap_remove(i)
        .map(|m| (m, scores))
        .ok_or_else(|| FitError::Numerical("order selection failed".into()))
}

// ---------------------------------------------------------------------------
// model reduction
// ---------------------------------------------------------------------------

/// Split `A` into stable (`|z| < 1`) and unstable (`|z| > 1`) invariant
/// subspaces. Returns `(T, T^-1, n_stable)` with `T = [V_s V_u]`.
fn stable_unstable_split(a: &DMatrix<f64>) -> Res<(DMatrix<f64>, DMatrix<f64>, usize)> {
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let am = a - &eye;
    let inv = inverse(
        &am,
        "A - I (A has an eigenvalue at z = 1, on the unit circle)",
    )?;
    // Cayley transform: |z| < 1  <->  Re < 0.
    let mut x = inv * (a + &eye);
    let mut converged = false;
    let mut diff_prev = f64::INFINITY;
    for _ in 0..100 {
        let xinv = inverse(
            &x,
            "Cayley transform iterate (eigenvalue on the unit circle)",
        )?;
        let det = x.determinant().abs();
        let g = if diff_prev > 1e-2 && det.is_finite() && det > 0.0 {
            det.powf(-1.0 / n as f64)
        } else {
            1.0
        };
        let xn = (&x * g + xinv / g) * 0.5;
        let diff = (&xn - &x).norm();
        x = xn;
        if diff <= 1e-12 * x.norm() {
            converged = true;
            break;
        }
        diff_prev = diff;
    }
    if !converged {
        return Err(FitError::Numerical(
            "stable/unstable separation failed: the sign iteration did not converge (an \
             eigenvalue lies on or very near the unit circle)"
                .into(),
        ));
    }
    let pu = (&eye + &x) * 0.5;
    let ps = (&eye - &x) * 0.5;
    let nu = (pu.trace().round().max(0.0) as usize).min(n);
    let ns = n - nu;
    let basis = |p: DMatrix<f64>, k: usize| -> Res<DMatrix<f64>> {
        let dec = svd(p, true)?;
        let uu = dec
            .u
            .ok_or_else(|| FitError::Numerical("SVD returned no vectors".into()))?;
        Ok(uu.columns(0, k).into_owned())
    };
    let mut t = DMatrix::zeros(n, n);
    if ns > 0 {
        t.columns_mut(0, ns).copy_from(&basis(ps, ns)?);
    }
    if nu > 0 {
        t.columns_mut(ns, nu).copy_from(&basis(pu, nu)?);
    }
    let tinv = inverse(&t, "stable/unstable basis")?;
    Ok((t, tinv, ns))
}

/// Solve the discrete Lyapunov equation `X = A X A^T + Q` (A stable) by the
/// Smith doubling iteration.
fn dlyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Res<DMatrix<f64>> {
    let mut x = q.clone();
    let mut ak = a.clone();
    for _ in 0..64 {
        let inc = &ak * &x * ak.transpose();
        x += &inc;
        ak = &ak * &ak;
        if !all_finite(&x) || ak.norm() > 1e100 {
            return Err(FitError::Numerical(
                "Lyapunov (Smith) iteration diverged: the stable part is not stable".into(),
            ));
        }
        if inc.norm() <= 1e-15 * x.norm() {
            return Ok((&x + x.transpose()) * 0.5);
        }
    }
    Err(FitError::Numerical(
        "Lyapunov (Smith) iteration did not converge in 64 doublings (pole too close to the \
         unit circle)"
            .into(),
    ))
}

/// Factor `L` with `P = L L^T` of a symmetric positive semidefinite matrix.
fn psd_factor(p: &DMatrix<f64>) -> Res<DMatrix<f64>> {
    let n = p.nrows();
    let e = SymmetricEigen::try_new(p.clone(), f64::EPSILON, 1000 + 100 * n)
        .ok_or_else(|| FitError::Numerical("symmetric eigendecomposition failed".into()))?;
    let mut l = e.eigenvectors;
    for j in 0..n {
        l.column_mut(j).scale_mut(e.eigenvalues[j].max(0.0).sqrt());
    }
    Ok(l)
}

/// Square-root balanced truncation of a stable `(A, B, C)` to order `r`.
fn balanced_truncation(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    r: usize,
) -> Res<(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> {
    let p = dlyap(a, &(b * b.transpose()))?;
    let q = dlyap(&a.transpose(), &(c.transpose() * c))?;
    let lc = psd_factor(&p)?;
    let lo = psd_factor(&q)?;
    let dec = svd(lo.transpose() * &lc, true)?;
    let (uu, vt) = match (dec.u, dec.v_t) {
        (Some(u), Some(v)) => (u, v),
        _ => return Err(FitError::Numerical("SVD returned no vectors".into())),
    };
    let hsv = dec.singular_values;
    if hsv[r - 1] <= 1e-14 * hsv[0] || hsv[r - 1] <= 0.0 {
        return Err(FitError::Order(format!(
            "reduced order exceeds the minimal order of the stable part (Hankel singular \
             value {} is {:.3e})",
            r,
            hsv[r - 1]
        )));
    }
    let w = DMatrix::from_diagonal(&DVector::from_fn(r, |i, _| 1.0 / hsv[i].sqrt()));
    let tl = &w * uu.columns(0, r).transpose() * lo.transpose();
    let tr = &lc * vt.rows(0, r).transpose() * &w;
    Ok((&tl * a * &tr, &tl * b, c * &tr))
}

/// Reduce a (possibly unstable) model to `order` states.
///
/// Balanced truncation of unstable modes is impossible, so the model is
/// first block-diagonalised into its stable (`|z| < 1`) and unstable
/// (`|z| > 1`) parts (spectral projectors from the matrix sign function of
/// the Cayley transform `(A - I)^-1 (A + I)`, Newton iteration with
/// determinant scaling; bases from the SVD of the projectors). All unstable
/// modes are kept; the stable part is reduced to `order - n_unstable` states
/// by square-root balanced truncation (Gramians from the Smith doubling
/// iteration). The result is `blockdiag(A_unstable, A_stable_reduced)`; `D` is
/// unchanged. Fails if `order` is smaller than the number of unstable modes or
/// larger than the model, or if an eigenvalue lies on the unit circle.
pub fn reduce_order(model: &Discrete, order: usize) -> Result<Discrete, FitError> {
    let n = model.order();
    if order == 0 || order > n {
        return Err(FitError::Order(format!(
            "reduced order {order} must be between 1 and the model order {n}"
        )));
    }
    if order == n {
        return Ok(model.clone());
    }
    let (t, tinv, ns) = stable_unstable_split(&model.a)?;
    let nu = n - ns;
    if order < nu {
        return Err(FitError::Order(format!(
            "plant order {order} is smaller than the number of unstable modes ({nu}) of the \
             identified model; unstable modes cannot be truncated"
        )));
    }
    let at = &tinv * &model.a * &t;
    let bt = &tinv * &model.b;
    let ct = &model.c * &t;
    let keep = order - nu;
    let (m, p) = (model.b.ncols(), model.c.nrows());
    let a_s = at.view((0, 0), (ns, ns)).into_owned();
    let b_s = bt.rows(0, ns).into_owned();
    let c_s = ct.columns(0, ns).into_owned();
    let (ar, br, cr) = if keep == ns {
        (a_s, b_s, c_s)
    } else if keep == 0 {
        (
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, m),
            DMatrix::zeros(p, 0),
        )
    } else {
        balanced_truncation(&a_s, &b_s, &c_s, keep)?
    };
    let mut a = DMatrix::zeros(order, order);
    let mut b = DMatrix::zeros(order, m);
    let mut c = DMatrix::zeros(p, order);
    a.view_mut((0, 0), (nu, nu))
        .copy_from(&at.view((ns, ns), (nu, nu)));
    a.view_mut((nu, nu), (keep, keep)).copy_from(&ar);
    b.rows_mut(0, nu).copy_from(&bt.rows(ns, nu));
    b.rows_mut(nu, keep).copy_from(&br);
    c.columns_mut(0, nu).copy_from(&ct.columns(ns, nu));
    c.columns_mut(nu, keep).copy_from(&cr);
    Ok(Discrete {
        a,
        b,
        c,
        d: model.d.clone(),
        dt: model.dt,
    })
}

// ---------------------------------------------------------------------------
// continuous time
// ---------------------------------------------------------------------------

fn check_ab(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Res<()> {
    if a.nrows() != a.ncols() || b.nrows() != a.nrows() {
        return Err(FitError::Dimension(format!(
            "A is {} x {} and B is {} x {}: A must be square with as many rows as B",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        )));
    }
    check_finite("A", a)?;
    check_finite("B", b)?;
    check_dt(dt)
}

/// ZOH block matrix `[[A, B], [0, I or 0]]`.
fn block(a: &DMatrix<f64>, b: &DMatrix<f64>, lower_identity: bool) -> DMatrix<f64> {
    let (n, m) = (a.nrows(), b.ncols());
    let mut mm = DMatrix::zeros(n + m, n + m);
    mm.view_mut((0, 0), (n, n)).copy_from(a);
    mm.view_mut((0, n), (n, m)).copy_from(b);
    if lower_identity {
        for i in n..n + m {
            mm[(i, i)] = 1.0;
        }
    }
    mm
}

/// Square root by the Denman-Beavers iteration.
fn sqrtm_db(x: &DMatrix<f64>) -> Res<DMatrix<f64>> {
    let n = x.nrows();
    let mut y = x.clone();
    let mut z = DMatrix::<f64>::identity(n, n);
    let mut prev = f64::INFINITY;
    for it in 0..100 {
        let yi = inverse(&y, "Denman-Beavers iterate")?;
        let zi = inverse(&z, "Denman-Beavers iterate")?;
        let yn = (&y + zi) * 0.5;
        let zn = (&z + yi) * 0.5;
        let diff = norm1(&(&yn - &y));
        let scale = norm1(&yn);
        y = yn;
        z = zn;
        if diff <= 1e-15 * scale || (it > 5 && diff >= 0.5 * prev && diff <= 1e-10 * scale) {
            return Ok(y);
        }
        prev = diff;
    }
    Err(FitError::Numerical(
        "matrix square root (Denman-Beavers) did not converge".into(),
    ))
}

/// Real matrix logarithm by inverse scaling and squaring: `k` square roots
/// until `||X - I||_1 < 0.25`, then the Gregory series
/// `log X = 2 atanh(Z)`, `Z = (X - I)(X + I)^-1`, times `2^k`.
fn logm(m: &DMatrix<f64>) -> Res<DMatrix<f64>> {
    let n = m.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut x = m.clone();
    let mut k = 0;
    while norm1(&(&x - &eye)) >= 0.25 {
        if k >= 60 {
            return Err(FitError::Numerical(
                "matrix logarithm: repeated square roots did not approach I".into(),
            ));
        }
        x = sqrtm_db(&x)?;
        k += 1;
    }
    let z = (&x + &eye)
        .lu()
        .solve(&(&x - &eye))
        .ok_or_else(|| FitError::Numerical("matrix logarithm: X + I singular".into()))?;
    // X and X + I commute, so (X + I)^-1 (X - I) = (X - I)(X + I)^-1.
    let z2 = &z * &z;
    let mut term = z.clone();
    let mut sum = z;
    let mut ok = false;
    for j in 1..200 {
        term = &term * &z2;
        let t = &term / (2 * j + 1) as f64;
        let tn = norm1(&t);
        sum += &t;
        if tn <= 1e-17 * norm1(&sum) || tn == 0.0 {
            ok = true;
            break;
        }
    }
    if !ok {
        return Err(FitError::Numerical(
            "matrix logarithm series did not converge".into(),
        ));
    }
    Ok(sum * (2.0 * 2f64.powi(k)))
}

/// Zero-order-hold discretisation: `[[Ad, Bd], [0, I]] = exp([[Ac, Bc], [0, 0]] dt)`
/// (nalgebra's matrix exponential). Returns `(Ad, Bd)`.
pub fn c2d(
    ac: &DMatrix<f64>,
    bc: &DMatrix<f64>,
    dt: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), FitError> {
    check_ab(ac, bc, dt)?;
    let n = ac.nrows();
    // nalgebra's exponential, as `shared_msgs::plant::StateSpace::zoh` uses.
    let e = (block(ac, bc, false) * dt).exp();
    if !all_finite(&e) {
        return Err(FitError::Numerical(
            "the matrix exponential of the zero-order hold is not finite".into(),
        ));
    }
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, bc.ncols())).into_owned(),
    ))
}

/// Inverse of the zero-order hold: `logm([[A, B], [0, I]]) / dt = [[Ac, Bc], [0, 0]]`
/// with a real matrix logarithm (inverse scaling and squaring, Denman-Beavers
/// square roots, Gregory series). Returns `(Ac, Bc)`.
///
/// Fails (naming the eigenvalue) when `A` has an eigenvalue on the closed
/// negative real axis (treated as such if its imaginary part is below
/// `1e-10 max(1, |z|)`): no real continuous-time equivalent exists then (a
/// zero eigenvalue also means no logarithm at all). Also fails if an
/// iteration does not converge.
pub fn d2c(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    dt: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), FitError> {
    check_ab(a, b, dt)?;
    for z in eigenvalues(a)? {
        if z.im.abs() <= 1e-10 * z.norm().max(1.0) && z.re <= 0.0 {
            return Err(FitError::Numerical(format!(
                "A has eigenvalue {:.6} on the closed negative real axis: no real \
                 continuous-time equivalent (matrix logarithm) exists",
                z.re
            )));
        }
    }
    let n = a.nrows();
    let l = logm(&block(a, b, true))? / dt;
    Ok((
        l.view((0, 0), (n, n)).into_owned(),
        l.view((0, n), (n, b.ncols())).into_owned(),
    ))
}

/// Continuous-time frequency response `C (jwI - A)^-1 B + D` at `w` rad/s
/// (infinite entries if `jw` is exactly an eigenvalue of `A`).
pub fn freq_response_c(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    w: f64,
) -> DMatrix<Complex<f64>> {
    resolvent_response(a, b, c, d, Complex::new(0.0, w))
}

// ---------------------------------------------------------------------------
// tests
// ---------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// splitmix64 + Box-Muller.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn uniform(&mut self) -> f64 {
            ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
        }
    }

    /// Random binary signal (+-1) per column, switching with probability `ps`.
    fn rbs(rng: &mut Rng, n: usize, m: usize, ps: f64) -> DMatrix<f64> {
        let mut u = DMatrix::zeros(n, m);
        for j in 0..m {
            let mut v = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
            for k in 0..n {
                if rng.uniform() < ps {
                    v = -v;
                }
                u[(k, j)] = v;
            }
        }
        u
    }

    /// 2-DOF mass-spring-damper, modes 2 Hz and 5 Hz, forces in, positions out.
    fn msd(zeta: f64) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let w = [2.0 * PI * 2.0, 2.0 * PI * 5.0];
        let (s, c) = (PI / 6.0).sin_cos();
        let phi = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        let k = &phi
            * DMatrix::from_diagonal(&DVector::from_vec(vec![w[0] * w[0], w[1] * w[1]]))
            * phi.transpose();
        let dm =
            &phi * DMatrix::from_diagonal(&DVector::from_vec(vec![
                2.0 * zeta * w[0],
                2.0 * zeta * w[1],
            ])) * phi.transpose();
        let mut a = DMatrix::zeros(4, 4);
        a.view_mut((0, 2), (2, 2)).fill_with_identity();
        a.view_mut((2, 0), (2, 2)).copy_from(&(-k));
        a.view_mut((2, 2), (2, 2)).copy_from(&(-dm));
        let mut b = DMatrix::zeros(4, 2);
        b.view_mut((2, 0), (2, 2)).fill_with_identity();
        let mut cc = DMatrix::zeros(2, 4);
        cc.view_mut((0, 0), (2, 2)).fill_with_identity();
        (a, b, cc)
    }

    fn rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    /// Worst relative magnitude error of the entries of two frequency responses.
    fn mag_err(g: &DMatrix<Complex<f64>>, g0: &DMatrix<Complex<f64>>) -> f64 {
        g.iter()
            .zip(g0.iter())
            .map(|(a, b)| (a.norm() - b.norm()).abs() / b.norm())
            .fold(0.0, f64::max)
    }

    /// Worst relative complex error of the entries.
    fn cplx_err(g: &DMatrix<Complex<f64>>, g0: &DMatrix<Complex<f64>>) -> f64 {
        g.iter()
            .zip(g0.iter())
            .map(|(a, b)| (a - b).norm() / b.norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn c2d_d2c_round_trip() {
        let (ac, bc, _) = msd(0.05);
        for dt in [1e-3, 0.02] {
            let (ad, bd) = c2d(&ac, &bc, dt).expect("c2d");
            let (ac2, bc2) = d2c(&ad, &bd, dt).expect("d2c");
            let (ea, eb) = (rel_err(&ac2, &ac), rel_err(&bc2, &bc));
            eprintln!("round trip dt={dt}: rel err A {ea:.2e}, B {eb:.2e}");
            assert!(ea < 1e-9 && eb < 1e-9, "round trip error {ea:e} {eb:e}");
        }
        // frequency responses agree (continuous vs discrete at low frequency)
        let (ad, bd) = c2d(&ac, &bc, 1e-3).expect("c2d");
        let cc = DMatrix::from_fn(2, 4, |i, j| if i == j { 1.0 } else { 0.0 });
        let sys = Discrete {
            a: ad,
            b: bd,
            c: cc.clone(),
            d: DMatrix::zeros(2, 2),
            dt: 1e-3,
        };
        let w = 2.0 * PI;
        let gc = freq_response_c(&ac, &bc, &cc, &DMatrix::zeros(2, 2), w);
        let gd = sys.freq_response(w);
        assert!(mag_err(&gd, &gc) < 1e-2);
    }

    #[test]
    fn d2c_refuses_negative_real_eigenvalue() {
        let a = DMatrix::from_row_slice(2, 2, &[0.9, 0.1, 0.0, -0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let e = d2c(&a, &b, 1e-3).expect_err("must refuse");
        eprintln!("d2c error: {e}");
        assert!(e.message().contains("-0.5"), "{e}");
        assert!(e.message().contains("negative real axis"), "{e}");
    }

    /// Simulate `sys` with white output noise at `snr_db` and quantisation to
    /// one count (= the noise standard deviation).
    fn noisy_output(sys: &Discrete, u: &DMatrix<f64>, rng: &mut Rng, snr_db: f64) -> DMatrix<f64> {
        let y0 = sys.simulate(u, &DVector::zeros(sys.order()));
        let mut y = y0.clone();
        for j in 0..y.ncols() {
            let rms = (y0.column(j).norm_squared() / y0.nrows() as f64).sqrt();
            let sd = rms * 10f64.powf(-snr_db / 20.0);
            for k in 0..y.nrows() {
                let v = y0[(k, j)] + sd * rng.gauss();
                y[(k, j)] = (v / sd).round() * sd;
            }
        }
        y
    }

    #[test]
    fn open_loop_mimo() {
        let dt = 1e-3;
        let (ac, bc, cc) = msd(0.03);
        // actuator cross-coupling, so that no entry of G is tiny at 20 Hz
        let bc = bc * DMatrix::from_row_slice(2, 2, &[1.0, 0.4, -0.3, 1.0]);
        let (ad, bd) = c2d(&ac, &bc, dt).expect("c2d");
        let truth = Discrete {
            a: ad,
            b: bd,
            c: cc,
            d: DMatrix::zeros(2, 2),
            dt,
        };
        let mut rng = Rng(0x1234_5678);
        let u_fit = rbs(&mut rng, 10_000, 2, 0.1);
        let y_fit = noisy_output(&truth, &u_fit, &mut rng, 40.0);
        let u_val = rbs(&mut rng, 5_000, 2, 0.1);
        let y_val = noisy_output(&truth, &u_val, &mut rng, 40.0);
        let horizon = 20;
        let sv = singular_values(&u_fit, &y_fit, horizon).expect("sv");
        eprintln!("singular values: {:?}", &sv[..8]);
        let (model, scores) =
            select_order(&u_fit, &y_fit, &u_val, &y_val, 1..=8, horizon, dt, true)
                .expect("select_order");
        for s in &scores {
            eprintln!(
                "order {}: fit {:.2?} mean {:.2}",
                s.order, s.fit_percent, s.mean_fit
            );
        }
        assert_eq!(model.order(), 4);
        let chosen = scores
            .iter()
            .find(|s| s.order == 4)
            .expect("order 4 scored");
        assert!(chosen.fit_percent.iter().all(|f| *f > 95.0), "{chosen:?}");
        assert!(model.d.iter().all(|v| *v == 0.0));
        for f in [1.0, 2.0, 5.0, 10.0, 20.0] {
            let w = 2.0 * PI * f;
            let e = mag_err(&model.freq_response(w), &truth.freq_response(w));
            eprintln!("open loop {f} Hz: worst magnitude error {:.3} %", 100.0 * e);
            assert!(e < 0.05, "{f} Hz: {e}");
        }
    }

    struct ClosedLoopData {
        r: DMatrix<f64>,
        u: DMatrix<f64>,
        y: DMatrix<f64>,
    }

    /// Mass with negative spring (unstable pole at 3 Hz) under discrete PD
    /// control with a first-order derivative filter, coloured output noise.
    fn closed_loop_data(
        plant: &Discrete,
        n: usize,
        rng: &mut Rng,
        r_sd: f64,
        v_sd: f64,
    ) -> ClosedLoopData {
        let dt = plant.dt;
        let a2 = (2.0 * PI * 3.0f64).powi(2);
        let wc = 2.0 * PI * 8.0;
        let kp = wc * wc + a2;
        let kd = 2.0 * 0.7 * wc;
        let alpha = (-dt * 2.0 * PI * 80.0).exp();
        let kdd = kd * (1.0 - alpha) / dt;
        let pole_v: f64 = 0.98;
        let v_gain = v_sd * (1.0 - pole_v * pole_v).sqrt();
        let (mut r, mut u, mut y) = (
            DMatrix::zeros(n, 1),
            DMatrix::zeros(n, 1),
            DMatrix::zeros(n, 1),
        );
        let mut xp = DVector::zeros(2);
        let mut xc = 0.0;
        let mut v = 0.0;
        for k in 0..n {
            let ym = (&plant.c * &xp)[0] + v;
            let rk = r_sd * rng.gauss();
            let uk = rk - ((kp + kdd) * ym + kdd * (alpha - 1.0) * xc);
            r[(k, 0)] = rk;
            u[(k, 0)] = uk;
            y[(k, 0)] = ym;
            xp = &plant.a * &xp + &plant.b * uk;
            xc = alpha * xc + ym;
            v = pole_v * v + v_gain * rng.gauss();
        }
        ClosedLoopData { r, u, y }
    }

    fn unstable_plant(dt: f64) -> Discrete {
        let a2 = (2.0 * PI * 3.0f64).powi(2);
        let ac = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, a2, 0.0]);
        let bc = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let (a, b) = c2d(&ac, &bc, dt).expect("c2d");
        Discrete {
            a,
            b,
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            d: DMatrix::zeros(1, 1),
            dt,
        }
    }

    fn unstable_pole(m: &Discrete) -> f64 {
        m.poles()
            .expect("poles")
            .iter()
            .map(|z| z.norm().ln() / m.dt)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn worst_frf(m: &Discrete, truth: &Discrete, freqs: &[f64]) -> f64 {
        freqs
            .iter()
            .map(|f| {
                cplx_err(
                    &m.freq_response(2.0 * PI * f),
                    &truth.freq_response(2.0 * PI * f),
                )
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn closed_loop_unstable_plant() {
        let dt = 1e-3;
        let truth = unstable_plant(dt);
        let mut rng = Rng(42);
        let fit = closed_loop_data(&truth, 20_000, &mut rng, 20.0, 2e-4);
        let val = closed_loop_data(&truth, 5_000, &mut rng, 20.0, 2e-4);
        let rms = |m: &DMatrix<f64>| (m.norm_squared() / m.nrows() as f64).sqrt();
        eprintln!(
            "rms r {:.3e} u {:.3e} y {:.3e}",
            rms(&fit.r),
            rms(&fit.u),
            rms(&fit.y)
        );
        let horizon = 30;
        let freqs = [1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0];
        let p_true = 2.0 * PI * 3.0;

        let model = closed_loop(&fit.r, &fit.u, &fit.y, 3, 2, horizon, dt).expect("closed_loop");
        let e_cl = worst_frf(&model, &truth, &freqs);
        let pole_cl = unstable_pole(&model);
        eprintln!(
            "closed_loop: worst FRF error {:.2} %, unstable pole {pole_cl:.3} rad/s (true {p_true:.3})",
            100.0 * e_cl
        );
        for f in freqs {
            let w = 2.0 * PI * f;
            let e = mag_err(&model.freq_response(w), &truth.freq_response(w));
            assert!(e < 0.05, "{f} Hz magnitude error {e}");
        }
        assert!(((pole_cl - p_true) / p_true).abs() < 0.05);

        let plain = moesp(&fit.u, &fit.y, 2, horizon, dt, true).expect("moesp");
        let e_ol = worst_frf(&plain, &truth, &freqs);
        let pole_ol = unstable_pole(&plain);
        eprintln!(
            "plain moesp on (u, y): worst FRF error {:.2} %, unstable pole {pole_ol:.3} rad/s",
            100.0 * e_ol
        );
        assert!(
            e_ol > 0.05 && e_ol > 2.0 * e_cl,
            "plain MOESP not worse: {e_ol} vs {e_cl}"
        );

        let (sel, scores) = closed_loop_select(
            &fit.r,
            &fit.u,
            &fit.y,
            &val.u,
            &val.y,
            3,
            1..=3,
            horizon,
            dt,
        )
        .expect("closed_loop_select");
        for s in &scores {
            eprintln!("plant order {}: k-step fit {:.2?}", s.order, s.fit_percent);
        }
        assert_eq!(sel.order(), 2);
    }

    #[test]
    fn error_cases() {
        let mut rng = Rng(7);
        let u = rbs(&mut rng, 50, 1, 0.1);
        let y = u.map(|v| 0.5 * v);
        let e = moesp(&u, &y, 2, 10, 1e-3, true).expect_err("too short");
        eprintln!("{e}");
        assert!(matches!(e, FitError::TooFewSamples(_)));
        assert!(e.message().contains("too few samples"), "{e}");

        let u = rbs(&mut rng, 500, 1, 0.1);
        let y = u.map(|v| 0.5 * v);
        let e = moesp(&u, &y, 12, 10, 1e-3, true).expect_err("order too large");
        eprintln!("{e}");
        assert!(e.message().contains("larger than the horizon"), "{e}");

        let mut y2 = y.clone();
        y2[(17, 0)] = f64::NAN;
        let e = moesp(&u, &y2, 2, 10, 1e-3, true).expect_err("nan");
        eprintln!("{e}");
        assert!(matches!(e, FitError::NonFinite(_)));
        assert!(
            e.message().contains("non-finite") && e.message().contains("y[17, 0]"),
            "{e}"
        );

        let e = closed_loop(&u, &u, &y, 0, 1, 10, 1e-3).expect_err("order 0");
        assert!(e.message().contains("at least 1"), "{e}");
    }
}
