//! Property tests of the active-set backend on random strictly convex
//! QPs, `Const` and `Dyn` sizes, including degenerate ones (duplicated
//! rows, redundant active constraints, zero rows, dependent equalities)
//! and infeasible ones. Each answer is checked against two independent
//! solvers (our interior point and Clarabel: objective within 1e-6
//! relative) and by its own optimality conditions; each infeasibility
//! claim by its Farkas certificate and by Clarabel's verdict.

#![allow(non_snake_case)]

use controller::reference as clarabel_ref;

use clarabel::solver::SolverStatus;
use controller::qp::active_set::{ActiveSetSolver, Settings};
use controller::qp::{Problem, QpAllocator, Solver, Start, Status};
use nalgebra::{Const, DefaultAllocator, Dim, Dyn};
use proptest::prelude::*;

#[path = "support/xorshift.rs"]
mod xorshift;
use xorshift::Gen;

/// What to build into the random QP.
#[derive(Clone, Copy, Debug)]
struct Kind {
    /// Copy some general rows (one of them scaled by a positive factor).
    duplicates: bool,
    /// Add rows that are positive combinations of rows active at `x0`
    /// (active too, and linearly dependent).
    redundant: bool,
    /// Zero some rows (with `h >= 0`) and add a dependent equality.
    zero_rows: bool,
    /// Make it infeasible: a row and its negation that exclude each other.
    infeasible: bool,
}

/// `Q = B B' + I/10` (strictly convex), `h = G x0 + s0` with about half
/// the general rows active at `x0` (`s0 = 0`), box rows `|x| <= 10`, `b =
/// A x0`; degenerate rows as `kind` asks, in the last general rows.
fn random_qp<N: Dim, M: Dim, P: Dim>(
    seed: u64,
    n: usize,
    m: usize,
    p: usize,
    kind: Kind,
) -> Problem<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    // Room for 8 special rows after the three general rows they use.
    assert!(m >= 2 * n + 11);
    let mut g = Gen(seed | 1);
    let mut qp = Problem::<N, M, P>::zeros(n, m, p).unwrap();
    let B: Vec<f64> = (0..n * n).map(|_| g.next()).collect();
    for i in 0..n {
        for j in 0..n {
            qp.Q[(i, j)] = (0..n).map(|k| B[i * n + k] * B[j * n + k]).sum::<f64>()
                + if i == j { 0.1 } else { 0.0 };
        }
        qp.q[i] = 5.0 * g.next();
    }
    let x0: Vec<f64> = (0..n).map(|_| 3.0 * g.next()).collect();
    for i in 0..n {
        qp.G[(2 * i, i)] = 1.0;
        qp.h[2 * i] = 10.0;
        qp.G[(2 * i + 1, i)] = -1.0;
        qp.h[2 * i + 1] = 10.0;
    }
    let gx = |qp: &Problem<N, M, P>, r: usize| (0..n).map(|j| qp.G[(r, j)] * x0[j]).sum::<f64>();
    for r in 2 * n..m {
        for j in 0..n {
            qp.G[(r, j)] = g.next();
        }
        let slack = if g.next() > 0.0 { 0.0 } else { g.next().abs() };
        qp.h[r] = gx(&qp, r) + slack;
    }
    for r in 0..p {
        for j in 0..n {
            qp.A[(r, j)] = g.next();
        }
        qp.b[r] = (0..n).map(|j| qp.A[(r, j)] * x0[j]).sum();
    }
    // The special rows overwrite the last general rows.
    let mut r = m;
    let mut take = |k: usize| {
        r -= k;
        r
    };
    let first = 2 * n;
    if kind.duplicates {
        let at = take(2);
        for j in 0..n {
            qp.G[(at, j)] = qp.G[(first, j)];
            qp.G[(at + 1, j)] = 3.0 * qp.G[(first + 1, j)];
        }
        qp.h[at] = qp.h[first];
        qp.h[at + 1] = 3.0 * qp.h[first + 1];
    }
    if kind.redundant {
        // Make rows first..first+2 active at x0, then add their positive
        // combinations (active and dependent).
        for k in 0..3 {
            qp.h[first + k] = gx(&qp, first + k);
        }
        let at = take(2);
        for j in 0..n {
            qp.G[(at, j)] = qp.G[(first, j)] + 0.5 * qp.G[(first + 1, j)];
            qp.G[(at + 1, j)] = 2.0 * qp.G[(first + 1, j)] + qp.G[(first + 2, j)];
        }
        qp.h[at] = qp.h[first] + 0.5 * qp.h[first + 1];
        qp.h[at + 1] = 2.0 * qp.h[first + 1] + qp.h[first + 2];
    }
    if kind.zero_rows {
        let at = take(2);
        for j in 0..n {
            qp.G[(at, j)] = 0.0;
            qp.G[(at + 1, j)] = 0.0;
        }
        qp.h[at] = 0.0;
        qp.h[at + 1] = 1.0;
        if p >= 2 {
            for j in 0..n {
                qp.A[(p - 1, j)] = 2.0 * qp.A[(0, j)];
            }
            qp.b[p - 1] = 2.0 * qp.b[0];
        }
    }
    if kind.infeasible {
        let at = take(2);
        for j in 0..n {
            qp.G[(at, j)] = qp.G[(first, j)];
            qp.G[(at + 1, j)] = -qp.G[(first, j)];
        }
        let v = gx(&qp, first);
        qp.h[at] = v - 1.0;
        qp.h[at + 1] = -v - 1.0;
    }
    qp
}

fn check<N: Dim, M: Dim, P: Dim>(qp: &Problem<N, M, P>, kind: Kind) -> Result<(), TestCaseError>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let (n, m, p) = qp.dims();
    let mut s = Box::new(ActiveSetSolver::<N, M, P>::new(n, m, p, Settings::default()).unwrap());
    let info = s.solve(qp, Start::Cold);
    let reference = clarabel_ref::solve(qp, clarabel_ref::default_settings());
    if kind.infeasible {
        prop_assert_eq!(info.status, Status::PrimalInfeasible, "{:?}", info);
        prop_assert!(
            matches!(
                reference.status,
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
            ),
            "Clarabel {:?}",
            reference.status
        );
        let (z, y) = (s.z(), s.y());
        let hb = qp.h.dot(z) + qp.b.dot(y);
        let r = qp.G.tr_mul(z) + qp.A.tr_mul(y);
        prop_assert!(
            z.iter().all(|&v| v >= 0.0) && hb < 0.0 && r.amax() <= 1e-8 * -hb,
            "certificate: h'z + b'y = {}, |G'z + A'y| = {}",
            hb,
            r.amax()
        );
        return Ok(());
    }
    prop_assert_eq!(info.status, Status::Solved, "{:?}", info);
    let scale = info.objective.abs().max(1.0);
    // Clarabel may stop short on a degenerate vertex (seed
    // 9696989421566710132, redundant rows: MaxIterations at 29.228 where
    // the optimum is 28.788); that is no verdict on the problem, and the
    // optimality conditions checked below prove ours.
    if reference.solved() {
        prop_assert!(
            (info.objective - reference.objective).abs() <= 1e-6 * scale,
            "objective {} vs Clarabel {}",
            info.objective,
            reference.objective
        );
    } else {
        prop_assert!(
            matches!(
                reference.status,
                SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
            ),
            "Clarabel {:?}",
            reference.status
        );
    }
    let mut ipm = Solver::<N, M, P>::new(n, m, p, Default::default()).unwrap();
    let ipm_info = ipm.solve(qp, Start::Cold);
    prop_assert_eq!(ipm_info.status, Status::Solved);
    prop_assert!(
        (info.objective - ipm_info.objective).abs() <= 1e-6 * scale,
        "objective {} vs IPM {}",
        info.objective,
        ipm_info.objective
    );
    // Optimality at our point: feasible, stationary, z >= 0, complementary.
    let x = s.x();
    prop_assert!(
        info.primal_residual <= 1e-8 * scale,
        "primal residual {}",
        info.primal_residual
    );
    prop_assert!(
        info.dual_residual <= 1e-8 * (1.0 + qp.q.amax()),
        "dual residual {}",
        info.dual_residual
    );
    prop_assert!(s.z().iter().all(|&v| v >= 0.0));
    let slack = &qp.h - &qp.G * x;
    // Per row, relative to the multiplier: an active row holds to the
    // primal tolerance, and a near-degenerate vertex can need multipliers
    // of 2e4 (seed 5796720912222049728, where the IPM's are as large).
    let comp = slack
        .iter()
        .zip(s.z().iter())
        .fold(0.0f64, |a, (s, z)| a.max((s * z).abs() / (1.0 + z)));
    prop_assert!(comp <= 1e-8 * scale, "complementarity {}", comp);
    Ok(())
}

fn kind_of(k: u8) -> Kind {
    Kind {
        duplicates: k & 1 != 0,
        redundant: k & 2 != 0,
        zero_rows: k & 4 != 0,
        infeasible: k & 8 != 0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn dyn_sizes_match_ipm_and_clarabel(seed in any::<u64>(), n in 2usize..12, extra in 4usize..20, p in 0usize..4, k in 0u8..16) {
        let kind = kind_of(k);
        let p = p.min(n - 1);
        let qp = random_qp::<Dyn, Dyn, Dyn>(seed, n, 2 * n + extra + 11, p, kind);
        check(&qp, kind)?;
    }

    #[test]
    fn const_4x20x0_matches_ipm_and_clarabel(seed in any::<u64>(), k in 0u8..16) {
        let kind = kind_of(k);
        check(&random_qp::<Const<4>, Const<20>, Const<0>>(seed, 4, 20, 0, kind), kind)?;
    }

    #[test]
    fn const_8x30x2_matches_ipm_and_clarabel(seed in any::<u64>(), k in 0u8..16) {
        let kind = kind_of(k);
        check(&random_qp::<Const<8>, Const<30>, Const<2>>(seed, 8, 30, 2, kind), kind)?;
    }
}
