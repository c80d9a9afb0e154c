//! PID proposal with discrete-time stability margins for square motion stages.
//!
//! # Controller (as implemented on the target, per control axis, period `T`)
//! ```text
//! i_k = i_{k-1} + T e_k                      integral, backward Euler
//! d_k = a d_{k-1} + b (e_k - e_{k-1})        filtered derivative, a = tf/(tf+T), b = kd/(tf+T)
//! u_k = kp e_k + ki i_k + d_k
//! ```
//! i.e. `C(z) = kp + ki T / (1 - z^-1) + b (1 - z^-1) / (1 - a z^-1)`, state
//! `x_k = [i_{k-1}, d_{k-1}, e_{k-1}]` (see [`pid_state_space`]).
//!
//! # Loop model
//! The daemon samples `y_k` at tick `k`, computes `u_k` and has it applied
//! within the same tick, a latency `d` after the tick (wake-up, compute,
//! bus); the plant holds `u_{k-1}` until then. The model takes the latency
//! budget [`LATENCY_SHARE`] of the period (a quarter: 250 us at 1 kHz, above
//! the p99 the daemon measures here) and discretises that exactly
//! ([`c2d_latency`]): `x_{k+1} = Ad x_k + B0 u_k + B1 u_{k-1}` with
//! `B0 = int_0^(T-d) e^(A s) ds B` and `B1 = e^(A (T-d)) int_0^d e^(A s) ds B`.
//! (A full sample of delay would be too pessimistic: the PILM preset is stable
//! with the daemon's latency and unstable with a whole tick of it.) Per axis the
//! open loop is `L(z) = C(z) G_ii(z)`, `G_ii(z) = k_i (zI - Ad)^-1 (B0 + B1 z^-1)`
//! the diagonal channel of the (possibly decoupled) discrete plant.
//!
//! # Decoupling
//! [`Decoupling::TranslationRotation`] (2x2 only, two parallel motors):
//! `e_T = (e_1 + e_2)/2`, `e_R = (e_1 - e_2)/2`, `u_1 = v_T + v_R`, `u_2 = v_T - v_R`.
//! When the target leaves the choice open, it is chosen for a 2x2 plant iff the
//! plant is coupled in motor coordinates (interaction index above 0.1) and its
//! *interaction index* in translation/rotation coordinates is below half of that in
//! motor coordinates; the index is
//! the mean, over 60 log-spaced frequencies from Nyquist/1000 to Nyquist/10, of
//! `max_i sum_{j != i} |G_ij| / |G_ii|` (each term capped at 1000) of the
//! discrete plant.
//!
//! # Design
//! Loop shaping at the crossover `wc`: with `tf = 1/(N wc)` and `ki = kp wc / 10`
//! (integral corner a decade below crossover, about 6 degrees of phase), `kp` and
//! `kd` are solved so that `L(e^{j wc T}) = 1 * e^{j(-180 + PM)}` exactly,
//! including ZOH and delay. `N` is tried in the order 10, 8, 12, 6, 15, 5, 20, 4, 3
//! and the first design meeting both margins (and a stable single-axis loop) is
//! kept. If the required phase lead is negative a PI design (`kd = 0`) solves the
//! same two equations for `kp`, `ki` instead.
//!
//! Margins are measured on `L(e^{jwT})` on a 3000-point log grid from
//! Nyquist * 1e-5 to Nyquist, refined by bisection. Phase margin: at every
//! `|L| = 1` crossing the distance of `arg L` from -180 degrees; gain margin: at
//! every crossing of the negative real axis the distance `|20 log10 |L||` (this
//! counts the gain-*reduction* margin of conditionally stable loops, e.g. with an
//! unstable plant). The worst (smallest) of each is reported. Stability itself is
//! verified by the eigenvalues of the full MIMO closed loop
//! ([`closed_loop_eigenvalues`]), not inferred from margins.

use nalgebra::{Complex, DMatrix, DVector};
use std::f64::consts::PI;
use std::fmt;

/// Continuous-time square plant `x' = A x + B u`, `y = C x` (inputs = outputs).
#[derive(Debug, Clone)]
pub struct Plant {
    /// State matrix `A`, `n x n`.
    pub a: DMatrix<f64>,
    /// Input matrix `B`, `n x m`.
    pub b: DMatrix<f64>,
    /// Output matrix `C`, `m x n`.
    pub c: DMatrix<f64>,
}

/// Parallel PID gains of one axis (see the module docs for the discrete law).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain (per second).
    pub ki: f64,
    /// Derivative gain (seconds).
    pub kd: f64,
    /// Derivative filter time constant `tf` in seconds (0: plain backward difference).
    pub derivative_filter_s: f64,
}

/// Coordinates in which the axes are controlled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoupling {
    /// Each controller acts on one motor/sensor pair directly.
    None,
    /// 2x2 only: translation `(e1+e2)/2` and rotation `(e1-e2)/2`; `u1 = vT + vR`, `u2 = vT - vR`.
    TranslationRotation,
}

/// Design targets for [`propose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Crossover in Hz for every axis; `None`: search the highest feasible one up to Nyquist/10.
    pub crossover_hz: Option<f64>,
    /// Required phase margin in degrees (default 45).
    pub phase_margin_deg: f64,
    /// Required gain margin in dB (default 6).
    pub gain_margin_db: f64,
    /// Decoupling to use; `None`: choose by the interaction-index rule (module docs).
    pub decoupling: Option<Decoupling>,
}

impl Default for Target {
    fn default() -> Self {
        Target {
            crossover_hz: None,
            phase_margin_deg: 45.0,
            gain_margin_db: 6.0,
            decoupling: None,
        }
    }
}

/// Design of one control axis with its measured discrete-loop margins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisDesign {
    /// PID gains.
    pub gains: Gains,
    /// Highest measured gain-crossover frequency of `L(e^{jwT})` in Hz.
    pub crossover_hz: f64,
    /// Worst phase margin over all gain crossovers, degrees.
    pub phase_margin_deg: f64,
    /// Worst gain margin over all -180 degree crossings, dB (`f64::INFINITY` if none).
    pub gain_margin_db: f64,
}

/// Result of [`propose`].
#[derive(Debug, Clone, PartialEq)]
pub struct Proposal {
    /// Coordinates the axes act in.
    pub decoupling: Decoupling,
    /// One design per control axis (translation, rotation for `TranslationRotation`).
    pub axes: Vec<AxisDesign>,
    /// Largest eigenvalue modulus of the full MIMO discrete closed loop (< 1).
    pub closed_loop_spectral_radius: f64,
}

/// Errors of [`c2d`], [`propose`] and [`closed_loop_matrix`].
#[derive(Debug, Clone, PartialEq)]
pub enum TuneError {
    /// The plant has a different number of inputs and outputs.
    NotSquare {
        /// Number of inputs (columns of `B`).
        inputs: usize,
        /// Number of outputs (rows of `C`).
        outputs: usize,
    },
    /// Matrix dimensions are inconsistent.
    Dimension(String),
    /// A matrix entry or parameter is NaN or infinite.
    NonFinite(String),
    /// A parameter is out of its allowed range.
    InvalidParameter(String),
    /// The requested crossover is at or above Nyquist/2.
    CrossoverTooHigh {
        /// Requested crossover, Hz.
        requested_hz: f64,
        /// Exclusive upper limit (Nyquist/2), Hz.
        limit_hz: f64,
    },
    /// The crossover is too close to an unstable open-loop pole of the channel.
    CrossoverBelowUnstablePole {
        /// Axis index.
        axis: usize,
        /// Requested crossover, Hz.
        crossover_hz: f64,
        /// Fastest unstable pole of the channel, Hz (`|s| / 2 pi`).
        pole_hz: f64,
        /// Minimum allowed crossover, Hz.
        required_hz: f64,
    },
    /// No design at the requested crossover meets the margins.
    MarginsNotMet {
        /// Axis index.
        axis: usize,
        /// Requested crossover, Hz.
        crossover_hz: f64,
        /// Best phase margin achieved, degrees (NaN if no design was possible).
        phase_margin_deg: f64,
        /// Gain margin of that design, dB.
        gain_margin_db: f64,
    },
    /// The crossover search found no design that meets everything.
    NoFeasibleCrossover {
        /// Axis index.
        axis: usize,
        /// Searched band, Hz.
        searched_hz: (f64, f64),
        /// Crossover of the best (least violating) design, Hz (NaN if none).
        best_crossover_hz: f64,
        /// Its phase margin, degrees.
        best_phase_margin_deg: f64,
        /// Its gain margin, dB.
        best_gain_margin_db: f64,
    },
    /// The full MIMO closed loop is not stable.
    ClosedLoopUnstable {
        /// Largest closed-loop eigenvalue modulus (must be < 1).
        spectral_radius: f64,
    },
    /// A numerical routine failed (singular matrix, no convergence).
    Numerical(String),
}

impl fmt::Display for TuneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TuneError::NotSquare { inputs, outputs } => write!(
                f,
                "plant is not square: {inputs} inputs but {outputs} outputs; one output per input is required"
            ),
            TuneError::Dimension(s) => write!(f, "dimension mismatch: {s}"),
            TuneError::NonFinite(s) => {
                write!(f, "non-finite value: {s}; all values must be finite")
            }
            TuneError::InvalidParameter(s) => write!(f, "invalid parameter: {s}"),
            TuneError::CrossoverTooHigh {
                requested_hz,
                limit_hz,
            } => write!(
                f,
                "crossover {requested_hz} Hz is too high: it must be below Nyquist/2 = {limit_hz} Hz \
                 (margins are only achievable well below Nyquist; Nyquist/10 is the search limit)"
            ),
            TuneError::CrossoverBelowUnstablePole {
                axis,
                crossover_hz,
                pole_hz,
                required_hz,
            } => write!(
                f,
                "axis {axis}: crossover {crossover_hz} Hz is too low for the unstable open-loop pole at \
                 {pole_hz:.3} Hz; the crossover must be at least {UNSTABLE_FACTOR} x the pole = {required_hz:.3} Hz"
            ),
            TuneError::MarginsNotMet {
                axis,
                crossover_hz,
                phase_margin_deg,
                gain_margin_db,
            } => write!(
                f,
                "axis {axis}: no PID at crossover {crossover_hz} Hz meets the margins; best achieved: phase \
                 margin {phase_margin_deg:.2} deg, gain margin {gain_margin_db:.2} dB; lower the crossover, \
                 relax the margins or leave the crossover to the search"
            ),
            TuneError::NoFeasibleCrossover {
                axis,
                searched_hz,
                best_crossover_hz,
                best_phase_margin_deg,
                best_gain_margin_db,
            } => write!(
                f,
                "axis {axis}: no crossover in [{:.3}, {:.3}] Hz meets both margins, a stable loop and the \
                 unstable-pole rule; best achieved: {best_crossover_hz:.3} Hz with phase margin \
                 {best_phase_margin_deg:.2} deg, gain margin {best_gain_margin_db:.2} dB; relax the \
                 margins or sample faster",
                searched_hz.0, searched_hz.1
            ),
            TuneError::ClosedLoopUnstable { spectral_radius } => write!(
                f,
                "the MIMO closed loop is unstable (spectral radius {spectral_radius:.6}, must be < 1): \
                 cross-coupling defeats the per-axis designs; try another decoupling or a lower crossover"
            ),
            TuneError::Numerical(s) => write!(f, "numerical failure: {s}"),
        }
    }
}

impl std::error::Error for TuneError {}

/// The crossover must be at least this many times the fastest unstable pole of the channel.
pub const UNSTABLE_FACTOR: f64 = 2.5;
/// Integral corner: `ki = kp * wc / INTEGRAL_RATIO`.
const INTEGRAL_RATIO: f64 = 10.0;
/// Derivative filter ratios `N` (tf = 1/(N wc)), in order of preference.
const FILTER_RATIOS: [f64; 9] = [10.0, 8.0, 12.0, 6.0, 15.0, 5.0, 20.0, 4.0, 3.0];
/// Phase margin tolerance (degrees) when accepting a design.
const PM_TOL: f64 = 0.5;
/// Margin grid size.
const GRID_POINTS: usize = 3000;

type C64 = Complex<f64>;

fn check_finite(name: &str, m: &DMatrix<f64>) -> Result<(), TuneError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(TuneError::NonFinite(format!(
            "matrix {name} has a NaN or infinite entry"
        )))
    }
}

fn check_dt(dt: f64) -> Result<(), TuneError> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(TuneError::InvalidParameter(format!(
            "sample period dt = {dt}; must be finite and > 0"
        )))
    }
}

/// Zero-order-hold discretisation of `x' = A x + B u` with period `dt`.
///
/// Returns `(Ad, Bd)` from the exponential of the block matrix `[[A, B], [0, 0]] dt`
/// ([`super::fit::c2d`], after the checks that name what is wrong here).
pub fn c2d(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    dt: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), TuneError> {
    check_dt(dt)?;
    let n = a.nrows();
    if a.ncols() != n || b.nrows() != n {
        return Err(TuneError::Dimension(format!(
            "A is {}x{} and B is {}x{}; A must be square and B must have as many rows as A",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        )));
    }
    check_finite("A", a)?;
    check_finite("B", b)?;
    super::fit::c2d(a, b, dt).map_err(|e| TuneError::Numerical(e.to_string()))
}

/// Discrete state space `(Ac, Bc, Cc, Dc)` of the PID law in the module docs,
/// state `[i_{k-1}, d_{k-1}, e_{k-1}]`.
pub fn pid_state_space(g: &Gains, dt: f64) -> (DMatrix<f64>, DVector<f64>, DVector<f64>, f64) {
    let (a, b) = pid_ab(g, dt);
    let ac = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.0, 0.0, a, -b, 0.0, 0.0, 0.0]);
    let bc = DVector::from_column_slice(&[dt, b, 1.0]);
    let cc = DVector::from_column_slice(&[g.ki, a, -b]);
    (ac, bc, cc, g.kp + g.ki * dt + b)
}

fn pid_ab(g: &Gains, dt: f64) -> (f64, f64) {
    let tf = g.derivative_filter_s;
    (tf / (tf + dt), g.kd / (tf + dt))
}

/// Frequency response `C(e^{j 2 pi f dt})` of the discrete PID law.
pub fn pid_response(g: &Gains, dt: f64, f_hz: f64) -> Complex<f64> {
    let w = 2.0 * PI * f_hz * dt;
    let zi = C64::new(w.cos(), -w.sin());
    let one = C64::new(1.0, 0.0);
    let (a, b) = pid_ab(g, dt);
    (one * g.kp) + (one * (g.ki * dt)) / (one - zi) + (one - zi) * b / (one - zi * a)
}

/// Error (axis) and command transforms `(Te, Tu)`: `e_axis = Te e`, `u = Tu v`.
fn transforms(m: usize, d: Decoupling) -> (DMatrix<f64>, DMatrix<f64>) {
    match d {
        Decoupling::None => (DMatrix::identity(m, m), DMatrix::identity(m, m)),
        Decoupling::TranslationRotation => (
            DMatrix::from_row_slice(2, 2, &[0.5, 0.5, 0.5, -0.5]),
            DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, -1.0]),
        ),
    }
}

/// Interaction index in motor coordinates below which a 2x2 plant counts as
/// decoupled already (an x-y stage): no translation/rotation axes then.
const COUPLED: f64 = 0.1;

/// Share of the period between a tick and its command taking effect that
/// the loop model assumes (module docs).
pub const LATENCY_SHARE: f64 = 0.25;

/// `(Ad, B0, B1)` of a discretisation with latency ([`c2d_latency`]).
pub type Latent = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

/// Zero-order hold with a latency of [`LATENCY_SHARE`] of `dt`: `(Ad, B0,
/// B1)` of `x_{k+1} = Ad x_k + B0 u_k + B1 u_{k-1}` (module docs).
pub fn c2d_latency(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Result<Latent, TuneError> {
    let d = LATENCY_SHARE * dt;
    let (ad, _) = c2d(a, b, dt)?;
    let (a_rest, b0) = c2d(a, b, dt - d)?;
    let (_, b_late) = c2d(a, b, d)?;
    Ok((ad, b0, a_rest * b_late))
}

/// Discrete plant in axis coordinates: `x+ = Ad x + B0 v_k + B1 v_{k-1}`,
/// `e_axis = -Ke x` (`bv = B0 + B1`, the plain zero-order hold).
struct AxisPlant {
    ad: DMatrix<f64>,
    bv: DMatrix<f64>,
    b0: DMatrix<f64>,
    b1: DMatrix<f64>,
    ke: DMatrix<f64>,
}

impl AxisPlant {
    /// `Ke (zI - Ad)^-1 Bv` at `f_hz` (full matrix).
    fn response(&self, dt: f64, f_hz: f64) -> Option<DMatrix<C64>> {
        let n = self.ad.nrows();
        let w = 2.0 * PI * f_hz * dt;
        let z = C64::new(w.cos(), w.sin());
        let zi_a = DMatrix::<C64>::identity(n, n) * z - self.ad.map(|v| C64::new(v, 0.0));
        let x = zi_a.lu().solve(&self.bv.map(|v| C64::new(v, 0.0)))?;
        Some(self.ke.map(|v| C64::new(v, 0.0)) * x)
    }
    /// `G_ii(z) = k_i (zI - Ad)^-1 (B0 + B1 z^-1)`: the plant channel with
    /// the latency (module docs).
    fn channel_with_delay(&self, dt: f64, f_hz: f64, i: usize) -> Option<C64> {
        let n = self.ad.nrows();
        let w = 2.0 * PI * f_hz * dt;
        let z = C64::new(w.cos(), w.sin());
        let zi_a = DMatrix::<C64>::identity(n, n) * z - self.ad.map(|v| C64::new(v, 0.0));
        let b = self.b0.column(i).map(|v| C64::new(v, 0.0))
            + self.b1.column(i).map(|v| C64::new(v, 0.0)) / z;
        let x = zi_a.lu().solve(&b)?;
        Some((0..n).map(|k| x[k] * self.ke[(i, k)]).sum())
    }
}

/// Loop margins measured on a grid with refinement.
#[derive(Debug, Clone, Copy)]
struct Margins {
    crossover_hz: f64,
    pm_deg: f64,
    gm_db: f64,
}

fn wrap180(deg: f64) -> f64 {
    let mut d = (deg + 180.0).rem_euclid(360.0) - 180.0;
    if d <= -180.0 {
        d += 360.0;
    }
    d
}

fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    let flo = f(lo);
    for _ in 0..50 {
        let mid = (lo * hi).sqrt();
        if (f(mid) > 0.0) == (flo > 0.0) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo * hi).sqrt()
}

fn margins(grid: &[f64], lvals: &[C64], eval: &dyn Fn(f64) -> C64, nyq: f64) -> Margins {
    let mut pm = f64::INFINITY;
    let mut gm = f64::INFINITY;
    let mut wc = f64::NAN;
    let last = grid.len() - 1;
    for k in 0..last {
        let (l0, l1) = (lvals[k], lvals[k + 1]);
        if (l0.norm() - 1.0) * (l1.norm() - 1.0) <= 0.0 && l0.norm() != l1.norm() {
            let f = bisect(grid[k], grid[k + 1], |f| eval(f).norm() - 1.0);
            let l = eval(f);
            pm = pm.min(wrap180(l.arg().to_degrees() + 180.0).abs());
            if wc.is_nan() || f > wc {
                wc = f;
            }
        }
        if k + 1 < last && l0.im * l1.im <= 0.0 && l0.im != l1.im {
            let f = bisect(grid[k], grid[k + 1], |f| eval(f).im);
            let l = eval(f);
            if l.re < 0.0 {
                gm = gm.min((20.0 * l.norm().log10()).abs());
            }
        }
    }
    let ln = eval(nyq);
    if ln.re < 0.0 {
        gm = gm.min((20.0 * ln.norm().log10()).abs());
    }
    Margins {
        crossover_hz: wc,
        pm_deg: pm,
        gm_db: gm,
    }
}

/// Closed-loop matrix of plant `(ad, bv, ke)` with one-sample delay and one PID per axis.
fn loop_matrix(
    ad: &DMatrix<f64>,
    (b0, b1): (&DMatrix<f64>, &DMatrix<f64>),
    ke: &DMatrix<f64>,
    tu: &DMatrix<f64>,
    gains: &[Gains],
    dt: f64,
) -> DMatrix<f64> {
    let n = ad.nrows();
    let q = gains.len();
    let mut acb = DMatrix::zeros(3 * q, 3 * q);
    let mut bcb = DMatrix::zeros(3 * q, q);
    let mut ccb = DMatrix::zeros(q, 3 * q);
    let mut dcb = DMatrix::zeros(q, q);
    for (i, g) in gains.iter().enumerate() {
        let (ac, bc, cc, dc) = pid_state_space(g, dt);
        acb.view_mut((3 * i, 3 * i), (3, 3)).copy_from(&ac);
        bcb.view_mut((3 * i, i), (3, 1)).copy_from(&bc);
        ccb.view_mut((i, 3 * i), (1, 3)).copy_from(&cc.transpose());
        dcb[(i, i)] = dc;
    }
    // b0, b1 are n x q in axis coordinates when tu = I, or n x q motor inputs
    // with tu mapping v -> u. u_k = tu (Ccb xc - Dcb ke x); the state w holds
    // u_{k-1}: x+ = Ad x + B0 u_k + B1 w, w+ = u_k.
    let dim = n + q + 3 * q;
    let u_x = -(tu * &dcb * ke);
    let u_c = tu * &ccb;
    let mut m = DMatrix::zeros(dim, dim);
    m.view_mut((0, 0), (n, n)).copy_from(&(ad + b0 * &u_x));
    m.view_mut((0, n), (n, q)).copy_from(b1);
    m.view_mut((0, n + q), (n, 3 * q)).copy_from(&(b0 * &u_c));
    m.view_mut((n, 0), (q, n)).copy_from(&u_x);
    m.view_mut((n, n + q), (q, 3 * q)).copy_from(&u_c);
    m.view_mut((n + q, 0), (3 * q, n))
        .copy_from(&(-(&bcb * ke)));
    m.view_mut((n + q, n + q), (3 * q, 3 * q)).copy_from(&acb);
    m
}

fn eigenvalues(m: DMatrix<f64>) -> Result<Vec<C64>, TuneError> {
    super::fit::eigenvalues(&m).map_err(|e| TuneError::Numerical(e.to_string()))
}

fn radius(ev: &[C64]) -> f64 {
    ev.iter().map(|z| z.norm()).fold(0.0, f64::max)
}

fn check_plant(plant: &Plant) -> Result<usize, TuneError> {
    let n = plant.a.nrows();
    let (m, p) = (plant.b.ncols(), plant.c.nrows());
    if m != p {
        return Err(TuneError::NotSquare {
            inputs: m,
            outputs: p,
        });
    }
    if plant.a.ncols() != n || plant.b.nrows() != n || plant.c.ncols() != n || n == 0 || m == 0 {
        return Err(TuneError::Dimension(format!(
            "A {}x{}, B {}x{}, C {}x{}; need A n x n, B n x m, C m x n with n, m >= 1",
            plant.a.nrows(),
            plant.a.ncols(),
            plant.b.nrows(),
            plant.b.ncols(),
            plant.c.nrows(),
            plant.c.ncols()
        )));
    }
    check_finite("A", &plant.a)?;
    check_finite("B", &plant.b)?;
    check_finite("C", &plant.c)?;
    Ok(m)
}

fn check_decoupling(m: usize, d: Decoupling) -> Result<(), TuneError> {
    if d == Decoupling::TranslationRotation && m != 2 {
        return Err(TuneError::InvalidParameter(format!(
            "TranslationRotation decoupling needs a 2-input 2-output plant, this one has {m}; use Decoupling::None"
        )));
    }
    Ok(())
}

/// Full MIMO discrete closed-loop matrix: ZOH plant with the latency
/// ([`c2d_latency`]), decoupling and the per-axis PID state space. State
/// `[x; u_{k-1}; pid states per axis]`.
pub fn closed_loop_matrix(plant: &Plant, dt: f64, p: &Proposal) -> Result<DMatrix<f64>, TuneError> {
    let m = check_plant(plant)?;
    check_decoupling(m, p.decoupling)?;
    if p.axes.len() != m {
        return Err(TuneError::Dimension(format!(
            "proposal has {} axes but the plant has {m} inputs; they must match",
            p.axes.len()
        )));
    }
    let (ad, b0, b1) = c2d_latency(&plant.a, &plant.b, dt)?;
    let (te, tu) = transforms(m, p.decoupling);
    let gains: Vec<Gains> = p.axes.iter().map(|a| a.gains).collect();
    Ok(loop_matrix(
        &ad,
        (&b0, &b1),
        &(te * &plant.c),
        &tu,
        &gains,
        dt,
    ))
}

/// Eigenvalues of the full MIMO discrete closed loop ([`closed_loop_matrix`]).
///
/// Returns an empty vector if the plant and proposal are inconsistent or the
/// eigenvalue iteration fails (use [`closed_loop_matrix`] for the reason).
pub fn closed_loop_eigenvalues(plant: &Plant, dt: f64, p: &Proposal) -> Vec<Complex<f64>> {
    closed_loop_matrix(plant, dt, p)
        .and_then(eigenvalues)
        .unwrap_or_default()
}

fn smallest_singular(m: DMatrix<C64>) -> f64 {
    m.svd(false, false)
        .singular_values
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min)
}

/// PBH test: is the eigenvalue `lam` of `a` both controllable from `b` and observable from `c`?
fn pole_visible(a: &DMatrix<f64>, lam: C64, b: &DVector<f64>, c: &DVector<f64>) -> bool {
    let n = a.nrows();
    let (bn, cn) = (b.norm(), c.norm());
    if bn == 0.0 || cn == 0.0 {
        return false;
    }
    let s = a.norm() + lam.norm() + f64::MIN_POSITIVE;
    let shifted =
        (a.map(|v| C64::new(v, 0.0)) - DMatrix::<C64>::identity(n, n) * lam) / C64::new(s, 0.0);
    let mut obs = DMatrix::<C64>::zeros(n + 1, n);
    obs.view_mut((0, 0), (n, n)).copy_from(&shifted);
    let mut ctr = DMatrix::<C64>::zeros(n, n + 1);
    ctr.view_mut((0, 0), (n, n)).copy_from(&shifted);
    for k in 0..n {
        obs[(n, k)] = C64::new(c[k] / cn, 0.0);
        ctr[(k, n)] = C64::new(b[k] / bn, 0.0);
    }
    smallest_singular(obs) > 1e-7 && smallest_singular(ctr) > 1e-7
}

/// The residue of the mode `lam` of `a` in each channel `(c_i, b_i)`:
/// `|c_i' v| |w^H b_i|` with `v`, `w` its right and left eigenvectors (the
/// singular vectors of the smallest singular value of `a - lam I`).
fn residues(a: &DMatrix<f64>, lam: C64, bs: &DMatrix<f64>, cs: &DMatrix<f64>) -> Vec<f64> {
    let n = a.nrows();
    let shifted = a.map(|v| C64::new(v, 0.0)) - DMatrix::<C64>::identity(n, n) * lam;
    let svd = shifted.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return vec![0.0; bs.ncols()];
    };
    let k = svd
        .singular_values
        .iter()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |b, (i, s)| if *s < b.1 { (i, *s) } else { b },
        )
        .0;
    // (A - lam I) v = 0 for v = the k-th row of V^H, conjugated; w^H (A - lam I)
    // = 0 for w = the k-th column of U.
    let v: Vec<C64> = (0..n).map(|j| vt[(k, j)].conj()).collect();
    let w: Vec<C64> = (0..n).map(|j| u[(j, k)]).collect();
    (0..bs.ncols())
        .map(|i| {
            let cv: C64 = (0..n).map(|j| v[j] * cs[(i, j)]).sum();
            let wb: C64 = (0..n).map(|j| w[j].conj() * bs[(j, i)]).sum();
            cv.norm() * wb.norm()
        })
        .collect()
}

/// Whether axis `axis` owns the mode `lam`: it is the channel with the
/// largest residue. An unstable mode is stabilised by the loop of the axis
/// that owns it; the other axes see it only through the coupling, and the
/// MIMO eigenvalue check covers them.
fn owns(a: &DMatrix<f64>, lam: C64, bs: &DMatrix<f64>, cs: &DMatrix<f64>, axis: usize) -> bool {
    let r = residues(a, lam, bs, cs);
    r.iter().all(|x| *x <= r[axis])
}

/// Fastest unstable continuous pole (Hz, `|s|/2pi`) that is controllable from
/// `b` and observable from `c` (PBH test), or 0 if none.
fn fastest_unstable_pole_hz(
    a: &DMatrix<f64>,
    bs: &DMatrix<f64>,
    cs: &DMatrix<f64>,
    axis: usize,
) -> Result<f64, TuneError> {
    let anorm = a.norm();
    let b = bs.column(axis).into_owned();
    let c = cs.row(axis).transpose();
    let mut fastest: f64 = 0.0;
    for lam in eigenvalues(a.clone())? {
        if lam.re > 1e-9 * anorm && pole_visible(a, lam, &b, &c) && owns(a, lam, bs, cs, axis) {
            fastest = fastest.max(lam.norm() / (2.0 * PI));
        }
    }
    Ok(fastest)
}

/// Discrete open-loop eigenvalues on or outside the unit circle that axis
/// `axis`'s channel cannot see (uncontrollable or unobservable) or that another
/// axis owns ([`owns`]): its single-axis loop need not move them, so the
/// single-axis stability test ignores them (the MIMO test does not).
fn hidden_unstable(
    ad: &DMatrix<f64>,
    bs: &DMatrix<f64>,
    cs: &DMatrix<f64>,
    axis: usize,
) -> Result<Vec<C64>, TuneError> {
    let b = bs.column(axis).into_owned();
    let c = cs.row(axis).transpose();
    Ok(eigenvalues(ad.clone())?
        .into_iter()
        .filter(|mu| {
            mu.norm() >= 1.0 - 1e-12
                && (!pole_visible(ad, *mu, &b, &c) || !owns(ad, *mu, bs, cs, axis))
        })
        .collect())
}

/// Interaction index (module docs) of a square discrete plant response.
fn interaction_index(ap: &AxisPlant, dt: f64) -> f64 {
    let nyq = 0.5 / dt;
    let fr = super::spectral::log_freqs(nyq / 1000.0, nyq / 10.0, 60);
    let mut total = 0.0;
    for &f in &fr {
        let Some(g) = ap.response(dt, f) else {
            total += 1e3;
            continue;
        };
        let m = g.nrows();
        let worst = (0..m)
            .map(|i| {
                let off: f64 = (0..m).filter(|&j| j != i).map(|j| g[(i, j)].norm()).sum();
                let d = g[(i, i)].norm();
                if d > 0.0 { (off / d).min(1e3) } else { 1e3 }
            })
            .fold(0.0, f64::max);
        total += worst;
    }
    total / fr.len() as f64
}

/// Per-axis design context: precomputed grid response of `z^-1 G_ii`.
struct AxisCtx<'a> {
    ap: &'a AxisPlant,
    axis: usize,
    dt: f64,
    grid: Vec<f64>,
    pgrid: Vec<C64>,
    hidden: Vec<C64>,
}

struct Candidate {
    gains: Gains,
    m: Margins,
    stable: bool,
}

impl AxisCtx<'_> {
    fn p_at(&self, f: f64) -> C64 {
        self.ap
            .channel_with_delay(self.dt, f, self.axis)
            .unwrap_or(C64::new(f64::INFINITY, 0.0))
    }

    /// Solve kp, kd (or PI kp, ki) so that L(e^{j wc T}) = e^{j(-pi + pm)}.
    fn design_at(&self, fc: f64, pm_deg: f64, nf: f64) -> Option<Gains> {
        let dt = self.dt;
        let wc = 2.0 * PI * fc;
        let pz = self.p_at(fc);
        if !(pz.norm() > 0.0 && pz.norm().is_finite()) {
            return None;
        }
        let w = wc * dt;
        let one = C64::new(1.0, 0.0);
        let zi = C64::new(w.cos(), -w.sin());
        let tf = 1.0 / (nf * wc);
        let target = C64::from_polar(1.0 / pz.norm(), -PI + pm_deg.to_radians() - pz.arg());
        let q = (one * dt) / (one - zi);
        let a1 = one + q * (wc / INTEGRAL_RATIO);
        let a2 = (one - zi) / (one * (tf + dt) - zi * tf);
        let det = a1.re * a2.im - a2.re * a1.im;
        if det.abs() > 1e-300 {
            let kp = (target.re * a2.im - a2.re * target.im) / det;
            let kd = (a1.re * target.im - a1.im * target.re) / det;
            if kp > 0.0 && kd >= 0.0 {
                return Some(Gains {
                    kp,
                    ki: kp * wc / INTEGRAL_RATIO,
                    kd,
                    derivative_filter_s: tf,
                });
            }
        }
        // PI fallback: kp + ki q = target.
        if q.im.abs() > 0.0 {
            let ki = target.im / q.im;
            let kp = target.re - ki * q.re;
            if kp > 0.0 && ki >= 0.0 {
                return Some(Gains {
                    kp,
                    ki,
                    kd: 0.0,
                    derivative_filter_s: tf,
                });
            }
        }
        None
    }

    /// Integral-only: `|L| = 1` at wc from `ki` alone. The design of a stiff
    /// axis (a spring below its resonance: the loop must stay well below 1
    /// at the resonance, which a proportional part of the crossover gain
    /// would not); `evaluate` checks the margins it gets.
    fn integral_only(&self, fc: f64) -> Option<Gains> {
        let dt = self.dt;
        let w = 2.0 * PI * fc * dt;
        let one = C64::new(1.0, 0.0);
        let zi = C64::new(w.cos(), -w.sin());
        let n = self.p_at(fc).norm() * ((one * dt) / (one - zi)).norm();
        (n > 0.0 && n.is_finite()).then(|| Gains {
            kp: 0.0,
            ki: 1.0 / n,
            kd: 0.0,
            derivative_filter_s: 0.0,
        })
    }

    /// Magnitude-only PI (integral corner a decade below): |L| = 1 at wc
    /// with whatever phase the plant leaves. A stiff stable axis below its
    /// resonance has more phase than asked, which no exact-phase PID reaches
    /// (and an exact one that adds lead there crosses over again at the
    /// resonance); `evaluate` checks the margins it gets.
    fn magnitude_pi(&self, fc: f64) -> Option<Gains> {
        let dt = self.dt;
        let wc = 2.0 * PI * fc;
        let pz = self.p_at(fc);
        let w = wc * dt;
        let one = C64::new(1.0, 0.0);
        let zi = C64::new(w.cos(), -w.sin());
        let a1 = one + (one * dt) / (one - zi) * (wc / INTEGRAL_RATIO);
        let n = pz.norm() * a1.norm();
        (n > 0.0 && n.is_finite()).then(|| {
            let kp = 1.0 / n;
            Gains {
                kp,
                ki: kp * wc / INTEGRAL_RATIO,
                kd: 0.0,
                derivative_filter_s: 0.0,
            }
        })
    }

    fn evaluate(&self, g: Gains) -> Result<Candidate, TuneError> {
        let dt = self.dt;
        let lvals: Vec<C64> = self
            .grid
            .iter()
            .zip(&self.pgrid)
            .map(|(&f, &p)| pid_response(&g, dt, f) * p)
            .collect();
        let eval = |f: f64| pid_response(&g, dt, f) * self.p_at(f);
        let m = margins(&self.grid, &lvals, &eval, 0.5 / dt);
        let b0 = self.ap.b0.columns(self.axis, 1).into_owned();
        let b1 = self.ap.b1.columns(self.axis, 1).into_owned();
        let ki = self.ap.ke.rows(self.axis, 1).into_owned();
        let one = DMatrix::identity(1, 1);
        let ev = eigenvalues(loop_matrix(&self.ap.ad, (&b0, &b1), &ki, &one, &[g], dt))?;
        // The unstable modes this loop need not move (unseen, or owned by
        // another axis) may stay unstable here, moved a little by the
        // coupling; any other is an unstable loop. The MIMO check decides.
        let stable = ev.iter().filter(|l| l.norm() >= 1.0).count() <= self.hidden.len();
        Ok(Candidate {
            gains: g,
            m,
            stable,
        })
    }

    /// First design (in N preference order) meeting the target at `fc`, else the best one.
    fn design(
        &self,
        fc: f64,
        t: &Target,
    ) -> Result<(Option<Candidate>, Option<Candidate>), TuneError> {
        let mut best: Option<(f64, Candidate)> = None;
        let exact = FILTER_RATIOS
            .iter()
            .filter_map(|&nf| self.design_at(fc, t.phase_margin_deg, nf));
        let others = [self.magnitude_pi(fc), self.integral_only(fc)];
        for g in exact.chain(others.into_iter().flatten()) {
            let c = self.evaluate(g)?;
            let ok_pm = c.m.pm_deg >= t.phase_margin_deg - PM_TOL;
            let ok_gm = c.m.gm_db >= t.gain_margin_db;
            if c.stable && ok_pm && ok_gm {
                return Ok((Some(c), None));
            }
            let score = if c.stable {
                (c.m.pm_deg - t.phase_margin_deg).min(c.m.gm_db - t.gain_margin_db)
            } else {
                -1e6
            };
            if best.as_ref().is_none_or(|(s, _)| score > *s) {
                best = Some((score, c));
            }
        }
        Ok((None, best.map(|(_, c)| c)))
    }
}

fn to_axis_design(c: &Candidate, fc: f64) -> AxisDesign {
    AxisDesign {
        gains: c.gains,
        crossover_hz: if c.m.crossover_hz.is_finite() {
            c.m.crossover_hz
        } else {
            fc
        },
        phase_margin_deg: c.m.pm_deg,
        gain_margin_db: c.m.gm_db,
    }
}

/// Propose PID gains (and decoupling) for a square continuous plant sampled at `dt`.
///
/// See the module docs for the loop model, the decoupling rule, the design and
/// how margins are measured. With `target.crossover_hz = Some(f)` every axis is
/// designed at `f` (must be in `(0, Nyquist/2)` and at least
/// [`UNSTABLE_FACTOR`] x the fastest unstable pole of the channel); with `None`
/// the highest crossover in `[max(2.5 x unstable pole, Nyquist/3000), Nyquist/10]`
/// (80 log-spaced candidates) meeting both margins with a stable axis loop is
/// chosen. Finally the full MIMO closed loop must have spectral radius < 1.
pub fn propose(plant: &Plant, dt: f64, target: Target) -> Result<Proposal, TuneError> {
    check_dt(dt)?;
    let m = check_plant(plant)?;
    if !(target.phase_margin_deg > 0.0 && target.phase_margin_deg < 90.0) {
        return Err(TuneError::InvalidParameter(format!(
            "phase margin target {} deg; must be in (0, 90)",
            target.phase_margin_deg
        )));
    }
    if !(target.gain_margin_db >= 0.0 && target.gain_margin_db.is_finite()) {
        return Err(TuneError::InvalidParameter(format!(
            "gain margin target {} dB; must be finite and >= 0",
            target.gain_margin_db
        )));
    }
    let nyq = 0.5 / dt;
    if let Some(fc) = target.crossover_hz {
        if !(fc.is_finite() && fc > 0.0) {
            return Err(TuneError::InvalidParameter(format!(
                "crossover {fc} Hz; must be finite and > 0"
            )));
        }
        if fc >= nyq / 2.0 {
            return Err(TuneError::CrossoverTooHigh {
                requested_hz: fc,
                limit_hz: nyq / 2.0,
            });
        }
    }
    let (ad, b0, b1) = c2d_latency(&plant.a, &plant.b, dt)?;
    let make = |d: Decoupling| {
        let (te, tu) = transforms(m, d);
        AxisPlant {
            ad: ad.clone(),
            bv: (&b0 + &b1) * &tu,
            b0: &b0 * &tu,
            b1: &b1 * &tu,
            ke: te * &plant.c,
        }
    };
    let decoupling = match target.decoupling {
        Some(d) => {
            check_decoupling(m, d)?;
            d
        }
        None if m == 2 => {
            let none = interaction_index(&make(Decoupling::None), dt);
            let tr = interaction_index(&make(Decoupling::TranslationRotation), dt);
            if none > COUPLED && tr < 0.5 * none {
                Decoupling::TranslationRotation
            } else {
                Decoupling::None
            }
        }
        None => Decoupling::None,
    };
    let ap = make(decoupling);
    let (te, tu) = transforms(m, decoupling);
    let grid = super::spectral::log_freqs(nyq * 1e-5, nyq, GRID_POINTS);
    let mut axes = Vec::with_capacity(m);
    for axis in 0..m {
        let pole = fastest_unstable_pole_hz(&plant.a, &(&plant.b * &tu), &(&te * &plant.c), axis)?;
        let required = UNSTABLE_FACTOR * pole;
        let mut pgrid = Vec::with_capacity(grid.len());
        for &f in &grid {
            pgrid.push(ap.channel_with_delay(dt, f, axis).ok_or_else(|| {
                TuneError::Numerical(format!(
                    "plant has a pole on the unit circle at {f} Hz (e.g. an undamped mode); add damping"
                ))
            })?);
        }
        let hidden = hidden_unstable(&ad, &ap.bv, &ap.ke, axis)?;
        let ctx = AxisCtx {
            ap: &ap,
            axis,
            dt,
            grid: grid.clone(),
            pgrid,
            hidden,
        };
        let design = match target.crossover_hz {
            Some(fc) => {
                if fc < required {
                    return Err(TuneError::CrossoverBelowUnstablePole {
                        axis,
                        crossover_hz: fc,
                        pole_hz: pole,
                        required_hz: required,
                    });
                }
                match ctx.design(fc, &target)? {
                    (Some(c), _) => to_axis_design(&c, fc),
                    (None, best) => {
                        return Err(TuneError::MarginsNotMet {
                            axis,
                            crossover_hz: fc,
                            phase_margin_deg: best.as_ref().map_or(f64::NAN, |c| c.m.pm_deg),
                            gain_margin_db: best.as_ref().map_or(f64::NAN, |c| c.m.gm_db),
                        });
                    }
                }
            }
            None => {
                let hi = nyq / 10.0;
                let lo = required.max(nyq / 3000.0);
                if lo >= hi {
                    return Err(TuneError::NoFeasibleCrossover {
                        axis,
                        searched_hz: (lo, hi),
                        best_crossover_hz: f64::NAN,
                        best_phase_margin_deg: f64::NAN,
                        best_gain_margin_db: f64::NAN,
                    });
                }
                let cands = super::spectral::log_freqs(lo, hi, 80);
                let mut found = None;
                let mut best: Option<(f64, f64, Margins)> = None;
                for &fc in cands.iter().rev() {
                    match ctx.design(fc, &target)? {
                        (Some(c), _) => {
                            found = Some(to_axis_design(&c, fc));
                            break;
                        }
                        (None, Some(c)) => {
                            let s = if c.stable {
                                (c.m.pm_deg - target.phase_margin_deg)
                                    .min(c.m.gm_db - target.gain_margin_db)
                            } else {
                                -1e6
                            };
                            if best.as_ref().is_none_or(|(bs, _, _)| s > *bs) {
                                best = Some((s, fc, c.m));
                            }
                        }
                        (None, None) => {}
                    }
                }
                match found {
                    Some(d) => d,
                    None => {
                        return Err(TuneError::NoFeasibleCrossover {
                            axis,
                            searched_hz: (lo, hi),
                            best_crossover_hz: best.as_ref().map_or(f64::NAN, |b| b.1),
                            best_phase_margin_deg: best.as_ref().map_or(f64::NAN, |b| b.2.pm_deg),
                            best_gain_margin_db: best.as_ref().map_or(f64::NAN, |b| b.2.gm_db),
                        });
                    }
                }
            }
        };
        axes.push(design);
    }
    let mut proposal = Proposal {
        decoupling,
        axes,
        closed_loop_spectral_radius: f64::NAN,
    };
    let ev = eigenvalues(closed_loop_matrix(plant, dt, &proposal)?)?;
    let r = radius(&ev);
    if r.is_nan() || r >= 1.0 {
        return Err(TuneError::ClosedLoopUnstable { spectral_radius: r });
    }
    proposal.closed_loop_spectral_radius = r;
    Ok(proposal)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn msd() -> Plant {
        let (m, wn, zeta) = (1.0, 2.0 * PI * 10.0, 0.05);
        Plant {
            a: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -wn * wn, -2.0 * zeta * wn]),
            b: DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / m]),
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        }
    }

    /// Beam on two parallel motors at +-l, sensors at the motors. Translation has a
    /// negative spring (unstable pole 3 Hz), rotation a 8 Hz spring. Motor 2 is 5 %
    /// stronger and the centre of mass is 5 mm off-centre.
    fn pilm() -> Plant {
        let (mass, inertia, l, off) = (2.0, 0.02, 0.1, 0.005);
        let (pu, wr) = (2.0 * PI * 3.0, 2.0 * PI * 8.0);
        let (k1, k2) = (1.0, 1.05);
        Plant {
            a: DMatrix::from_row_slice(
                4,
                4,
                &[
                    0.0,
                    1.0,
                    0.0,
                    0.0,
                    pu * pu,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    0.0,
                    0.0,
                    -wr * wr,
                    -2.0 * 0.02 * wr,
                ],
            ),
            b: DMatrix::from_row_slice(
                4,
                2,
                &[
                    0.0,
                    0.0,
                    k1 / mass,
                    k2 / mass,
                    0.0,
                    0.0,
                    (l + off) * k1 / inertia,
                    (-l + off) * k2 / inertia,
                ],
            ),
            c: DMatrix::from_row_slice(2, 4, &[1.0, 0.0, l, 0.0, 1.0, 0.0, -l, 0.0]),
        }
    }

    /// x-y stage: springs at 2 Hz (zeta 0.8), b = 0.0158 m/s^2 per V, plus a 5 Hz
    /// yaw mode weakly excited by both motors and seen in both outputs (metres * scale),
    /// with a sign pattern that translation/rotation coordinates would make worse.
    fn maps(scale: f64) -> Plant {
        let (w, z, bb) = (2.0 * PI * 2.0, 0.8, 0.0158);
        let (wy, zy) = (2.0 * PI * 5.0, 0.02);
        let mut a = DMatrix::zeros(6, 6);
        for (k, (wk, zk)) in [(w, z), (w, z), (wy, zy)].iter().enumerate() {
            a[(2 * k, 2 * k + 1)] = 1.0;
            a[(2 * k + 1, 2 * k)] = -wk * wk;
            a[(2 * k + 1, 2 * k + 1)] = -2.0 * zk * wk;
        }
        let mut b = DMatrix::zeros(6, 2);
        b[(1, 0)] = bb;
        b[(3, 1)] = bb;
        b[(5, 0)] = 0.5 * bb; // yaw, rad/s^2 per V: both motors torque the same way
        b[(5, 1)] = 0.5 * bb;
        let mut c = DMatrix::zeros(2, 6);
        c[(0, 0)] = scale;
        c[(1, 2)] = scale;
        c[(0, 4)] = 0.01 * scale; // 10 mm lever arm
        c[(1, 4)] = -0.01 * scale;
        Plant { a, b, c }
    }

    fn target(fc: Option<f64>) -> Target {
        Target {
            crossover_hz: fc,
            ..Target::default()
        }
    }

    fn assert_margins(p: &Proposal) {
        for (i, a) in p.axes.iter().enumerate() {
            assert!(
                a.phase_margin_deg >= 45.0 - PM_TOL,
                "axis {i} PM {}",
                a.phase_margin_deg
            );
            assert!(a.gain_margin_db >= 6.0, "axis {i} GM {}", a.gain_margin_db);
        }
        assert!(p.closed_loop_spectral_radius < 1.0);
    }

    #[test]
    fn c2d_matches_closed_form() {
        // Double integrator: Ad = [[1, T], [0, 1]], Bd = [T^2/2, T].
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let (ad, bd) = c2d(&a, &b, 0.01).expect("c2d");
        assert!((ad[(0, 1)] - 0.01).abs() < 1e-15 && (ad[(0, 0)] - 1.0).abs() < 1e-15);
        assert!((bd[0] - 5e-5).abs() < 1e-17 && (bd[1] - 0.01).abs() < 1e-16);
        // First-order stiff: exp(-1000 * 0.1) with heavy squaring.
        let a = DMatrix::from_row_slice(1, 1, &[-1000.0]);
        let b = DMatrix::from_row_slice(1, 1, &[1000.0]);
        let (ad, bd) = c2d(&a, &b, 0.01).expect("c2d");
        assert!((ad[(0, 0)] - (-10.0f64).exp()).abs() < 1e-15);
        assert!((bd[(0, 0)] - (1.0 - (-10.0f64).exp())).abs() < 1e-12);
        // Oscillator vs analytic rotation.
        let w = 2.0 * PI * 10.0;
        let a = DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]);
        let (ad, _) = c2d(&a, &DMatrix::zeros(2, 1), 0.3).expect("c2d");
        assert!(
            (ad[(0, 0)] - (w * 0.3).cos()).abs() < 1e-10,
            "{}",
            ad[(0, 0)]
        );
        assert!((ad[(0, 1)] - (w * 0.3).sin()).abs() < 1e-10);
    }

    #[test]
    fn pid_state_space_matches_law_and_transfer_function() {
        let g = Gains {
            kp: 3.0,
            ki: 40.0,
            kd: 0.05,
            derivative_filter_s: 0.002,
        };
        let (ac, bc, cc, dc) = pid_state_space(&g, DT);
        // Difference equations as on the target vs state space.
        let (a, b) = pid_ab(&g, DT);
        let (mut i, mut d, mut ep) = (0.0, 0.0, 0.0);
        let mut x = DVector::zeros(3);
        for k in 0..50 {
            let e = ((k * 37) % 11) as f64 - 5.0;
            i += DT * e;
            d = a * d + b * (e - ep);
            ep = e;
            let u = g.kp * e + g.ki * i + d;
            let us = cc.dot(&x) + dc * e;
            x = &ac * &x + &bc * e;
            assert!(
                (u - us).abs() < 1e-12 * (1.0 + u.abs()),
                "k {k}: {u} vs {us}"
            );
        }
        // Transfer function used in the design vs state space.
        for f in [0.3, 12.0, 170.0, 499.0] {
            let w = 2.0 * PI * f * DT;
            let z = C64::new(w.cos(), w.sin());
            let zi_a = DMatrix::<C64>::identity(3, 3) * z - ac.map(|v| C64::new(v, 0.0));
            let xs = zi_a
                .lu()
                .solve(&bc.map(|v| C64::new(v, 0.0)))
                .expect("solve");
            let ss: C64 = (0..3).map(|k| xs[k] * cc[k]).sum::<C64>() + dc;
            assert!(
                (ss - pid_response(&g, DT, f)).norm() < 1e-9 * ss.norm(),
                "{f}"
            );
        }
    }

    #[test]
    fn msd_target_40hz() {
        let p = propose(&msd(), DT, target(Some(40.0))).expect("propose");
        let a = p.axes[0];
        eprintln!(
            "MSD 40 Hz: {:?} radius {:.5}",
            a, p.closed_loop_spectral_radius
        );
        assert!((a.phase_margin_deg - 45.0).abs() < 3.0);
        assert!(a.gain_margin_db >= 6.0);
        assert!((a.crossover_hz - 40.0).abs() < 0.5);
        assert_eq!(p.decoupling, Decoupling::None);
        assert!(p.closed_loop_spectral_radius < 1.0);
        // Independent check of the loop at the reported crossover.
        let l = pid_response(&a.gains, DT, a.crossover_hz) * {
            let (ad, b0, b1) = c2d_latency(&msd().a, &msd().b, DT).expect("c2d");
            let ap = AxisPlant {
                ad,
                bv: &b0 + &b1,
                b0,
                b1,
                ke: msd().c,
            };
            ap.channel_with_delay(DT, a.crossover_hz, 0).expect("resp")
        };
        assert!((l.norm() - 1.0).abs() < 1e-6);
        assert!((wrap180(l.arg().to_degrees() + 180.0) - 45.0).abs() < 1e-3);
        let ev = closed_loop_eigenvalues(&msd(), DT, &p);
        assert_eq!(ev.len(), 2 + 1 + 3);
    }

    #[test]
    fn msd_search() {
        let p = propose(&msd(), DT, Target::default()).expect("propose");
        let a = p.axes[0];
        eprintln!(
            "MSD search: {:?} radius {:.5}",
            a, p.closed_loop_spectral_radius
        );
        assert!(
            a.crossover_hz > 10.0 && a.crossover_hz <= 50.0 + 1e-6,
            "{}",
            a.crossover_hz
        );
        assert_margins(&p);
    }

    #[test]
    fn pilm_decouples_and_refuses_slow_crossover() {
        let plant = pilm();
        let p = propose(&plant, DT, Target::default()).expect("propose");
        eprintln!("PILM: {:?}", p);
        assert_eq!(p.decoupling, Decoupling::TranslationRotation);
        assert_margins(&p);
        // Translation sees the unstable pole, so its crossover exceeds 2.5 x 3 Hz.
        assert!(p.axes[0].crossover_hz > 7.5);
        let ev = closed_loop_eigenvalues(&plant, DT, &p);
        assert!(radius(&ev) < 1.0);
        // Explicit motor coordinates are strongly coupled: the rule prefers T/R.
        let (ad, bd) = c2d(&plant.a, &plant.b, DT).expect("c2d");
        let zero = DMatrix::zeros(bd.nrows(), bd.ncols());
        let none = interaction_index(
            &AxisPlant {
                ad: ad.clone(),
                bv: bd.clone(),
                b0: bd.clone(),
                b1: zero.clone(),
                ke: plant.c.clone(),
            },
            DT,
        );
        let (te, tu) = transforms(2, Decoupling::TranslationRotation);
        let tr = interaction_index(
            &AxisPlant {
                ad,
                bv: &bd * &tu,
                b0: bd * &tu,
                b1: zero,
                ke: te * &plant.c,
            },
            DT,
        );
        eprintln!("PILM interaction index: motor {none:.3}, T/R {tr:.3}");
        assert!(none > 0.5 && tr < 0.2);

        let e = propose(&plant, DT, target(Some(5.0))).unwrap_err();
        eprintln!("{e}");
        match e {
            TuneError::CrossoverBelowUnstablePole {
                axis: 0, pole_hz, ..
            } => {
                assert!((pole_hz - 3.0).abs() < 1e-6, "{pole_hz}")
            }
            other => panic!("wrong error {other}"),
        }
        // Motor coordinates with a slow crossover: one motor channel owns the
        // pole (the rule refuses it) or, designed anyway, misses the margins.
        let t = Target {
            crossover_hz: Some(6.0),
            decoupling: Some(Decoupling::None),
            ..Target::default()
        };
        let e = propose(&plant, DT, t).unwrap_err().to_string();
        assert!(
            e.contains("unstable open-loop pole") || e.contains("meets the margins"),
            "{e}"
        );
    }

    #[test]
    fn maps_stage_conditioning() {
        let p = propose(&maps(1.0), DT, Target::default()).expect("propose");
        eprintln!("MAPS: {:?}", p);
        assert_eq!(p.decoupling, Decoupling::None);
        assert_margins(&p);
        assert!(p.axes[0].gains.kp > 1e5, "{}", p.axes[0].gains.kp);
        // Same stage with outputs in micrometres: gains scale by exactly 1e-6 and the
        // closed loop is similar, so eigenvalues must agree.
        let pu = propose(&maps(1e6), DT, Target::default()).expect("propose um");
        for (a, b) in p.axes.iter().zip(&pu.axes) {
            let r = b.gains.kp * 1e6 / a.gains.kp;
            assert!((r - 1.0).abs() < 1e-9, "{r}");
            assert!((b.gains.kd * 1e6 / a.gains.kd - 1.0).abs() < 1e-9);
        }
        let (e1, e2) = (
            closed_loop_eigenvalues(&maps(1.0), DT, &p),
            closed_loop_eigenvalues(&maps(1e6), DT, &pu),
        );
        assert!(
            (radius(&e1) - radius(&e2)).abs() < 1e-9,
            "{} {}",
            radius(&e1),
            radius(&e2)
        );
        // Unbalanced vs balanced eigen-solve of the ~1e6-gain loop agree.
        let mcl = closed_loop_matrix(&maps(1.0), DT, &p).expect("matrix");
        let raw = nalgebra::linalg::Schur::try_new(mcl, f64::EPSILON, 100_000)
            .expect("schur")
            .complex_eigenvalues();
        let rr = raw.iter().map(|z| z.norm()).fold(0.0, f64::max);
        assert!((rr - radius(&e1)).abs() < 1e-8, "{rr} vs {}", radius(&e1));
    }

    /// The `pilm` preset's model (config/pilm.toml): translation with a
    /// negative spring, a stiff damped yaw mode at ~60 Hz.
    #[test]
    fn pilm_preset_gets_stable_gains_with_the_margins() {
        let plant = Plant {
            a: DMatrix::from_row_slice(
                4,
                4,
                &[
                    0.0,
                    0.0,
                    1.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    450.0,
                    65.25,
                    -2.5,
                    0.0,
                    3262.5,
                    -141649.24087568672,
                    0.0,
                    -226.19467105846508,
                ],
            ),
            b: DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 0.0, 0.0, 20.0, 18.0, 145.0, -139.5]),
            c: DMatrix::from_row_slice(2, 4, &[1.0, 0.145, 0.0, 0.0, 1.0, -0.155, 0.0, 0.0]),
        };
        let p = propose(&plant, DT, Target::default()).unwrap_or_else(|e| panic!("{e}"));
        eprintln!("{p:?}");
        assert_margins(&p);
        assert!(p.closed_loop_spectral_radius < 1.0);
    }

    #[test]
    fn errors_named() {
        let mut p = msd();
        p.c = DMatrix::zeros(2, 2);
        assert_eq!(
            propose(&p, DT, Target::default()).unwrap_err(),
            TuneError::NotSquare {
                inputs: 1,
                outputs: 2
            }
        );
        let e = propose(&msd(), DT, target(Some(250.0))).unwrap_err();
        assert!(
            matches!(e, TuneError::CrossoverTooHigh { limit_hz, .. } if limit_hz == 250.0),
            "{e}"
        );
        assert!(e.to_string().contains("Nyquist/2"));
        let e = propose(&msd(), -1.0, Target::default()).unwrap_err();
        assert!(matches!(e, TuneError::InvalidParameter(_)), "{e}");
        let t = Target {
            decoupling: Some(Decoupling::TranslationRotation),
            ..Target::default()
        };
        let e = propose(&msd(), DT, t).unwrap_err();
        assert!(e.to_string().contains("2-input 2-output"), "{e}");
        let mut p = msd();
        p.a[(1, 0)] = f64::NAN;
        assert!(matches!(
            propose(&p, DT, Target::default()).unwrap_err(),
            TuneError::NonFinite(_)
        ));
        // Margins impossible: 80 deg phase margin at 200 Hz with a 1 ms delay.
        let t = Target {
            crossover_hz: Some(200.0),
            phase_margin_deg: 80.0,
            ..Target::default()
        };
        let e = propose(&msd(), DT, t).unwrap_err();
        assert!(matches!(e, TuneError::MarginsNotMet { axis: 0, .. }), "{e}");
        // Search impossible: 60 dB gain margin.
        let t = Target {
            gain_margin_db: 60.0,
            ..Target::default()
        };
        let e = propose(&msd(), DT, t).unwrap_err();
        assert!(matches!(e, TuneError::NoFeasibleCrossover { .. }), "{e}");
        eprintln!("{e}");
        // Inconsistent proposal: no eigenvalues, matrix says why.
        let good = propose(&msd(), DT, target(Some(40.0))).expect("propose");
        assert!(closed_loop_eigenvalues(&pilm(), DT, &good).is_empty());
        assert!(matches!(
            closed_loop_matrix(&pilm(), DT, &good),
            Err(TuneError::Dimension(_))
        ));
    }
}
