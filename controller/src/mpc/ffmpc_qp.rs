//! The QP solvers of the FF-MPC (chapter 3): one trait, [`QpBackend`], and
//! three implementations for the same problems ([`super::ffmpc::QpData`],
//! `min 1/2 z'Qz + q'z  s.t.  Gz <= h`, `Q` and `G` constant, `q` and `h`
//! new every sample):
//!
//! * [`OnlineBackend`]: this project's interior-point solver
//!   ([`crate::qp`], section 4.7) warm-started by residual regulation
//!   (eq. 4.15) from the previous sample's solution. Generic over the
//!   nalgebra sizes: `Const` sizes keep the whole workspace inline, `Dyn`
//!   sizes allocate it in `new()`; `solve()` allocates nothing either way.
//!   This is the solver the daemon runs on line.
//! * [`ClarabelBackend`]: Clarabel, an independent solver, the offline
//!   reference the on-line one is checked against.
//! * [`UnconstrainedBackend`]: the closed-form optimum of eq. 3.6 (no
//!   inequalities), for the convergence study of section 3.2.

#![allow(non_snake_case)]

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim, U0};

use super::ffmpc::QpData;
use super::fts::FfMpcConfig;
use crate::qp::{self, QpAllocator};

/// The result of one QP solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Solve {
    /// The solver reports success.
    pub ok: bool,
    /// Status code for telemetry ([`qp::Status::code`] numbering: 1 solved,
    /// 2 iteration cap, 3 deadline, 4/5 infeasible, 6 numerical error,
    /// 7 invalid input).
    pub status: u32,
    /// Iterations.
    pub iterations: u32,
    /// Inequality rows active at the returned point (0 if unknown).
    pub active: u32,
    /// Wall time of the solve itself, ns.
    pub solve_ns: u64,
}

/// A QP solver for the FF-MPC's problems.
pub trait QpBackend {
    /// Name in reports.
    fn name(&self) -> &'static str;
    /// Solve `data` into `z`.
    fn solve(&mut self, data: &QpData, z: &mut DVector<f64>) -> Solve;
    /// Forget any previous solution (the next solve starts cold).
    fn reset(&mut self) {}
}

/// Settings of the on-line solver for the FF-MPC's QPs: `tolerance` for
/// feasibility and gap, `max-iterations` as the cap of one tick,
/// `refine-steps` of iterative refinement per Newton solve.
///
/// The problems are scaled (errors in micrometres, every constraint row
/// divided by its limit, see [`super::ffmpc`]), so the tolerances apply as
/// they are. A capped solve still returns its best iterate, which the
/// governor applies and flags.
pub fn online_settings(c: &FfMpcConfig) -> qp::Settings {
    qp::Settings {
        max_iter: c.max_iterations,
        feastol: c.tolerance,
        abstol: c.tolerance,
        reltol: c.tolerance,
        refine_steps: c.refine_steps,
        ..qp::Settings::default()
    }
}

/// How a receding-horizon QP's variables and rows move one sample on: the
/// first `plan_blocks` blocks of `n` variables and the first `row_blocks`
/// blocks of `n` inequality rows are time series over the horizon (what was
/// planned for step `j + 1` becomes the guess for step `j`; the last step
/// repeats); everything after them (slacks, their bounds) stays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Horizon {
    /// Steps per block.
    pub n: usize,
    /// Time-series blocks at the start of `x`.
    pub plan_blocks: usize,
    /// Time-series blocks at the start of the rows of `G` (`z`, `s`).
    pub row_blocks: usize,
}

impl Horizon {
    fn shift(n: usize, blocks: usize, v: &mut [f64]) {
        for b in 0..blocks {
            v.copy_within(b * n + 1..(b + 1) * n, b * n);
        }
    }
}

/// This project's solver ([`crate::qp`]) on the FF-MPC's QPs, warm-started
/// (eq. 4.15, residual regulation) from its previous solution, or, with
/// [`OnlineBackend::shifted`], from that solution moved one sample along
/// the horizon. `Q` and `G` are copied once in [`OnlineBackend::new`]; each
/// solve copies `q` and `h` in place.
#[derive(Debug)]
pub struct OnlineBackend<N: Dim, M: Dim>
where
    DefaultAllocator: QpAllocator<N, M, U0> + Allocator<N, N> + Allocator<M, N>,
{
    problem: qp::Problem<N, M, U0>,
    solver: qp::Solver<N, M, U0>,
    start: qp::Start,
    horizon: Option<Horizon>,
    have_previous: bool,
    x: nalgebra::OVector<f64, N>,
    y: nalgebra::OVector<f64, U0>,
    z: nalgebra::OVector<f64, M>,
    s: nalgebra::OVector<f64, M>,
}

/// The on-line solver with sizes known at run time.
pub type DynOnlineBackend = OnlineBackend<nalgebra::Dyn, nalgebra::Dyn>;

/// Variables and rows of the `fts` preset's dual-stage QP (two stages of
/// `n = 20` inputs and 7 slacks; 7 constraint groups of `2 n` rows and the
/// 7 slack bounds): compiled with fixed sizes, which the experiment
/// measured 1.2x faster than `Dyn` on the same QPs (trip counts known to
/// the compiler).
pub const PRESET_DIMS: (usize, usize) = (47, 287);

/// The on-line solver for QPs shaped like `data`, warm-started from the
/// previous solution shifted along `horizon` when given: `Const` sizes
/// when they are the preset's, `Dyn` otherwise. The `Const` workspace is
/// ~0.7 MB and passes through the stack once while it is boxed (fine on a
/// main or test thread; the loop thread only receives the box).
pub fn online_backend(
    data: &QpData,
    settings: qp::Settings,
    horizon: Option<Horizon>,
) -> Result<Box<dyn QpBackend + Send>, qp::SettingsError> {
    use nalgebra::{Const, Dyn};
    type Preset = OnlineBackend<Const<{ PRESET_DIMS.0 }>, Const<{ PRESET_DIMS.1 }>>;
    Ok(if (data.q.len(), data.h.len()) == PRESET_DIMS {
        let mut b = Box::new(Preset::new(data, settings)?);
        b.horizon = horizon;
        b
    } else {
        let mut b = Box::new(OnlineBackend::<Dyn, Dyn>::new(data, settings)?);
        b.horizon = horizon;
        b
    })
}

impl<N: Dim, M: Dim> OnlineBackend<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0> + Allocator<N, N> + Allocator<M, N>,
{
    /// Set up for the structure of `data` (sizes must match `Const` ones).
    pub fn new(data: &QpData, settings: qp::Settings) -> Result<Self, qp::SettingsError> {
        let (n, m) = (data.q.len(), data.h.len());
        let mut problem = qp::Problem::<N, M, U0>::zeros(n, m, 0)?;
        problem.Q.as_mut_slice().copy_from_slice(data.Q.as_slice());
        problem.G.as_mut_slice().copy_from_slice(data.G.as_slice());
        let (x, y, z) = (problem.q.clone(), problem.b.clone(), problem.h.clone());
        Ok(Self {
            solver: qp::Solver::new(n, m, 0, settings)?,
            start: qp::Start::Warm,
            horizon: None,
            have_previous: false,
            s: z.clone(),
            x,
            y,
            z,
            problem,
        })
    }

    /// Start every solve from `start` instead (default: [`qp::Start::Warm`]).
    pub fn with_start(mut self, start: qp::Start) -> Self {
        self.start = start;
        self
    }

    /// Warm-start from the previous solution shifted along `horizon`.
    pub fn shifted(mut self, horizon: Horizon) -> Self {
        self.horizon = Some(horizon);
        self
    }

    /// The last solve's figures.
    pub fn info(&self) -> &qp::Info {
        self.solver.info()
    }
}

impl<N: Dim, M: Dim> QpBackend for OnlineBackend<N, M>
where
    DefaultAllocator: QpAllocator<N, M, U0> + Allocator<N, N> + Allocator<M, N>,
{
    fn name(&self) -> &'static str {
        "ours"
    }

    fn reset(&mut self) {
        self.solver.reset();
        self.have_previous = false;
    }

    fn solve(&mut self, data: &QpData, z: &mut DVector<f64>) -> Solve {
        self.problem
            .q
            .as_mut_slice()
            .copy_from_slice(data.q.as_slice());
        self.problem
            .h
            .as_mut_slice()
            .copy_from_slice(data.h.as_slice());
        if let (Some(hz), true, qp::Start::Warm) = (self.horizon, self.have_previous, self.start) {
            self.x.copy_from(self.solver.x());
            self.z.copy_from(self.solver.z());
            self.s.copy_from(self.solver.s());
            Horizon::shift(hz.n, hz.plan_blocks, self.x.as_mut_slice());
            Horizon::shift(hz.n, hz.row_blocks, self.z.as_mut_slice());
            Horizon::shift(hz.n, hz.row_blocks, self.s.as_mut_slice());
            self.solver
                .set_warm_start(&self.x, &self.y, &self.z, &self.s);
        }
        let info = self.solver.solve(&self.problem, self.start);
        self.have_previous = matches!(
            info.status,
            qp::Status::Solved | qp::Status::MaxIterations | qp::Status::Deadline
        );
        z.as_mut_slice().copy_from_slice(self.solver.x().as_slice());
        Solve {
            ok: info.status.is_solved(),
            status: info.status.code(),
            iterations: info.iterations,
            active: self.solver.active_count(),
            solve_ns: info.solve_ns,
        }
    }
}

/// Clarabel (interior point, sparse, independent of this project): the
/// offline reference. `Q` and `G` are set up once; each solve updates `q`
/// and `h` in place.
pub struct ClarabelBackend {
    solver: clarabel::solver::DefaultSolver<f64>,
    qv: Vec<f64>,
    hv: Vec<f64>,
}

impl std::fmt::Debug for ClarabelBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ClarabelBackend")
    }
}

fn csc(m: &DMatrix<f64>, upper_only: bool) -> clarabel::algebra::CscMatrix<f64> {
    let (rows, cols) = m.shape();
    let (mut colptr, mut rowval, mut nzval) = (vec![0], vec![], vec![]);
    for j in 0..cols {
        for i in 0..rows {
            if upper_only && i > j {
                break;
            }
            let v = m[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    clarabel::algebra::CscMatrix::new(rows, cols, colptr, rowval, nzval)
}

impl ClarabelBackend {
    /// Set up for the structure of `data` (its `q`, `h` are replaced each
    /// solve), with gap and feasibility tolerances `tol`.
    pub fn new(data: &QpData, tol: f64) -> Self {
        use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, NonnegativeConeT};
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            .tol_ktratio(tol.sqrt().min(1e-6))
            .max_iter(200)
            .build()
            .expect("valid Clarabel settings");
        let P = csc(&data.Q, true);
        let A = csc(&data.G, false);
        let cones = [NonnegativeConeT(data.h.len())];
        let solver = DefaultSolver::new(
            &P,
            data.q.as_slice(),
            &A,
            data.h.as_slice(),
            &cones,
            settings,
        )
        .expect("FF-MPC QP has consistent dimensions");
        Self {
            solver,
            qv: data.q.as_slice().to_vec(),
            hv: data.h.as_slice().to_vec(),
        }
    }
}

impl QpBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, data: &QpData, z: &mut DVector<f64>) -> Solve {
        use clarabel::solver::{IPSolver, SolverStatus};
        self.qv.copy_from_slice(data.q.as_slice());
        self.hv.copy_from_slice(data.h.as_slice());
        let ok_update =
            self.solver.update_q(&self.qv).is_ok() && self.solver.update_b(&self.hv).is_ok();
        let t0 = std::time::Instant::now();
        self.solver.solve();
        let solve_ns = t0.elapsed().as_nanos() as u64;
        let sol = &self.solver.solution;
        z.copy_from_slice(&sol.x);
        let ok = ok_update
            && matches!(
                sol.status,
                SolverStatus::Solved | SolverStatus::AlmostSolved
            );
        Solve {
            ok,
            status: if ok { 1 } else { 6 },
            iterations: sol.iterations,
            active: 0,
            solve_ns,
        }
    }
}

/// The unconstrained optimum (eq. 3.6): `Q_uu u = -q_u`, slacks zero.
/// Used for the convergence check of section 3.2.
#[derive(Debug)]
pub struct UnconstrainedBackend {
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    rhs: DVector<f64>,
    nu: usize,
}

impl UnconstrainedBackend {
    /// Factor the input block of `Q` once.
    ///
    /// # Panics
    /// If `Q` is not positive definite (it is by construction).
    pub fn new(data: &QpData, nu: usize) -> Self {
        let quu = data.Q.view((0, 0), (nu, nu)).into_owned();
        Self {
            chol: quu.cholesky().expect("Q is positive definite"),
            rhs: DVector::zeros(nu),
            nu,
        }
    }
}

impl QpBackend for UnconstrainedBackend {
    fn name(&self) -> &'static str {
        "unconstrained"
    }

    fn solve(&mut self, data: &QpData, z: &mut DVector<f64>) -> Solve {
        let t0 = std::time::Instant::now();
        self.rhs.copy_from(&data.q.rows(0, self.nu));
        self.rhs.neg_mut();
        self.chol.solve_mut(&mut self.rhs);
        z.fill(0.0);
        z.rows_mut(0, self.nu).copy_from(&self.rhs);
        Solve {
            ok: true,
            status: 1,
            iterations: 1,
            active: 0,
            solve_ns: t0.elapsed().as_nanos() as u64,
        }
    }
}
