//! Warm starts along a receding-horizon sequence (section 4.7): a
//! condensed MPC (eqs. 3.1 / 4.4 via `mpc::prediction::lift`) of a
//! double integrator tracking a fast reference, so the input and
//! velocity limits are active much of the time — the boundary where the
//! dissertation says naive warm starts go wrong.

#![allow(non_snake_case)]

use controller::mpc::prediction::lift;
use controller::qp::{ConstProblem, ConstSolver, Info, Settings, Start, Status};
use nalgebra::{DMatrix, DVector};

const H: usize = 20; // horizon (inputs)
const M: usize = 4 * H; // |u| <= umax, |v| <= vmax

struct Mpc {
    Hp: DMatrix<f64>,
    Xp: DMatrix<f64>,
    Hv: DMatrix<f64>,
    Xv: DMatrix<f64>,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    umax: f64,
    vmax: f64,
    rho: f64,
}

impl Mpc {
    fn new() -> Self {
        let dt = 0.01;
        let a = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.5 * dt * dt, dt]);
        let d = DMatrix::<f64>::zeros(1, 1);
        // Predict x(k+1).. : lift with C = [1 0] A and D = [1 0] B gives positions after each input.
        let cp = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]) * &a;
        let dp = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]) * &b;
        let cv = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]) * &a;
        let dv = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]) * &b;
        let _ = d;
        // y(k) = C x(k) + D u(k) with C = c A, D = c B is the state after u(k).
        let lp = lift(&a, &b, &cp, &dp, H);
        let lv = lift(&a, &b, &cv, &dv, H);
        Self {
            Hp: lp.h,
            Xp: lp.x,
            Hv: lv.h,
            Xv: lv.x,
            a,
            b,
            umax: 50.0,
            vmax: 1.0,
            rho: 1e-6,
        }
    }

    /// The QP for state `x0` and reference samples `r` (length H).
    fn qp(&self, x0: &DVector<f64>, r: &DVector<f64>) -> ConstProblem<H, M, 0> {
        let mut qp = ConstProblem::<H, M, 0>::zeros(H, M, 0).unwrap();
        // min ||Hp u + Xp x0 - r||^2 + rho ||u||^2
        let e0 = &self.Xp * x0 - r;
        let Q = 2.0 * (self.Hp.transpose() * &self.Hp + self.rho * DMatrix::identity(H, H));
        let q = 2.0 * self.Hp.transpose() * &e0;
        qp.Q.copy_from(&Q);
        qp.q.copy_from(&q);
        qp.r = e0.dot(&e0);
        let v0 = &self.Xv * x0;
        for k in 0..H {
            qp.G[(k, k)] = 1.0;
            qp.h[k] = self.umax;
            qp.G[(H + k, k)] = -1.0;
            qp.h[H + k] = self.umax;
            for j in 0..H {
                qp.G[(2 * H + k, j)] = self.Hv[(k, j)];
                qp.G[(3 * H + k, j)] = -self.Hv[(k, j)];
            }
            qp.h[2 * H + k] = self.vmax - v0[k];
            qp.h[3 * H + k] = self.vmax + v0[k];
        }
        qp
    }
}

/// Square-wave reference of amplitude 0.3 with period 0.8 s: the stage
/// saturates on every edge.
fn reference(t0: usize) -> DVector<f64> {
    DVector::from_fn(H, |k, _| {
        let t = (t0 + k + 1) as f64 * 0.01;
        if (t / 0.4).floor() as i64 % 2 == 0 {
            0.3
        } else {
            -0.3
        }
    })
}

/// How the warm solver is started each tick.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    /// `Start::Warm` from the solver's own previous solution.
    Warm,
    /// `Start::Warm` from the previous plan shifted one step
    /// (`set_warm_start`), as an MPC governor does.
    ShiftedWarm,
    /// `Start::NaiveWarm`.
    Naive,
}

/// Shift a time-major block of `H` entries starting at `at` one step.
fn shift_block(v: &mut [f64], at: usize) {
    v.copy_within(at + 1..at + H, at);
}

/// Run `ticks` ticks; per tick the (warm, cold) infos.
fn run(mode: Mode, ticks: usize) -> Vec<(Info, Info)> {
    let mpc = Mpc::new();
    let mut x = DVector::from_vec(vec![0.0, 0.0]);
    let settings = Settings::default();
    let mut warm = Box::new(ConstSolver::<H, M, 0>::new(H, M, 0, settings).unwrap());
    let mut cold = Box::new(ConstSolver::<H, M, 0>::new(H, M, 0, settings).unwrap());
    let mut out = Vec::new();
    for t in 0..ticks {
        let qp = mpc.qp(&x, &reference(t));
        let start = if mode == Mode::Naive {
            Start::NaiveWarm
        } else {
            Start::Warm
        };
        let wi = warm.solve(&qp, start);
        let ci = cold.solve(&qp, Start::Cold);
        assert!(
            (wi.objective - ci.objective).abs() <= 1e-5 * ci.objective.abs().max(1.0)
                || wi.status != Status::Solved
        );
        out.push((wi, ci));
        if mode == Mode::ShiftedWarm && wi.status == Status::Solved {
            let (mut xs, y, mut zs, mut ss) = (*warm.x(), *warm.y(), *warm.z(), *warm.s());
            shift_block(xs.as_mut_slice(), 0);
            for b in 0..4 {
                shift_block(zs.as_mut_slice(), b * H);
                shift_block(ss.as_mut_slice(), b * H);
            }
            assert!(warm.set_warm_start(&xs, &y, &zs, &ss));
        }
        // Apply the first input of the (reference) cold plan.
        let u = cold.x()[0];
        x = &mpc.a * &x + &mpc.b * u;
    }
    out
}

struct Stats {
    fails: usize,
    total: u32,
    max: u32,
}

fn stats(infos: impl Iterator<Item = Info>) -> Stats {
    let mut s = Stats {
        fails: 0,
        total: 0,
        max: 0,
    };
    for i in infos {
        s.fails += usize::from(i.status != Status::Solved);
        s.total += i.iterations;
        s.max = s.max.max(i.iterations);
    }
    s
}

const TICKS: usize = 400;

#[test]
fn regulated_warm_starts_never_fail_and_beat_cold() {
    for mode in [Mode::Warm, Mode::ShiftedWarm] {
        let r = run(mode, TICKS);
        if mode == Mode::ShiftedWarm {
            // The caller-supplied (shifted) point: never fails, never worse
            // than cold on any tick. Not faster than the plain warm start
            // here: the horizon's tail and the reference edges dominate.
            let w = stats(r.iter().map(|p| p.0));
            assert_eq!(w.fails, 0);
            assert!(r.iter().all(|(wi, ci)| wi.iterations <= ci.iterations + 1));
            continue;
        }
        let w = stats(r.iter().map(|p| p.0));
        let c = stats(r.iter().map(|p| p.1));
        println!(
            "{mode:?}: warm {} iterations (max {}, {} failed), cold {} (max {}); ratio {:.2}",
            w.total,
            w.max,
            w.fails,
            c.total,
            c.max,
            w.total as f64 / c.total as f64
        );
        assert_eq!(w.fails, 0, "{mode:?}: a warm start failed");
        assert!(
            w.total < c.total,
            "{mode:?}: warm {} >= cold {}",
            w.total,
            c.total
        );
        // On nine ticks in ten the warm start is at least as fast as cold;
        // the others are reference edges where the previous plan is useless.
        let no_worse = r
            .iter()
            .filter(|(wi, ci)| wi.iterations <= ci.iterations)
            .count();
        println!("  warm <= cold on {no_worse} of {TICKS} ticks");
        assert!(
            10 * no_worse >= 9 * TICKS,
            "{mode:?}: warm <= cold on only {no_worse} ticks"
        );
    }
}

#[test]
fn naive_warm_start_stalls_near_the_boundary() {
    let naive = run(Mode::Naive, TICKS);
    let regulated = run(Mode::Warm, TICKS);
    let n = stats(naive.iter().map(|p| p.0));
    let r = stats(regulated.iter().map(|p| p.0));
    let c = stats(naive.iter().map(|p| p.1));
    println!(
        "naive: {} iterations, max {}, {} failed; regulated: {}, max {}; cold: {}, max {}",
        n.total, n.max, n.fails, r.total, r.max, c.total, c.max
    );
    // On the reference edges (the stage at its limits) the naive start
    // either hits the iteration cap or needs far more steps than cold;
    // residual regulation does not.
    assert!(
        n.fails > 0 || n.max > 2 * c.max,
        "naive never stalled: max {} vs cold {}",
        n.max,
        c.max
    );
    assert!(
        n.total > r.total,
        "naive {} <= regulated {}",
        n.total,
        r.total
    );
    assert_eq!(r.fails, 0);
}

#[test]
fn set_warm_start_uses_the_given_point_and_refuses_bad_ones() {
    let mpc = Mpc::new();
    let x0 = DVector::from_vec(vec![0.1, -0.5]);
    let qp = mpc.qp(&x0, &reference(30));
    let mut a = Box::new(ConstSolver::<H, M, 0>::new(H, M, 0, Settings::default()).unwrap());
    let cold = a.solve(&qp, Start::Cold);
    let (x, y, z, s) = (*a.x(), *a.y(), *a.z(), *a.s());
    // A fresh solver given the solution starts next to it.
    let mut b = Box::new(ConstSolver::<H, M, 0>::new(H, M, 0, Settings::default()).unwrap());
    assert!(b.set_warm_start(&x, &y, &z, &s));
    let warm = b.solve(&qp, Start::Warm);
    assert_eq!(warm.status, Status::Solved);
    assert!(
        warm.iterations <= 3 && warm.iterations < cold.iterations,
        "{} vs {}",
        warm.iterations,
        cold.iterations
    );
    // Non-positive slacks or NaN are refused, and Warm then starts cold.
    let mut bad = s;
    bad[3] = 0.0;
    assert!(!b.set_warm_start(&x, &y, &z, &bad));
    let mut nan = x;
    nan[0] = f64::NAN;
    assert!(!b.set_warm_start(&nan, &y, &z, &s));
    let again = b.solve(&qp, Start::Warm);
    assert_eq!(again.iterations, cold.iterations);
}

#[test]
fn a_changed_constraint_matrix_is_seen_by_cold_and_warm_solves() {
    // The solver skips its analysis of G (and keeps the warm start's G'G
    // factor) while G stays the same; a changed G must be picked up.
    let mpc = Mpc::new();
    let x0 = DVector::from_vec(vec![0.1, -0.5]);
    let mut qp = mpc.qp(&x0, &reference(30));
    let mut solver = Box::new(ConstSolver::<H, M, 0>::new(H, M, 0, Settings::default()).unwrap());
    assert_eq!(solver.solve(&qp, Start::Cold).status, Status::Solved);
    assert_eq!(solver.solve(&qp, Start::Warm).status, Status::Solved);
    // Tighter velocity rows: scale the |v| <= vmax block of G by 3.
    for k in 2 * H..4 * H {
        for j in 0..H {
            qp.G[(k, j)] *= 3.0;
        }
    }
    let mut fresh = Box::new(ConstSolver::<H, M, 0>::new(H, M, 0, Settings::default()).unwrap());
    let want = fresh.solve(&qp, Start::Cold);
    assert_eq!(want.status, Status::Solved);
    for start in [Start::Warm, Start::Cold] {
        let got = solver.solve(&qp, start);
        assert_eq!(got.status, Status::Solved, "{start:?}");
        assert!(
            (got.objective - want.objective).abs() <= 1e-6 * want.objective.abs().max(1.0),
            "{start:?}: {} vs {}",
            got.objective,
            want.objective
        );
        assert!(
            got.primal_residual <= 1e-6,
            "{start:?}: {}",
            got.primal_residual
        );
    }
}
