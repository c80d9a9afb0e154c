//! The time-optimal contour-tracking QP of sections 4.3-4.6.
//!
//! # Prediction
//!
//! The loop (plant under the daemon's own feedback, [`ClosedLoop`]) is
//! predicted over `n` samples `t_j ... t_j + (n - 1) dt` with the condensed
//! matrices of section 4.4, `y = H1 r + X1 x0`, `u = H2 r - R2`. The
//! reference is down-sampled (section 4.6): it is the linear interpolation
//! `r = S_d r~` of `nd` nodes `alpha` samples apart
//! ([`super::downsample`]); `alpha = 1` is the full
//! horizon.
//!
//! # Decision variables: `[delta_tau; r]`
//!
//! `delta_tau` is the parameter step from the nodal point `tau_bar` to the
//! foot point of the predicted position on the linearised contour (eq. 4.8):
//! `delta_tau_j = g_j . (y_j - S(tau_bar_j))` with `g = S' / |S'|^2`. As
//! printed, eq. 4.9 constrains `Q_p (K_tau + K_v delta_tau - y)`, but the
//! projection `Q_p` onto the normal annihilates `K_v = S'`, so nothing
//! would tie `tau` to the stage. Defining `delta_tau` as the foot point
//! makes the monotonic-feed constraint (4.10) say the stage's projected
//! progress never goes backwards and `tau <= tau_max` bound how far it gets.
//! Being affine in `r`, `delta_tau` is substituted out: the QP's variables
//! are the reference nodes (scaled, see below) and three slacks, and
//! `delta_tau` is recovered from the solution (the nodal points of the next
//! tick, figure 4.3).
//!
//! # QP
//!
//! Variables `z = [z_r (2 nd); s_f, s_c, s_v]`, `r~_j = rbar_j + eps z_r,j`:
//! the change of node `j`'s reference from `rbar_j`, the previous
//! solution's node `j`, in units of the contour bound `eps`. The solver
//! then works on small changes with constraint rows whose right-hand sides
//! are of order one (its tolerances are relative to `|q|` and `|h|`; in
//! absolute coordinates the free response is micrometres from the plan),
//! and its previous point, last tick's change, predicts this tick's. Objective (eq. 4.11 plus
//! regularisation):
//!
//! ```text
//! w_end |y_(n-1) - S(tau_max)|^2 / eps^2                   eq. 4.11: end position to S(tau_max)
//! + w_smooth sum_j |r~_j+1 - r~_j|^2 / eps^2               unique, smooth plans (eq. 4.11 alone
//! + w_anchor |r~_0 - r_hint|^2 / eps^2                      fixes only the end position)
//! + rho_1 (s_f + s_c + s_v) + rho_2 / 2 |s|^2              exact penalty on state-constraint slack
//! ```
//!
//! Constraints, every row divided by its bound (so `h` is about 1):
//!
//! ```text
//! sigma_j (tau_(j-1) - tau_j) <= s_f,  j >= 1                 eq. 4.10 monotonic feed
//! sigma (tau_(nd-1) - tau_max) <= s_f                          eq. 4.10 tau_max
//! |n_j . (S(tau_bar_j) - y_j)| <= eps / k_c + s_c eps, j >= 1 eq. 4.9 contour error band
//! |D_p y|_j,axis <= v_max / k_v + s_v v_max                  eq. 4.7 axis velocity
//! |u|_j,input <= u_max / k_u,  all nodes (hard)               eq. 4.6 drive
//! s >= 0
//! ```
//!
//! `sigma_j = |S'(tau_bar_j)| / eps` turns parameter steps into arc length
//! in units of `eps`. The state constraints (feed, contour, velocity) get
//! slacks because with model error or noise the first samples of the
//! horizon are not controllable: a hard bound there makes the QP infeasible
//! exactly when correction is needed. The drive is always reachable (the
//! feedback's `Dc` is invertible), so it stays hard. Node 0 (the present:
//! `y_0` is measured, not chosen) carries only drive rows.
//!
//! `k_c, k_v, k_u` are the inter-sample tightenings of eqs. 4.12-4.14:
//! with constraints checked only at the nodes, a node bound of
//! `h / (K_s + beta_dt / beta_DT)`, `K_s = 1 - dt / DT`, keeps the samples
//! between nodes within `h` (`beta` from the loop's step response of each
//! constrained output; factors below 1 mean no tightening is needed).
//!
//! Only the feed and contour rows of `G` change from tick to tick (they
//! depend on the nodal points); `Q`, the velocity, drive and slack rows are
//! constant and written once.

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector, Dim, Matrix, StorageMut, U1};

use super::tighten::{self, Tightening};
use crate::mpc::backend::Horizon;
use crate::mpc::prediction::{ClosedLoop, ClosedLoopLifted, lift};
use crate::path::{Linearised, Point, Spline};
use crate::qp::active_set::{Combinations, Series, Shift};
use crate::validate::Invalid;

/// Limits of section 4.5 (table 4.2 for the MAPS preset).
#[derive(Clone, Debug, PartialEq)]
pub struct ContourLimits {
    /// Contour error bound `eps` (length).
    pub contour: f64,
    /// Axis velocity bound `v_max` (length / s), per contour axis.
    pub velocity: f64,
    /// Drive bound `u_max` per plant input (input unit).
    pub drive: Vec<f64>,
}

/// Objective weights (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContourWeights {
    /// `w_end`: eq. 4.11's distance of the end position to `S(tau_max)`.
    pub end: f64,
    /// `w_smooth`: squared differences of consecutive reference nodes.
    pub smooth: f64,
    /// `w_anchor`: first node to the previous plan's next reference.
    pub anchor: f64,
    /// `rho_1`: linear slack penalty (exact penalty when large enough).
    pub slack_linear: f64,
    /// `rho_2`: quadratic slack penalty.
    pub slack_quadratic: f64,
}

impl Default for ContourWeights {
    fn default() -> Self {
        Self {
            end: 1.0,
            smooth: 1e-2,
            anchor: 1e-2,
            slack_linear: 1e3,
            slack_quadratic: 1e2,
        }
    }
}

/// What the contour QP is built from.
#[derive(Clone, Debug, PartialEq)]
pub struct ContourQpSpec {
    /// Sample period, s.
    pub dt: f64,
    /// Steps the horizon spans: `n = steps + 1` samples, the first being
    /// the present.
    pub horizon_steps: usize,
    /// Down-sampling ratio `alpha` (1: every sample is a node).
    pub alpha: usize,
    /// Limits.
    pub limits: ContourLimits,
    /// Objective weights.
    pub weights: ContourWeights,
    /// Apply the inter-sample tightening of eqs. 4.12-4.14.
    pub tighten: bool,
    /// The plant outputs that span the contour plane (x, y).
    pub axes: [usize; 2],
    /// Samples after the present constrained at the full rate before the
    /// nodes take over (at most `alpha - 1`): the loop executes only the
    /// first sample of each plan, so these must hold the bounds exactly
    /// rather than through the nodes' interpolation.
    pub dense_samples: usize,
}

/// The three slack variables.
pub const SLACKS: usize = 3;

/// Terms of a feed row as a combination (see [`ContourQp::combinations`]):
/// two nodes' positions on two axes, and the slack. Its slot is its row.
const COMBINATION_TERMS: usize = 5;

/// One row's terms: `(basis row, coefficient)`, unused ones `(0, 0.0)`.
type Terms = [(usize, f64); COMBINATION_TERMS];

/// The data of one tick that the QP depends on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TickInput {
    /// Nodal points `tau_bar_j`, one per node; entry 0 is the foot point of
    /// the measured position.
    pub nodal: Vec<f64>,
    /// `tau_max` (eq. 4.10).
    pub tau_max: f64,
    /// The reference the previous plan had for this tick (anchor).
    pub r_hint: Point,
    /// `rbar_j`: the previous solution's reference of every node (the
    /// variables are the change from it).
    pub reference: Vec<Point>,
}

/// The contour QP: set-up data and per-tick assembly. Assembly writes into
/// caller-owned matrices of any nalgebra storage and allocates nothing.
///
/// State constraints are imposed at the *constraint points*: the first
/// `dense_samples` samples after the present, at the full rate, and every
/// node after them. The loop executes only the first sample of every plan;
/// constrained only at the nodes, the plan would keep its first samples
/// fast and "brake" on paper at the first node, re-planned every tick.
/// Point 0 is the present.
#[derive(Clone, Debug)]
pub struct ContourQp {
    spec: ContourQpSpec,
    spline: Spline,
    /// Samples `n`.
    n: usize,
    /// Nodes `nd` (reference variables per axis).
    nd: usize,
    /// Sample index of every constraint point.
    points: Vec<usize>,
    /// Plant outputs, inputs, loop states.
    p: usize,
    m_in: usize,
    nx: usize,
    /// Contour-axis positions at the points: row `2 i + a` (times eps).
    ypos: DMatrix<f64>,
    xpos: DMatrix<f64>,
    /// Contour-axis velocities at the points: row `2 i + a`.
    yvel: DMatrix<f64>,
    xvel: DMatrix<f64>,
    /// Drive at the points: row `m i + k`.
    ydrv: DMatrix<f64>,
    xdrv: DMatrix<f64>,
    /// Contributions of the held (non-contour) references.
    fix_pos: DVector<f64>,
    fix_vel: DVector<f64>,
    fix_drv: DVector<f64>,
    /// Responses at the points to each output's reference held constant
    /// over the horizon (for `set_held`).
    unit_pos: DMatrix<f64>,
    unit_vel: DMatrix<f64>,
    unit_drv: DMatrix<f64>,
    tightening: Tightening,
    /// Translation of the contour (a contour relative to the start).
    shift: Point,
    // Per-tick state.
    lin: Vec<Linearised>,
    pos_free: DVector<f64>,
    vel_free: DVector<f64>,
    drv_free: DVector<f64>,
    /// `rbar` of this tick's input, `[x_0, y_0, x_1, ...]`.
    rbar: DVector<f64>,
    /// The feed and contour rows of `G` as combinations: the basis (`Ypos`,
    /// then a unit row per slack; see [`ContourQp::combinations`]) and
    /// each row's terms this tick.
    basis: DMatrix<f64>,
    terms: Vec<Terms>,
    /// `c_i = tau_bar_i + g_i . (P_i - S_i)`: the foot parameter of the free
    /// response at point `i`.
    c: Vec<f64>,
    s_max: Point,
}

/// Row offsets of the constraint families (`np` constraint points).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowLayout {
    /// Monotonic feed rows (`np - 1`) then the `tau_max` row.
    pub feed: usize,
    /// Contour rows, `2 (np - 1)`: upper then lower bound per point.
    pub contour: usize,
    /// Velocity rows, `4 np`: the velocity over `[k, k + 1]` at every point
    /// (point 0 included: with a derivative term the feedback moves `y_1`
    /// with this tick's reference, so the executed velocity is partly
    /// chosen now).
    pub velocity: usize,
    /// Drive rows, `2 m np`.
    pub drive: usize,
    /// Slack sign rows, 3.
    pub slack: usize,
    /// Total rows `m`.
    pub total: usize,
}

/// `S_d (x) I_channels` (time-major), the down-sampling operator of
/// section 4.6.
pub(crate) fn interpolation(n: usize, alpha: usize, channels: usize) -> DMatrix<f64> {
    super::downsample::interpolation_matrix_channels(n, alpha, channels)
        .expect("n >= 1 and alpha >= 1 are validated")
}

impl ContourQp {
    /// Build the QP for `lp` (the loop) with its feedback and `spline`.
    pub fn new(
        spec: ContourQpSpec,
        lp: &ClosedLoop,
        feedback: (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        spline: &Spline,
    ) -> Result<Self, Invalid> {
        let p = lp.c.nrows();
        let m_in = lp.cu.nrows();
        let nx = lp.n();
        Self::validate(&spec, p, m_in)?;
        let eps = spec.limits.contour;
        let n = spec.horizon_steps + 1;
        let alpha = spec.alpha;
        let nd = super::downsample::coarse_len(n, alpha);
        let dense = spec.dense_samples.min(alpha - 1).min(n - 1);
        let mut points: Vec<usize> = (0..=dense).collect();
        points.extend((1..nd).map(|j| (j * alpha).min(n - 1)));
        points.dedup();
        let npts = points.len();
        let lifted = ClosedLoopLifted::new(lp, feedback, n);
        let drive = lift(&lp.a, &lp.b, &lp.cu, &lp.du, n);
        // Contour-axis references of the nodes -> every output's reference
        // at every sample (other outputs: 0 here, their held value enters
        // through set_held).
        let sd = interpolation(n, alpha, 1);
        let mut s_r = DMatrix::zeros(n * p, 2 * nd);
        for i in 0..n {
            for j in 0..nd {
                for (a, &ax) in spec.axes.iter().enumerate() {
                    s_r[(i * p + ax, 2 * j + a)] = sd[(i, j)];
                }
            }
        }
        let y_full = &lifted.h1 * &s_r; // (n p) x (2 nd)
        let u_full = &drive.h * &s_r; // (n m) x (2 nd)
        // Unit responses of each output's reference held over the horizon.
        let mut hold = DMatrix::zeros(n * p, p);
        for i in 0..n {
            for o in 0..p {
                hold[(i * p + o, o)] = 1.0;
            }
        }
        let y_hold = &lifted.h1 * &hold;
        let u_hold = &drive.h * &hold;

        let mut ypos = DMatrix::zeros(2 * npts, 2 * nd);
        let mut xpos = DMatrix::zeros(2 * npts, nx);
        let mut yvel = DMatrix::zeros(2 * npts, 2 * nd);
        let mut xvel = DMatrix::zeros(2 * npts, nx);
        let mut ydrv = DMatrix::zeros(m_in * npts, 2 * nd);
        let mut xdrv = DMatrix::zeros(m_in * npts, nx);
        let mut unit_pos = DMatrix::zeros(2 * npts, p);
        let mut unit_vel = DMatrix::zeros(2 * npts, p);
        let mut unit_drv = DMatrix::zeros(m_in * npts, p);
        for (i, &k) in points.iter().enumerate() {
            // Velocity by forward difference from the point, backward at the end.
            let (k0, k1) = if k + 1 < n { (k, k + 1) } else { (k - 1, k) };
            for (a, &ax) in spec.axes.iter().enumerate() {
                let row = 2 * i + a;
                let (r, r0, r1) = (k * p + ax, k0 * p + ax, k1 * p + ax);
                ypos.row_mut(row).copy_from(&(y_full.row(r) * eps));
                xpos.row_mut(row).copy_from(&lifted.x1.row(r));
                unit_pos.row_mut(row).copy_from(&y_hold.row(r));
                yvel.row_mut(row)
                    .copy_from(&((y_full.row(r1) - y_full.row(r0)) * (eps / spec.dt)));
                xvel.row_mut(row)
                    .copy_from(&((lifted.x1.row(r1) - lifted.x1.row(r0)) / spec.dt));
                unit_vel
                    .row_mut(row)
                    .copy_from(&((y_hold.row(r1) - y_hold.row(r0)) / spec.dt));
            }
            for k_in in 0..m_in {
                let (row, r) = (m_in * i + k_in, k * m_in + k_in);
                ydrv.row_mut(row).copy_from(&(u_full.row(r) * eps));
                xdrv.row_mut(row).copy_from(&drive.x.row(r));
                unit_drv.row_mut(row).copy_from(&u_hold.row(r));
            }
        }
        let tightening = if spec.tighten {
            tighten::factors(lp, spec.alpha, &spec.axes, spec.dt)
        } else {
            Tightening::NONE
        };
        let mut qp = Self {
            spline: spline.clone(),
            n,
            nd,
            points,
            p,
            m_in,
            nx,
            ypos,
            xpos,
            yvel,
            xvel,
            ydrv,
            xdrv,
            fix_pos: DVector::zeros(2 * npts),
            fix_vel: DVector::zeros(2 * npts),
            fix_drv: DVector::zeros(m_in * npts),
            unit_pos,
            unit_vel,
            unit_drv,
            tightening,
            shift: Point::zeros(),
            lin: vec![Linearised::default(); npts],
            pos_free: DVector::zeros(2 * npts),
            vel_free: DVector::zeros(2 * npts),
            drv_free: DVector::zeros(m_in * npts),
            rbar: DVector::zeros(2 * nd),
            basis: DMatrix::zeros(0, 0),
            terms: Vec::new(),
            c: vec![0.0; npts],
            s_max: Point::zeros(),
            spec,
        };
        let (nz, _) = qp.dims();
        let mut basis = DMatrix::zeros(2 * npts + SLACKS, nz);
        basis
            .view_mut((0, 0), (2 * npts, 2 * nd))
            .copy_from(&qp.ypos);
        for k in 0..SLACKS {
            basis[(2 * npts + k, qp.slack0() + k)] = 1.0;
        }
        qp.basis = basis;
        qp.terms = vec![[(0, 0.0); COMBINATION_TERMS]; qp.layout().velocity];
        let zero = [0.0; shared_msgs::MAX_AXES];
        qp.set_held(&zero[..p]);
        Ok(qp)
    }

    fn validate(spec: &ContourQpSpec, p: usize, m_in: usize) -> Result<(), Invalid> {
        let eps = spec.limits.contour;
        if !(spec.dt.is_finite() && spec.dt > 0.0) {
            return Err(Invalid::new("dt", spec.dt, "a period > 0 s"));
        }
        if !(1..=2000).contains(&spec.horizon_steps) {
            return Err(Invalid::new(
                "horizon",
                spec.horizon_steps,
                "1 to 2000 steps",
            ));
        }
        if spec.alpha == 0 || spec.alpha > spec.horizon_steps {
            return Err(Invalid::new(
                "downsample",
                spec.alpha,
                format!("1 to the horizon's {} steps", spec.horizon_steps),
            ));
        }
        if !(eps.is_finite() && eps > 0.0) {
            return Err(Invalid::new("contour-bound", eps, "a length > 0"));
        }
        let v = spec.limits.velocity;
        if !(v.is_finite() && v > 0.0) {
            return Err(Invalid::new("velocity-bound", v, "a velocity > 0"));
        }
        if spec.limits.drive.len() != m_in
            || spec
                .limits
                .drive
                .iter()
                .any(|u| !(u.is_finite() && *u > 0.0))
        {
            return Err(Invalid::new(
                "drive-bound",
                format!("{:?}", spec.limits.drive),
                format!("{m_in} drive bounds > 0, one per plant input"),
            ));
        }
        if spec.axes[0] == spec.axes[1] || spec.axes.iter().any(|&a| a >= p) {
            return Err(Invalid::new(
                "axes",
                format!("{:?}", spec.axes),
                format!("two different plant outputs below {p}"),
            ));
        }
        let w = spec.weights;
        for (k, val) in [
            ("weights.end", w.end),
            ("weights.smooth", w.smooth),
            ("weights.anchor", w.anchor),
            ("weights.slack-linear", w.slack_linear),
            ("weights.slack-quadratic", w.slack_quadratic),
        ] {
            if !(val.is_finite() && val > 0.0) {
                return Err(Invalid::new(k, val, "a weight > 0"));
            }
        }
        Ok(())
    }

    /// Set the value the non-contour outputs' references hold (`held[o]`
    /// for every output `o`; the contour axes' entries are ignored). Called
    /// at reset; allocates nothing.
    pub fn set_held(&mut self, held: &[f64]) {
        let mut r = [0.0; shared_msgs::MAX_AXES];
        r[..self.p].copy_from_slice(&held[..self.p]);
        r[self.spec.axes[0]] = 0.0;
        r[self.spec.axes[1]] = 0.0;
        self.fix_pos.fill(0.0);
        self.fix_vel.fill(0.0);
        self.fix_drv.fill(0.0);
        for (o, &ro) in r.iter().enumerate().take(self.p) {
            self.fix_pos.axpy(ro, &self.unit_pos.column(o), 1.0);
            self.fix_vel.axpy(ro, &self.unit_vel.column(o), 1.0);
            self.fix_drv.axpy(ro, &self.unit_drv.column(o), 1.0);
        }
    }

    /// Translate the contour by `shift` (allocation-free).
    pub fn set_shift(&mut self, shift: Point) {
        self.shift = shift;
    }

    /// The translation in use.
    pub fn shift(&self) -> Point {
        self.shift
    }

    /// The (translated) contour point `S(tau)`.
    pub fn point(&self, tau: f64) -> Point {
        self.spline.point(tau) + self.shift
    }

    /// The (translated) contour linearised at `tau_bar` (eq. 4.8).
    pub fn linearise(&self, tau_bar: f64) -> Linearised {
        let mut l = Linearised::at(&self.spline, tau_bar);
        l.s += self.shift;
        l
    }

    /// `(variables, inequality rows)`.
    pub fn dims(&self) -> (usize, usize) {
        (2 * self.nd + SLACKS, self.layout().total)
    }

    /// Row offsets.
    pub fn layout(&self) -> RowLayout {
        let np = self.points.len();
        let feed = 0;
        let contour = feed + np;
        let velocity = contour + 2 * (np - 1);
        let drive = velocity + 4 * np;
        let slack = drive + 2 * self.m_in * np;
        RowLayout {
            feed,
            contour,
            velocity,
            drive,
            slack,
            total: slack + SLACKS,
        }
    }

    /// How the rows move one tick on, for shifted warm starts: when the
    /// constraint points are consecutive samples (no down-sampling of the
    /// points), the point `c + 1` of this tick constrains the sample the
    /// point `c` constrains next tick, so each family's rows move up by
    /// one point (feed, contour, velocity and drive rows; the `tau_max`
    /// and slack rows stay). With points further apart a tick moves them
    /// by a fraction of a point, and there is nothing to shift: `None`.
    /// The variables are not shifted: their origin is the previous plan
    /// as it was (see `ContourPlanner::begin`), so last tick's solution is
    /// already this tick's guess.
    pub fn horizon(&self) -> Option<Horizon> {
        let np = self.points.len();
        if np < 2 || self.points.windows(2).any(|w| w[1] != w[0] + 1) {
            return None;
        }
        let lay = self.layout();
        let series = |start, stride, stages| Series {
            start,
            stride,
            stages,
            blocks: 1,
        };
        let rows = Shift::of(
            &[
                series(lay.feed, 1, np - 1),
                series(lay.contour, 2, np - 1),
                series(lay.velocity, 4, np),
                series(lay.drive, 2 * self.m_in, np),
            ],
            lay.total,
        )
        .ok()?;
        Some(Horizon {
            plan: Shift::default(),
            rows,
        })
    }

    /// Samples `n` and nodes `nd`.
    pub fn samples_and_nodes(&self) -> (usize, usize) {
        (self.n, self.nd)
    }

    /// Sample index of every constraint point (the first is 0, the last
    /// `n - 1`).
    pub fn points(&self) -> &[usize] {
        &self.points
    }

    /// The spec it was built from.
    pub fn spec(&self) -> &ContourQpSpec {
        &self.spec
    }

    /// The contour (untranslated; see [`ContourQp::point`]).
    pub fn spline(&self) -> &Spline {
        &self.spline
    }

    /// Tightening factors in use.
    pub fn tightening_factors(&self) -> Tightening {
        self.tightening
    }

    /// Loop states expected in `x0`.
    pub fn loop_states(&self) -> usize {
        self.nx
    }

    /// Index of the first slack variable.
    fn slack0(&self) -> usize {
        2 * self.nd
    }

    fn eps(&self) -> f64 {
        self.spec.limits.contour
    }

    /// Tightening of point `i`: the samples of the first interval are
    /// constrained themselves, the nodes after it stand for the samples
    /// around them (eq. 4.14).
    fn factor(&self, i: usize, family: f64) -> f64 {
        if self.points[i] < self.spec.alpha.min(self.spec.dense_samples + 1) {
            1.0
        } else {
            family
        }
    }

    /// Write the constant parts: all of `Q`, and the velocity, drive and
    /// slack rows of `G`. Call once after building the problem.
    pub fn fill_constant<N: Dim, M: Dim, SQ, SG>(
        &self,
        Q: &mut Matrix<f64, N, N, SQ>,
        G: &mut Matrix<f64, M, N, SG>,
    ) where
        SQ: StorageMut<f64, N, N>,
        SG: StorageMut<f64, M, N>,
    {
        let (nz, _) = self.dims();
        let nd = self.nd;
        let np = self.points.len();
        let w = self.spec.weights;
        let eps = self.eps();
        Q.fill(0.0);
        // eq. 4.11: 2 w_end Ypos_last' Ypos_last (Ypos carries eps, the
        // objective is in units of eps^2).
        let last = 2 * (np - 1);
        for a in 0..2 {
            let row = self.ypos.row(last + a);
            for i in 0..2 * nd {
                for k in 0..2 * nd {
                    Q[(i, k)] += 2.0 * w.end * row[i] * row[k] / (eps * eps);
                }
            }
        }
        // Smoothness: 2 w_smooth D'D on each axis.
        for j in 0..nd - 1 {
            for a in 0..2 {
                let (i0, i1) = (2 * j + a, 2 * (j + 1) + a);
                Q[(i0, i0)] += 2.0 * w.smooth;
                Q[(i1, i1)] += 2.0 * w.smooth;
                Q[(i0, i1)] -= 2.0 * w.smooth;
                Q[(i1, i0)] -= 2.0 * w.smooth;
            }
        }
        // Anchor on node 0.
        for a in 0..2 {
            Q[(a, a)] += 2.0 * w.anchor;
        }
        let s0 = self.slack0();
        for k in 0..SLACKS {
            Q[(s0 + k, s0 + k)] = w.slack_quadratic;
        }

        let lay = self.layout();
        for r in lay.velocity..lay.total {
            for c in 0..nz {
                G[(r, c)] = 0.0;
            }
        }
        let vs = self.spec.limits.velocity;
        let mut row = lay.velocity;
        for i in 0..np {
            let vb = vs / self.factor(i, self.tightening.velocity);
            for a in 0..2 {
                for sign in [1.0, -1.0] {
                    for c in 0..2 * nd {
                        G[(row, c)] = sign * self.yvel[(2 * i + a, c)] / vb;
                    }
                    // Slack in units of the untightened bound.
                    G[(row, s0 + 2)] = -vs / vb;
                    row += 1;
                }
            }
        }
        for i in 0..np {
            for k in 0..self.m_in {
                let ub = self.spec.limits.drive[k] / self.factor(i, self.tightening.drive);
                for sign in [1.0, -1.0] {
                    for c in 0..2 * nd {
                        G[(row, c)] = sign * self.ydrv[(self.m_in * i + k, c)] / ub;
                    }
                    row += 1;
                }
            }
        }
        for k in 0..SLACKS {
            G[(lay.slack + k, s0 + k)] = -1.0;
        }
    }

    /// The feed and contour rows of `G` (rows `0 .. layout().velocity`)
    /// as combinations of the position prediction's rows, for a backend
    /// that takes them ([`Combinations`]): the basis is `Ypos` (row `2 i
    /// + a`: axis `a` of point `i`) and then one unit row per slack,
    /// [`Self::fill_tick`] writes the terms. Allocates.
    pub fn combinations(&self) -> Combinations {
        let rows = (0..self.layout().velocity).collect();
        Combinations::new(self.basis.clone(), rows, COMBINATION_TERMS)
            .expect("a finite basis, ascending rows")
    }

    /// Write this tick's `q`, the feed and contour rows of `G` (and their
    /// terms into `combos`, if given: see [`Self::combinations`]), and
    /// `h`, for loop state `x0` and `input` (one nodal point per
    /// constraint point). Allocates nothing.
    pub fn fill_tick<N: Dim, M: Dim, Sq, SG, Sh>(
        &mut self,
        x0: &DVector<f64>,
        input: &TickInput,
        q: &mut Matrix<f64, N, U1, Sq>,
        G: &mut Matrix<f64, M, N, SG>,
        h: &mut Matrix<f64, M, U1, Sh>,
        combos: Option<&mut Combinations>,
    ) where
        Sq: StorageMut<f64, N, U1>,
        SG: StorageMut<f64, M, N>,
        Sh: StorageMut<f64, M, U1>,
    {
        let nd = self.nd;
        let np = self.points.len();
        let eps = self.eps();
        let w = self.spec.weights;
        let lay = self.layout();
        let s0 = self.slack0();
        let (nz, _) = self.dims();
        // Free responses: the previous plan's reference (z = 0), held
        // references, initial state.
        self.pos_free.copy_from(&self.fix_pos);
        self.pos_free.gemv(1.0, &self.xpos, x0, 1.0);
        self.vel_free.copy_from(&self.fix_vel);
        self.vel_free.gemv(1.0, &self.xvel, x0, 1.0);
        self.drv_free.copy_from(&self.fix_drv);
        self.drv_free.gemv(1.0, &self.xdrv, x0, 1.0);
        // The banks carry eps (they map z); rbar is a length.
        self.rbar.fill(0.0);
        for (j, r) in input.reference.iter().enumerate() {
            self.rbar[2 * j] = r.x;
            self.rbar[2 * j + 1] = r.y;
        }
        self.pos_free.gemv(1.0 / eps, &self.ypos, &self.rbar, 1.0);
        self.vel_free.gemv(1.0 / eps, &self.yvel, &self.rbar, 1.0);
        self.drv_free.gemv(1.0 / eps, &self.ydrv, &self.rbar, 1.0);
        for i in 0..np {
            self.lin[i] = self.linearise(input.nodal[i]);
            let l = &self.lin[i];
            let pi = Point::new(self.pos_free[2 * i], self.pos_free[2 * i + 1]);
            self.c[i] = l.tau + l.delta_tau(&pi);
        }
        self.s_max = self.point(input.tau_max);

        // q: eq. 4.11 end term, anchor, slack.
        q.fill(0.0);
        let last = 2 * (np - 1);
        let e = [
            (self.pos_free[last] - self.s_max.x) / eps,
            (self.pos_free[last + 1] - self.s_max.y) / eps,
        ];
        for a in 0..2 {
            for c in 0..2 * nd {
                q[c] += 2.0 * w.end * self.ypos[(last + a, c)] / eps * e[a];
            }
        }
        let hint = (input.r_hint - input.reference[0]) / eps;
        q[0] -= 2.0 * w.anchor * hint.x;
        q[1] -= 2.0 * w.anchor * hint.y;
        // Smoothness of r~ = rbar + eps z: the linear part 2 w D'D rbar / eps.
        for j in 0..nd - 1 {
            let d = (input.reference[j + 1] - input.reference[j]) / eps;
            q[2 * j] -= 2.0 * w.smooth * d.x;
            q[2 * j + 1] -= 2.0 * w.smooth * d.y;
            q[2 * (j + 1)] += 2.0 * w.smooth * d.x;
            q[2 * (j + 1) + 1] += 2.0 * w.smooth * d.y;
        }
        for k in 0..SLACKS {
            q[s0 + k] = w.slack_linear;
        }

        // Feed rows: sigma_i (tau_(i-1) - tau_i) - s_f <= 0, tau_i = c_i + g_i' Ypos_i z;
        // contour rows: eps_i = n_i . (S_i - P_i) - n_i' Ypos_i z. Their
        // terms first (basis rows: 2 i + axis for point i, 2 np + k for
        // slack k), then G column by column, where it and the basis are
        // contiguous.
        let (pos, slack) = (|i: usize| (2 * i, 2 * i + 1), |k: usize| 2 * np + k);
        for i in 1..np {
            let sigma = self.lin[i].ds.norm() / eps;
            let row = lay.feed + i - 1;
            let (g0, g1) = (self.lin[i - 1].g, self.lin[i].g);
            let ((a0, a1), (b0, b1)) = (pos(i - 1), pos(i));
            self.terms[row] = [
                (a0, sigma * g0.x),
                (a1, sigma * g0.y),
                (b0, -sigma * g1.x),
                (b1, -sigma * g1.y),
                (slack(0), -1.0),
            ];
            h[row] = sigma * (self.c[i] - self.c[i - 1]);
        }
        {
            let i = np - 1;
            let sigma = self.lin[i].ds.norm() / eps;
            let row = lay.feed + np - 1;
            let (g, (a0, a1)) = (self.lin[i].g, pos(i));
            let none = (0, 0.0);
            self.terms[row] = [
                (a0, sigma * g.x),
                (a1, sigma * g.y),
                (slack(0), -1.0),
                none,
                none,
            ];
            h[row] = sigma * (input.tau_max - self.c[i]);
        }
        for i in 1..np {
            let cb = eps / self.factor(i, self.tightening.contour);
            let l = &self.lin[i];
            let pi = Point::new(self.pos_free[2 * i], self.pos_free[2 * i + 1]);
            let e0 = l.error(&pi);
            let row = lay.contour + 2 * (i - 1);
            let (nx, ny, (a0, a1)) = (l.normal.x / cb, l.normal.y / cb, pos(i));
            let (s, none) = ((slack(1), -eps / cb), (0, 0.0));
            self.terms[row] = [(a0, -nx), (a1, -ny), s, none, none];
            self.terms[row + 1] = [(a0, nx), (a1, ny), s, none, none];
            h[row] = 1.0 - e0 / cb;
            h[row + 1] = 1.0 + e0 / cb;
        }
        for c in 0..nz {
            let b = self.basis.column(c);
            for (r, t) in self.terms.iter().enumerate() {
                G[(lay.feed + r, c)] = t.iter().fold(0.0, |acc, &(k, a)| acc + a * b[k]);
            }
        }
        if let Some(cmb) = combos {
            for (r, t) in self.terms.iter().enumerate() {
                cmb.set(r, t);
            }
        }
        // Velocity and drive rows: constant G; h = 1 -/+ free / bound.
        let mut row = lay.velocity;
        for i in 0..np {
            let vb = self.spec.limits.velocity / self.factor(i, self.tightening.velocity);
            for a in 0..2 {
                let v0 = self.vel_free[2 * i + a] / vb;
                h[row] = 1.0 - v0;
                h[row + 1] = 1.0 + v0;
                row += 2;
            }
        }
        for i in 0..np {
            for k in 0..self.m_in {
                let ub = self.spec.limits.drive[k] / self.factor(i, self.tightening.drive);
                let u0 = self.drv_free[self.m_in * i + k] / ub;
                h[row] = 1.0 - u0;
                h[row + 1] = 1.0 + u0;
                row += 2;
            }
        }
        for k in 0..SLACKS {
            h[lay.slack + k] = 0.0;
        }
    }

    /// The reference of node `j` for solution `z` of the QP built from
    /// `input`.
    pub fn node_reference<N: Dim, S>(
        &self,
        input: &TickInput,
        z: &Matrix<f64, N, U1, S>,
        j: usize,
    ) -> Point
    where
        S: nalgebra::Storage<f64, N, U1>,
    {
        input.reference[j] + Point::new(z[2 * j], z[2 * j + 1]) * self.eps()
    }

    /// Predicted position at constraint point `i` for solution `z` (after
    /// `fill_tick`).
    pub fn point_position<N: Dim, S>(&self, z: &Matrix<f64, N, U1, S>, i: usize) -> Point
    where
        S: nalgebra::Storage<f64, N, U1>,
    {
        let mut p = Point::new(self.pos_free[2 * i], self.pos_free[2 * i + 1]);
        for c in 0..2 * self.nd {
            p.x += self.ypos[(2 * i, c)] * z[c];
            p.y += self.ypos[(2 * i + 1, c)] * z[c];
        }
        p
    }

    /// Predicted `tau` (foot point) at constraint point `i` for solution `z`.
    pub fn point_tau<N: Dim, S>(&self, z: &Matrix<f64, N, U1, S>, i: usize) -> f64
    where
        S: nalgebra::Storage<f64, N, U1>,
    {
        let l = &self.lin[i];
        l.tau + l.delta_tau(&self.point_position(z, i))
    }

    /// Predicted linearised contour error at constraint point `i` (eq. 4.9).
    pub fn point_contour_error<N: Dim, S>(&self, z: &Matrix<f64, N, U1, S>, i: usize) -> f64
    where
        S: nalgebra::Storage<f64, N, U1>,
    {
        self.lin[i].error(&self.point_position(z, i))
    }

    /// `S(tau_max)` of the last `fill_tick`.
    pub fn target(&self) -> Point {
        self.s_max
    }
}

#[cfg(test)]
#[path = "qp_tests.rs"]
pub(crate) mod tests;
