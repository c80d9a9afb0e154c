//! Table 4.1 rebuilt: solves per second of the nominal run's QPs, by solver
//! variant. The QPs are recorded from closed-loop runs (the full 50-step
//! horizon and the down-sampled one) and re-solved offline in the order the
//! loop met them, so warm starts see the same sequence as on line.

use std::sync::{Arc, Mutex};

use controller::mpc::backend::{
    Fixed, Horizon, Method, QpBackend, QpView, SolveReport, active_set, fixed,
};
use controller::mpc::contour::ContourPlanner;
use controller::qp::{DynProblem, Kkt, Settings, Start};
use nalgebra::Dyn;

use crate::experiment::common::quantile;

/// The fixed-size solver on `Dyn` sizes that also keeps a copy of the
/// problems of the solves in `[from, to)` (allocates: tools only).
#[derive(Debug)]
pub struct Recorder {
    inner: Fixed<Dyn, Dyn>,
    from: u64,
    to: u64,
    tick: u64,
    problems: Arc<Mutex<Vec<DynProblem>>>,
}

impl Recorder {
    /// Record ticks `[from, to)` of a solver built with `settings` into
    /// the returned list (in tick order).
    pub fn new(
        planner: &ContourPlanner,
        settings: Settings,
        start: Start,
        from: u64,
        to: u64,
    ) -> (Self, Arc<Mutex<Vec<DynProblem>>>) {
        let (n, m) = planner.qp().dims();
        let problems = Arc::new(Mutex::new(Vec::new()));
        (
            Self {
                inner: Fixed::new(n, m, settings, start, None).expect("valid settings"),
                from,
                to,
                tick: 0,
                problems: problems.clone(),
            },
            problems,
        )
    }
}

impl QpBackend for Recorder {
    fn name(&self) -> &'static str {
        "qp (recording)"
    }
    fn dims(&self) -> (usize, usize) {
        self.inner.dims()
    }
    fn data(&mut self) -> QpView<'_> {
        self.inner.data()
    }
    fn solve(&mut self) -> SolveReport {
        if (self.from..self.to).contains(&self.tick) {
            let p = DynProblem::try_from_problem(self.inner.problem()).expect("Dyn sizes fit");
            self.problems.lock().expect("not poisoned").push(p);
        }
        self.tick += 1;
        self.inner.solve()
    }
    fn solution(&self) -> &[f64] {
        self.inner.solution()
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// Timing of one solver variant over a problem sequence.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Timing {
    /// Solves per second, `1 / median solve time` (the solver's own
    /// wall-clock time).
    pub hz: f64,
    /// Solves per second of this thread's CPU time, `1 / median`: what the
    /// solver costs when it has a core to itself (the wall clock also
    /// counts the time slices other processes took on a shared machine).
    pub hz_cpu: f64,
    /// Median CPU time per solve, ns.
    pub median_cpu_ns: f64,
    /// Median solve time, ns.
    pub median_ns: f64,
    /// Mean solve time, ns.
    pub mean_ns: f64,
    /// Median iterations (working-set changes for the active set).
    pub iterations_median: f64,
    /// Mean iterations.
    pub iterations_mean: f64,
    /// 99 % and longest solve time, ns.
    pub p99_ns: f64,
    /// See `p99_ns`.
    pub max_ns: f64,
    /// Problems timed.
    pub problems: usize,
    /// Of which solved to tolerance.
    pub solved: usize,
}

/// Solve `problems` in order with `settings` but `kkt` from `start` (the
/// first solve of a warm sequence starts cold and is not timed), with an
/// iteration cap of 100 and no deadline, on the backend of `method` the
/// daemon builds for their size (`Const` sizes for a compiled size, such
/// as the preset's; the active set with its default settings and the
/// interior point as its fallback), warm starts shifted along `horizon`.
/// Each problem is first copied into the backend's one
/// problem, as the governor builds its QP in place every tick: the solve
/// then finds its data in cache as in the loop, not in a recording
/// megabytes long.
pub fn time_sequence(
    problems: &[DynProblem],
    settings: Settings,
    kkt: Kkt,
    start: Start,
    method: Method,
    horizon: Option<Horizon>,
) -> Timing {
    let (n, m, _) = problems[0].dims();
    let settings = Settings {
        kkt,
        max_iter: 100,
        deadline_ns: None,
        ..settings
    };
    let mut backend = match method {
        Method::ActiveSet => active_set(n, m, Default::default(), settings, start, horizon),
        _ => fixed(n, m, settings, start, horizon),
    }
    .expect("valid settings");
    let mut ns = Vec::new();
    let mut cpu = Vec::new();
    let mut it = Vec::new();
    let mut solved = 0;
    for (i, problem) in problems.iter().enumerate() {
        let mut d = backend.data();
        d.Q.copy_from(&problem.Q);
        d.q.copy_from(&problem.q);
        d.G.copy_from(&problem.G);
        d.h.copy_from(&problem.h);
        let c0 = thread_cpu_ns();
        let report = backend.solve();
        let c1 = thread_cpu_ns();
        if start != Start::Cold && i == 0 {
            continue;
        }
        ns.push(report.solve_ns as f64);
        cpu.push(c1.saturating_sub(c0) as f64);
        it.push(report.iterations as f64);
        solved += report.solved as usize;
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        quantile(v, 0.5).unwrap_or(f64::NAN)
    };
    let mean = ns.iter().sum::<f64>() / ns.len().max(1) as f64;
    let iterations_mean = it.iter().sum::<f64>() / it.len().max(1) as f64;
    let count = ns.len();
    let median_ns = med(&mut ns);
    let p99_ns = quantile(&ns, 0.99).unwrap_or(f64::NAN);
    let max_ns = quantile(&ns, 1.0).unwrap_or(f64::NAN);
    let median_cpu_ns = med(&mut cpu);
    Timing {
        hz: 1e9 / median_ns,
        hz_cpu: 1e9 / median_cpu_ns,
        median_cpu_ns,
        median_ns,
        mean_ns: mean,
        iterations_median: med(&mut it),
        iterations_mean,
        p99_ns,
        max_ns,
        problems: count,
        solved,
    }
}

/// This thread's CPU time, ns (`CLOCK_THREAD_CPUTIME_ID`).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a
    // constant Linux supports, so the call only writes `ts`.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
