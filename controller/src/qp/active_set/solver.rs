//! The dual active-set loop (DAQP: Arnstrom, Bemporad, Axehill, "A dual
//! active-set solver for embedded quadratic programming using recursive
//! LDL' updates", IEEE TAC 2022, Algorithm 1), the proximal outer loop
//! for a singular `Q` (DAQP's proximal-point extension: Arnstrom,
//! Bemporad, Axehill, "A linear programming method based on proximal-point
//! iterations with applications to multi-parametric programming", IEEE
//! L-CSS 2022), warm starts from a working set and the answer in the
//! interior-point solver's [`Info`]. Written once, generic over the
//! nalgebra dimensions; it ends in a [`Status`], never a panic.

#![allow(non_snake_case)]

use super::factors::{FactorError, Factors, Update};
use super::ldl::Ldl;
use super::{Combinations, Settings};
use crate::qp::linalg::{all_finite, amax, dot, gemv_n, gemv_t};
use crate::qp::problem::{dim, size};
use crate::qp::solver::Isa;
use crate::qp::{Info, Problem, QpAllocator, SettingsError, Start, Status};
use nalgebra::{DefaultAllocator, Dim, OVector, U1};
use std::time::Instant;
use thiserror::Error;

mod working_set;

/// No index (an empty ratio test).
const NONE: usize = usize::MAX;

/// A warm working set is dropped for a cold start only when at least this
/// many of its rows would leave (see `Settings::restart_share`).
const RESTART_MIN_ROWS: usize = 3;

/// Rounds of [`ActiveSetSolver::enter_violated`] at a warm start (on the
/// full-horizon contour MPC, mean changes per tick in motion 23.4 with
/// none, 16.9 with one, 14.1 with two, 14.1 with five).
const WARM_ROUNDS: u32 = 2;

/// Warm solves in a row that end at the deadline before their first
/// change, after which the next solve starts cold. A warm set whose own
/// factors and subproblem take the whole deadline never changes again: on
/// an overloaded machine (the full-horizon contour MPC at 2-3x its usual
/// solve times) the set grew to 85-97 rows through interrupted solves,
/// then every tick ended at the deadline with no change until the
/// governor latched `qp_exhausted`. One such tick alone is often a
/// pre-emption, and the set is worth keeping.
const STALL_LIMIT: u8 = 2;

/// Relative round-off allowed for in the screening of
/// [`ActiveSetSolver::most_violated`]: `M_g u` and a row's own dot product
/// each round to about `n eps |u|` (the rows are unit length), far below
/// this for any `n` a dense solver meets.
const SCREEN_ROUNDING: f64 = 1e-12;

/// A working set given to [`ActiveSetSolver::set_working_set`] that cannot
/// be one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum WorkingSetError {
    /// A row index past the inequalities.
    #[error("working set: row {row} does not exist (inequality rows are 0..{m})")]
    RowOutOfRange {
        /// The row given.
        row: usize,
        /// Number of inequality rows.
        m: usize,
    },
    /// A row given twice.
    #[error("working set: row {0} is listed twice")]
    Duplicate(usize),
    /// More rows than variables can be linearly independent.
    #[error("working set: {given} rows given, at most n = {n} can be active")]
    TooMany {
        /// Rows given.
        given: usize,
        /// Number of variables.
        n: usize,
    },
}

/// Dual active-set QP solver with its whole workspace.
///
/// `new()` allocates everything (for `Const` sizes inline in the struct:
/// box large ones, as for the interior-point solver); `solve()` allocates
/// nothing.
#[derive(Debug)]
pub struct ActiveSetSolver<N: Dim, M: Dim, P: Dim>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    settings: Settings,
    n: usize,
    m: usize,
    p: usize,
    isa: Isa,
    fac: Factors<N, M, P>,
    ldl: Ldl<N>,
    /// Working set, in the order of the rows of `ldl`: inequality `i` as
    /// `i`, equality `e` as `m + e`; `nws` in use.
    ws: OVector<usize, N>,
    nws: usize,
    /// Copy of the working set while it is re-factored.
    ws_old: OVector<usize, N>,
    /// Multipliers of the working set (LDP scale) and the candidate `lam*`.
    lam: OVector<f64, N>,
    lam_star: OVector<f64, N>,
    /// Gram row of a constraint about to enter, and its dependency on the
    /// working set when it is linearly dependent.
    gram: OVector<f64, N>,
    dep: OVector<f64, N>,
    /// Inequality in the working set?
    active: OVector<bool, M>,
    /// Equality linearly dependent on the others (not in the working set).
    redundant: OVector<bool, P>,
    /// LDP point `u`, `v = L^-1 f`, linear term `f = q - rho x_k`.
    u: OVector<f64, N>,
    v: OVector<f64, N>,
    f: OVector<f64, N>,
    /// Normalised right-hand sides and `M_g u`.
    dg: OVector<f64, M>,
    da: OVector<f64, P>,
    mu: OVector<f64, M>,
    /// `mu` is `M_g u` for the current `u` in every row (not only the rows
    /// a screened pass evaluated).
    mu_fresh: bool,
    /// The screening's reference (see [`ActiveSetSolver::most_violated`]):
    /// the point `uref` and every row's slack `d - M_g uref` there, valid
    /// while `screen` holds (the rows of `M` and `d` are those of the
    /// current pass of the dual loop). `cand` holds the rows to evaluate.
    uref: OVector<f64, N>,
    sref: OVector<f64, M>,
    cand: OVector<usize, M>,
    screen: bool,
    /// Solution (a ray for `DualInfeasible`), its multipliers, and the
    /// proximal centre.
    x: OVector<f64, N>,
    z: OVector<f64, M>,
    y: OVector<f64, P>,
    xk: OVector<f64, N>,
    tn: OVector<f64, N>,
    tm: OVector<f64, M>,
    tp: OVector<f64, P>,
    /// `ws` and `lam` are a usable warm start.
    warm: bool,
    /// ... moved along the horizon by `shift_working_set` since the last
    /// solve (a prediction, not a set that was optimal).
    shifted: bool,
    /// Solves in a row that ended at the deadline with no change (see
    /// [`STALL_LIMIT`]).
    stalls: u8,
    /// Generation of the factors the rows of `ldl` were built on (0: `ldl`
    /// does not describe `ws`).
    ldl_for: u64,
    /// `z`, `y` already hold an infeasibility certificate.
    certificate: bool,
    info: Info,
}

impl<N: Dim, M: Dim, P: Dim> ActiveSetSolver<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    /// Allocate the solver for `n >= 1` variables, `m` inequalities and
    /// `p` equalities (which must match `Const` sizes).
    pub fn new(n: usize, m: usize, p: usize, settings: Settings) -> Result<Self, SettingsError> {
        settings.validate()?;
        crate::qp::settings::check("n", 0.0, n > 0, "at least 1 variable")?;
        let (nd, md, pd) = (dim::<N>("n", n)?, dim::<M>("m", m)?, dim::<P>("p", p)?);
        let zn = || OVector::<f64, N>::zeros_generic(nd, U1);
        Ok(Self {
            settings,
            n,
            m,
            p,
            isa: Isa::detect(),
            fac: Factors::new(nd, md, pd),
            ldl: Ldl::new(nd),
            ws: OVector::from_element_generic(nd, U1, 0),
            nws: 0,
            ws_old: OVector::from_element_generic(nd, U1, 0),
            lam: zn(),
            lam_star: zn(),
            gram: zn(),
            dep: zn(),
            active: OVector::from_element_generic(md, U1, false),
            redundant: OVector::from_element_generic(pd, U1, false),
            u: zn(),
            v: zn(),
            f: zn(),
            dg: OVector::zeros_generic(md, U1),
            da: OVector::zeros_generic(pd, U1),
            mu: OVector::zeros_generic(md, U1),
            mu_fresh: false,
            uref: zn(),
            sref: OVector::zeros_generic(md, U1),
            cand: OVector::from_element_generic(md, U1, 0),
            screen: false,
            x: zn(),
            z: OVector::zeros_generic(md, U1),
            y: OVector::zeros_generic(pd, U1),
            xk: zn(),
            tn: zn(),
            tm: OVector::zeros_generic(md, U1),
            tp: OVector::zeros_generic(pd, U1),
            warm: false,
            shifted: false,
            stalls: 0,
            ldl_for: 0,
            certificate: false,
            info: Info::default(),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Change settings between solves (none is structural).
    pub fn update_settings(&mut self, settings: Settings) -> Result<(), SettingsError> {
        settings.validate()?;
        self.settings = settings;
        Ok(())
    }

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
        &self.x
    }
    /// Inequality multipliers (a certificate for `PrimalInfeasible`).
    pub fn z(&self) -> &OVector<f64, M> {
        &self.z
    }
    /// Equality multipliers (a certificate for `PrimalInfeasible`).
    pub fn y(&self) -> &OVector<f64, P> {
        &self.y
    }
    /// Figures of the last solve.
    pub fn info(&self) -> &Info {
        &self.info
    }

    /// Take the rows `c.rows()` of `G` as combinations of `c.basis()` from
    /// now on (see [`Combinations`]): a changed row of `M` then costs
    /// `O(terms n)`, and `G` is not compared. The caller then promises
    /// that `Q`, `A` and the other rows of `G` stay as they are at the
    /// next solve until [`Self::reset`] (debug builds check it), and
    /// writes each tick's terms with [`Self::combinations_mut`] along with
    /// `G`. Refused if the basis does not have `n` columns or a row is
    /// not below `m`. Call it at set-up: it allocates, and the next solve
    /// refactors.
    pub fn set_combinations(&mut self, c: Combinations) -> Result<(), SettingsError> {
        let (n, m) = (self.n, self.m);
        crate::validate::check(
            c.basis().ncols() == n,
            "combinations.basis",
            format!("{} columns", c.basis().ncols()),
            &format!("{n} columns, one per variable"),
        )?;
        let last = c.rows().last().copied();
        crate::validate::check(
            last.is_none_or(|r| r < m),
            "combinations.rows",
            format!("row {}", last.unwrap_or(0)),
            &format!("rows below {m}"),
        )?;
        self.fac.set_combinations(c);
        self.ldl_for = 0;
        Ok(())
    }

    /// The installed combinations, to write this tick's terms (`None`
    /// without [`Self::set_combinations`]).
    pub fn combinations_mut(&mut self) -> Option<&mut Combinations> {
        self.fac.combinations_mut()
    }

    /// Forget the previous working set and the factors: the next solve is
    /// cold and refactors `Q`, `G`, `A` (e.g. after changing them with
    /// `Settings::constant_matrices` set).
    pub fn reset(&mut self) {
        self.forget_start();
        self.fac.invalidate();
    }

    /// Forget the previous working set only: the next solve is cold, on
    /// the factors it has (for matrices that did not change, e.g. those
    /// promised with [`Self::set_combinations`]).
    pub fn forget_start(&mut self) {
        self.warm = false;
        self.shifted = false;
        self.stalls = 0;
        self.nws = 0;
        self.ldl_for = 0;
    }

    /// Solve `problem` from `start`: [`Start::Cold`] from the empty working
    /// set (equalities only); [`Start::Warm`] (and `NaiveWarm`, the same
    /// here) from the previous solution's working set and multipliers, or
    /// the one given by [`Self::set_working_set`] or moved by
    /// [`Self::shift_working_set`], cold when there is none. Factors of
    /// unchanged `Q`, `G`, `A` are reused either way. Never panics; every
    /// outcome is a [`Status`] in the returned [`Info`]. Allocates nothing.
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
        self.shifted = false;
        self.info = info;
        info
    }

    /// The whole solve compiled with AVX2 and FMA (everything it calls is
    /// `#[inline(always)]`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn solve_avx2(&mut self, prob: &Problem<N, M, P>, start: Start, t0: &Instant) -> Info {
        self.solve_body(prob, start, t0)
    }

    #[inline(always)]
    fn solve_body(&mut self, prob: &Problem<N, M, P>, start: Start, t0: &Instant) -> Info {
        let mut iters = 0;
        self.certificate = false;
        let status = self.run(prob, start, t0, &mut iters);
        self.finish(prob, status, iters, t0)
    }

    #[inline(always)]
    fn run(
        &mut self,
        prob: &Problem<N, M, P>,
        start: Start,
        t0: &Instant,
        iters: &mut u32,
    ) -> Status {
        let (n, m, p) = self.sizes();
        let vectors_finite = all_finite(prob.q.as_slice())
            & all_finite(prob.h.as_slice())
            & all_finite(prob.b.as_slice())
            & prob.r.is_finite();
        if !prob.shapes_match(self.n, self.m, self.p) || !vectors_finite {
            self.warm = false;
            return Status::InvalidInput;
        }
        let gen_before = self.fac.generation();
        let update = match self.fac.update(prob, &self.settings) {
            Ok(u) => u,
            Err(FactorError::NonConvex) => {
                self.warm = false;
                return Status::NonConvex;
            }
            Err(FactorError::NotFinite) => {
                self.warm = false;
                return if prob.is_finite() {
                    Status::NumericalError
                } else {
                    Status::InvalidInput
                };
            }
        };
        // A zero row is infeasible on its own or never binds.
        let tol = self.settings.primal_tol;
        for i in 0..m {
            if self.fac.scale(i) == 0.0 && prob.h[i] < -tol {
                self.z.fill(0.0);
                self.y.fill(0.0);
                self.z[i] = 1.0;
                self.certificate = true;
                self.warm = false;
                return Status::PrimalInfeasible;
            }
        }
        for e in 0..p {
            if self.fac.scale(m + e) == 0.0 && prob.b[e].abs() > tol {
                self.z.fill(0.0);
                self.y.fill(0.0);
                self.y[e] = -prob.b[e].signum();
                self.certificate = true;
                self.warm = false;
                return Status::PrimalInfeasible;
            }
        }
        let warm = start != Start::Cold && self.warm;
        if !warm {
            self.nws = 0;
        }
        // Only rows of G outside the working set changed: its factors hold.
        if update == Update::Rows
            && self.ldl_for == gen_before
            && self.ws.as_slice()[..self.nws]
                .iter()
                .all(|&id| id >= m || !self.fac.changed(id))
        {
            self.ldl_for = self.fac.generation();
        }
        if !warm || self.ldl_for != self.fac.generation() {
            self.refactor();
        }
        let rho = self.fac.rho();
        if !(warm && rho > 0.0) {
            self.xk.fill(0.0);
        } else {
            self.xk.copy_from(&self.x);
        }
        // Proximal outer loop; a single pass when Q is positive definite.
        let mut restartable = warm;
        loop {
            for j in 0..n {
                self.f[j] = prob.q[j] - rho * self.xk[j];
            }
            self.fac.linear(
                self.f.as_slice(),
                prob.h.as_slice(),
                prob.b.as_slice(),
                self.v.as_mut_slice(),
                self.dg.as_mut_slice(),
                self.da.as_mut_slice(),
            );
            let status = self.dual_loop(iters, t0, restartable);
            restartable = false;
            if status != Status::Solved {
                return status;
            }
            self.fac
                .x_of(self.u.as_slice(), self.v.as_slice(), self.x.as_mut_slice());
            if rho == 0.0 {
                return Status::Solved;
            }
            for j in 0..n {
                self.tn[j] = self.x[j] - self.xk[j];
            }
            // Stationarity of the QP holds up to rho (x_k+1 - x_k).
            let step = amax(self.tn.as_slice());
            if rho * step <= self.settings.prox_tol * amax(prob.q.as_slice()).max(1.0) {
                return Status::Solved;
            }
            if self.is_ray(prob) {
                let t = &mut self.tn;
                self.x.copy_from(t);
                self.x /= step;
                return Status::DualInfeasible;
            }
            self.xk.copy_from(&self.x);
            *iters += 1;
            if *iters >= self.settings.max_iter {
                return Status::MaxIterations;
            }
            if self.past_deadline(t0) {
                return Status::Deadline;
            }
        }
    }

    #[inline(always)]
    fn past_deadline(&self, t0: &Instant) -> bool {
        self.settings
            .deadline_ns
            .is_some_and(|b| t0.elapsed().as_nanos() as u64 >= b)
    }

    /// Right-hand side of constraint `id`.
    #[inline(always)]
    fn d_of(&self, id: usize) -> f64 {
        let m = size::<M>(self.m);
        if id < m { self.dg[id] } else { self.da[id - m] }
    }

    /// `u = -M_W' lam`: the LDP point of the current multipliers (of the
    /// working set's own optimum `lam*` when `star`).
    #[inline(always)]
    fn primal_u(&mut self, star: bool) {
        let k = self.ldl.len();
        let lam = if star { &self.lam_star } else { &self.lam };
        let u = self.u.as_mut_slice();
        u.fill(0.0);
        for i in 0..k {
            self.fac.axpy_row(-lam[i], self.ws[i], u);
        }
    }

    /// The smallest ratio `num(i) / den(i)` over inequality entries with
    /// `den(i) > 0`: `(entry, ratio)`, ties to the lowest row (Bland's
    /// rule, against cycling on degenerate steps), `NONE` if none.
    #[inline(always)]
    fn ratio_test(&self, num: impl Fn(usize) -> f64, den: impl Fn(usize) -> f64) -> (usize, f64) {
        let m = size::<M>(self.m);
        let (mut r, mut best) = (NONE, f64::INFINITY);
        for i in 0..self.ldl.len() {
            let id = self.ws[i];
            let d = den(i);
            if id >= m || !(d > 0.0) {
                continue;
            }
            let a = (num(i) / d).max(0.0);
            if a < best || (a == best && id < self.ws[r]) {
                (r, best) = (i, a);
            }
        }
        (r, best)
    }

    /// DAQP Algorithm 1 on the current `d`, from the current working set
    /// and dual-feasible multipliers. `Solved`: `u` (and `lam`) optimal.
    #[inline(always)]
    fn dual_loop(&mut self, iters: &mut u32, t0: &Instant, mut restartable: bool) -> Status {
        let s = self.settings;
        // Changes made since the point first met `polish_tol`.
        let mut polishing = 0;
        let mut warm_rounds = if restartable && self.shifted {
            WARM_ROUNDS
        } else {
            0
        };
        // `d` is new (a new tick or proximal step).
        self.screen = false;
        self.mu_fresh = false;
        loop {
            if *iters >= s.max_iter {
                return Status::MaxIterations;
            }
            if self.past_deadline(t0) {
                return Status::Deadline;
            }
            let k = self.ldl.len();
            // DAQP eq. (11): lam* = -(M_W M_W')^-1 d_W.
            for i in 0..k {
                self.lam_star[i] = -self.d_of(self.ws[i]);
            }
            self.ldl.solve(&mut self.lam_star.as_mut_slice()[..k]);
            if restartable {
                restartable = false;
                if self.warm_set_is_poor() {
                    self.nws = 0;
                    self.refactor();
                    continue;
                }
            }
            if warm_rounds > 0 {
                warm_rounds -= 1;
                if self.enter_violated(iters) {
                    continue;
                }
                warm_rounds = 0;
            }
            // A negative lam*: step from lam towards lam* until the first
            // multiplier reaches zero, and drop its constraint.
            let (lam, lam_star, tol) = (&self.lam, &self.lam_star, s.dual_tol);
            let (r, alpha) = self.ratio_test(
                |i| lam[i],
                |i| {
                    if lam_star[i] < -tol {
                        lam[i] - lam_star[i]
                    } else {
                        0.0
                    }
                },
            );
            if r != NONE {
                for i in 0..k {
                    self.lam[i] += alpha * (self.lam_star[i] - self.lam[i]);
                }
                self.drop_entry(r);
                *iters += 1;
                continue;
            }
            self.lam
                .as_mut_slice()
                .copy_from_slice(self.lam_star.as_slice());
            self.primal_u(false);
            let (j, worst) = self.most_violated();
            if j == NONE {
                return self.check_redundant();
            }
            if -worst <= s.polish_tol {
                if polishing >= s.polish_changes {
                    return self.check_redundant();
                }
                polishing += 1;
            }
            *iters += 1;
            let pivot = self.prepare(j);
            if self.commit_if_independent(j, pivot, 0.0) {
                continue;
            }
            // M_j = sum_i c_i M_i over the working set: the dual objective
            // rises without bound along lam_W -= t c, lam_j = t unless a
            // multiplier with c_i > 0 reaches zero first (DAQP section 4.2).
            self.ldl.dependency(self.dep.as_mut_slice());
            let (lam, dep) = (&self.lam, &self.dep);
            let (r, t) = self.ratio_test(|i| lam[i], |i| if dep[i] > tol { dep[i] } else { 0.0 });
            if r == NONE {
                // A certificate only if the violation exceeds what the
                // working set's own slack (each row holds to about
                // `primal_tol`) can add up to along `c`: a round-off
                // violation of a row that is a large combination of an
                // ill-conditioned working set is not infeasibility (seen
                // on generated QPs with redundant active rows: 2.4e-9
                // against sum |c_i| = 1800).
                let mut reach = 1.0;
                for i in 0..k {
                    reach += self.dep[i].abs();
                }
                if -worst <= s.primal_tol * reach {
                    return if -worst <= s.polish_tol {
                        self.check_redundant()
                    } else {
                        Status::NumericalError
                    };
                }
                self.farkas(j, 1.0);
                return Status::PrimalInfeasible;
            }
            for i in 0..k {
                self.lam[i] -= t * self.dep[i];
            }
            self.drop_entry(r);
            // Now independent (it replaces row r in the span); if round-off
            // says otherwise the next pass selects it again.
            self.try_add(j, t);
        }
    }

    /// The most violated inactive constraint at `u`, ties to the lowest
    /// row: `(row, slack)`, `(NONE, -primal_tol)` when every row holds to
    /// `primal_tol`.
    ///
    /// Screened: the rows of `M` are unit length, so from the reference
    /// point `uref` to `u` no row's slack falls by more than
    /// `|u - uref|`. A row whose slack at `uref` exceeds that by
    /// `primal_tol` cannot be violated at `u` and is not evaluated; the
    /// others are, one dot product each. Only when those would read half
    /// of what `M_g u` reads is the full product formed, and `u` becomes
    /// the reference. The choice is the unscreened one (up to the rounding
    /// of a dot product against the full product's): a step of the dual
    /// loop moves `u` a short way next to the distance of most rows (the
    /// full-horizon contour MPC: 562 rows, 40-76 changes on a hard tick,
    /// each an `M_g u` of 240 KB before), so most changes read a few rows.
    #[inline(always)]
    fn most_violated(&mut self) -> (usize, f64) {
        let (n, m, _) = self.sizes();
        let tol = self.settings.primal_tol;
        if self.screen {
            let (u, ur) = (self.u.as_slice(), self.uref.as_slice());
            let (mut moved, mut size) = (0.0, 0.0);
            for j in 0..n {
                let e = u[j] - ur[j];
                moved += e * e;
                size += u[j] * u[j] + ur[j] * ur[j];
            }
            // A row can be violated only if its slack at `uref` is below
            // `reach - tol`.
            let reach =
                moved.sqrt() * (1.0 + SCREEN_ROUNDING) + SCREEN_ROUNDING * (1.0 + size.sqrt());
            let (lim, budget) = (reach - tol, self.fac.work_g() / 2);
            let (mut k, mut work, mut few) = (0, 0, true);
            for i in 0..m {
                if !self.active[i] && self.sref[i] < lim {
                    self.cand[k] = i;
                    k += 1;
                    work += n - self.fac.first(i);
                    if work > budget {
                        few = false;
                        break;
                    }
                }
            }
            if few {
                self.mu_fresh = false;
                let (mut j, mut worst) = (NONE, -tol);
                for &i in &self.cand.as_slice()[..k] {
                    let slack = self.dg[i] - self.fac.dot_row(i, u);
                    if slack < worst {
                        (j, worst) = (i, slack);
                    }
                }
                return (j, worst);
            }
        }
        self.full_slacks();
        self.mu_fresh = true;
        let (mut j, mut worst) = (NONE, -tol);
        for i in 0..m {
            if !self.active[i] && self.sref[i] < worst {
                (j, worst) = (i, self.sref[i]);
            }
        }
        (j, worst)
    }

    /// `mu = M_g u` and every row's slack `d - mu` into `sref`, with `u`
    /// as the screening's reference point.
    #[inline(always)]
    fn full_slacks(&mut self) {
        let m = size::<M>(self.m);
        self.fac.mul_g(self.u.as_slice(), self.mu.as_mut_slice());
        for i in 0..m {
            self.sref[i] = self.dg[i] - self.mu[i];
        }
        self.uref.copy_from(&self.u);
        self.screen = true;
        self.mu_fresh = false;
    }

    /// A working set moved along the horizon is a prediction: it misses
    /// what entered at the end of the horizon, and when its own subproblem
    /// gives some rows a negative multiplier, the dual loop would step
    /// towards `lam*` and drop one row at a time. Along a chain of coupled
    /// rows `lam*` alternates in sign: on the full-horizon contour MPC
    /// (velocity rows on consecutive samples of a low-pass loop) the loop
    /// dropped every other row and added them back, 45-48 changes where
    /// the optimal set differed from the shifted one by 3 rows. So the
    /// rows violated at the subproblem's own optimum `u* = -M_W' lam*`
    /// enter first (lowest rows first, as many as `lam*` has negative
    /// inequality entries, each counted as a change), with zero
    /// multipliers: `lam` stays dual feasible and the dual loop goes on
    /// from a larger set.
    /// Only for shifted sets: the FF-MPC's unshifted set (last tick's own
    /// optimum) needed 2520 changes on its test sequence with it, 315
    /// without. Returns whether a row entered.
    #[inline(never)]
    fn enter_violated(&mut self, iters: &mut u32) -> bool {
        let m = size::<M>(self.m);
        let (_, leaving) = self.leaving();
        if leaving == 0 {
            return false;
        }
        self.primal_u(true);
        self.full_slacks();
        let mut entered = 0;
        for i in 0..m {
            if entered >= leaving || *iters >= self.settings.max_iter {
                break;
            }
            if !self.active[i] && self.sref[i] < -self.settings.primal_tol {
                *iters += 1;
                entered += usize::from(self.try_add(i, 0.0));
            }
        }
        entered > 0
    }

    /// Would most of a warm working set leave? More than
    /// `restart_share` of its inequality rows (and at least
    /// [`RESTART_MIN_ROWS`]) have a negative multiplier `lam*` in its own
    /// subproblem: the dual loop would drop them one change at a time (on
    /// WHLIPBAL1-4 from a 1 % perturbation, 39-44 changes where a cold
    /// solve needs 0-2), so a cold start is cheaper.
    #[inline(always)]
    fn warm_set_is_poor(&self) -> bool {
        let (rows, leaving) = self.leaving();
        leaving >= RESTART_MIN_ROWS && leaving as f64 > self.settings.restart_share * rows as f64
    }

    /// `(rows, leaving)`: the working set's inequality rows, and those of
    /// them with a negative `lam*` (equality multipliers are free).
    #[inline(always)]
    fn leaving(&self) -> (usize, usize) {
        let m = size::<M>(self.m);
        let (mut rows, mut leaving) = (0usize, 0usize);
        for i in 0..self.ldl.len() {
            if self.ws[i] < m {
                rows += 1;
                leaving += usize::from(self.lam_star[i] < -self.settings.dual_tol);
            }
        }
        (rows, leaving)
    }

    /// At an optimum of the working set: every redundant equality must
    /// hold (it follows from the others, so its residual is fixed by the
    /// data); one that does not makes the equalities inconsistent.
    #[inline(always)]
    fn check_redundant(&mut self) -> Status {
        let (_, m, p) = self.sizes();
        for e in 0..p {
            if !self.redundant[e] || self.fac.scale(m + e) == 0.0 {
                continue;
            }
            let res = self.da[e] - dot(self.fac.row(m + e), self.u.as_slice());
            if res.abs() > self.settings.primal_tol {
                self.prepare(m + e);
                self.ldl.dependency(self.dep.as_mut_slice());
                self.farkas(m + e, -res.signum());
                return Status::PrimalInfeasible;
            }
        }
        Status::Solved
    }

    /// Farkas certificate `sign (e_j - sum_i c_i e_W(i))` (scaled back to
    /// the QP's rows) into `z`, `y`: `G'z + A'y = 0`, `h'z + b'y < 0`,
    /// `z >= 0`, for a constraint `j` dependent on the working set by `dep`.
    #[inline(always)]
    fn farkas(&mut self, j: usize, sign: f64) {
        let m = size::<M>(self.m);
        self.z.fill(0.0);
        self.y.fill(0.0);
        let put = |id: usize, w: f64, s: &mut Self| {
            let w = w * s.fac.scale(id);
            if id < m {
                // Entries the ratio test treated as zero (|c_i| <= dual_tol)
                // may be round-off negative.
                s.z[id] = w.max(0.0);
            } else {
                s.y[id - m] = w;
            }
        };
        put(j, sign, self);
        for i in 0..self.ldl.len() {
            put(self.ws[i], -sign * self.dep[i], self);
        }
        self.certificate = true;
    }

    /// Is the proximal step `tn` a ray along which the objective falls
    /// without bound: `q'd < 0` and `|Q d|, (G d)+, |A d| <= tol (-q'd)`?
    #[inline(always)]
    fn is_ray(&mut self, prob: &Problem<N, M, P>) -> bool {
        let (n, m, p) = self.sizes();
        let d = self.tn.as_slice();
        let qd = dot(prob.q.as_slice(), d);
        if !(qd < 0.0) {
            return false;
        }
        let lim = self.settings.infeasibility_tol * -qd;
        let t = self.f.as_mut_slice();
        t.fill(0.0);
        gemv_n(prob.Q.as_slice(), n, n, n, d, t);
        let tm = self.tm.as_mut_slice();
        tm.fill(0.0);
        gemv_n(prob.G.as_slice(), m, m, n, d, tm);
        let tp = self.tp.as_mut_slice();
        tp.fill(0.0);
        gemv_n(prob.A.as_slice(), p, p, n, d, tp);
        amax(t) <= lim && amax(tp) <= lim && tm.iter().all(|&v| v <= lim)
    }

    /// Multipliers from the working set, the point for a status that
    /// stopped early, and the figures.
    #[inline(always)]
    fn finish(
        &mut self,
        prob: &Problem<N, M, P>,
        status: Status,
        iters: u32,
        t0: &Instant,
    ) -> Info {
        let (n, m, p) = self.sizes();
        let mut info = Info {
            status,
            iterations: iters,
            ..Info::default()
        };
        if matches!(status, Status::InvalidInput | Status::NonConvex) {
            info.primal_residual = f64::NAN;
            info.dual_residual = f64::NAN;
            info.gap = f64::NAN;
            info.objective = f64::NAN;
            info.solve_ns = t0.elapsed().as_nanos() as u64;
            return info;
        }
        if !matches!(status, Status::Solved | Status::DualInfeasible) {
            // The latest dual-feasible iterate.
            self.primal_u(false);
            self.fac
                .x_of(self.u.as_slice(), self.v.as_slice(), self.x.as_mut_slice());
        }
        if !self.certificate {
            self.z.fill(0.0);
            self.y.fill(0.0);
            for i in 0..self.ldl.len() {
                let id = self.ws[i];
                let w = self.lam[i] * self.fac.scale(id);
                if id < m {
                    self.z[id] = w;
                } else {
                    self.y[id - m] = w;
                }
            }
        }
        let x = self.x.as_slice();
        // Residuals on the QP's own data: Gx - h, Ax - b, and
        // Qx + q + G'z + A'y.
        let tm = self.tm.as_mut_slice();
        if status == Status::Solved {
            // `mu = M_g u` for this very `u`: left by the last pass of the
            // dual loop when it was a full one, formed here after a
            // screened one. Then `G_i x - h_i = (mu_i - d_i) / s_i` (the
            // rows of `M` are `s_i G_i L'^-1`, `x = L'^-1 (u - v)`): no
            // product with `G` again.
            if !self.mu_fresh {
                self.fac.mul_g(self.u.as_slice(), self.mu.as_mut_slice());
            }
            for i in 0..m {
                let s = self.fac.scale(i);
                tm[i] = if s > 0.0 {
                    (self.mu[i] - self.dg[i]) / s
                } else {
                    -prob.h[i]
                };
            }
        } else {
            for i in 0..m {
                tm[i] = -prob.h[i];
            }
            gemv_n(prob.G.as_slice(), m, m, n, x, tm);
        }
        let tp = self.tp.as_mut_slice();
        for e in 0..p {
            tp[e] = -prob.b[e];
        }
        gemv_n(prob.A.as_slice(), p, p, n, x, tp);
        let gviol = tm.iter().fold(0.0f64, |v, &r| v.max(r));
        info.primal_residual = gviol.max(amax(tp));
        info.gap = tm
            .iter()
            .zip(self.z.as_slice())
            .fold(0.0, |g, (&r, &z)| g + (r * z).abs());
        let t = self.tn.as_mut_slice();
        t.fill(0.0);
        gemv_n(prob.Q.as_slice(), n, n, n, x, t);
        let xqx = dot(x, t);
        for j in 0..n {
            t[j] += prob.q[j];
        }
        if self.certificate {
            gemv_t(prob.G.as_slice(), m, m, n, self.z.as_slice(), t);
        } else {
            // `z` is zero off the working set.
            let g = prob.G.as_slice();
            for &id in &self.ws.as_slice()[..self.ldl.len()] {
                if id < m {
                    let zi = self.z[id];
                    for (j, tj) in t.iter_mut().enumerate().take(n) {
                        *tj += zi * g[id + j * m];
                    }
                }
            }
        }
        gemv_t(prob.A.as_slice(), p, p, n, self.y.as_slice(), t);
        info.dual_residual = amax(t);
        info.objective = 0.5 * xqx + dot(prob.q.as_slice(), x) + prob.r;
        let stalled = status == Status::Deadline && iters == 0;
        self.stalls = if stalled {
            self.stalls.saturating_add(1)
        } else {
            0
        };
        self.warm = matches!(
            status,
            Status::Solved | Status::MaxIterations | Status::Deadline
        ) && self.stalls < STALL_LIMIT;
        info.solve_ns = t0.elapsed().as_nanos() as u64;
        info
    }
}
