//! The tick-to-tick logic of the contour MPC around its QP: the observer
//! (eq. 4.5), the nodal points shifted from the previous solution (figure
//! 4.3), `tau_max` from a maximum feed (eq. 4.3's `f_max`), and the plan
//! kept for the fallback. Solver-agnostic: [`ContourPlanner::begin`] fills
//! the QP data, the caller solves, [`ContourPlanner::finish`] takes the
//! solution (or its absence) and produces the reference.
//!
//! # `tau_max`
//!
//! `f_max ~= dS/dtau(tau_max) (tau_max - tau(t_j + (n - 2) dt)) / dt`: the
//! end of the horizon may advance by at most one step of `f_max` past
//! where the previous plan ended. The objective pulls the end position
//! towards `S(tau_max)`, so the end of the plan runs ahead as fast as `f_max`
//! and the constraints allow, and the stage follows it. With no `f_max` the
//! feed is bounded by the axis velocity alone: `f = sqrt(2) v_max` (both
//! axes at their limit), which no feasible plan exceeds, so the objective
//! always has somewhere to go (a closed contour's `S(tau_end)` is its start:
//! `tau_max = tau_end` from the first tick would pull the stage backwards).
//!
//! Everything is allocated in [`ContourPlanner::new`]; `begin` and `finish`
//! allocate nothing.

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector, Dim, Matrix, StorageMut, U1};

use super::observer::LoopObserver;
use super::qp::{ContourQp, TickInput};
use crate::path::Point;
use crate::qp::active_set::Combinations;

/// Observer design noise levels (standard deviations).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserverNoise {
    /// Input (drive) disturbance, input unit.
    pub input: f64,
    /// Position measurement, length unit.
    pub position: f64,
}

/// What the planner decided this tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlanOutput {
    /// Reference per plant output.
    pub reference: [f64; shared_msgs::MAX_AXES],
    /// Contour parameter of the measured position's foot point.
    pub tau: f64,
    /// Linearised contour error of the measured position (eq. 4.8).
    pub contour_error: f64,
    /// Following the last feasible plan (no fresh solution this tick).
    pub fallback: bool,
    /// The contour is finished.
    pub done: bool,
    /// Following the fallback plan past its end: no plan is left.
    pub exhausted: bool,
}

/// Tick-to-tick state of the contour MPC.
#[derive(Clone, Debug)]
pub struct ContourPlanner {
    qp: ContourQp,
    observer: LoopObserver,
    /// Plant state at rest for a given output: `xp = E y`.
    rest: DMatrix<f64>,
    /// Feed bound for `tau_max` (length / s).
    feed: f64,
    p: usize,
    np: usize,
    nc: usize,
    x0: DVector<f64>,
    y: DVector<f64>,
    r: DVector<f64>,
    xp_rest: DVector<f64>,
    xc_zero: DVector<f64>,
    /// Plan of the last accepted solution, per sample from its tick.
    plan_r: Vec<Point>,
    plan_tau: Vec<f64>,
    /// Ticks since the plan was made (1 at the `begin` after it).
    offset: usize,
    input: TickInput,
    held: [f64; shared_msgs::MAX_AXES],
    start: Point,
    tau0: f64,
    started: bool,
    done: bool,
    fallbacks: u64,
    relative: bool,
    /// The next start resumes from the foot point of the measured position
    /// (after a fault) instead of starting the contour over.
    resuming: bool,
}

impl ContourPlanner {
    /// Planner for `qp`, with the plant `(ap, bp, cp)` and feedback of the
    /// loop, the observer noise design and an optional maximum feed.
    pub fn new(
        qp: ContourQp,
        (ap, bp, cp): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        feedback: (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        noise: ObserverNoise,
        f_max: Option<f64>,
        relative: bool,
    ) -> Self {
        let (np, p) = (ap.nrows(), cp.nrows());
        let nc = feedback.0.nrows();
        let observer = LoopObserver::new((ap, bp, cp), feedback, noise.input, noise.position);
        // At rest: (Ap - I) x = 0, Cp x = y, least norm.
        let mut k = DMatrix::zeros(np + p, np);
        k.view_mut((0, 0), (np, np))
            .copy_from(&(ap - DMatrix::identity(np, np)));
        k.view_mut((np, 0), (p, np)).copy_from(cp);
        let pinv = k
            .pseudo_inverse(1e-12)
            .unwrap_or_else(|_| DMatrix::zeros(np, np + p));
        let rest = pinv.columns(np, p).into_owned();
        let vmax = qp.spec().limits.velocity;
        let feed = f_max.unwrap_or(vmax * 2f64.sqrt());
        let (n, nd) = qp.samples_and_nodes();
        let npts = qp.points().len();
        let start = qp.spline().point(0.0);
        Self {
            observer,
            rest,
            feed,
            p,
            np,
            nc,
            x0: DVector::zeros(np + nc),
            y: DVector::zeros(p),
            r: DVector::zeros(p),
            xp_rest: DVector::zeros(np),
            xc_zero: DVector::zeros(nc),
            plan_r: vec![start; n],
            plan_tau: vec![0.0; n],
            offset: 0,
            input: TickInput {
                nodal: vec![0.0; npts],
                tau_max: 0.0,
                r_hint: start,
                reference: vec![start; nd],
            },
            held: [0.0; shared_msgs::MAX_AXES],
            start,
            tau0: 0.0,
            started: false,
            done: false,
            fallbacks: 0,
            relative,
            resuming: false,
            qp,
        }
    }

    /// The QP formulation.
    pub fn qp(&self) -> &ContourQp {
        &self.qp
    }

    /// Plant outputs the measurement carries.
    pub fn outputs(&self) -> usize {
        self.p
    }

    /// The feed bound behind `tau_max`.
    pub fn feed_bound(&self) -> f64 {
        self.feed
    }

    /// Ticks that followed the fallback plan since the reset.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// This tick's QP input (nodal points, `tau_max`).
    pub fn tick_input(&self) -> &TickInput {
        &self.input
    }

    /// Loop state the QP was built from this tick.
    pub fn loop_state(&self) -> &DVector<f64> {
        &self.x0
    }

    /// Restart: the next `begin` starts the contour from rest at the
    /// measured position. A relative planner translates the contour so that
    /// `S(0)` is there; otherwise the contour stays where its knots are (and
    /// the stage should already be at `S(0)`).
    pub fn reset(&mut self) {
        self.started = false;
        self.done = false;
        self.fallbacks = 0;
    }

    /// Restart after a fault: the next `begin` starts from rest at the
    /// measured position, on the contour where it stopped: the path
    /// parameter of the contour point nearest the stage, the reference the
    /// measured position (bumpless), the contour where the first start put
    /// it (a relative contour is not moved again).
    pub fn resume(&mut self) {
        let started_before = self.started || self.resuming;
        self.reset();
        self.resuming = started_before;
    }

    /// The path parameter of the contour point nearest `here`: a scan of
    /// the whole contour, then a few projections.
    fn nearest_tau(&self, here: Point) -> f64 {
        const SCAN: usize = 512;
        let end = self.tau_end();
        let mut best = (f64::INFINITY, 0.0);
        for k in 0..=SCAN {
            let t = end * k as f64 / SCAN as f64;
            let d = (self.qp.point(t) - here).norm_squared();
            if d < best.0 {
                best = (d, t);
            }
        }
        let mut tau = best.1;
        for _ in 0..3 {
            tau = (tau + self.qp.linearise(tau).delta_tau(&here)).clamp(0.0, end);
        }
        tau
    }

    /// Where the contour starts (after the shift of a relative start).
    pub fn start_point(&self) -> Point {
        self.start
    }

    fn tau_end(&self) -> f64 {
        self.qp.spline().tau_end()
    }

    /// Previous plan's `tau` at sample `i` from its tick, extrapolated past
    /// its end by at most one step of the feed bound per sample.
    fn plan_tau_at(&self, i: usize) -> f64 {
        let n = self.plan_tau.len();
        if i < n {
            return self.plan_tau[i];
        }
        let last = self.plan_tau[n - 1];
        let slope = if n > 1 {
            (last - self.plan_tau[n - 2]).max(0.0)
        } else {
            0.0
        };
        let speed = self.qp.spline().derivative(last, 1).norm();
        let feed_step = if speed > 0.0 {
            self.feed * self.qp.spec().dt / speed
        } else {
            0.0
        };
        (last + (i + 1 - n) as f64 * slope.min(feed_step)).min(self.tau_end())
    }

    fn plan_r_at(&self, i: usize) -> Point {
        self.plan_r[i.min(self.plan_r.len() - 1)]
    }

    /// Start of a tick: correct the observer with the measured outputs `y`
    /// (one per plant output), set the nodal points and `tau_max`, and
    /// write this tick's `q`, `G` (changing rows) and `h`. On the first tick
    /// after a reset, also initialise at rest at `y`.
    pub fn begin<N: Dim, M: Dim, Sq, SG, Sh>(
        &mut self,
        y: &[f64],
        q: &mut Matrix<f64, N, U1, Sq>,
        G: &mut Matrix<f64, M, N, SG>,
        h: &mut Matrix<f64, M, U1, Sh>,
        combos: Option<&mut Combinations>,
    ) where
        Sq: StorageMut<f64, N, U1>,
        SG: StorageMut<f64, M, N>,
        Sh: StorageMut<f64, M, U1>,
    {
        for (o, v) in self.y.iter_mut().zip(y) {
            *o = *v;
        }
        let axes = self.qp.spec().axes;
        if !self.started {
            self.started = true;
            self.held[..self.p].copy_from_slice(&y[..self.p]);
            let s0 = self.qp.spline().point(0.0);
            let here = Point::new(y[axes[0]], y[axes[1]]);
            let resuming = core::mem::take(&mut self.resuming);
            if !resuming {
                self.qp.set_shift(if self.relative {
                    here - s0
                } else {
                    Point::zeros()
                });
                self.start = self.qp.point(0.0);
            }
            self.qp.set_held(&self.held[..self.p]);
            self.xp_rest.gemv(1.0, &self.rest, &self.y, 0.0);
            self.observer.reset(&self.xp_rest, &self.xc_zero);
            let (r0, tau0) = if resuming {
                (here, self.nearest_tau(here))
            } else {
                (self.start, 0.0)
            };
            self.plan_r.fill(r0);
            self.plan_tau.fill(tau0);
            self.offset = 0;
            self.tau0 = tau0;
        } else {
            self.observer.correct(&self.y);
        }
        self.offset += 1;
        self.observer.state(&mut self.x0);
        let pos = Point::new(self.y[axes[0]], self.y[axes[1]]);
        // Foot point of the measured position: a few projections from the
        // previous plan's value for now.
        let tau_end = self.tau_end();
        let mut tau = self.plan_tau_at(self.offset - 1).max(self.tau0);
        for _ in 0..3 {
            let lin = self.qp.linearise(tau);
            tau = (tau + lin.delta_tau(&pos)).clamp(0.0, tau_end);
        }
        self.tau0 = tau;
        let npts = self.qp.points().len();
        self.input.nodal[0] = tau;
        for i in 1..npts {
            let k = self.qp.points()[i];
            let t = self.plan_tau_at(self.offset - 1 + k);
            let prev = self.input.nodal[i - 1];
            self.input.nodal[i] = t.max(prev).min(tau_end);
        }
        // tau_max: one step of the feed bound past the previous plan's end
        // per tick since it was made.
        let n = self.plan_tau.len();
        let end = self.plan_tau[n - 1];
        let speed = self.qp.spline().derivative(end, 1).norm();
        let step = if speed > 0.0 {
            self.feed * self.qp.spec().dt / speed
        } else {
            0.0
        };
        self.input.tau_max = (end + self.offset as f64 * step).min(tau_end).max(tau);
        self.input.r_hint = self.plan_r_at(self.offset);
        let alpha = self.qp.spec().alpha;
        // The variables' origin: the previous solution's nodes as they were
        // (not shifted), so the solver's previous point, the change of the
        // last tick, predicts this tick's change.
        for j in 0..self.input.reference.len() {
            self.input.reference[j] = self.plan_r_at(self.offset - 1 + j * alpha);
        }
        self.qp.fill_tick(&self.x0, &self.input, q, G, h, combos);
    }

    /// End of a tick: accept the solution `z` of this tick's QP (or `None`
    /// when the solve failed or was refused), update the plan and the
    /// observer, and say what to command.
    pub fn finish<N: Dim, S>(&mut self, z: Option<&Matrix<f64, N, U1, S>>) -> PlanOutput
    where
        S: nalgebra::Storage<f64, N, U1>,
    {
        let axes = self.qp.spec().axes;
        let eps = self.qp.spec().limits.contour;
        let (n, nd) = self.qp.samples_and_nodes();
        let mut fallback = true;
        let was_done = self.done;
        if was_done {
            // Finished: hold the end point.
            let tau_end = self.tau_end();
            let end = self.qp.point(tau_end);
            self.plan_r.fill(end);
            self.plan_tau.fill(tau_end);
            self.offset = 0;
            fallback = false;
        } else if let Some(z) = z {
            let alpha = self.qp.spec().alpha;
            // Reference: the linear interpolation of the nodes (S_d).
            for i in 0..n {
                let j = (i / alpha).min(nd - 1);
                let w = (i - j * alpha) as f64 / alpha as f64;
                let r0 = self.qp.node_reference(&self.input, z, j);
                self.plan_r[i] = if w == 0.0 || j + 1 >= nd {
                    r0
                } else {
                    r0 + (self.qp.node_reference(&self.input, z, j + 1) - r0) * w
                };
            }
            // tau: linear between the constraint points.
            let npts = self.qp.points().len();
            for c in 0..npts - 1 {
                let (k0, k1) = (self.qp.points()[c], self.qp.points()[c + 1]);
                let (t0, t1) = (self.qp.point_tau(z, c), self.qp.point_tau(z, c + 1));
                for i in k0..=k1 {
                    let w = (i - k0) as f64 / (k1 - k0) as f64;
                    self.plan_tau[i] = t0 + (t1 - t0) * w;
                }
            }
            // The solution's taus are monotonic up to the solver's tolerance.
            for i in 1..n {
                self.plan_tau[i] = self.plan_tau[i].max(self.plan_tau[i - 1]);
            }
            self.offset = 0;
            fallback = false;
        } else {
            self.fallbacks += 1;
        }
        let now = self.plan_r_at(self.offset);
        for o in 0..self.p {
            self.r[o] = self.held[o];
        }
        self.r[axes[0]] = now.x;
        self.r[axes[1]] = now.y;
        self.observer.predict(&self.r, &self.y);
        let pos = Point::new(self.y[axes[0]], self.y[axes[1]]);
        let lin = self.qp.linearise(self.tau0);
        let end = self.qp.point(self.tau_end());
        if self.tau0 >= self.tau_end() - 1e-3 && (pos - end).norm() <= 0.5 * eps {
            self.done = true;
        }
        let mut out = PlanOutput {
            tau: self.tau0,
            contour_error: lin.error(&pos),
            fallback,
            done: self.done,
            exhausted: fallback && self.offset >= self.plan_r.len(),
            ..PlanOutput::default()
        };
        out.reference[..self.p].copy_from_slice(self.r.as_slice());
        out
    }

    /// [`ContourPlanner::finish`] when there is no solution this tick.
    pub fn finish_without_solution(&mut self) -> PlanOutput {
        self.finish(None::<&DVector<f64>>)
    }

    /// The contour is finished.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The plan (reference per sample) of the last accepted solution.
    pub fn plan(&self) -> (&[Point], &[f64]) {
        (&self.plan_r, &self.plan_tau)
    }

    /// Plant and feedback state counts.
    pub fn state_counts(&self) -> (usize, usize) {
        (self.np, self.nc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc::contour::ContourQpSpec;
    use crate::mpc::contour::qp::tests::{clarabel_solve, test_loop, test_spec};
    use crate::mpc::prediction::ClosedLoop;
    use crate::path::{error::nearest, preset};

    type Loop = (
        DMatrix<f64>,
        DMatrix<f64>,
        DMatrix<f64>,
        (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>),
    );

    /// The maps preset plant at 1 kHz with its documented PID
    /// (kp 1.2e6, ki 2.4e7, kd 1e4, no derivative filter).
    pub(crate) fn maps_loop() -> Loop {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/maps.toml");
        let desc =
            shared_msgs::plant::PlantDescription::from_file(std::path::Path::new(path)).unwrap();
        let d = desc.model.zoh(1e-3);
        let fb = crate::mpc::contour::qp::tests::pid_backbone(
            &[1.2e6, 1.2e6],
            &[2.4e7, 2.4e7],
            &[1e4, 1e4],
            1e-3,
        );
        (d.ad, d.bd, d.c, fb)
    }

    /// Closed loop with Clarabel as the solver, exact model, no noise.
    /// Returns (ticks to done, max contour error, max |v|, max |u|, fallbacks).
    pub(crate) fn run(
        lp_parts: &Loop,
        spec: ContourQpSpec,
        size: f64,
        ticks: usize,
    ) -> (Option<usize>, f64, f64, f64, u64) {
        let (ap, bp, cp, fb) = lp_parts;
        let fbr = (&fb.0, &fb.1, &fb.2, &fb.3);
        let lp = ClosedLoop::new((ap, bp, cp), fbr);
        let spline = preset::diamond(size);
        let qp = ContourQp::new(spec, &lp, fbr, &spline).unwrap();
        let (nz, m) = qp.dims();
        let mut Q = DMatrix::zeros(nz, nz);
        let mut G = DMatrix::zeros(m, nz);
        let mut q = DVector::zeros(nz);
        let mut h = DVector::zeros(m);
        qp.fill_constant(&mut Q, &mut G);
        let noise = ObserverNoise {
            input: 0.01,
            position: 1e-9,
        };
        let mut pl = ContourPlanner::new(qp, (ap, bp, cp), fbr, noise, None, true);
        // True plant starts at rest at the origin.
        let mut xp = DVector::zeros(ap.nrows());
        let mut xc = DVector::zeros(fb.0.nrows());
        let (mut emax, mut vmax, mut umax) = (0.0f64, 0.0f64, 0.0f64);
        let mut done = None;
        let mut prev_y = cp * &xp;
        for k in 0..ticks {
            let y = cp * &xp;
            pl.begin(y.as_slice(), &mut q, &mut G, &mut h, None);
            let (status, z) = clarabel_solve(&Q, &q, &G, &h);
            let ok = status == clarabel::solver::SolverStatus::Solved;
            let out = pl.finish(if ok { Some(&z) } else { None });
            let r = DVector::from_column_slice(&out.reference[..2]);
            let e = &r - &y;
            let u = &fb.2 * &xc + &fb.3 * &e;
            xc = &fb.0 * &xc + &fb.1 * &e;
            xp = ap * &xp + bp * &u;
            let shift = pl.qp().shift();
            let pos = Point::new(y[0], y[1]) - shift;
            emax = emax.max(nearest(pl.qp().spline(), &pos).distance);
            vmax = vmax
                .max(((y[0] - prev_y[0]) / 1e-3).abs())
                .max(((y[1] - prev_y[1]) / 1e-3).abs());
            umax = umax.max(u.abs().max());
            prev_y = y;
            if out.done && done.is_none() {
                done = Some(k);
                break;
            }
        }
        (done, emax, vmax, umax, pl.fallbacks())
    }

    #[test]
    fn short_closed_loop_run_respects_the_bounds() {
        // Exact model, no noise, Clarabel as the solver: the plan is
        // executed as predicted, so every bound holds at every tick.
        for (lp, alpha) in [(test_loop(), 5), (maps_loop(), 13)] {
            let spec = test_spec(alpha);
            let lim = spec.limits.clone();
            let (done, e, v, u, fb) = run(&lp, spec, 0.1e-6, 4000);
            assert!(done.is_some(), "alpha {alpha}: not finished");
            assert!(e <= lim.contour, "alpha {alpha}: contour error {e:e}");
            assert!(
                v <= lim.velocity * (1.0 + 1e-6),
                "alpha {alpha}: velocity {v:e}"
            );
            assert!(u <= lim.drive[0], "alpha {alpha}: drive {u}");
            assert_eq!(fb, 0, "alpha {alpha}: fallbacks");
            // Faster than the velocity limit allows on average: the feed is
            // modulated, not just capped (a diamond side runs at sqrt(2)
            // times the axis limit).
            let length = preset::diamond(0.1e-6).length();
            let cycle = done.unwrap() as f64 * 1e-3;
            assert!(
                length / cycle > 0.9 * lim.velocity,
                "alpha {alpha}: mean feed {}",
                length / cycle
            );
        }
    }
}
