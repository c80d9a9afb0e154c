//! Feedforward model predictive control with realistic constraints
//! (chapter 3, figure 3.2, eqs. 3.1-3.7).
//!
//! The FF-MPC runs its own nominal copy of the closed loop (plant and
//! feedback cascade, the "whole system" of eq. 3.2, see
//! [`super::WholeSystem`]) and, every sample, chooses the feedforward
//! signals `u3`, `u4` (`ff_s` here) of the next `n` samples:
//!
//! ```text
//! min  sum_k W_k (y1 + y2 - r)(k)^2 + eps |u|^2 + rho sum_g s_g      eqs. 3.3, 3.7
//! s.t. -(1 + s_g) L_g <= H_g [u; xi] <= (1 + s_g) L_g,  s_g >= 0      eq. 3.4
//! ```
//!
//! with the lifted prediction (eq. 3.1 via [`crate::mpc::prediction::lift`]) of
//! the positions at `k = 1..n` and the drives at `k = 0..n-1`,
//! `W = diag(0 (n_d times), 1, ..)` (eq. 3.7), and the rows `H_g` of eq. 3.4:
//! acceleration `H_a` and velocity `H_v` (backward differences of the
//! motor position), stroke, moving mean `H_m` over `mean-window` samples,
//! drive, and drive rate `H_v u <= v2 = i2 / (Kp Cp)` (piezo current). The
//! "compensation vector `R`" of eq. 3.4 is the history those filters reach
//! back into (past positions, the last drive, the part of the mean window
//! before the horizon); it is part of the exogenous vector `xi` together
//! with the state `x0`, the reference `r(0..n)` and the repetitive outputs.
//! Only the first element is applied (receding horizon).
//!
//! Choices the text leaves open, and why:
//! * Positions are predicted from `k = 1` (the strictly proper plant cannot
//!   change `y(0)`); `W` zeroes the first `n_d` of them. With this indexing
//!   the section 3.2 statement holds on the `fts` preset: `n_d` < 2 (its two
//!   unstable piezo zeros) diverges, `n_d >= 2` converges.
//! * Constraints are soft with one slack per group and an exact (linear)
//!   penalty: when the hard problem is feasible the solution is the same,
//!   and when the horizon is too short to avoid a violation the controller
//!   still commands the least-violating plan instead of failing.
//! * Limits are tightened by `margin` and by one encoder count as the
//!   quantity sees it (`res` for stroke and mean, `2 res / dt` for the
//!   velocity, `4 res / dt^2` for the acceleration), so that the real loop,
//!   which tracks quantised measurements (up to one count below the truth),
//!   stays inside the untightened limits. The piezo's mean limit (10 nm)
//!   is only ten of its 1 nm counts.
//! * An input weight `eps` makes the optimum unique and well conditioned:
//!   with two inputs and one tool-tip output the split between the stages
//!   is free wherever no limit is active, and the last inputs of the
//!   horizon reach no weighted output, so `Q` has `eps` as 22 of its 47
//!   eigenvalues. The preset's 0.1 um^2/V^2 costs little tracking (see
//!   `config/controller-fts.toml`) and fixes the plan to ~1e-7 V, so that
//!   the on-line solver and Clarabel can be compared.
//! * The QPs depend on the profile and the nominal model only, not on the
//!   measurements (a feedforward, figure 3.2): the same sequence of QPs is
//!   solved in the daemon and in the in-process experiment.
//! * Errors are scaled to micrometres and every constraint row to its limit,
//!   so the QP's numbers are O(1).
//!
//! Everything is allocated in [`FfMpc::new`]; [`FfMpc::prepare`] and
//! [`FfMpc::advance`] only overwrite preallocated vectors.

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};

use super::loops::Repetitive;
use super::system::{FtsConfig, Limit, Quantity, WholeSystem};
use crate::mpc::backend::{Horizon, QpBackend, SolveReport};
use crate::mpc::prediction::lift;

/// Errors are expressed in micrometres inside the QP.
const ERROR_SCALE: f64 = 1e6;
/// Quadratic weight of the slacks (keeps Q positive definite).
const SLACK_QUADRATIC: f64 = 1e-3;

/// One constraint group of eq. 3.4 as the QP sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Group {
    /// The limit (untightened).
    pub limit: Limit,
    /// Position of the stage among the active stages.
    pub active_index: usize,
    /// The tightened limit the QP uses.
    pub tightened: f64,
}

/// The QP of one sample: `min 1/2 z'Qz + q'z  s.t.  Gz <= h`. `Q` and `G`
/// are constant; `q` and `h` are rewritten by [`FfMpc::prepare`].
#[derive(Clone, Debug, PartialEq)]
pub struct QpData {
    /// Quadratic cost.
    pub Q: DMatrix<f64>,
    /// Linear cost.
    pub q: DVector<f64>,
    /// Inequality matrix.
    pub G: DMatrix<f64>,
    /// Inequality bound.
    pub h: DVector<f64>,
}

impl QpData {
    /// Write the whole problem into `backend`'s storage (after it was
    /// built, and whenever `Q` or `G` change: never, for the FF-MPC).
    pub fn load(&self, backend: &mut dyn QpBackend) {
        let mut d = backend.data();
        d.Q.copy_from(&self.Q);
        d.G.copy_from(&self.G);
        d.q.copy_from(&self.q);
        d.h.copy_from(&self.h);
    }

    /// Write this sample's `q` and `h` into `backend`'s storage.
    pub fn load_sample(&self, backend: &mut dyn QpBackend) {
        let mut d = backend.data();
        d.q.copy_from(&self.q);
        d.h.copy_from(&self.h);
    }

    /// Solve this sample on `backend` (its `Q`, `G` loaded): `q` and `h`
    /// copied in, the solution copied out to `z`.
    pub fn solve_on(&self, backend: &mut dyn QpBackend, z: &mut DVector<f64>) -> SolveReport {
        self.load_sample(backend);
        let r = backend.solve();
        z.as_mut_slice().copy_from_slice(backend.solution());
        r
    }

    /// A backend for problems of this shape as the `solver` section says,
    /// warm-started from the previous plan shifted along `horizon` when
    /// given, with `Q` and `G` loaded.
    pub fn backend<D: crate::mpc::backend::SolverDefaults>(
        &self,
        solver: &crate::mpc::backend::SolverConfig<D>,
        deadlines: bool,
        horizon: Option<Horizon>,
    ) -> Result<Box<dyn QpBackend>, crate::qp::SettingsError> {
        let shape = crate::mpc::backend::Shape {
            horizon,
            constant_matrices: true,
        };
        let mut b =
            crate::mpc::backend::backend(solver, self.q.len(), self.h.len(), deadlines, shape)?;
        self.load(b.as_mut());
        Ok(b)
    }
}

/// An affine function of the decision `u` and the exogenous vector `xi`.
#[derive(Clone, Debug)]
struct Row {
    z: DVector<f64>,
    xi: DVector<f64>,
}

impl Row {
    fn zeros(nz: usize, nxi: usize) -> Self {
        Self {
            z: DVector::zeros(nz),
            xi: DVector::zeros(nxi),
        }
    }
    fn add(&mut self, a: f64, o: &Row) {
        self.z.axpy(a, &o.z, 1.0);
        self.xi.axpy(a, &o.xi, 1.0);
    }
}

/// Layout of the exogenous vector `xi`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Layout {
    nx: usize,
    r: usize,
    d: usize,
    y_prev: usize,
    u_prev: usize,
    mean_past: usize,
    len: usize,
}

/// The FF-MPC: its QP (constant parts built once) and its nominal model.
#[derive(Debug)]
pub struct FfMpc {
    n: usize,
    nd: usize,
    ns: usize,
    dt: f64,
    mean_window: usize,
    ws: WholeSystem,
    groups: Vec<Group>,
    layout: Layout,
    /// The QP of the current sample.
    pub qp: QpData,
    q_map: DMatrix<f64>,
    q_const: DVector<f64>,
    h_map: DMatrix<f64>,
    h_const: DVector<f64>,
    /// Unconstrained prediction pieces for tests: positions of stage s at
    /// k = 0..n as rows over (u, xi).
    pos_z: DMatrix<f64>,
    pos_xi: DMatrix<f64>,
    xi: DVector<f64>,
    // Nominal closed loop.
    x: DVector<f64>,
    x_next: DVector<f64>,
    w: DVector<f64>,
    y: DVector<f64>,
    reps: Vec<Option<Repetitive>>,
    pos_hist: Vec<Box<[f64]>>,
    /// Per stage, the sum of the positions at lags `1..mean_window`,
    /// kept up to date in [`FfMpc::advance`] (summing the 1000-sample
    /// window of the preset afresh every tick was a third of the `fts`
    /// tick).
    window_sum: Vec<RunningSum>,
    tick: usize,
    y_prev: Vec<f64>,
    u_prev: Vec<f64>,
}

impl FfMpc {
    /// Build the FF-MPC for the active stages of `cfg` (indices into
    /// `cfg.stages`, slowest first) with look-ahead `nd`.
    pub fn new(cfg: &FtsConfig, active: &[usize], nd: usize) -> Self {
        let f = &cfg.ffmpc;
        let (n, dt, mw_len) = (f.horizon, cfg.dt, cfg.mean_window);
        let ws = cfg.whole_system(active);
        let ns = active.len();
        let (nx, mw, pw) = (ws.n(), 2 * ns + 1, 2 * ns);
        let lifted = lift(&ws.a, &ws.b, &ws.c, &ws.d, n + 1);
        let layout = {
            let r = nx;
            let d = r + n + 1;
            let y_prev = d + ns * (n + 1);
            let u_prev = y_prev + ns;
            let mean_past = u_prev + ns;
            Layout {
                nx,
                r,
                d,
                y_prev,
                u_prev,
                mean_past,
                len: mean_past + ns * n,
            }
        };
        let nu = ns * n;
        let nxi = layout.len;
        // Lifted row of output `o` at step k over (u, xi).
        let lifted_row = |o: usize, k: usize| {
            let row = k * pw + o;
            let mut out = Row::zeros(nu, nxi);
            for t in 0..ns {
                for j in 0..n {
                    out.z[t * n + j] = lifted.h[(row, j * mw + t)];
                }
            }
            for j in 0..nx {
                out.xi[j] = lifted.x[(row, j)];
            }
            for j in 0..=n {
                out.xi[layout.r + j] = lifted.h[(row, j * mw + ns)];
                for t in 0..ns {
                    out.xi[layout.d + t * (n + 1) + j] = lifted.h[(row, j * mw + ns + 1 + t)];
                }
            }
            out
        };
        let pos: Vec<Vec<Row>> = (0..ns)
            .map(|s| (0..=n).map(|k| lifted_row(s, k)).collect())
            .collect();
        let drive: Vec<Vec<Row>> = (0..ns)
            .map(|s| (0..n).map(|k| lifted_row(ns + s, k)).collect())
            .collect();
        let unit = |idx: usize| {
            let mut r = Row::zeros(nu, nxi);
            r.xi[idx] = 1.0;
            r
        };
        // Constraint groups and their rows.
        let mut groups = Vec::new();
        for (ai, &s) in active.iter().enumerate() {
            let res = cfg.plant.outputs[cfg.stages[s].axis].resolution;
            for limit in cfg.limits(s) {
                // The loop tracks the quantised measurement, which lies up to
                // one count below the true position: the true position
                // quantities can differ from the plan by that much.
                let count = match limit.quantity {
                    Quantity::Stroke | Quantity::Mean => res,
                    Quantity::Velocity => 2.0 * res / dt,
                    Quantity::Acceleration => 4.0 * res / (dt * dt),
                    Quantity::Drive | Quantity::DriveRate => 0.0,
                };
                groups.push(Group {
                    limit,
                    active_index: ai,
                    tightened: limit.value * (1.0 - f.margin) - count,
                });
            }
        }
        let ng = groups.len();
        let nz = nu + ng;
        let m = 2 * ng * n + ng;
        let mut G = DMatrix::zeros(m, nz);
        let mut h_map = DMatrix::zeros(m, nxi);
        let mut h_const = DVector::zeros(m);
        for (g, grp) in groups.iter().enumerate() {
            let s = grp.active_index;
            let p = |k: isize| -> Row {
                if k < 0 {
                    unit(layout.y_prev + s)
                } else {
                    pos[s][k as usize].clone()
                }
            };
            let u = |k: isize| -> Row {
                if k < 0 {
                    unit(layout.u_prev + s)
                } else {
                    drive[s][k as usize].clone()
                }
            };
            for i in 0..n {
                let k = i as isize + 1;
                let mut row = Row::zeros(nu, nxi);
                match grp.limit.quantity {
                    Quantity::Stroke => row.add(1.0, &p(k)),
                    // eq. 3.4 H_v: backward difference / dt.
                    Quantity::Velocity => {
                        row.add(1.0 / dt, &p(k));
                        row.add(-1.0 / dt, &p(k - 1));
                    }
                    // eq. 3.4 H_a: second backward difference / dt^2.
                    Quantity::Acceleration => {
                        row.add(1.0 / (dt * dt), &p(k));
                        row.add(-2.0 / (dt * dt), &p(k - 1));
                        row.add(1.0 / (dt * dt), &p(k - 2));
                    }
                    // eq. 3.4 H_m: moving mean over the last mean-window samples.
                    Quantity::Mean => {
                        let mwf = mw_len as f64;
                        let first = k - mw_len as isize + 1;
                        for j in first.max(0)..=k {
                            row.add(1.0 / mwf, &p(j));
                        }
                        if first < 0 {
                            row.add(1.0 / mwf, &unit(layout.mean_past + s * n + i));
                        }
                    }
                    Quantity::Drive => row.add(1.0, &u(i as isize)),
                    // v2 = i2 / (Kp Cp): the drive's backward difference / dt.
                    Quantity::DriveRate => {
                        row.add(1.0 / dt, &u(i as isize));
                        row.add(-1.0 / dt, &u(i as isize - 1));
                    }
                }
                let l = grp.tightened;
                let (up, lo) = (2 * g * n + i, (2 * g + 1) * n + i);
                for j in 0..nu {
                    G[(up, j)] = row.z[j] / l;
                    G[(lo, j)] = -row.z[j] / l;
                }
                G[(up, nu + g)] = -1.0;
                G[(lo, nu + g)] = -1.0;
                for j in 0..nxi {
                    h_map[(up, j)] = -row.xi[j] / l;
                    h_map[(lo, j)] = row.xi[j] / l;
                }
                h_const[up] = 1.0;
                h_const[lo] = 1.0;
            }
            G[(2 * ng * n + g, nu + g)] = -1.0;
        }
        // Objective, eqs. 3.3 and 3.7, errors in um.
        let mut Q = DMatrix::zeros(nz, nz);
        let mut q_map = DMatrix::zeros(nz, nxi);
        let mut q_const = DVector::zeros(nz);
        let sc2 = ERROR_SCALE * ERROR_SCALE;
        for k in 1..=n {
            if k - 1 < nd {
                continue;
            }
            let mut e = Row::zeros(nu, nxi);
            for s in 0..ns {
                e.add(1.0, &pos[s][k]);
            }
            e.xi[layout.r + k] -= 1.0;
            Q.view_mut((0, 0), (nu, nu)).ger(sc2, &e.z, &e.z, 1.0);
            q_map.view_mut((0, 0), (nu, nxi)).ger(sc2, &e.z, &e.xi, 1.0);
        }
        for j in 0..nu {
            Q[(j, j)] += f.input_weight;
        }
        for g in 0..ng {
            Q[(nu + g, nu + g)] = SLACK_QUADRATIC;
            q_const[nu + g] = f.slack_penalty;
        }
        let mut pos_z = DMatrix::zeros(ns * (n + 1), nu);
        let mut pos_xi = DMatrix::zeros(ns * (n + 1), nxi);
        for s in 0..ns {
            for k in 0..=n {
                pos_z
                    .row_mut(s * (n + 1) + k)
                    .copy_from(&pos[s][k].z.transpose());
                pos_xi
                    .row_mut(s * (n + 1) + k)
                    .copy_from(&pos[s][k].xi.transpose());
            }
        }
        let reps = cfg.repetitive(active);
        Self {
            n,
            nd,
            ns,
            dt,
            mean_window: mw_len,
            groups,
            layout,
            qp: QpData {
                Q,
                q: DVector::zeros(nz),
                G,
                h: DVector::zeros(m),
            },
            q_map,
            q_const,
            h_map,
            h_const,
            pos_z,
            pos_xi,
            xi: DVector::zeros(nxi),
            x: DVector::zeros(nx),
            x_next: DVector::zeros(nx),
            w: DVector::zeros(mw),
            y: DVector::zeros(pw),
            reps,
            pos_hist: (0..ns)
                .map(|_| vec![0.0; mw_len].into_boxed_slice())
                .collect(),
            window_sum: vec![RunningSum::default(); ns],
            tick: 0,
            y_prev: vec![0.0; ns],
            u_prev: vec![0.0; ns],
            ws,
        }
    }

    /// Horizon `n`.
    pub fn horizon(&self) -> usize {
        self.n
    }
    /// Look-ahead `n_d`.
    pub fn look_ahead(&self) -> usize {
        self.nd
    }
    /// Active stages.
    pub fn stages(&self) -> usize {
        self.ns
    }
    /// Decision variables `(feedforward samples, slacks)`.
    pub fn sizes(&self) -> (usize, usize, usize) {
        (self.qp.q.len(), self.qp.h.len(), self.ns * self.n)
    }
    /// How the QP moves one sample along the horizon (for shifted warm
    /// starts): the feedforward plan is one block of `n` per stage, the rows
    /// two blocks (upper, lower) per constraint group; the slacks and their
    /// bounds follow.
    pub fn horizon_layout(&self) -> Horizon {
        Horizon::blocks(self.n, self.ns, 2 * self.groups.len())
    }

    /// The constraint groups, in QP order.
    pub fn groups(&self) -> &[Group] {
        &self.groups
    }
    /// The whole system the FF-MPC predicts.
    pub fn whole_system(&self) -> &WholeSystem {
        &self.ws
    }
    /// Sampling period.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Back to rest at sample 0.
    pub fn reset(&mut self) {
        self.x.fill(0.0);
        for r in self.reps.iter_mut().flatten() {
            r.reset();
        }
        for h in &mut self.pos_hist {
            h.fill(0.0);
        }
        self.window_sum.fill(RunningSum::default());
        self.tick = 0;
        self.y_prev.fill(0.0);
        self.u_prev.fill(0.0);
    }

    fn past_position(&self, s: usize, lag: usize) -> f64 {
        // Position `lag` samples before the current one (0 before the start).
        if lag == 0 || lag > self.tick || lag > self.mean_window {
            return 0.0;
        }
        self.pos_hist[s][(self.tick - lag) % self.mean_window]
    }

    /// Write this sample's `q` and `h` for the reference `r[0..=n]` (from
    /// the current sample on; shorter slices hold their last value).
    pub fn prepare(&mut self, r: &[f64]) {
        let (n, l) = (self.n, self.layout);
        self.xi.rows_mut(0, l.nx).copy_from(&self.x);
        for j in 0..=n {
            self.xi[l.r + j] = r.get(j).or(r.last()).copied().unwrap_or(0.0);
        }
        for s in 0..self.ns {
            for j in 0..=n {
                self.xi[l.d + s * (n + 1) + j] =
                    self.reps[s].as_ref().map_or(0.0, |rc| rc.predict(j));
            }
            self.xi[l.y_prev + s] = self.y_prev[s];
            self.xi[l.u_prev + s] = self.u_prev[s];
            // Mean rows k = 1..n: the window part before the horizon,
            // samples k - m + 1 ..= -1 relative to now.
            let m = self.mean_window;
            let mut sum = self.window_sum[s].value();
            for k in 1..=n {
                // Window of row k starts at k - m + 1: lag m - k drops out.
                if m > k {
                    sum -= self.past_position(s, m - k);
                    self.xi[l.mean_past + s * n + k - 1] = if m > k + 1 { sum } else { 0.0 };
                } else {
                    self.xi[l.mean_past + s * n + k - 1] = 0.0;
                }
            }
        }
        self.qp.q.copy_from(&self.q_const);
        self.qp.q.gemv(1.0, &self.q_map, &self.xi, 1.0);
        self.qp.h.copy_from(&self.h_const);
        self.qp.h.gemv(1.0, &self.h_map, &self.xi, 1.0);
    }

    /// Apply the first element of the plan `z` (feedforward of every active
    /// stage, written into `ff`) to the nominal model and move to the next
    /// sample.
    pub fn advance(&mut self, z: &DVector<f64>, ff: &mut [f64]) {
        let (n, ns) = (self.n, self.ns);
        for s in 0..ns {
            ff[s] = z[s * n];
            self.w[s] = z[s * n];
            self.w[ns + 1 + s] = self.xi[self.layout.d + s * (n + 1)];
        }
        self.w[ns] = self.xi[self.layout.r];
        self.y.gemv(1.0, &self.ws.c, &self.x, 0.0);
        self.y.gemv(1.0, &self.ws.d, &self.w, 1.0);
        let mut e = self.w[ns];
        for s in 0..ns {
            e -= self.y[s];
            if let Some(rc) = &mut self.reps[s] {
                rc.push(self.w[ns + 1 + s], e);
            }
            let m = self.mean_window;
            if m > 1 {
                // Lags 1..m next tick: this position in, lag m - 1 out.
                let out = self.past_position(s, m - 1);
                self.window_sum[s].add(self.y[s]);
                self.window_sum[s].add(-out);
            }
            self.pos_hist[s][self.tick % m] = self.y[s];
            self.y_prev[s] = self.y[s];
            self.u_prev[s] = self.y[ns + s];
        }
        self.x_next.gemv(1.0, &self.ws.a, &self.x, 0.0);
        self.x_next.gemv(1.0, &self.ws.b, &self.w, 1.0);
        std::mem::swap(&mut self.x, &mut self.x_next);
        self.tick += 1;
    }

    /// Predicted positions of stage `s` at `k = 0..=n` for the decision `z`
    /// (after [`Self::prepare`]), into `out`.
    pub fn predicted_positions(&self, s: usize, z: &DVector<f64>, out: &mut [f64]) {
        let nu = self.ns * self.n;
        for k in 0..=self.n {
            let row = s * (self.n + 1) + k;
            let mut v = self.pos_xi.row(row).dot(&self.xi.transpose());
            for j in 0..nu {
                v += self.pos_z[(row, j)] * z[j];
            }
            out[k] = v;
        }
    }

    /// The current nominal state of the whole system.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// The largest slack of a solution (0: every limit met in the plan).
    pub fn max_slack(&self, z: &DVector<f64>) -> f64 {
        let nu = self.ns * self.n;
        (nu..z.len()).map(|i| z[i]).fold(0.0, f64::max)
    }
}

/// A sum kept up to date by additions, with Neumaier's compensation, so
/// that a window sum updated every tick for hours stays within round-off
/// of the sum taken afresh.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct RunningSum {
    sum: f64,
    compensation: f64,
}

impl RunningSum {
    fn add(&mut self, x: f64) {
        let t = self.sum + x;
        self.compensation += if self.sum.abs() >= x.abs() {
            (self.sum - t) + x
        } else {
            (x - t) + self.sum
        };
        self.sum = t;
    }

    fn value(&self) -> f64 {
        self.sum + self.compensation
    }
}

#[cfg(test)]
mod tests {
    use super::RunningSum;

    #[test]
    fn a_window_sum_kept_by_additions_matches_the_sum_taken_afresh() {
        // A 1000-sample window over 200k samples of a signal whose values
        // span five decades: the running sum stays at round-off of the
        // fresh one (an uncompensated one drifts by ~1e-12 here).
        let x = |t: usize| 1e-6 * ((t as f64 * 0.37).sin() + 1e-5 * (t % 7) as f64) + 3e-6;
        let w = 1000;
        let mut s = RunningSum::default();
        for t in 0..200_000 {
            s.add(x(t));
            if t >= w {
                s.add(-x(t - w));
            }
            if t % 9973 == 0 || t == 199_999 {
                let lo = t.saturating_sub(w - 1);
                let fresh: f64 = (lo..=t).map(x).sum();
                assert!(
                    (s.value() - fresh).abs() <= 1e-15 * fresh.abs().max(1e-12) * 8.0,
                    "t {t}: running {} fresh {fresh}",
                    s.value()
                );
            }
        }
    }
}
