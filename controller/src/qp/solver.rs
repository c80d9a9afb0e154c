//! The interior-point loop (section 4.7): Mehrotra predictor-corrector of
//! the CVXOPT `coneqp` family on the nonnegative orthant, with the
//! scaling `W = diag(sqrt(s ./ z))`, `lambda = W z = W^-T s`, centering
//! `sigma = ((s + a ds)'(z + a dz) / s'z)^3`, and a step to
//! `step_fraction` (0.99) of the boundary. Written once, generic over the
//! nalgebra dimensions; it ends in a [`Status`], never a panic.

#![allow(non_snake_case)]

use super::convexity::{PSD_TOL, is_semidefinite};
use super::kkt::{KktSystem, Newton, Refine, Scaling, StepError};
use super::linalg::{all_finite, amax, dot, gemv_n, gemv_t, nrm2};
use super::problem::{dim, size};
use super::start::WarmMemory;
use super::structure::Rows;
use super::{Info, Problem, QpAllocator, Settings, SettingsError, Start, Status};
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};
use std::time::Instant;

/// Relative residual of a regulated warm point above which `Warm` starts
/// cold: the previous solution is then no nearer than CVXOPT's start.
const WARM_FALLBACK: f64 = 1.0;

/// Least decrease of the gap per unit step, `gap(a) <= (1 - GAP_DECREASE a) gap`
/// (the sufficient-decrease condition of infeasible path-following).
const GAP_DECREASE: f64 = 0.01;

/// Steps in a row that did not improve the best merit after which every
/// step must lower the merit (`Measures::falls`), until one improves it.
/// Two, not one: Mehrotra's steps often raise the gap for a step and then
/// gain more than they lost; on 108 random QPs, one cost 9 more iterations
/// in all, two cost 2, three let a cycling QP run 24 steps before the guard.
const STALLED: u32 = 2;

/// A shortened corrector step shorter than this share of the full one is
/// given up for the first-order direction.
const SHORTEST_CAPPED: f64 = 0.25;

/// Primal-dual interior-point QP solver with its whole workspace.
///
/// `new()` allocates everything (for `Const` sizes the workspace is inline
/// in the struct — see the module docs on boxing large ones); `solve()`
/// allocates nothing.
#[derive(Debug)]
pub struct Solver<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    settings: Settings,
    n: usize,
    m: usize,
    p: usize,
    /// Current iterate `(x, y, z, s)`; the solution after `solve()`.
    it: Newton<N, M, P>,
    /// Best iterate of this solve (returned when not solved).
    best: Newton<N, M, P>,
    /// Residuals `(rx, ry, rz)` in the `x, y, z` blocks; `Qx` in `s`-sized
    /// scratch is kept separately.
    res: Newton<N, M, P>,
    qx: OVector<f64, N>,
    rhs: Newton<N, M, P>,
    aff: Newton<N, M, P>,
    dir: Newton<N, M, P>,
    /// `1 ./ s`, `1 ./ z` of the current iterate.
    inv_s: OVector<f64, M>,
    inv_z: OVector<f64, M>,
    /// `max(1, ||q||)`, `max(1, ||b||)`, `max(1, ||h||)` of this solve's data.
    norms: [f64; 3],
    /// Instruction set the loop runs with (detected in `new()`).
    isa: Isa,
    /// Measures of the current iterate (from the last `residuals`).
    last: Measures,
    /// Scratch for certificates.
    tn: OVector<f64, N>,
    tm: OVector<f64, M>,
    tp: OVector<f64, P>,
    /// Scratch of the convexity test at cold starts.
    psd: OMatrix<f64, N, N>,
    refine: Refine<N, M, P>,
    kkt: KktSystem<N, M, P>,
    rows: Rows<N, M>,
    warm: WarmMemory<N, M>,
    info: Info,
}

/// Which compiled copy of the loop runs: the same code, built for the
/// baseline target or with AVX2 + FMA (chosen once, in `new()`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
}

impl Isa {
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Isa::Avx2Fma;
        }
        Isa::Baseline
    }
}

/// Where `Solver::newton_solve` writes its step.
#[derive(Clone, Copy)]
enum Dest {
    /// The predictor (affine-scaling) step.
    Aff,
    /// The step taken.
    Dir,
}

/// Figures of the current iterate.
#[derive(Clone, Copy, Debug, Default)]
struct Measures {
    pres: f64,
    dres: f64,
    gap: f64,
    relgap: f64,
    pcost: f64,
}

impl Measures {
    /// Would a step `a` that leaves the gap at `gap_after` lower the merit
    /// by at least `GAP_DECREASE a` of itself? The residuals fall by
    /// `1 - a` along any Newton direction; the gap's term moves with it.
    fn falls(&self, s: &Settings, a: f64, gap_after: f64) -> bool {
        let (res, gap) = self.terms(s);
        let after = (res * (1.0 - a)).max(gap * gap_after / self.gap);
        after <= (1.0 - GAP_DECREASE * a) * res.max(gap)
    }

    /// The longest step that [`Measures::falls`] accepts along a direction
    /// whose gap after a step `a` is `gap + a c1 + a^2 c2`; infinite if
    /// every step is accepted, 0 if none is.
    fn longest(&self, s: &Settings, c1: f64, c2: f64) -> f64 {
        let (res, gap) = self.terms(s);
        if !(gap > 0.0) {
            return f64::INFINITY;
        }
        // gap(a) / gap <= (1 - GAP_DECREASE a) k with k = merit / gap term,
        // i.e. c2 a^2 + b a + c <= 0 with c <= 0.
        let k = res.max(gap) / gap;
        let b = c1 + k * GAP_DECREASE * self.gap;
        let c = (1.0 - k) * self.gap;
        if c2 == 0.0 {
            return if b > 0.0 { -c / b } else { f64::INFINITY };
        }
        let disc = b * b - 4.0 * c2 * c;
        if c2 < 0.0 && (b <= 0.0 || disc < 0.0) {
            return f64::INFINITY;
        }
        // The smaller nonnegative root for c2 < 0, the larger for c2 > 0.
        ((-b + disc.max(0.0).sqrt()) / (2.0 * c2)).max(0.0)
    }

    /// `<= 1` means converged; used to rank iterates.
    fn merit(&self, s: &Settings) -> f64 {
        let (res, gap) = self.terms(s);
        res.max(gap)
    }

    /// The merit's two terms: the residuals over `feastol`, and the gap
    /// over `abstol` or, relative, over `reltol` (the smaller).
    fn terms(&self, s: &Settings) -> (f64, f64) {
        (
            (self.pres / s.feastol).max(self.dres / s.feastol),
            (self.gap / s.abstol).min(self.relgap / s.reltol),
        )
    }
}

impl<N: Dim, M: Dim, P: Dim> Solver<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    /// Allocate the solver for `n` variables, `m` inequalities and `p`
    /// equalities (which must match `Const` sizes).
    pub fn new(n: usize, m: usize, p: usize, settings: Settings) -> Result<Self, SettingsError> {
        settings.validate()?;
        let (nd, md, pd) = (dim::<N>("n", n)?, dim::<M>("m", m)?, dim::<P>("p", p)?);
        Ok(Self {
            settings,
            n,
            m,
            p,
            it: Newton::zeros(nd, md, pd),
            best: Newton::zeros(nd, md, pd),
            res: Newton::zeros(nd, md, pd),
            qx: OVector::zeros_generic(nd, U1),
            rhs: Newton::zeros(nd, md, pd),
            aff: Newton::zeros(nd, md, pd),
            dir: Newton::zeros(nd, md, pd),
            inv_s: OVector::zeros_generic(md, U1),
            inv_z: OVector::zeros_generic(md, U1),
            norms: [1.0; 3],
            isa: Isa::detect(),
            last: Measures::default(),
            tn: OVector::zeros_generic(nd, U1),
            tm: OVector::zeros_generic(md, U1),
            tp: OVector::zeros_generic(pd, U1),
            psd: OMatrix::zeros_generic(nd, nd),
            refine: Refine::new(nd, md, pd),
            kkt: KktSystem::new(settings.kkt, nd, md, pd),
            rows: Rows::new(nd, md),
            warm: WarmMemory::new(nd, md),
            info: Info::default(),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Change settings between solves; the KKT method is structural and
    /// cannot change.
    pub fn update_settings(&mut self, settings: Settings) -> Result<(), SettingsError> {
        settings.validate()?;
        if settings.kkt != self.settings.kkt {
            return Err(SettingsError::Structural { name: "kkt" });
        }
        self.settings = settings;
        Ok(())
    }

    /// `(n, m, p)`, compile-time constants for `Const` sizes.
    #[inline(always)]
    fn sizes(&self) -> (usize, usize, usize) {
        (size::<N>(self.n), size::<M>(self.m), size::<P>(self.p))
    }

    /// `(n, m, p)`.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.n, self.m, self.p)
    }

    /// Primal solution (a ray when the status is `DualInfeasible`).
    pub fn x(&self) -> &OVector<f64, N> {
        &self.it.x
    }
    /// Inequality multipliers.
    pub fn z(&self) -> &OVector<f64, M> {
        &self.it.z
    }
    /// Inequality slacks `h - Gx` (up to the primal residual).
    pub fn s(&self) -> &OVector<f64, M> {
        &self.it.s
    }
    /// Equality multipliers.
    pub fn y(&self) -> &OVector<f64, P> {
        &self.it.y
    }
    /// Figures of the last solve.
    pub fn info(&self) -> &Info {
        &self.info
    }
    /// Inequalities active at the last solution (`z_i > s_i`).
    pub fn active_count(&self) -> u32 {
        (0..self.m).filter(|&i| self.it.z[i] > self.it.s[i]).count() as u32
    }
    /// Supply the point the next [`Start::Warm`] starts from instead of the
    /// previous solution — e.g. the previous plan shifted one step along a
    /// receding horizon, which only the caller can do. It is regulated like
    /// a previous solution (eq. 4.15 with zero remembered residuals).
    /// Returns `false`, and forgets any warm start, unless every entry is
    /// finite and `s`, `z` are strictly positive. Allocates nothing.
    pub fn set_warm_start(
        &mut self,
        x: &OVector<f64, N>,
        y: &OVector<f64, P>,
        z: &OVector<f64, M>,
        s: &OVector<f64, M>,
    ) -> bool {
        let ok = x.iter().chain(y.iter()).all(|v| v.is_finite())
            && z.iter().chain(s.iter()).all(|&v| v > 0.0 && v.is_finite());
        self.warm.valid = ok;
        if ok {
            self.it.x.copy_from(x);
            self.it.y.copy_from(y);
            self.it.z.copy_from(z);
            self.it.s.copy_from(s);
            self.warm.rx.fill(0.0);
            self.warm.rz.fill(0.0);
        }
        ok
    }

    /// Forget the previous solution: the next `Warm` start is cold.
    pub fn reset(&mut self) {
        self.warm.valid = false;
    }

    /// Solve `problem` from `start`. Never panics; every outcome is a
    /// [`Status`] in the returned [`Info`]. Allocates nothing.
    pub fn solve(&mut self, problem: &Problem<N, M, P>, start: Start) -> Info {
        let t0 = Instant::now();
        #[cfg(target_arch = "x86_64")]
        let info = if self.isa == Isa::Avx2Fma {
            // SAFETY: `isa` is `Avx2Fma` only if `new()` detected AVX2 and
            // FMA on this CPU, which is all `solve_avx2` requires.
            unsafe { self.solve_avx2(problem, start, &t0) }
        } else {
            self.solve_body(problem, start, &t0)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let info = self.solve_body(problem, start, &t0);
        self.info = info;
        info
    }

    /// The whole solve compiled with AVX2 and FMA (everything it calls is
    /// `#[inline(always)]`, so the kernels are vectorized for them too).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn solve_avx2(&mut self, prob: &Problem<N, M, P>, start: Start, t0: &Instant) -> Info {
        self.solve_body(prob, start, t0)
    }

    #[inline(always)]
    fn solve_body(&mut self, prob: &Problem<N, M, P>, start: Start, t0: &Instant) -> Info {
        let mut status = self.run_body(prob, start, t0);
        if matches!(status, Status::NumericalError | Status::NonConvex) && !prob.is_finite() {
            status = Status::InvalidInput;
        }
        self.finish(prob, status, t0)
    }

    #[inline(always)]
    fn run_body(&mut self, prob: &Problem<N, M, P>, start: Start, t0: &Instant) -> Status {
        self.info.iterations = 0;
        // The vectors are checked here; the matrices only if the loop meets
        // a non-finite number (see `solve`), which is where NaN in Q, G or A
        // would show — scanning them every tick costs more than a step.
        let vectors_finite = all_finite(prob.q.as_slice())
            & all_finite(prob.h.as_slice())
            & all_finite(prob.b.as_slice())
            & prob.r.is_finite();
        if !prob.shapes_match(self.n, self.m, self.p) || !vectors_finite {
            self.warm.valid = false;
            return Status::InvalidInput;
        }
        self.rows.analyse(&prob.G);
        self.norms = [
            nrm2(prob.q.as_slice()).max(1.0),
            nrm2(prob.b.as_slice()).max(1.0),
            nrm2(prob.h.as_slice()).max(1.0),
        ];
        let started = match start {
            Start::Warm if self.warm.valid => {
                self.residuals(prob);
                // rhs.x := Qx + q + A'y (new data), i.e. rx without G'z.
                self.tn.copy_from(&self.res.x);
                self.rows
                    .tmul_add(-1.0, self.it.z.as_slice(), self.tn.as_mut_slice());
                let (it, rows, warm) = (&mut self.it, &mut self.rows, &mut self.warm);
                warm.regulate(prob, rows, &it.x, &self.tn, &mut it.z, &mut it.s);
                // A regulated point with residuals beyond the data's own size
                // belongs to a different problem: start cold instead.
                let meas = self.residuals(prob);
                meas.pres <= WARM_FALLBACK && meas.dres <= WARM_FALLBACK
            }
            Start::NaiveWarm if self.warm.valid => true,
            _ => false,
        };
        if !started && !self.convex(prob) {
            self.warm.valid = false;
            return Status::NonConvex;
        }
        if !started && self.cold_start(prob).is_err() {
            self.warm.valid = false;
            return Status::NumericalError;
        }
        let s = self.settings;
        let deadline = s.deadline_ns;
        let mut best = f64::INFINITY;
        let mut have_dir = false;
        let mut k: u32 = 0;
        let mut best_k: u32 = 0;
        loop {
            let meas = self.residuals(prob);
            self.last = meas;
            if !meas.pres.is_finite()
                || !meas.dres.is_finite()
                || !meas.gap.is_finite()
                || !self.it.is_finite()
            {
                return Status::NumericalError;
            }
            let merit = meas.merit(&s);
            if merit < best {
                best = merit;
                best_k = k;
                self.best.copy_from(&self.it);
            }
            self.info.iterations = k;
            if merit <= 1.0 {
                return Status::Solved;
            }
            if meas.pres > s.feastol && self.primal_infeasible(prob) {
                return Status::PrimalInfeasible;
            }
            if have_dir && meas.dres > s.feastol && self.dual_infeasible(prob) {
                return Status::DualInfeasible;
            }
            if k >= s.max_iter {
                return Status::MaxIterations;
            }
            if let Some(budget) = deadline
                && t0.elapsed().as_nanos() as u64 >= budget
            {
                return Status::Deadline;
            }
            if self.step(prob, &meas, k >= best_k + STALLED).is_err() {
                return Status::NumericalError;
            }
            have_dir = true;
            k += 1;
        }
    }

    /// Is `Q` positive semidefinite? Asked at every cold start, before
    /// either KKT form is factored: at a saddle of an indefinite `Q` the
    /// iteration would otherwise stop with small residuals and call it
    /// solved. One pivoted Cholesky of `n x n`, about the cost of one
    /// factorization; warm starts skip it (their `Q` was checked when the
    /// sequence started cold).
    #[inline(always)]
    fn convex(&mut self, prob: &Problem<N, M, P>) -> bool {
        let q = prob.Q.as_slice();
        let a = self.psd.as_mut_slice();
        a.copy_from_slice(q);
        is_semidefinite(a, self.n, PSD_TOL * amax(q).max(f64::MIN_POSITIVE))
    }

    /// CVXOPT's initial point: solve `[Q A' G'; A 0 0; G 0 -I] [x; y; z] =
    /// [-q; b; h]` (the step system at `s = z = 1` with `r4 = 0`), then
    /// `s = -z` and both shifted into the interior.
    #[inline(always)]
    fn cold_start(&mut self, prob: &Problem<N, M, P>) -> Result<(), StepError> {
        self.it.s.fill(1.0);
        self.it.z.fill(1.0);
        self.inv_s.fill(1.0);
        let steps = self.factor(prob)?;
        self.rhs.x.copy_from(&prob.q);
        self.rhs.x.neg_mut();
        self.rhs.y.copy_from(&prob.b);
        self.rhs.z.copy_from(&prob.h);
        self.rhs.s.fill(0.0);
        self.newton_solve(prob, steps, Dest::Dir)?;
        self.it.x.copy_from(&self.dir.x);
        self.it.y.copy_from(&self.dir.y);
        // G x - z = h  =>  s = h - G x = -z.
        self.it.z.copy_from(&self.dir.z);
        self.it.s.copy_from(&self.dir.z);
        self.it.s.neg_mut();
        shift_into_interior(self.it.s.as_mut_slice());
        shift_into_interior(self.it.z.as_mut_slice());
        Ok(())
    }

    /// Factor the step system at the current `(s, z)` (`inv_s` set);
    /// returns the refinement steps its solves need: refine only a
    /// dynamically regularized factorization.
    #[inline(always)]
    fn factor(&mut self, prob: &Problem<N, M, P>) -> Result<u32, StepError> {
        let st = self.settings;
        let w = Scaling {
            s: &self.it.s,
            inv_s: &self.inv_s,
            z: &self.it.z,
        };
        let bumped = self.kkt.factor(prob, &mut self.rows, &w, &st)?;
        Ok(if bumped > 0 { st.refine_steps } else { 0 })
    }

    /// Residuals `rx = Qx + q + A'y + G'z`, `ry = Ax - b`,
    /// `rz = Gx + s - h` and the convergence measures.
    #[inline(always)]
    fn residuals(&mut self, prob: &Problem<N, M, P>) -> Measures {
        let (n, m, p) = self.sizes();
        let x = self.it.x.as_slice();
        self.qx.fill(0.0);
        gemv_n(prob.Q.as_slice(), n, n, n, x, self.qx.as_mut_slice());
        let xqx = dot(x, self.qx.as_slice());
        let qtx = dot(prob.q.as_slice(), x);
        let rx = self.res.x.as_mut_slice();
        rx.copy_from_slice(self.qx.as_slice());
        for (r, q) in rx.iter_mut().zip(prob.q.as_slice()) {
            *r += q;
        }
        gemv_t(prob.A.as_slice(), p, p, n, self.it.y.as_slice(), rx);
        self.rows.tmul_add(1.0, self.it.z.as_slice(), rx);
        let ry = self.res.y.as_mut_slice();
        for (r, b) in ry.iter_mut().zip(prob.b.as_slice()) {
            *r = -b;
        }
        gemv_n(prob.A.as_slice(), p, p, n, x, ry);
        let rz = self.res.z.as_mut_slice();
        for i in 0..m {
            rz[i] = self.it.s[i] - prob.h[i];
        }
        self.rows.mul(1.0, x, 1.0, rz);
        let gap = dot(self.it.s.as_slice(), self.it.z.as_slice());
        let pcost = 0.5 * xqx + qtx + prob.r;
        let dcost = pcost
            + dot(self.it.y.as_slice(), self.res.y.as_slice())
            + dot(self.it.z.as_slice(), self.res.z.as_slice())
            - gap;
        let relgap = if pcost < 0.0 {
            gap / -pcost
        } else if dcost > 0.0 {
            gap / dcost
        } else {
            f64::INFINITY
        };
        let pres = (nrm2(self.res.y.as_slice()) / self.norms[1])
            .max(nrm2(self.res.z.as_slice()) / self.norms[2]);
        let dres = nrm2(self.res.x.as_slice()) / self.norms[0];
        Measures {
            pres,
            dres,
            gap,
            relgap,
            pcost,
        }
    }

    /// One Mehrotra predictor-corrector step.
    #[inline(always)]
    fn step(
        &mut self,
        prob: &Problem<N, M, P>,
        meas: &Measures,
        guard: bool,
    ) -> Result<(), StepError> {
        let m = self.sizes().1;
        let s = self.settings;
        let gap = meas.gap;
        for i in 0..m {
            self.inv_s[i] = 1.0 / self.it.s[i];
            self.inv_z[i] = 1.0 / self.it.z[i];
        }
        let steps = self.factor(prob)?;
        // Predictor (affine scaling): r4 = -lambda o lambda = -s o z.
        self.rhs.x.copy_from(&self.res.x);
        self.rhs.x.neg_mut();
        self.rhs.y.copy_from(&self.res.y);
        self.rhs.y.neg_mut();
        self.rhs.z.copy_from(&self.res.z);
        self.rhs.z.neg_mut();
        for i in 0..m {
            self.rhs.s[i] = -self.it.s[i] * self.it.z[i];
        }
        self.newton_solve(prob, steps, Dest::Aff)?;
        let mu = if m > 0 { gap / m as f64 } else { 0.0 };
        let a_aff = max_step(&self.inv_s, &self.inv_z, &self.aff).min(1.0);
        // sigma = ((s + a ds)'(z + a dz) / s'z)^3
        let sigma = if m > 0 && gap > 0.0 {
            let dsdz = dot(self.aff.s.as_slice(), self.aff.z.as_slice());
            (1.0 - a_aff + dsdz / gap * a_aff * a_aff)
                .clamp(0.0, 1.0)
                .powi(3)
        } else {
            0.0
        };
        // Corrector: r4 = -s o z + sigma mu e - ds_aff o dz_aff.
        for i in 0..m {
            self.rhs.s[i] =
                -self.it.s[i] * self.it.z[i] + sigma * mu - self.aff.s[i] * self.aff.z[i];
        }
        self.newton_solve(prob, steps, Dest::Dir)?;
        let mut alpha = (s.step_fraction * max_step(&self.inv_s, &self.inv_z, &self.dir)).min(1.0);
        let (c1, c2) = if guard { self.gap_slopes() } else { (0.0, 0.0) };
        if guard && m > 0 && gap > 0.0 && !meas.falls(&s, alpha, gap + alpha * (c1 + alpha * c2)) {
            // The corrector's second-order term raised the gap enough to
            // raise the merit (Mehrotra's heuristic can cycle so on a QP,
            // where ds'dz = dx'Q dx > 0). Shorten the step to where the
            // merit still falls; if that is too short to be worth it, take
            // the first-order centred direction instead, shortened alike.
            let cap = meas.longest(&s, c1, c2);
            if cap >= SHORTEST_CAPPED * alpha {
                alpha = cap;
            } else {
                for i in 0..m {
                    self.rhs.s[i] = -self.it.s[i] * self.it.z[i] + sigma * mu;
                }
                self.newton_solve(prob, steps, Dest::Dir)?;
                let (c1, c2) = self.gap_slopes();
                alpha = (s.step_fraction * max_step(&self.inv_s, &self.inv_z, &self.dir)).min(1.0);
                // No step lowers the merit only if sigma ~ 1 (pure
                // centring): take it whole rather than stand still.
                let cap = meas.longest(&s, c1, c2);
                if cap > 0.0 {
                    alpha = alpha.min(cap);
                }
            }
        }
        self.it.axpy(alpha, &self.dir);
        Ok(())
    }

    /// Solve the factored step system for the right-hand side in `rhs`
    /// at the current scaling, into `aff` or `dir` (the refinement's
    /// residual is not needed here).
    #[inline(always)]
    fn newton_solve(
        &mut self,
        prob: &Problem<N, M, P>,
        steps: u32,
        into: Dest,
    ) -> Result<(), StepError> {
        let w = Scaling {
            s: &self.it.s,
            inv_s: &self.inv_s,
            z: &self.it.z,
        };
        let out = match into {
            Dest::Aff => &mut self.aff,
            Dest::Dir => &mut self.dir,
        };
        self.refine
            .solve(
                &mut self.kkt,
                prob,
                &mut self.rows,
                &w,
                &self.rhs,
                out,
                steps,
            )
            .map(|_| ())
    }

    /// `(s'dz + z'ds, ds'dz)` of the direction in `dir`: the gap after a
    /// step `a` is `s'z + a c1 + a^2 c2`.
    #[inline(always)]
    fn gap_slopes(&self) -> (f64, f64) {
        let (s, z) = (self.it.s.as_slice(), self.it.z.as_slice());
        let (ds, dz) = (self.dir.s.as_slice(), self.dir.z.as_slice());
        (dot(s, dz) + dot(z, ds), dot(ds, dz))
    }

    /// `(y, z)` certifies primal infeasibility: `z >= 0`,
    /// `||A'y + G'z|| <= tol * -(h'z + b'y)`.
    #[inline(always)]
    fn primal_infeasible(&mut self, prob: &Problem<N, M, P>) -> bool {
        let (n, _, p) = self.sizes();
        let hzby = dot(prob.h.as_slice(), self.it.z.as_slice())
            + dot(prob.b.as_slice(), self.it.y.as_slice());
        if !(hzby < 0.0) {
            return false;
        }
        let t = self.tn.as_mut_slice();
        t.fill(0.0);
        gemv_t(prob.A.as_slice(), p, p, n, self.it.y.as_slice(), t);
        self.rows.tmul_add(1.0, self.it.z.as_slice(), t);
        amax(t) <= self.settings.infeasibility_tol * -hzby
    }

    /// The last step `dx` certifies dual infeasibility (a ray along which
    /// the objective decreases without bound): `q'dx < 0` and
    /// `||Q dx||, (G dx)+, ||A dx|| <= tol * -q'dx`.
    #[inline(always)]
    fn dual_infeasible(&mut self, prob: &Problem<N, M, P>) -> bool {
        let (n, _, p) = self.sizes();
        let d = self.dir.x.as_slice();
        let qd = dot(prob.q.as_slice(), d);
        if !(qd < 0.0) {
            return false;
        }
        let lim = self.settings.infeasibility_tol * -qd;
        let t = self.tn.as_mut_slice();
        t.fill(0.0);
        gemv_n(prob.Q.as_slice(), n, n, n, d, t);
        if !(amax(t) <= lim) {
            return false;
        }
        let tp = self.tp.as_mut_slice();
        tp.fill(0.0);
        gemv_n(prob.A.as_slice(), p, p, n, d, tp);
        if !(amax(tp) <= lim) {
            return false;
        }
        let tm = self.tm.as_mut_slice();
        self.rows.mul(1.0, d, 0.0, tm);
        tm.iter().all(|&v| v <= lim)
    }

    /// Pick the returned point, measure it, remember it for warm starts.
    #[inline(always)]
    fn finish(&mut self, prob: &Problem<N, M, P>, status: Status, t0: &Instant) -> Info {
        let mut info = Info {
            status,
            iterations: self.info.iterations,
            ..Info::default()
        };
        if matches!(status, Status::InvalidInput | Status::NonConvex) {
            info.iterations = 0;
            info.primal_residual = f64::NAN;
            info.dual_residual = f64::NAN;
            info.gap = f64::NAN;
            info.objective = f64::NAN;
            info.solve_ns = t0.elapsed().as_nanos() as u64;
            return info;
        }
        // `res` and `last` describe the current iterate unless it changes here.
        let mut meas = self.last;
        match status {
            Status::Solved => {}
            Status::DualInfeasible => {
                let scale = amax(self.dir.x.as_slice());
                self.it.x.copy_from(&self.dir.x);
                if scale > 0.0 {
                    self.it.x /= scale;
                }
            }
            Status::PrimalInfeasible => {}
            _ => self.it.copy_from(&self.best),
        }
        if status != Status::Solved {
            meas = self.residuals(prob);
        }
        // Primal violation max(Gx - h)+ and |Ax - b| at x.
        let tm = self.tm.as_mut_slice();
        for i in 0..self.m {
            tm[i] = -prob.h[i];
        }
        self.rows.mul(1.0, self.it.x.as_slice(), 1.0, tm);
        let gviol = tm
            .iter()
            .fold(0.0f64, |v, &r| if r.is_nan() { f64::NAN } else { v.max(r) });
        info.primal_residual = gviol.max(amax(self.res.y.as_slice()));
        if gviol.is_nan() {
            info.primal_residual = f64::NAN;
        }
        info.dual_residual = amax(self.res.x.as_slice());
        info.gap = meas.gap;
        info.objective = meas.pcost;
        let usable = status.is_usable()
            && self.it.is_finite()
            && self.it.s.iter().all(|&v| v > 0.0)
            && self.it.z.iter().all(|&v| v > 0.0);
        self.warm.valid = usable;
        if usable {
            self.warm.rx.copy_from(&self.res.x);
            self.warm.rz.copy_from(&self.res.z);
            self.warm.mu = if self.m > 0 {
                meas.gap / self.m as f64
            } else {
                0.0
            };
        }
        info.solve_ns = t0.elapsed().as_nanos() as u64;
        info
    }
}

/// CVXOPT's shift: if `v` is not strictly positive with margin, add
/// `(1 + t) e` where `t = -min(v)`.
fn shift_into_interior(v: &mut [f64]) {
    if v.is_empty() {
        return;
    }
    let t = -v.iter().fold(f64::INFINITY, |a, &b| a.min(b));
    let nrm = nrm2(v);
    if t >= -1e-8 * nrm.max(1.0) {
        for e in v.iter_mut() {
            *e += 1.0 + t;
        }
    }
}

/// Largest `a` with `s + a ds >= 0` and `z + a dz >= 0` (infinite if none
/// binds), from `inv_s = 1 ./ s`, `inv_z = 1 ./ z`: `1 / max(-ds ./ s, -dz ./ z)`.
#[inline(always)]
fn max_step<N: Dim, M: Dim, P: Dim>(
    inv_s: &OVector<f64, M>,
    inv_z: &OVector<f64, M>,
    d: &Newton<N, M, P>,
) -> f64
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    // Four independent lanes so the maximum vectorizes.
    let mut t = [0.0f64; 4];
    let (is, iz, ds, dz) = (
        inv_s.as_slice(),
        inv_z.as_slice(),
        d.s.as_slice(),
        d.z.as_slice(),
    );
    let sel = |a: f64, b: f64| if a > b { a } else { b };
    let n4 = is.len() / 4 * 4;
    for i in (0..n4).step_by(4) {
        for k in 0..4 {
            let v = sel(-ds[i + k] * is[i + k], -dz[i + k] * iz[i + k]);
            t[k] = sel(v, t[k]);
        }
    }
    for i in n4..is.len() {
        t[0] = sel(sel(-ds[i] * is[i], -dz[i] * iz[i]), t[0]);
    }
    let t = sel(sel(t[0], t[1]), sel(t[2], t[3]));
    if t > 0.0 { 1.0 / t } else { f64::INFINITY }
}
