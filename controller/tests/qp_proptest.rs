//! Property tests: random feasible QPs of several sizes, `Const` and
//! `Dyn`, both KKT methods. The objective matches Clarabel's (an
//! independent solver), and the KKT conditions hold at our point.

#![allow(non_snake_case)]

use controller::reference as clarabel_ref;

use controller::qp::{
    ConstProblem, ConstSolver, DynProblem, DynSolver, Kkt, Problem, QpAllocator, Settings, Solver,
    Start, Status,
};
use nalgebra::{DefaultAllocator, Dim};
use proptest::prelude::*;

/// Deterministic generator (xorshift) so a failing case reproduces from its seed.
struct Gen(u64);
impl Gen {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// A feasible, bounded QP: `Q = B B'` of rank `rank` (singular when
/// `rank < n`), `h = G x0 + s0` with some `s0 = 0` (active at `x0`),
/// `b = A x0`, and box rows `-10 <= x <= 10` among the general rows so
/// it stays bounded when `Q` is singular.
fn random_qp<N: Dim, M: Dim, P: Dim>(
    seed: u64,
    n: usize,
    m: usize,
    p: usize,
    rank: usize,
) -> Problem<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    assert!(m >= 2 * n);
    let mut g = Gen(seed | 1);
    let mut qp = Problem::<N, M, P>::zeros(n, m, p).unwrap();
    // Q = B B' with B n x rank drawn from the stream: rank-deficient
    // (singular Q) when rank < n.
    let B: Vec<f64> = (0..n * rank).map(|_| g.next()).collect();
    for i in 0..n {
        for j in 0..n {
            qp.Q[(i, j)] = (0..rank).map(|k| B[i * rank + k] * B[j * rank + k]).sum();
        }
    }
    let x0: Vec<f64> = (0..n).map(|_| 3.0 * g.next()).collect();
    for i in 0..n {
        qp.q[i] = 2.0 * g.next();
    }
    // 2n box rows, then general rows.
    for i in 0..n {
        qp.G[(2 * i, i)] = 1.0;
        qp.h[2 * i] = 10.0;
        qp.G[(2 * i + 1, i)] = -1.0;
        qp.h[2 * i + 1] = 10.0;
    }
    for r in 2 * n..m {
        let mut gx = 0.0;
        for j in 0..n {
            let v = g.next();
            qp.G[(r, j)] = v;
            gx += v * x0[j];
        }
        let slack = if g.next() > 0.0 { 0.0 } else { g.next().abs() };
        qp.h[r] = gx + slack;
    }
    for r in 0..p {
        let mut ax = 0.0;
        for j in 0..n {
            let v = g.next();
            qp.A[(r, j)] = v;
            ax += v * x0[j];
        }
        qp.b[r] = ax;
    }
    qp
}

/// Solve with ours (both KKT methods) and Clarabel; check agreement and KKT.
fn check<N: Dim, M: Dim, P: Dim>(qp: &Problem<N, M, P>) -> Result<(), TestCaseError>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let (n, m, p) = qp.dims();
    let reference = clarabel_ref::solve(qp, clarabel_ref::default_settings());
    // Clarabel's reduced-accuracy answer still pins the objective to ~1e-5;
    // when Clarabel itself fails, our KKT conditions alone certify optimality.
    let compare = reference.solved()
        || matches!(
            reference.status,
            clarabel::solver::SolverStatus::AlmostSolved
        );
    for kkt in [Kkt::Reduced, Kkt::Full] {
        let mut s = Solver::<N, M, P>::new(
            n,
            m,
            p,
            Settings {
                kkt,
                ..Settings::default()
            },
        )
        .unwrap();
        let info = s.solve(qp, Start::Cold);
        prop_assert_eq!(info.status, Status::Solved, "{:?}: {:?}", kkt, info);
        let scale = info.objective.abs().max(1.0);
        prop_assert!(
            !compare || (info.objective - reference.objective).abs() <= 1e-5 * scale,
            "{:?}: objective {} vs Clarabel {}",
            kkt,
            info.objective,
            reference.objective
        );
        // KKT conditions at the returned point.
        let (x, y, z, sl) = (s.x(), s.y(), s.z(), s.s());
        let rd = &qp.Q * x + &qp.q + qp.A.tr_mul(y) + qp.G.tr_mul(z);
        let dscale = 1.0 + qp.q.amax() + (&qp.Q * x).amax();
        prop_assert!(
            rd.amax() <= 1e-6 * dscale,
            "{:?}: dual residual {}",
            kkt,
            rd.amax()
        );
        prop_assert!(
            info.primal_residual <= 1e-6 * (1.0 + qp.h.amax()),
            "{:?}: primal {}",
            kkt,
            info.primal_residual
        );
        prop_assert!(z.iter().all(|&v| v > 0.0) && sl.iter().all(|&v| v > 0.0));
        prop_assert!(sl.dot(z) <= 1e-5 * scale, "{:?}: gap {}", kkt, sl.dot(z));
        // Strictly convex: the minimizer is unique, and f(x) - f* >=
        // lambda_min |x - x*|^2 / 2 bounds how far apart two points whose
        // objectives agree to df can be.
        let lambda_min = nalgebra::DMatrix::from_column_slice(n, n, qp.Q.as_slice())
            .symmetric_eigenvalues()
            .min();
        if compare && lambda_min > 1e-8 {
            let df = 1e-5 * scale + info.gap + sl.dot(z).abs();
            let tol = (2.0 * df / lambda_min).sqrt() + 1e-6 * (1.0 + x.amax());
            let dx = reference
                .x
                .iter()
                .zip(x.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            prop_assert!(
                dx <= tol,
                "{:?}: x differs by {} (allowed {})",
                kkt,
                dx,
                tol
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn dyn_random_qps_match_clarabel(seed in any::<u64>(), n in 1usize..24, extra in 0usize..30, p in 0usize..4, singular in any::<bool>()) {
        let p = p.min(n.saturating_sub(1));
        let m = 2 * n + extra;
        let rank = if singular { n / 2 } else { n };
        let qp = random_qp::<nalgebra::Dyn, nalgebra::Dyn, nalgebra::Dyn>(seed, n, m, p, rank);
        check::<nalgebra::Dyn, nalgebra::Dyn, nalgebra::Dyn>(&qp)?;
        let _: &DynProblem = &qp;
        let _ = DynSolver::new(n, m, p, Settings::default()).unwrap();
    }

    #[test]
    fn const_4x10x1_random_qps_match_clarabel(seed in any::<u64>(), singular in any::<bool>()) {
        let qp: ConstProblem<4, 10, 1> = random_qp(seed, 4, 10, 1, if singular { 1 } else { 4 });
        check(&qp)?;
    }

    #[test]
    fn const_16x40x0_random_qps_match_clarabel(seed in any::<u64>(), singular in any::<bool>()) {
        let qp: ConstProblem<16, 40, 0> = random_qp(seed, 16, 40, 0, if singular { 8 } else { 16 });
        check(&qp)?;
        let _ = ConstSolver::<16, 40, 0>::new(16, 40, 0, Settings::default()).unwrap();
    }

    #[test]
    fn const_30x70x3_random_qps_match_clarabel(seed in any::<u64>()) {
        let qp: ConstProblem<30, 70, 3> = random_qp(seed, 30, 70, 3, 30);
        check(&qp)?;
    }
}

/// Mehrotra's corrector cycled on this QP (found by CI at 94c3d91): the
/// gap went 6.4, 20.6, 7.6, 22.5, 6.4, ... with the residuals at zero, and
/// the solve stopped at `MaxIterations` with gap 6.43. Its optimum is
/// interior to every inequality. The merit guard of `step` breaks the
/// cycle; the case stays named here, not only in the regressions file.
#[test]
fn the_cycling_4x10x1_qp_is_solved_well_inside_the_iteration_cap() {
    let qp: ConstProblem<4, 10, 1> = random_qp(15507732990916938128, 4, 10, 1, 4);
    check(&qp).unwrap();
    let mut s = ConstSolver::<4, 10, 1>::new(4, 10, 1, Settings::default()).unwrap();
    let info = s.solve(&qp, Start::Cold);
    assert_eq!(info.status, Status::Solved, "{info:?}");
    assert!(info.iterations <= 30, "{} iterations", info.iterations);
}
