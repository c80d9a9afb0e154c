//! One closed-loop run of chapter 4 on the daemon's tick ([`sim`]): the
//! contour MPC on either QP solver, the contour MPC recording its QPs for
//! Table 4.1, and the constant-feed baseline with the bisection that finds
//! its largest feasible feed.

use controller::factory;
use controller::mpc::backend::Horizon;
use controller::mpc::contour::{ContourMpc, ContourMpcConfig};
use controller::path::Point;
use controller::qp::{DynProblem, Kkt};
use controller::reference::{ClarabelBackend, default_settings};
use indicatif::ProgressBar;
use shared_msgs::plant::PlantDescription;

use super::error::ExperimentError;
use super::metrics::summarise;
use super::report::Summary;
use super::setup::{Setup, drive_bound};
use super::sim::{self, ConstantFeed, Evaluation, Trace, evaluate};
use super::{SolverChoice, table41};

/// Simulated seconds after the governor reports the contour done.
const SETTLE_S: f64 = 0.05;

/// One contour-MPC run with `mpc` settings on `plant`: the trace, the
/// contour's translation, and the heap allocations counted in the ticks'
/// `compute` after the first ten (0 unless the binary installs
/// [`controller::alloc_count::CountingAllocator`]).
pub fn run_mpc(
    setup: &Setup,
    mpc: &ContourMpcConfig,
    plant: &PlantDescription,
    solver: SolverChoice,
    bar: &ProgressBar,
) -> Result<(Trace, Point, u64), ExperimentError> {
    let mut config = setup.config.clone();
    config.governor.contour_mpc = mpc.clone();
    let parts = setup.parts(&config, |ctx| match solver {
        SolverChoice::Qp => factory::build_governor(ctx).map_err(|e| setup.controller_err(e)),
        SolverChoice::Clarabel => {
            let planner = setup.planner(ctx, mpc)?;
            let (n, m) = planner.qp().dims();
            let backend = Box::new(ClarabelBackend::new(n, m, default_settings()));
            Ok(Box::new(ContourMpc::new(
                planner,
                backend,
                mpc.solver.accept_tolerance,
            )))
        }
    })?;
    let max_s = 8.0 * setup.spline.length() / mpc.velocity_bound + 2.0;
    let mut tick = |_| bar.inc(1);
    let mut allocations = 0;
    let mut wrap = |k: u64, f: &mut dyn FnMut()| {
        if k >= 10 {
            allocations += controller::alloc_count::count_allocations(f).0;
        } else {
            f();
        }
    };
    let trace = sim::run_with(
        plant,
        parts,
        setup.period_ns,
        max_s,
        SETTLE_S,
        &mut tick,
        &mut wrap,
    );
    Ok((trace, sim::start_shift(plant, &setup.spline), allocations))
}

/// A contour-MPC run on the fixed-size solver (Dyn sizes) that records the
/// QPs of ticks `[from, to)`, with how their rows move from tick to tick
/// (the planner's [`Horizon`], for shifted warm starts on replay).
pub fn run_recorded(
    setup: &Setup,
    mpc: &ContourMpcConfig,
    plant: &PlantDescription,
    (from, to): (u64, u64),
    max_s: f64,
    bar: &ProgressBar,
) -> Result<(Trace, Vec<DynProblem>, Option<Horizon>), ExperimentError> {
    let mut config = setup.config.clone();
    config.governor.contour_mpc = mpc.clone();
    let mut list = None;
    let mut horizon = None;
    let parts = setup.parts(&config, |ctx| {
        let planner = setup.planner(ctx, mpc)?;
        horizon = planner.qp().horizon();
        let settings = mpc.solver.settings(Kkt::Reduced, false);
        let (rec, l) =
            table41::Recorder::new(&planner, settings, mpc.solver.start.start(), from, to);
        list = Some(l);
        Ok(Box::new(ContourMpc::new(
            planner,
            Box::new(rec),
            mpc.solver.accept_tolerance,
        )))
    })?;
    let mut tick = |_| bar.inc(1);
    let trace = sim::run(plant, parts, setup.period_ns, max_s, SETTLE_S, &mut tick);
    let problems = list
        .map(|l| std::mem::take(&mut *l.lock().expect("not poisoned")))
        .unwrap_or_default();
    Ok((trace, problems, horizon))
}

/// One constant-feed run at `feed` on `plant`, evaluated.
pub fn constant_feed_run(
    setup: &Setup,
    plant: &PlantDescription,
    feed: f64,
    bar: &ProgressBar,
) -> (Trace, Summary) {
    let mpc = setup.mpc();
    let shift = sim::start_shift(plant, &setup.spline);
    let parts = setup
        .parts(&setup.config, |_| {
            Ok(Box::new(ConstantFeed::new(&setup.spline, feed)))
        })
        .expect("the configuration was built once already");
    let max_s = setup.spline.length() / feed + 1.0;
    let mut tick = |_| bar.inc(1);
    let mut t = sim::run(plant, parts, setup.period_ns, max_s, SETTLE_S, &mut tick);
    let eval = Evaluation {
        spline: &setup.spline,
        shift,
        contour_bound: mpc.contour_bound,
    };
    evaluate(&mut t, &eval);
    let s = summarise(&t, mpc, drive_bound(plant));
    (t, s)
}

/// The largest constant feed keeping the contour and drive bounds (and the
/// velocity bound when `keep_velocity`) on `plant`, by bisection with
/// `steps` halvings; returns it with its run and summary.
pub fn baseline(
    setup: &Setup,
    plant: &PlantDescription,
    keep_velocity: bool,
    steps: usize,
    bar: &ProgressBar,
) -> (f64, Trace, Summary) {
    let run_at = |feed: f64| {
        let (t, s) = constant_feed_run(setup, plant, feed, bar);
        let ok = s.violations.contour == 0
            && s.violations.drive == 0
            && (!keep_velocity || s.violations.velocity == 0)
            && s.cycle_time_s.is_some();
        (ok, t, s)
    };
    let mpc = setup.mpc();
    // Bracket: lo feasible, hi infeasible.
    let mut lo = mpc.velocity_bound * 0.05;
    let mut hi = mpc.velocity_bound * 2f64.sqrt();
    let mut best = run_at(lo);
    let top = run_at(hi);
    if top.0 {
        // Grow until infeasible (contour and drive only).
        let mut cur = top;
        lo = hi;
        loop {
            hi = lo * 2.0;
            let r = run_at(hi);
            if !r.0 || hi > 1e3 * mpc.velocity_bound {
                break;
            }
            lo = hi;
            cur = r;
        }
        best = cur;
    }
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        let r = run_at(mid);
        if r.0 {
            lo = mid;
            best = r;
        } else {
            hi = mid;
        }
    }
    (lo, best.1, best.2)
}
