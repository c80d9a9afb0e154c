//! The active-set backend on every public test problem in
//! `shared/qp-problems`, on `Dyn` sizes and — for the two MPC families —
//! on `Const` sizes: objective within `1e-6 max(1, |objective|)` of the
//! reference and of both independent solvers (our interior point and
//! Clarabel), residuals within 1e-6; then its failure statuses, each with
//! the certificate or point it claims.

#![allow(non_snake_case)]

use controller::reference as clarabel_ref;

use controller::qp::active_set::{
    ActiveSetSolver, ConstActiveSetSolver, DynActiveSetSolver, Settings,
};
use controller::qp::problem_file::{self, ProblemFile};
use controller::qp::{
    ConstProblem, DynProblem, DynSolver, Info, Settings as IpmSettings, Start, Status,
};

fn problems() -> Vec<ProblemFile> {
    let dir = problem_file::shared_dir().expect("shared/qp-problems not found (set QP_PROBLEMS)");
    let all = problem_file::read_dir(&dir).expect("problem files parse");
    assert!(
        all.len() >= 20,
        "expected the shared set, found {}",
        all.len()
    );
    all
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

/// Solved, the objective within 1e-6 of the reference, of our IPM and of
/// Clarabel, and the point what `Info` says it is.
fn check(f: &ProblemFile, info: &Info, x_obj: f64, what: &str) -> Result<(), String> {
    let want = f.objective.expect("reference objective");
    let scale = want.abs().max(1.0);
    if info.status != Status::Solved {
        return Err(format!(
            "{} {what}: {:?} after {} iterations",
            f.name, info.status, info.iterations
        ));
    }
    if !close(info.objective, want) {
        return Err(format!(
            "{} {what}: objective {} vs reference {want}",
            f.name, info.objective
        ));
    }
    if !close(x_obj, info.objective) {
        return Err(format!(
            "{} {what}: Info objective {} but x gives {x_obj}",
            f.name, info.objective
        ));
    }
    if info.primal_residual > 1e-6 * scale {
        return Err(format!(
            "{} {what}: primal residual {}",
            f.name, info.primal_residual
        ));
    }
    let p = &f.problem;
    let (n, m, k) = p.dims();
    let mut ipm = DynSolver::new(n, m, k, IpmSettings::default()).unwrap();
    let ipm_info = ipm.solve(p, Start::Cold);
    if !ipm_info.status.is_solved() || !close(info.objective, ipm_info.objective) {
        return Err(format!(
            "{} {what}: objective {} vs IPM {:?} {}",
            f.name, info.objective, ipm_info.status, ipm_info.objective
        ));
    }
    let cl = clarabel_ref::solve(p, clarabel_ref::default_settings());
    if !cl.solved() || !close(info.objective, cl.objective) {
        return Err(format!(
            "{} {what}: objective {} vs Clarabel {:?} {}",
            f.name, info.objective, cl.status, cl.objective
        ));
    }
    Ok(())
}

#[test]
fn every_shared_problem_on_dyn_matches_reference_ipm_and_clarabel() {
    let mut failures = Vec::new();
    for f in problems() {
        let (n, m, p) = f.problem.dims();
        let mut solver = DynActiveSetSolver::new(n, m, p, Settings::default()).unwrap();
        let info = solver.solve(&f.problem, Start::Cold);
        println!(
            "{:10} {:?} it={:3} obj={:.9e} pres={:.1e} dres={:.1e} gap={:.1e}",
            f.name,
            info.status,
            info.iterations,
            info.objective,
            info.primal_residual,
            info.dual_residual,
            info.gap
        );
        let x_obj = f.problem.objective(solver.x());
        if let Err(e) = check(&f, &info, x_obj, "Dyn cold") {
            failures.push(e);
        }
        // The same problem again from its own solution: already optimal.
        let again = solver.solve(&f.problem, Start::Warm);
        if again.iterations != 0 || !close(again.objective, info.objective) {
            failures.push(format!(
                "{}: warm re-solve took {} iterations, objective {} vs {}",
                f.name, again.iterations, again.objective, info.objective
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

fn const_family<const N: usize, const M: usize>(prefix: &str) {
    let mut seen = 0;
    for f in problems()
        .into_iter()
        .filter(|f| f.name.starts_with(prefix))
    {
        seen += 1;
        let qp = ConstProblem::<N, M, 0>::try_from_problem(&f.problem).unwrap();
        let mut s =
            Box::new(ConstActiveSetSolver::<N, M, 0>::new(N, M, 0, Settings::default()).unwrap());
        let info = s.solve(&qp, Start::Cold);
        check(&f, &info, qp.objective(s.x()), "Const cold").unwrap();
        // Const and Dyn run the same algorithm: the same iterations.
        let (n, m, p) = f.problem.dims();
        let mut d = DynActiveSetSolver::new(n, m, p, Settings::default()).unwrap();
        assert_eq!(
            d.solve(&f.problem, Start::Cold).iterations,
            info.iterations,
            "{}",
            f.name
        );
    }
    assert_eq!(seen, 5, "{prefix} family");
}

#[test]
fn lipmwalk_family_on_const_16x32() {
    const_family::<16, 32>("LIPMWALK");
}

#[test]
fn whlipbal_family_on_const_50x100() {
    const_family::<50, 100>("WHLIPBAL");
}

/// `min 1/2 x'Qx + q'x` over `n` variables with the given rows.
fn qp(Q: &[&[f64]], q: &[f64], G: &[&[f64]], h: &[f64], A: &[&[f64]], b: &[f64]) -> DynProblem {
    let (n, m, p) = (q.len(), h.len(), b.len());
    let mut out = DynProblem::zeros(n, m, p).unwrap();
    for i in 0..n {
        for j in 0..n {
            out.Q[(i, j)] = Q[i][j];
        }
        out.q[i] = q[i];
    }
    for (i, r) in G.iter().enumerate() {
        for j in 0..n {
            out.G[(i, j)] = r[j];
        }
        out.h[i] = h[i];
    }
    for (i, r) in A.iter().enumerate() {
        for j in 0..n {
            out.A[(i, j)] = r[j];
        }
        out.b[i] = b[i];
    }
    out
}

fn solver_for(p: &DynProblem) -> DynActiveSetSolver {
    let (n, m, k) = p.dims();
    ActiveSetSolver::new(n, m, k, Settings::default()).unwrap()
}

/// `z >= 0`, `G'z + A'y = 0` and `h'z + b'y < 0` (to round-off).
fn assert_farkas(p: &DynProblem, s: &DynActiveSetSolver) {
    let (z, y) = (s.z(), s.y());
    assert!(z.iter().all(|&v| v >= 0.0), "z = {z}");
    let r = p.G.transpose() * z + p.A.transpose() * y;
    let hb = p.h.dot(z) + p.b.dot(y);
    assert!(hb < 0.0, "h'z + b'y = {hb}");
    assert!(r.amax() <= 1e-9 * -hb, "G'z + A'y = {r}, h'z + b'y = {hb}");
}

#[test]
fn infeasible_problems_come_with_a_farkas_certificate() {
    let I = [&[1.0, 0.0][..], &[0.0, 1.0]];
    // x0 <= -1 and x0 >= 1.
    let p = qp(
        &I,
        &[1.0, 1.0],
        &[&[1.0, 0.0], &[-1.0, 0.0]],
        &[-1.0, -1.0],
        &[],
        &[],
    );
    let mut s = solver_for(&p);
    assert_eq!(s.solve(&p, Start::Cold).status, Status::PrimalInfeasible);
    assert_farkas(&p, &s);
    // Three half-planes with an empty intersection (a dependent third row).
    let p = qp(
        &I,
        &[0.0, 0.0],
        &[&[1.0, 0.0], &[0.0, 1.0], &[-1.0, -1.0]],
        &[1.0, 1.0, -3.0],
        &[],
        &[],
    );
    let mut s = solver_for(&p);
    assert_eq!(s.solve(&p, Start::Cold).status, Status::PrimalInfeasible);
    assert_farkas(&p, &s);
    // Inconsistent equalities: x0 + x1 = 1, 2 x0 + 2 x1 = 3.
    let p = qp(
        &I,
        &[0.0, 0.0],
        &[],
        &[],
        &[&[1.0, 1.0], &[2.0, 2.0]],
        &[1.0, 3.0],
    );
    let mut s = solver_for(&p);
    assert_eq!(s.solve(&p, Start::Cold).status, Status::PrimalInfeasible);
    assert_farkas(&p, &s);
    // A zero row with a negative right-hand side.
    let p = qp(&I, &[0.0, 0.0], &[&[0.0, 0.0]], &[-1.0], &[], &[]);
    let mut s = solver_for(&p);
    assert_eq!(s.solve(&p, Start::Cold).status, Status::PrimalInfeasible);
    assert_farkas(&p, &s);
}

#[test]
fn consistent_redundant_equalities_and_zero_rows_are_solved() {
    let I = [&[1.0, 0.0][..], &[0.0, 1.0]];
    // x0 + x1 = 1 twice (once scaled), a zero row, min |x - (2, 0)|^2.
    let p = qp(
        &[&[2.0, 0.0], &[0.0, 2.0]],
        &[-4.0, 0.0],
        &[&[0.0, 0.0], &[1.0, 0.0]],
        &[1.0, 0.75],
        &[&[1.0, 1.0], &[2.0, 2.0], &[0.0, 0.0]],
        &[1.0, 2.0, 0.0],
    );
    let mut s = solver_for(&p);
    let info = s.solve(&p, Start::Cold);
    assert_eq!(info.status, Status::Solved);
    assert!(
        (s.x()[0] - 0.75).abs() < 1e-12 && (s.x()[1] - 0.25).abs() < 1e-12,
        "{}",
        s.x()
    );
    assert!(info.dual_residual < 1e-12, "{info:?}");
    let _ = I;
}

#[test]
fn an_indefinite_Q_is_reported_non_convex_never_solved() {
    // A saddle at the origin inside the box: stationary, not a minimum.
    let box2 = [&[1.0, 0.0][..], &[-1.0, 0.0], &[0.0, 1.0], &[0.0, -1.0]];
    let p = qp(
        &[&[1.0, 0.0], &[0.0, -1.0]],
        &[0.0, 0.0],
        &box2,
        &[1.0; 4],
        &[],
        &[],
    );
    let mut s = solver_for(&p);
    let info = s.solve(&p, Start::Cold);
    assert_eq!(info.status, Status::NonConvex);
    assert!(info.objective.is_nan());
    // A zero diagonal with coupling is indefinite too.
    let p = qp(
        &[&[0.0, 1.0], &[1.0, 0.0]],
        &[0.0, 0.0],
        &box2,
        &[1.0; 4],
        &[],
        &[],
    );
    assert_eq!(
        solver_for(&p).solve(&p, Start::Cold).status,
        Status::NonConvex
    );
}

#[test]
fn semidefinite_problems_use_the_proximal_loop_and_rays_are_found() {
    // An LP: min -x0 - x1 s.t. x0 + 2 x1 <= 4, 3 x0 + x1 <= 6, x >= 0.
    let Z = [&[0.0, 0.0][..], &[0.0, 0.0]];
    let G = [&[1.0, 2.0][..], &[3.0, 1.0], &[-1.0, 0.0], &[0.0, -1.0]];
    let p = qp(&Z, &[-1.0, -1.0], &G, &[4.0, 6.0, 0.0, 0.0], &[], &[]);
    let mut s = solver_for(&p);
    let info = s.solve(&p, Start::Cold);
    assert_eq!(info.status, Status::Solved, "{info:?}");
    assert!(
        (s.x()[0] - 1.6).abs() < 1e-7 && (s.x()[1] - 1.2).abs() < 1e-7,
        "{}",
        s.x()
    );
    // Unbounded: min -x0 s.t. x >= 0 (Q = 0); the ray must be one.
    let p = qp(
        &Z,
        &[-1.0, 0.0],
        &[&[-1.0, 0.0], &[0.0, -1.0]],
        &[0.0, 0.0],
        &[],
        &[],
    );
    let mut s = solver_for(&p);
    let info = s.solve(&p, Start::Cold);
    assert_eq!(info.status, Status::DualInfeasible, "{info:?}");
    let d = s.x();
    assert!(
        p.q.dot(d) < 0.0 && (&p.G * d).iter().all(|&v| v <= 1e-9),
        "ray {d}"
    );
}

#[test]
fn iteration_cap_and_deadline_return_the_latest_dual_iterate() {
    let f = problems()
        .into_iter()
        .find(|f| f.name == "WHLIPBAL0")
        .unwrap();
    let p = &f.problem;
    let (n, m, k) = p.dims();
    let mut s = DynActiveSetSolver::new(
        n,
        m,
        k,
        Settings {
            max_iter: 2,
            ..Settings::default()
        },
    )
    .unwrap();
    let info = s.solve(p, Start::Cold);
    assert_eq!((info.status, info.iterations), (Status::MaxIterations, 2));
    // The point is the one Info describes, and it is a proper dual iterate
    // (lower objective than the optimum: the dual bound).
    assert!(close(p.objective(s.x()), info.objective));
    assert!(info.objective <= f.objective.unwrap() + 1e-9);
    let mut s = DynActiveSetSolver::new(
        n,
        m,
        k,
        Settings {
            deadline_ns: Some(1),
            ..Settings::default()
        },
    )
    .unwrap();
    let info = s.solve(p, Start::Cold);
    assert_eq!(info.status, Status::Deadline);
    assert!(info.objective.is_finite());
}

#[test]
fn bad_input_is_refused_with_a_status_or_a_named_error() {
    let p = qp(
        &[&[1.0, 0.0], &[0.0, 1.0]],
        &[1.0, 0.0],
        &[&[1.0, 0.0]],
        &[1.0],
        &[],
        &[],
    );
    let mut s = solver_for(&p);
    let mut bad = p.clone();
    bad.h[0] = f64::NAN;
    assert_eq!(s.solve(&bad, Start::Cold).status, Status::InvalidInput);
    let mut bad = p.clone();
    bad.Q[(0, 1)] = f64::INFINITY;
    assert_eq!(s.solve(&bad, Start::Cold).status, Status::InvalidInput);
    let other = DynProblem::zeros(3, 1, 0).unwrap();
    assert_eq!(s.solve(&other, Start::Cold).status, Status::InvalidInput);
    // And it still solves the good problem afterwards.
    assert_eq!(s.solve(&p, Start::Cold).status, Status::Solved);
    let e = s.set_working_set(&[0, 0]).unwrap_err().to_string();
    assert!(e.contains("twice"), "{e}");
    let e = s.set_working_set(&[5]).unwrap_err().to_string();
    assert!(e.contains("row 5") && e.contains("0..1"), "{e}");
    let e = DynActiveSetSolver::new(0, 1, 0, Settings::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("`n`"), "{e}");
}
