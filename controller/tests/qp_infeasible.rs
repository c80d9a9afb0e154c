//! Infeasible and unbounded problems return the right status, with a
//! certificate that checks out, within the iteration cap — by both KKT
//! methods.

#![allow(non_snake_case)]

use controller::qp::problem_file;
use controller::qp::{DynProblem, DynSolver, Kkt, Settings, Start, Status};
use nalgebra::{DMatrix, DVector};

fn qp(Q: &[f64], q: &[f64], G: &[f64], h: &[f64], A: &[f64], b: &[f64]) -> DynProblem {
    let n = q.len();
    let (m, p) = (h.len(), b.len());
    DynProblem {
        Q: DMatrix::from_row_slice(n, n, Q),
        q: DVector::from_column_slice(q),
        G: DMatrix::from_row_slice(m, n, G),
        h: DVector::from_column_slice(h),
        A: DMatrix::from_row_slice(p, n, A),
        b: DVector::from_column_slice(b),
        r: 0.0,
    }
}

fn solve(prob: &DynProblem, kkt: Kkt) -> (Status, u32, DynSolver) {
    let (n, m, p) = prob.dims();
    let settings = Settings {
        kkt,
        ..Settings::default()
    };
    let mut s = DynSolver::new(n, m, p, settings).unwrap();
    let info = s.solve(prob, Start::Cold);
    (info.status, info.iterations, s)
}

/// `z >= 0`, `A'y + G'z ~ 0`, `h'z + b'y < 0`, normalized.
fn assert_primal_certificate(prob: &DynProblem, s: &DynSolver) {
    let (y, z) = (s.y(), s.z());
    assert!(z.iter().all(|&v| v >= 0.0));
    let c = -(prob.h.dot(z) + prob.b.dot(y));
    assert!(c > 0.0, "h'z + b'y = {}", -c);
    let r = (prob.G.transpose() * z + prob.A.transpose() * y) / c;
    assert!(r.amax() < 1e-6, "A'y + G'z normalized = {}", r.amax());
}

/// `Qd ~ 0`, `Ad ~ 0`, `Gd <= 0`, `q'd < 0`, normalized.
fn assert_dual_certificate(prob: &DynProblem, s: &DynSolver) {
    let d = s.x();
    let c = -prob.q.dot(d);
    assert!(c > 0.0, "q'd = {}", -c);
    assert!((&prob.Q * d).amax() / c < 1e-6);
    assert!((&prob.A * d).amax() / c < 1e-6);
    assert!((&prob.G * d).max() / c < 1e-6);
}

#[test]
fn primal_infeasible_problems_are_certified() {
    let cases = [
        // x <= -1 and x >= 1
        qp(&[1.0], &[0.0], &[1.0, -1.0], &[-1.0, -1.0], &[], &[]),
        // x1 + x2 = 3 with 0 <= x <= 1
        qp(
            &[1.0, 0.0, 0.0, 1.0],
            &[1.0, -1.0],
            &[1.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0, -1.0],
            &[1.0, 1.0, 0.0, 0.0],
            &[1.0, 1.0],
            &[3.0],
        ),
        // LP: x1 + x2 <= -1, x >= 0
        qp(
            &[0.0; 4],
            &[1.0, 1.0],
            &[1.0, 1.0, -1.0, 0.0, 0.0, -1.0],
            &[-1.0, 0.0, 0.0],
            &[],
            &[],
        ),
    ];
    for (k, prob) in cases.iter().enumerate() {
        for kkt in [Kkt::Reduced, Kkt::Full] {
            let (st, it, s) = solve(prob, kkt);
            println!("case {k} {kkt:?}: {st:?} in {it}");
            assert_eq!(st, Status::PrimalInfeasible, "case {k} {kkt:?}");
            assert_primal_certificate(prob, &s);
        }
    }
}

#[test]
fn dual_infeasible_problems_are_certified() {
    let cases = [
        // min -x1 + x2^2 s.t. x1 >= 0
        qp(
            &[0.0, 0.0, 0.0, 2.0],
            &[-1.0, 0.0],
            &[-1.0, 0.0],
            &[0.0],
            &[],
            &[],
        ),
        // LP: min -x1 - x2 s.t. x1 - x2 <= 0, x >= 0
        qp(
            &[0.0; 4],
            &[-1.0, -1.0],
            &[1.0, -1.0, -1.0, 0.0, 0.0, -1.0],
            &[0.0, 0.0, 0.0],
            &[],
            &[],
        ),
        // with an equality: min -x1 s.t. x1 - x2 = 0, x2 >= 1, Q = diag(0, 0, 1)
        qp(
            &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            &[-1.0, 0.0, 0.0],
            &[0.0, -1.0, 0.0],
            &[-1.0],
            &[1.0, -1.0, 0.0],
            &[0.0],
        ),
    ];
    for (k, prob) in cases.iter().enumerate() {
        for kkt in [Kkt::Reduced, Kkt::Full] {
            let (st, it, s) = solve(prob, kkt);
            println!("case {k} {kkt:?}: {st:?} in {it}");
            assert_eq!(st, Status::DualInfeasible, "case {k} {kkt:?}");
            assert_dual_certificate(prob, &s);
        }
    }
}

#[test]
fn an_mpc_problem_made_infeasible_is_certified() {
    // WHLIPBAL0 with one variable's lower bound above its upper bound.
    let dir = problem_file::shared_dir().expect("shared/qp-problems");
    let mut f = problem_file::read(&dir.join("WHLIPBAL0.json")).unwrap();
    let pr = &mut f.problem;
    // Find the two bound rows on variable 0.
    let rows: Vec<usize> = (0..pr.G.nrows()).filter(|&i| pr.G[(i, 0)] != 0.0).collect();
    assert_eq!(rows.len(), 2);
    let (up, lo) = if pr.G[(rows[0], 0)] > 0.0 {
        (rows[0], rows[1])
    } else {
        (rows[1], rows[0])
    };
    // x0 <= u and -x0 <= -(u + 1)
    let u = pr.h[up] / pr.G[(up, 0)];
    pr.h[lo] = pr.G[(lo, 0)] * (u + 1.0);
    for kkt in [Kkt::Reduced, Kkt::Full] {
        let (st, it, s) = solve(pr, kkt);
        println!("WHLIPBAL0 infeasible {kkt:?}: {st:?} in {it}");
        assert_eq!(st, Status::PrimalInfeasible);
        assert_primal_certificate(pr, &s);
    }
}

#[test]
fn an_indefinite_Q_is_non_convex_by_both_kkt_methods_never_solved() {
    // Finding 13 of the fault issue: P = diag(1, -1) inside a box was called
    // "solved" at the saddle x = 0.
    let box2 = [1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0];
    let saddle = qp(
        &[1.0, 0.0, 0.0, -1.0],
        &[0.0, 0.0],
        &box2,
        &[1.0; 4],
        &[],
        &[],
    );
    // A zero diagonal with coupling, with an equality.
    let coupled = qp(
        &[0.0, 1.0, 1.0, 0.0],
        &[0.1, 0.0],
        &box2,
        &[1.0; 4],
        &[1.0, 1.0],
        &[0.5],
    );
    // Semidefinite (an LP direction) stays convex and is solved.
    let singular = qp(
        &[1.0, 0.0, 0.0, 0.0],
        &[0.0, 1.0],
        &box2,
        &[1.0; 4],
        &[],
        &[],
    );
    for kkt in [Kkt::Full, Kkt::Reduced] {
        for (name, p) in [("saddle", &saddle), ("coupled", &coupled)] {
            let (status, iterations, s) = solve(p, kkt);
            assert_eq!(status, Status::NonConvex, "{name}, {kkt:?}");
            assert_eq!(iterations, 0);
            assert!(s.info().objective.is_nan());
            // A warm start after the refusal has nothing to start from and
            // checks again.
            let mut s = s;
            assert_eq!(s.solve(p, Start::Warm).status, Status::NonConvex);
        }
        let (status, _, s) = solve(&singular, kkt);
        assert_eq!(status, Status::Solved, "{kkt:?}");
        assert!((s.x()[1] + 1.0).abs() < 1e-6, "x = {}", s.x());
    }
}
