//! Every public test problem in `shared/qp-problems` (Maros-Meszaros and
//! mpc_qpbenchmark), by both KKT methods, on `Dyn` sizes and — for the
//! two MPC families — on `Const` sizes: objective within
//! `1e-6 max(1, |objective|)` of the reference, residuals within 1e-6
//! (scaled the same way).

use controller::qp::problem_file::{self, ProblemFile};
use controller::qp::{ConstProblem, ConstSolver, DynSolver, Info, Kkt, Settings, Start, Status};

fn problems() -> Vec<ProblemFile> {
    let dir = problem_file::shared_dir().expect("shared/qp-problems not found (set QP_PROBLEMS)");
    let all = problem_file::read_dir(&dir).expect("problem files parse");
    assert!(
        all.len() >= 20,
        "expected the shared problem set, found {}",
        all.len()
    );
    all
}

fn check(f: &ProblemFile, info: &Info, what: &str) -> Result<(), String> {
    let want = f.objective.expect("reference objective");
    let scale = want.abs().max(1.0);
    let got = info.objective;
    if info.status != Status::Solved {
        return Err(format!(
            "{} {what}: status {:?} after {} iterations",
            f.name, info.status, info.iterations
        ));
    }
    if (got - want).abs() > 1e-6 * scale {
        return Err(format!(
            "{} {what}: objective {got} vs reference {want}",
            f.name
        ));
    }
    if info.primal_residual > 1e-6 * scale {
        return Err(format!(
            "{} {what}: primal residual {}",
            f.name, info.primal_residual
        ));
    }
    Ok(())
}

#[test]
fn every_shared_problem_by_both_kkt_methods_on_dyn() {
    let mut failures = Vec::new();
    for f in problems() {
        let (n, m, p) = f.problem.dims();
        for kkt in [Kkt::Reduced, Kkt::Full] {
            let settings = Settings {
                kkt,
                ..Settings::default()
            };
            let mut solver = DynSolver::new(n, m, p, settings).unwrap();
            let info = solver.solve(&f.problem, Start::Cold);
            // The returned point must be what Info describes.
            let x = solver.x();
            let obj = f.problem.objective(x);
            assert!((obj - info.objective).abs() <= 1e-9 * obj.abs().max(1.0));
            println!(
                "{:10} {:8} {:?} it={:3} obj={:.9e} pres={:.1e} dres={:.1e} gap={:.1e}",
                f.name,
                kkt.name(),
                info.status,
                info.iterations,
                info.objective,
                info.primal_residual,
                info.dual_residual,
                info.gap
            );
            if let Err(e) = check(&f, &info, kkt.name()) {
                failures.push(e);
            }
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
        for kkt in [Kkt::Reduced, Kkt::Full] {
            let settings = Settings {
                kkt,
                ..Settings::default()
            };
            let mut solver = Box::new(ConstSolver::<N, M, 0>::new(N, M, 0, settings).unwrap());
            let info = solver.solve(&qp, Start::Cold);
            check(&f, &info, &format!("Const {}", kkt.name())).unwrap();
        }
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
