//! Formulation tests: the assembled QP, solved by Clarabel (an independent
//! solver), must produce a plan whose direct closed-loop simulation keeps
//! every bound at the nodes and makes progress along the contour.

use super::*;
use crate::path::preset;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};

/// A discrete state space `(A, B, C, D)`.
pub(crate) type Abcd = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

/// A 2-axis air-bearing-like stage (damped masses, weak x-y coupling) and a
/// PID per axis with a filtered derivative, both discretised at 1 kHz.
pub(crate) fn test_loop() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, Abcd) {
    let dt = 1e-3;
    // x'' = -20 x' + 2e-4 u (m, V); coupling 5 % through the velocities.
    let ac = DMatrix::from_row_slice(
        4,
        4,
        &[
            0.0, 1.0, 0.0, 0.0, //
            0.0, -20.0, 0.0, 1.0, //
            0.0, 0.0, 0.0, 1.0, //
            0.0, 1.0, 0.0, -20.0,
        ],
    );
    let bc = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 2e-4, 0.0, 0.0, 0.0, 0.0, 2e-4]);
    let cc = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    let ss = shared_msgs::plant::StateSpace {
        a: ac,
        b: bc,
        c: cc,
        d: DMatrix::zeros(2, 2),
    };
    let d = ss.zoh(dt);
    let fb = pid2(6e7, 6e8, 2.5e5, 2000.0, dt);
    (d.ad, d.bd, d.c, fb)
}

/// Discrete PID per axis: `u = Kp e + Ki xi + D`, `xi+ = xi + dt e`,
/// `D` a backward-Euler filtered derivative `Kd s / (1 + s / wf)`.
pub(crate) fn pid2(
    kp: f64,
    ki: f64,
    kd: f64,
    wf: f64,
    dt: f64,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let a = 1.0 / (1.0 + wf * dt);
    let b = kd * wf * a;
    // States per axis: [xi, d_prev, e_prev].
    let mut ac = DMatrix::zeros(6, 6);
    let mut bc = DMatrix::zeros(6, 2);
    let mut cc = DMatrix::zeros(2, 6);
    let mut dc = DMatrix::zeros(2, 2);
    for ax in 0..2 {
        let o = 3 * ax;
        ac[(o, o)] = 1.0;
        bc[(o, ax)] = dt;
        // d = a d_prev + b (e - e_prev)
        ac[(o + 1, o + 1)] = a;
        ac[(o + 1, o + 2)] = -b;
        bc[(o + 1, ax)] = b;
        bc[(o + 2, ax)] = 1.0;
        cc[(ax, o)] = ki;
        cc[(ax, o + 1)] = a;
        cc[(ax, o + 2)] = -b;
        dc[(ax, ax)] = kp + b;
    }
    (ac, bc, cc, dc)
}

/// The backbone's PID law in state-space form (`feedback::pid`): per axis
/// states `[i, d, e_prev]`, no derivative filter.
pub(crate) fn pid_backbone(
    kp: &[f64],
    ki: &[f64],
    kd: &[f64],
    t: f64,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let n = kp.len();
    let mut ac = DMatrix::zeros(3 * n, 3 * n);
    let mut bc = DMatrix::zeros(3 * n, n);
    let mut cc = DMatrix::zeros(n, 3 * n);
    let mut dc = DMatrix::zeros(n, n);
    for k in 0..n {
        let s = 3 * k;
        let b = kd[k] / t;
        ac[(s, s)] = 1.0;
        ac[(s + 1, s + 2)] = -b;
        bc[(s, k)] = t;
        bc[(s + 1, k)] = b;
        bc[(s + 2, k)] = 1.0;
        cc[(k, s)] = ki[k];
        cc[(k, s + 2)] = -b;
        dc[(k, k)] = kp[k] + ki[k] * t + b;
    }
    (ac, bc, cc, dc)
}

pub(crate) fn test_spec(alpha: usize) -> ContourQpSpec {
    ContourQpSpec {
        dt: 1e-3,
        horizon_steps: 50,
        alpha,
        limits: ContourLimits {
            contour: 1e-8,
            velocity: 5e-7,
            drive: vec![0.2, 0.2],
        },
        weights: ContourWeights::default(),
        tighten: true,
        axes: [0, 1],
        dense_samples: 4,
    }
}

/// Solve `min 1/2 z'Qz + q'z s.t. G z <= h` with Clarabel.
pub(crate) fn clarabel_solve(
    Q: &DMatrix<f64>,
    q: &DVector<f64>,
    G: &DMatrix<f64>,
    h: &DVector<f64>,
) -> (SolverStatus, DVector<f64>) {
    let csc = |m: &DMatrix<f64>, upper| {
        crate::reference::csc(m.nrows(), m.ncols(), |i, j| m[(i, j)], upper)
    };
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let cones = [NonnegativeConeT(G.nrows())];
    let mut solver = DefaultSolver::new(
        &csc(Q, true),
        q.as_slice(),
        &csc(G, false),
        h.as_slice(),
        &cones,
        settings,
    )
    .unwrap();
    solver.solve();
    (
        solver.solution.status,
        DVector::from_column_slice(&solver.solution.x),
    )
}

struct Setup {
    qp: ContourQp,
    lp: ClosedLoop,
    Q: DMatrix<f64>,
    G: DMatrix<f64>,
    q: DVector<f64>,
    h: DVector<f64>,
}

fn setup(alpha: usize) -> Setup {
    let (ap, bp, cp, fb) = test_loop();
    let fbr = (&fb.0, &fb.1, &fb.2, &fb.3);
    let lp = ClosedLoop::new((&ap, &bp, &cp), fbr);
    let spline = preset::diamond(5e-7);
    let qp = ContourQp::new(test_spec(alpha), &lp, fbr, &spline).unwrap();
    let (nz, m) = qp.dims();
    let mut Q = DMatrix::zeros(nz, nz);
    let mut G = DMatrix::zeros(m, nz);
    qp.fill_constant(&mut Q, &mut G);
    Setup {
        qp,
        lp,
        Q,
        G,
        q: DVector::zeros(nz),
        h: DVector::zeros(m),
    }
}

/// Loop state at rest at `p` (plant positions `p`, velocities and
/// feedback states zero).
fn at_rest(p: Point) -> DVector<f64> {
    let mut x = DVector::zeros(10);
    x[0] = p.x;
    x[2] = p.y;
    x
}

#[test]
fn sizes_and_row_layout() {
    let s = setup(5);
    let (n, nd) = s.qp.samples_and_nodes();
    assert_eq!((n, nd), (51, 11));
    assert_eq!(
        s.qp.points(),
        &[0, 1, 2, 3, 4, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50]
    );
    let (nz, m) = s.qp.dims();
    assert_eq!(nz, 2 * 11 + 3);
    // 15 points: feed 15, contour 28, velocity 60, drive 60, slack 3
    assert_eq!(m, 15 + 28 + 60 + 60 + 3);
    // Q symmetric positive definite.
    assert!((&s.Q - s.Q.transpose()).abs().max() == 0.0);
    assert!(s.Q.clone().cholesky().is_some());
    let full = setup(1);
    assert_eq!(full.qp.points().len(), 51);
    assert_eq!(full.qp.dims(), (2 * 51 + 3, 51 + 100 + 204 + 204 + 3));
}

#[test]
fn rows_shift_one_point_per_tick_only_when_the_points_are_consecutive() {
    // Down-sampled: points 5 samples apart move a fifth of a point a tick.
    assert_eq!(setup(5).qp.horizon(), None);
    let full = setup(1);
    let hz = full.qp.horizon().expect("consecutive points shift");
    let (nz, m) = full.qp.dims();
    let lay = full.qp.layout();
    let np = full.qp.points().len();
    let mut src: Vec<usize> = (0..m).collect();
    hz.rows.apply(&mut src);
    // Every family's row at point c takes the same row of point c + 1;
    // the last point, the tau_max row and the slack rows keep their own.
    for c in 0..np - 2 {
        assert_eq!(src[lay.feed + c], lay.feed + c + 1);
        assert_eq!(src[lay.contour + 2 * c + 1], lay.contour + 2 * (c + 1) + 1);
    }
    for (start, per) in [(lay.velocity, 4), (lay.drive, 4)] {
        for c in 0..np {
            for r in 0..per {
                let row = start + per * c + r;
                let next = if c + 1 < np { row + per } else { row };
                assert_eq!(src[row], next, "row {row}");
            }
        }
    }
    assert_eq!(src[lay.feed + np - 2], lay.feed + np - 2);
    assert_eq!(src[lay.feed + np - 1], lay.feed + np - 1, "tau_max row");
    for k in lay.slack..m {
        assert_eq!(src[k], k);
    }
    // The variables' origin is the previous plan as it was: not shifted.
    let mut vars: Vec<usize> = (0..nz).collect();
    hz.plan.apply(&mut vars);
    assert!(vars.iter().enumerate().all(|(i, &v)| i == v));
}

#[test]
fn tightening_factors_follow_eq_4_14() {
    let s = setup(5);
    let t = s.qp.tightening_factors();
    // Between 1 and alpha; the drive of a PID loop peaks right after a reference
    // change (beta_dt > beta_DT), so it is tightened.
    assert!(
        t.contour >= 1.0 && t.velocity >= 1.0 && t.drive > 1.0,
        "{t:?}"
    );
    for x in [t.contour, t.velocity, t.drive] {
        assert!(x <= 5.0, "capped at alpha: {t:?}");
    }
    let f = setup(1).qp.tightening_factors();
    assert_eq!((f.contour, f.velocity, f.drive), (1.0, 1.0, 1.0));
}

#[test]
fn clarabel_plan_keeps_every_bound_in_direct_simulation() {
    for alpha in [5, 1] {
        let mut s = setup(alpha);
        let spline = s.qp.spline().clone();
        let (n, nd) = s.qp.samples_and_nodes();
        // Start at rest at S(0) with nodal points spread a little ahead (as
        // after some ticks) and tau_max further ahead.
        let x0 = at_rest(spline.point(0.0));
        let input = TickInput {
            nodal: s.qp.points().iter().map(|&k| 0.0004 * k as f64).collect(),
            tau_max: 0.05,
            r_hint: spline.point(0.0),
            // An arbitrary previous plan: the solution must not depend on it
            // (only the variables' origin moves).
            reference: (0..nd)
                .map(|j| spline.point(0.0) + Point::new(1e-9 * j as f64, -2e-9))
                .collect(),
        };
        s.qp.fill_tick(&x0, &input, &mut s.q, &mut s.G, &mut s.h, None);
        let (status, z) = clarabel_solve(&s.Q, &s.q, &s.G, &s.h);
        assert_eq!(status, SolverStatus::Solved, "alpha {alpha}");
        let viol = (&s.G * &z - &s.h).max();
        assert!(viol < 1e-6, "alpha {alpha}: violation {viol}");
        // Slacks unused: the problem is feasible from rest.
        for k in 0..SLACKS {
            assert!(z[2 * nd + k].abs() < 1e-6, "slack {k} = {}", z[2 * nd + k]);
        }
        // Full-rate reference by interpolation of the nodes.
        let sd = interpolation(n, alpha, 1);
        let mut r = vec![Point::zeros(); n];
        for i in 0..n {
            for j in 0..nd {
                r[i] += s.qp.node_reference(&input, &z, j) * sd[(i, j)];
            }
        }
        // Direct simulation of the loop.
        let mut x = x0.clone();
        let mut ys = Vec::new();
        let mut us = Vec::new();
        for ri in &r {
            let rv = DVector::from_column_slice(&[ri.x, ri.y]);
            ys.push(&s.lp.c * &x);
            us.push(&s.lp.cu * &x + &s.lp.du * &rv);
            x = &s.lp.a * &x + &s.lp.b * &rv;
        }
        let lim = &s.qp.spec().limits;
        let npts = s.qp.points().len();
        for (j, &k) in s.qp.points().iter().enumerate() {
            let y = Point::new(ys[k][0], ys[k][1]);
            assert!(
                (y - s.qp.point_position(&z, j)).norm() < 1e-15,
                "prediction at node {j}"
            );
            for i in 0..2 {
                assert!(
                    us[k][i].abs() <= lim.drive[i] * (1.0 + 1e-6),
                    "drive node {j}"
                );
            }
            if j > 0 {
                let e = s.qp.point_contour_error(&z, j);
                assert!(
                    e.abs() <= lim.contour * (1.0 + 1e-6),
                    "contour node {j}: {e}"
                );
                let (k0, k1) = if k + 1 < n { (k, k + 1) } else { (k - 1, k) };
                for a in 0..2 {
                    let v = (ys[k1][a] - ys[k0][a]) / 1e-3;
                    assert!(
                        v.abs() <= lim.velocity * (1.0 + 1e-6),
                        "velocity node {j}: {v}"
                    );
                }
                assert!(
                    s.qp.point_tau(&z, j) >= s.qp.point_tau(&z, j - 1) - 1e-9,
                    "monotonic"
                );
            }
        }
        // Progress: the plan moves the stage forward along the contour.
        let tau_end = s.qp.point_tau(&z, npts - 1);
        assert!(
            tau_end > 0.005 && tau_end <= 0.05 + 1e-9,
            "tau at the end {tau_end}"
        );
    }
}

/// The feed and contour rows `fill_tick` writes are the combinations it
/// writes with them, every other row is the constant one, and an active
/// set taking the combinations solves a sequence of ticks as one reading
/// `G` does.
#[test]
fn the_turning_rows_are_the_combinations_fill_tick_writes() {
    use crate::qp::active_set::{DynActiveSetSolver, Settings};
    use crate::qp::{DynProblem, Start, Status};
    for alpha in [5, 1] {
        let mut s = setup(alpha);
        let (nz, m) = s.qp.dims();
        let lay = s.qp.layout();
        let constant = s.G.clone();
        let combos = s.qp.combinations();
        assert_eq!(combos.rows(), (0..lay.velocity).collect::<Vec<_>>());
        let spline = s.qp.spline().clone();
        let nd = s.qp.samples_and_nodes().1;
        let mut with = DynActiveSetSolver::new(nz, m, 0, Settings::default()).unwrap();
        with.set_combinations(combos).unwrap();
        let mut without = DynActiveSetSolver::new(nz, m, 0, Settings::default()).unwrap();
        let mut prob = DynProblem::zeros(nz, m, 0).unwrap();
        prob.Q.copy_from(&s.Q);
        for tick in 0..12 {
            // Nodal points that move on along the first corner, and a
            // stage a little off the contour.
            let at = 0.002 * tick as f64;
            let x0 = at_rest(spline.point(at) + Point::new(2e-9, -1e-9 * tick as f64));
            let input = TickInput {
                nodal: s
                    .qp
                    .points()
                    .iter()
                    .map(|&k| at + 0.0015 * k as f64)
                    .collect(),
                tau_max: at + 0.08,
                r_hint: spline.point(at),
                reference: (0..nd)
                    .map(|j| spline.point(at + 0.0015 * (alpha * j) as f64))
                    .collect(),
            };
            let combos = with.combinations_mut();
            s.qp.fill_tick(&x0, &input, &mut s.q, &mut s.G, &mut s.h, combos);
            let worst = with.combinations_mut().unwrap().mismatch(s.G.as_slice(), m);
            assert!(
                worst < 1e-13,
                "alpha {alpha} tick {tick}: mismatch {worst:e}"
            );
            let moved = (lay.velocity..m).find(|&r| s.G.row(r) != constant.row(r));
            assert_eq!(
                moved, None,
                "alpha {alpha} tick {tick}: a constant row moved"
            );
            prob.q.copy_from(&s.q);
            prob.G.copy_from(&s.G);
            prob.h.copy_from(&s.h);
            let a = with.solve(&prob, Start::Warm);
            let b = without.solve(&prob, Start::Warm);
            assert_eq!(a.status, Status::Solved, "alpha {alpha} tick {tick}: {a:?}");
            assert_eq!(b.status, Status::Solved, "alpha {alpha} tick {tick}: {b:?}");
            let rel = (a.objective - b.objective).abs() / b.objective.abs().max(1.0);
            assert!(
                rel < 1e-9,
                "alpha {alpha} tick {tick}: {} vs {}",
                a.objective,
                b.objective
            );
            let dx = (with.x() - without.x()).amax();
            assert!(
                dx < 1e-6 * without.x().amax().max(1.0),
                "alpha {alpha} tick {tick}: |dx| {dx:e}"
            );
        }
    }
}
