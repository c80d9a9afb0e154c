//! `tools qp solve` and `tools qp bench`: the QP solvers of
//! `controller::qp` (the interior point of dissertation section 4.7 and the
//! dual active-set backend of `qp::active_set`) on problem files in the
//! exchange format of `shared/qp-problems`, against Clarabel.

#![allow(non_snake_case)]

use controller::reference as clarabel_ref;

use controller::qp::active_set::{ActiveSetSolver, Settings as AsSettings};
use controller::qp::problem_file::{self, ProblemFile};
use controller::qp::{
    ConstProblem, ConstSolver, DynProblem, DynSolver, Info, Kkt, Problem, QpAllocator, Settings,
    Start,
};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Const, DefaultAllocator, Dim, Dyn};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// `tools qp ...`.
#[derive(clap::Subcommand, Debug)]
pub enum QpCommand {
    /// Solve one problem file and print the result.
    Solve(SolveArgs),
    /// Time ours (interior point and active set: Dyn cold, warm, Const)
    /// against Clarabel on every file in a directory.
    Bench(BenchArgs),
}

/// KKT method on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum KktArg {
    /// The whole (n + p + 2m) step system, LU.
    Full,
    /// Eq. 4.16: Cholesky of M = Q + G'W^-2 G.
    Reduced,
}

impl From<KktArg> for Kkt {
    fn from(k: KktArg) -> Self {
        match k {
            KktArg::Full => Kkt::Full,
            KktArg::Reduced => Kkt::Reduced,
        }
    }
}

/// Arguments of `tools qp solve`.
#[derive(clap::Args, Debug)]
pub struct SolveArgs {
    /// Problem file (JSON, `shared/qp-problems` format).
    pub file: PathBuf,
    /// KKT method.
    #[arg(long, value_enum, default_value = "reduced")]
    pub kkt: KktArg,
    /// Solve this problem file (same dimensions) first and warm-start
    /// from its solution with residual regulation.
    #[arg(long)]
    pub warm: Option<PathBuf>,
    /// Write one JSON object (stable keys) to FILE instead of the text;
    /// `-` or no FILE: to stdout.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    pub json: Option<PathBuf>,
    /// Iteration cap.
    #[arg(long, default_value_t = Settings::default().max_iter)]
    pub max_iter: u32,
}

/// Arguments of `tools qp bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Directory of problem files (default: the public test problems
    /// shipped in the workspace, `qp-problems/`).
    pub dir: Option<PathBuf>,
    /// Timed solves per problem and solver (median reported).
    #[arg(long, default_value_t = 51)]
    pub repeat: usize,
    /// Write `{"problems": [...]}` (stable keys) to FILE instead of the
    /// table; `-` or no FILE: to stdout.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    pub json: Option<PathBuf>,
}

/// What went wrong in `tools qp`.
#[derive(Debug, Error)]
pub enum QpToolError {
    /// A problem file is unreadable or malformed.
    #[error(transparent)]
    File(#[from] problem_file::ProblemFileError),
    /// The solver refused its settings or sizes.
    #[error(transparent)]
    Settings(#[from] controller::qp::SettingsError),
    /// `--warm` names a problem of other dimensions.
    #[error("--warm {warm}: dimensions {got:?} differ from {file}'s {want:?} (n, m, p)")]
    WarmDims {
        /// The warm file.
        warm: String,
        /// The problem file.
        file: String,
        /// Its dimensions.
        got: (usize, usize, usize),
        /// The problem's dimensions.
        want: (usize, usize, usize),
    },
    /// `--repeat` must be positive.
    #[error("--repeat must be at least 1 (got {0})")]
    Repeat(usize),
    /// The directory holds no problem files.
    #[error("{0}: no *.json problem files")]
    Empty(String),
    /// No directory given and none shipped.
    #[error(
        "no problem directory: give one, or set QP_PROBLEMS (the workspace's qp-problems/ is missing)"
    )]
    NoProblems,
    /// The JSON could not be written.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
}

/// Run `tools qp ...`.
pub fn run(cmd: QpCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        QpCommand::Solve(a) => solve_cmd(&a).map_err(Into::into),
        QpCommand::Bench(a) => bench_cmd(&a).map_err(Into::into),
    }
}

fn solve_cmd(a: &SolveArgs) -> Result<(), QpToolError> {
    let f = problem_file::read(&a.file)?;
    let (n, m, p) = f.problem.dims();
    let settings = Settings {
        kkt: a.kkt.into(),
        max_iter: a.max_iter,
        ..Settings::default()
    };
    let mut solver = DynSolver::new(n, m, p, settings)?;
    let mut start = Start::Cold;
    let mut warm_info = None;
    if let Some(w) = &a.warm {
        let wf = problem_file::read(w)?;
        if wf.problem.dims() != (n, m, p) {
            return Err(QpToolError::WarmDims {
                warm: w.display().to_string(),
                file: a.file.display().to_string(),
                got: wf.problem.dims(),
                want: (n, m, p),
            });
        }
        warm_info = Some(solver.solve(&wf.problem, Start::Cold));
        start = Start::Warm;
    }
    let info = solver.solve(&f.problem, start);
    let x: Vec<f64> = solver.x().iter().copied().collect();
    if let Some(out) = &a.json {
        let mut o = json!({
            "name": f.name,
            "kkt": Kkt::from(a.kkt).name(),
            "start": start.name(),
            "status": info.status.name(),
            "status_code": info.status.code(),
            "objective": finite_or_null(info.objective),
            "reference_objective": f.objective,
            "iterations": info.iterations,
            "primal_residual": finite_or_null(info.primal_residual),
            "dual_residual": finite_or_null(info.dual_residual),
            "gap": finite_or_null(info.gap),
            "solve_ns": info.solve_ns,
            "x": x,
        });
        if let Some(w) = warm_info {
            o["warm_source_iterations"] = json!(w.iterations);
        }
        write_json(out, &o.to_string())?;
    } else {
        println!("problem          {} (n={n}, m={m}, p={p})", f.name);
        println!(
            "kkt, start       {}, {}",
            Kkt::from(a.kkt).name(),
            start.name()
        );
        println!("status           {}", info.status.name());
        match f.objective {
            Some(r) => println!(
                "objective        {:.10e}  (reference {r:.10e})",
                info.objective
            ),
            None => println!("objective        {:.10e}", info.objective),
        }
        println!("iterations       {}", info.iterations);
        println!("primal_residual  {:.3e}", info.primal_residual);
        println!("dual_residual    {:.3e}", info.dual_residual);
        println!("gap              {:.3e}", info.gap);
        println!("solve_ns         {}", info.solve_ns);
        println!("x                {x:?}");
    }
    Ok(())
}

/// `text` to `out`, or to stdout when `out` is `-`.
fn write_json(out: &std::path::Path, text: &str) -> Result<(), QpToolError> {
    if out.as_os_str() == "-" {
        println!("{text}");
        Ok(())
    } else {
        std::fs::write(out, format!("{text}\n")).map_err(|e| QpToolError::Write {
            path: out.display().to_string(),
            reason: e.to_string(),
        })
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// A row of the bench.
#[derive(Clone, Debug, Default)]
struct Row {
    name: String,
    dims: (usize, usize, usize),
    solved: bool,
    cold_ns: u64,
    warm_ns: u64,
    const_ns: Option<u64>,
    full_ns: Option<u64>,
    clarabel_ns: u64,
    clarabel_solve_ns: u64,
    clarabel_solved: bool,
    it_cold: u32,
    it_warm: u32,
    it_full: Option<u32>,
    it_clarabel: u32,
    act: ActiveSetRow,
}

/// The active-set columns of a bench row (`None`: not run).
#[derive(Clone, Debug, Default)]
struct ActiveSetRow {
    solved: bool,
    cold_ns: u64,
    warm_ns: u64,
    const_ns: Option<u64>,
    const_warm_ns: Option<u64>,
    reused_ns: u64,
    it_cold: u32,
    it_warm: u32,
}

/// Active-set solves of `p` on the dimension types `(N, M, P)`: median ns
/// of cold solves (factors recomputed: `reset()` before each), of warm
/// solves (from the solution of a 1 % perturbation of `h` and `q`, solved
/// untimed before each; the factors of the unchanged `Q`, `G` reused) and
/// of cold solves with reused factors; iterations of the last cold and warm
/// solve.
fn active_set_times<N: Dim, M: Dim, P: Dim>(
    p: &DynProblem,
    repeat: usize,
) -> (u64, u64, u64, Info, Info)
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let qp = Problem::<N, M, P>::try_from_problem::<Dyn, Dyn, Dyn>(p).expect("sizes checked");
    let near = Problem::<N, M, P>::try_from_problem::<Dyn, Dyn, Dyn>(&perturbed(p))
        .expect("sizes checked");
    let (n, m, k) = p.dims();
    let mut s =
        Box::new(ActiveSetSolver::<N, M, P>::new(n, m, k, AsSettings::default()).expect("valid"));
    let (cold_ns, cold) = timed(repeat, || {
        s.reset();
        s.solve(&qp, Start::Cold)
    });
    let (reused_ns, _) = timed(repeat, || s.solve(&qp, Start::Cold));
    let mut warm_times = Vec::with_capacity(repeat);
    let mut warm = cold;
    for _ in 0..repeat {
        s.solve(&near, Start::Cold);
        let t = Instant::now();
        warm = s.solve(&qp, Start::Warm);
        warm_times.push(t.elapsed().as_nanos() as u64);
    }
    (cold_ns, median(warm_times), reused_ns, cold, warm)
}

fn active_set_bench(f: &ProblemFile, repeat: usize) -> ActiveSetRow {
    let p = &f.problem;
    let (cold_ns, warm_ns, reused_ns, cold, warm) = active_set_times::<Dyn, Dyn, Dyn>(p, repeat);
    let fixed = match p.dims() {
        (16, 32, 0) => Some(active_set_times::<Const<16>, Const<32>, Const<0>>(
            p, repeat,
        )),
        (50, 100, 0) => Some(active_set_times::<Const<50>, Const<100>, Const<0>>(
            p, repeat,
        )),
        _ => None,
    };
    ActiveSetRow {
        solved: solved_like_reference(f, &cold),
        cold_ns,
        warm_ns,
        const_ns: fixed.map(|t| t.0),
        const_warm_ns: fixed.map(|t| t.1),
        reused_ns,
        it_cold: cold.iterations,
        it_warm: warm.iterations,
    }
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort_unstable();
    v[v.len() / 2]
}

/// Time `f` `k` times; median ns and the last result.
fn timed<R>(k: usize, mut f: impl FnMut() -> R) -> (u64, R) {
    let mut times = Vec::with_capacity(k);
    let mut last = None;
    for _ in 0..k {
        let t = Instant::now();
        let r = f();
        times.push(t.elapsed().as_nanos() as u64);
        last = Some(r);
    }
    (median(times), last.expect("k >= 1"))
}

/// Deterministic +-1% perturbation of `q` and `h`.
fn perturbed(p: &DynProblem) -> DynProblem {
    let mut out = p.clone();
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for v in out.q.iter_mut().chain(out.h.iter_mut()) {
        *v *= 1.0 + 0.01 * next();
    }
    out
}

fn solved_like_reference(f: &ProblemFile, info: &Info) -> bool {
    if !info.status.is_solved() {
        return false;
    }
    match f.objective {
        Some(want) => {
            let scale = want.abs().max(1.0);
            (info.objective - want).abs() <= 1e-6 * scale && info.primal_residual <= 1e-6 * scale
        }
        None => true,
    }
}

/// Cold solves on compile-time sizes: median ns, or `None` when the
/// problem is not one of the MPC families' sizes.
fn const_bench(p: &DynProblem, repeat: usize) -> Option<u64> {
    fn run<const N: usize, const M: usize, const P: usize>(p: &DynProblem, repeat: usize) -> u64 {
        let qp =
            ConstProblem::<N, M, P>::try_from_problem::<Dyn, Dyn, Dyn>(p).expect("sizes checked");
        let mut s =
            Box::new(ConstSolver::<N, M, P>::new(N, M, P, Settings::default()).expect("valid"));
        timed(repeat, || s.solve(&qp, Start::Cold)).0
    }
    match p.dims() {
        (16, 32, 0) => Some(run::<16, 32, 0>(p, repeat)),
        (50, 100, 0) => Some(run::<50, 100, 0>(p, repeat)),
        _ => None,
    }
}

fn bench_one(f: &ProblemFile, repeat: usize) -> Result<Row, QpToolError> {
    let p = &f.problem;
    let (n, m, k) = p.dims();
    let mut solver = DynSolver::new(n, m, k, Settings::default())?;
    let (cold_ns, cold) = timed(repeat, || solver.solve(p, Start::Cold));
    // Warm: solve a perturbed copy (untimed), then the problem from there.
    let near = perturbed(p);
    let mut warm_times = Vec::with_capacity(repeat);
    let mut warm = cold;
    for _ in 0..repeat {
        solver.solve(&near, Start::Cold);
        let t = Instant::now();
        warm = solver.solve(p, Start::Warm);
        warm_times.push(t.elapsed().as_nanos() as u64);
    }
    let const_ns = const_bench(p, repeat);
    // Full KKT is the O((n+2m)^3) baseline: fewer repeats on big problems.
    let (full_ns, it_full) = if n + k + 2 * m <= 260 {
        let mut fs = DynSolver::new(
            n,
            m,
            k,
            Settings {
                kkt: Kkt::Full,
                ..Settings::default()
            },
        )?;
        let reps = if n + k + 2 * m > 100 {
            repeat.min(5)
        } else {
            repeat
        };
        let (ns, info) = timed(reps, || fs.solve(p, Start::Cold));
        (Some(ns), Some(info.iterations))
    } else {
        (None, None)
    };
    let (clarabel_ns, reference) = timed(repeat, || {
        clarabel_ref::solve(p, clarabel_ref::matched_settings())
    });
    let mut built = clarabel_ref::build(p, clarabel_ref::matched_settings());
    let (clarabel_solve_ns, _) = timed(repeat, || clarabel_ref::solve_built(&mut built, p));
    Ok(Row {
        name: f.name.clone(),
        dims: (n, m, k),
        solved: solved_like_reference(f, &cold),
        cold_ns,
        warm_ns: median(warm_times),
        const_ns,
        full_ns,
        clarabel_ns,
        clarabel_solve_ns,
        clarabel_solved: reference.solved(),
        it_cold: cold.iterations,
        it_warm: warm.iterations,
        it_full,
        it_clarabel: reference.iterations,
        act: active_set_bench(f, repeat),
    })
}

fn bench_cmd(a: &BenchArgs) -> Result<(), QpToolError> {
    if a.repeat == 0 {
        return Err(QpToolError::Repeat(a.repeat));
    }
    let dir = match &a.dir {
        Some(d) => d.clone(),
        None => problem_file::shared_dir().ok_or(QpToolError::NoProblems)?,
    };
    let files = problem_file::read_dir(&dir)?;
    if files.is_empty() {
        return Err(QpToolError::Empty(dir.display().to_string()));
    }
    let bar = ProgressBar::new(files.len() as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}").expect("valid template"),
    );
    let mut rows = Vec::with_capacity(files.len());
    for f in &files {
        bar.set_message(f.name.clone());
        rows.push(bench_one(f, a.repeat)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(out) = &a.json {
        let problems: Vec<Value> = rows
            .iter()
            .map(|r| {
                json!({
                    "name": r.name,
                    "solved": r.solved,
                    "ours_cold_ns": r.cold_ns,
                    "ours_warm_ns": r.warm_ns,
                    "ours_const_ns": r.const_ns,
                    "clarabel_ns": r.clarabel_ns,
                    "ours_iterations_cold": r.it_cold,
                    "ours_iterations_warm": r.it_warm,
                    "n": r.dims.0, "m": r.dims.1, "p": r.dims.2,
                    "ours_full_ns": r.full_ns,
                    "ours_iterations_full": r.it_full,
                    "clarabel_solve_only_ns": r.clarabel_solve_ns,
                    "clarabel_solved": r.clarabel_solved,
                    "clarabel_iterations": r.it_clarabel,
                    "ratio_clarabel_over_ours": ratio(r),
                    "as_solved": r.act.solved,
                    "as_cold_ns": r.act.cold_ns,
                    "as_warm_ns": r.act.warm_ns,
                    "as_const_ns": r.act.const_ns,
                    "as_iterations_cold": r.act.it_cold,
                    "as_iterations_warm": r.act.it_warm,
                    "as_const_warm_ns": r.act.const_warm_ns,
                    "as_cold_reused_factors_ns": r.act.reused_ns,
                })
            })
            .collect();
        let text = json!({ "repeat": a.repeat, "problems": problems }).to_string();
        write_json(out, &text)?;
    } else {
        print_table(&rows, a.repeat, &dir);
    }
    Ok(())
}

/// Clarabel (setup + solve) over our fastest cold solve (Const if any).
fn ratio(r: &Row) -> f64 {
    r.clarabel_ns as f64 / r.const_ns.unwrap_or(r.cold_ns).max(1) as f64
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

fn print_table(rows: &[Row], repeat: usize, dir: &Path) {
    println!(
        "QP bench, {} problems from {}, median of {repeat} solves (us); Clarabel = setup + solve",
        rows.len(),
        dir.display()
    );
    println!("interior point:");
    println!(
        "{:10} {:>11} {:>3} | {:>9} {:>3} | {:>9} {:>3} | {:>9} | {:>10} {:>3} | {:>10} {:>10} {:>3} {:>3} | {:>7}",
        "problem",
        "n,m,p",
        "ok",
        "cold",
        "it",
        "warm",
        "it",
        "const",
        "full",
        "it",
        "clarabel",
        "cl.solve",
        "it",
        "ok",
        "cl/ours"
    );
    for r in rows {
        let (n, m, p) = r.dims;
        println!(
            "{:10} {:>11} {:>3} | {:>9} {:>3} | {:>9} {:>3} | {:>9} | {:>10} {:>3} | {:>10} {:>10} {:>3} {:>3} | {:>6.1}x",
            r.name,
            format!("{n},{m},{p}"),
            if r.solved { "yes" } else { "NO" },
            us(r.cold_ns),
            r.it_cold,
            us(r.warm_ns),
            r.it_warm,
            r.const_ns.map_or("-".into(), us),
            r.full_ns.map_or("-".into(), us),
            r.it_full.map_or("-".into(), |i| i.to_string()),
            us(r.clarabel_ns),
            us(r.clarabel_solve_ns),
            r.it_clarabel,
            if r.clarabel_solved { "yes" } else { "NO" },
            ratio(r)
        );
    }
    println!(
        "active set (cold: factors recomputed; warm: from a 1 % perturbation, factors reused; \
         reused: cold start, factors reused):"
    );
    println!(
        "{:10} {:>3} | {:>9} {:>3} | {:>9} {:>3} | {:>9} | {:>9} {:>9} | {:>8}",
        "problem", "ok", "cold", "it", "warm", "it", "reused", "const", "c.warm", "ipm/as"
    );
    for r in rows {
        let a = &r.act;
        println!(
            "{:10} {:>3} | {:>9} {:>3} | {:>9} {:>3} | {:>9} | {:>9} {:>9} | {:>7.1}x",
            r.name,
            if a.solved { "yes" } else { "NO" },
            us(a.cold_ns),
            a.it_cold,
            us(a.warm_ns),
            a.it_warm,
            us(a.reused_ns),
            a.const_ns.map_or("-".into(), us),
            a.const_warm_ns.map_or("-".into(), us),
            r.const_ns.unwrap_or(r.cold_ns) as f64 / a.const_ns.unwrap_or(a.cold_ns).max(1) as f64
        );
    }
}
