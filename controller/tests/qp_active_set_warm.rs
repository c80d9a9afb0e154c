//! Warm starts of the active-set backend: a sequence of perturbed problems
//! solved warm gives what a fresh cold solve gives (and needs fewer
//! iterations), a receding-horizon shift of the working set follows a
//! moving reference, a given working set is used, and factors of constant
//! `Q`, `G` are reused (detected, or promised by `constant_matrices`).

#![allow(non_snake_case)]

use controller::qp::active_set::{
    ActiveSetSolver, Combinations, DynActiveSetSolver, Series, Settings, Shift,
};
use controller::qp::problem_file;
use controller::qp::{DynProblem, DynSolver, Info, Problem, QpAllocator, Start, Status};
use nalgebra::{Const, DefaultAllocator, Dim, Dyn};

fn load(name: &str) -> DynProblem {
    let dir = problem_file::shared_dir().expect("shared/qp-problems");
    problem_file::read(&dir.join(format!("{name}.json")))
        .unwrap()
        .problem
}

#[path = "support/xorshift.rs"]
mod xorshift;
use xorshift::Gen;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
}

/// The warm solve `w` of a tick solved it as the fresh cold one `c` did
/// (objective to 1e-9).
fn assert_same_solution(tick: usize, w: &Info, c: &Info) {
    assert_eq!(
        (w.status, c.status),
        (Status::Solved, Status::Solved),
        "tick {tick}"
    );
    assert!(
        close(w.objective, c.objective, 1e-9),
        "tick {tick}: warm {} cold {}",
        w.objective,
        c.objective
    );
}

/// 20 ticks, each `h` and `q` moved by up to 1 % from the previous
/// tick's: warm solve == fresh cold solve (objective to 1e-9, x to 1e-6).
/// Returns the `(cold, warm)` iteration totals.
fn sequence<N: Dim, M: Dim, P: Dim>(base: &DynProblem) -> (u32, u32)
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let mut prob = Problem::<N, M, P>::try_from_problem::<Dyn, Dyn, Dyn>(base).unwrap();
    let (n, m, p) = prob.dims();
    let mut warm = Box::new(ActiveSetSolver::<N, M, P>::new(n, m, p, Settings::default()).unwrap());
    let mut g = Gen(0x9e37_79b9_7f4a_7c15);
    let (mut it_cold, mut it_warm) = (0, 0);
    for tick in 0..20 {
        for v in prob.h.iter_mut().chain(prob.q.iter_mut()) {
            *v *= 1.0 + 0.01 * g.next();
        }
        let start = if tick == 0 { Start::Cold } else { Start::Warm };
        let w = warm.solve(&prob, start);
        let mut fresh =
            Box::new(ActiveSetSolver::<N, M, P>::new(n, m, p, Settings::default()).unwrap());
        let c = fresh.solve(&prob, Start::Cold);
        assert_same_solution(tick, &w, &c);
        let dx = (warm.x() - fresh.x()).amax();
        assert!(
            dx <= 1e-6 * fresh.x().amax().max(1.0),
            "tick {tick}: |x_warm - x_cold| = {dx}"
        );
        if tick > 0 {
            it_cold += c.iterations;
            it_warm += w.iterations;
        }
    }
    (it_cold, it_warm)
}

#[test]
fn perturbed_sequences_solved_warm_equal_cold_on_const_and_dyn() {
    for (name, f) in [
        (
            "LIPMWALK1 Const",
            sequence::<Const<16>, Const<32>, Const<0>> as fn(&DynProblem) -> (u32, u32),
        ),
        ("LIPMWALK1 Dyn", sequence::<Dyn, Dyn, Dyn>),
    ] {
        let (c, w) = f(&load("LIPMWALK1"));
        println!("{name}: cold {c} warm {w} iterations over 19 ticks");
        assert!(2 * w < c, "{name}: warm {w} vs cold {c} iterations");
    }
    for (name, f) in [
        (
            "WHLIPBAL2 Const",
            sequence::<Const<50>, Const<100>, Const<0>> as fn(&DynProblem) -> (u32, u32),
        ),
        ("WHLIPBAL2 Dyn", sequence::<Dyn, Dyn, Dyn>),
    ] {
        let (c, w) = f(&load("WHLIPBAL2"));
        println!("{name}: cold {c} warm {w} iterations over 19 ticks");
        assert!(2 * w < c, "{name}: warm {w} vs cold {c} iterations");
    }
    let (c, w) = sequence::<Const<5>, Const<10>, Const<3>>(&load("HS53"));
    println!("HS53 Const: cold {c} warm {w}");
    assert!(w <= c, "HS53: warm {w} vs cold {c} iterations");
}

/// A horizon of `T` stages tracking a reference that moves one stage per
/// tick, with `-1 <= x_t <= 1` as two blocks of `T` rows: `min sum (x_t -
/// r_t)^2 + smoothness`, `r` a sine that leaves the bounds.
fn horizon(T: usize, tick: usize) -> DynProblem {
    let mut p = DynProblem::zeros(T, 2 * T, 0).unwrap();
    for t in 0..T {
        p.Q[(t, t)] = 2.0 + 0.2;
        if t + 1 < T {
            p.Q[(t, t + 1)] = -0.1;
            p.Q[(t + 1, t)] = -0.1;
        }
        let r = 2.0 * (0.3 * (t + tick) as f64).sin();
        p.q[t] = -2.0 * r;
        p.G[(t, t)] = 1.0;
        p.h[t] = 1.0;
        p.G[(T + t, t)] = -1.0;
        p.h[T + t] = 1.0;
    }
    p
}

#[test]
fn a_shifted_working_set_follows_a_moving_horizon() {
    let T = 40;
    let shift = Shift::new(2, T, 2 * T).unwrap();
    let mut shifted = DynActiveSetSolver::new(T, 2 * T, 0, Settings::default()).unwrap();
    let mut plain = DynActiveSetSolver::new(T, 2 * T, 0, Settings::default()).unwrap();
    let (mut it_shift, mut it_plain, mut it_cold) = (0, 0, 0);
    for tick in 0..15 {
        let p = horizon(T, tick);
        let start = if tick == 0 { Start::Cold } else { Start::Warm };
        if tick > 0 {
            shifted.shift_working_set(&shift).unwrap();
        }
        let a = shifted.solve(&p, start);
        let b = plain.solve(&p, start);
        let c = DynActiveSetSolver::new(T, 2 * T, 0, Settings::default())
            .unwrap()
            .solve(&p, Start::Cold);
        for i in [a, b, c] {
            assert_eq!(i.status, Status::Solved, "tick {tick}");
        }
        assert!(close(a.objective, c.objective, 1e-9) && close(b.objective, c.objective, 1e-9));
        if tick > 0 {
            it_shift += a.iterations;
            it_plain += b.iterations;
            it_cold += c.iterations;
        }
    }
    println!(
        "shifted warm {it_shift}, unshifted warm {it_plain}, cold {it_cold} iterations over 14 ticks"
    );
    assert!(it_shift < it_plain, "shift {it_shift} vs plain {it_plain}");
    assert!(
        3 * it_shift <= it_cold,
        "shift {it_shift} vs cold {it_cold}"
    );
}

#[test]
fn a_given_working_set_is_used_as_the_start() {
    // 85 variables, 170 bounds and an equality; 22 cold iterations.
    let p = load("DUAL1");
    let (n, m, k) = p.dims();
    // The rows active at the interior-point solution.
    let mut ipm = DynSolver::new(n, m, k, Default::default()).unwrap();
    assert!(ipm.solve(&p, Start::Cold).status.is_solved());
    let rows: Vec<usize> = (0..m).filter(|&i| ipm.z()[i] > ipm.s()[i]).collect();
    assert!(rows.len() > 5, "{} active rows", rows.len());
    let mut s = DynActiveSetSolver::new(n, m, k, Settings::default()).unwrap();
    let cold = s.solve(&p, Start::Cold);
    let mut t = DynActiveSetSolver::new(n, m, k, Settings::default()).unwrap();
    t.set_working_set(&rows).unwrap();
    let warm = t.solve(&p, Start::Warm);
    assert_eq!(warm.status, Status::Solved);
    assert!(close(warm.objective, cold.objective, 1e-9));
    assert!(
        warm.iterations < cold.iterations,
        "given set {} vs cold {}",
        warm.iterations,
        cold.iterations
    );
    let mut got: Vec<usize> = t.working_set().collect();
    got.sort_unstable();
    assert_eq!(
        got, rows,
        "the optimal set is the one the interior point found"
    );
}

#[test]
fn factors_of_constant_matrices_are_reused_and_reset_forgets_them() {
    let base = load("WHLIPBAL1");
    let (n, m, k) = base.dims();
    let promised = Settings {
        constant_matrices: true,
        ..Settings::default()
    };
    let mut detect = DynActiveSetSolver::new(n, m, k, Settings::default()).unwrap();
    let mut trust = DynActiveSetSolver::new(n, m, k, promised).unwrap();
    let mut g = Gen(7);
    let mut p = base.clone();
    for tick in 0..5 {
        for v in p.h.iter_mut().chain(p.q.iter_mut()) {
            *v *= 1.0 + 0.01 * g.next();
        }
        let a = detect.solve(&p, Start::Warm);
        let b = trust.solve(&p, Start::Warm);
        let c = DynActiveSetSolver::new(n, m, k, Settings::default())
            .unwrap()
            .solve(&p, Start::Cold);
        assert!(
            close(a.objective, c.objective, 1e-9) && close(b.objective, c.objective, 1e-9),
            "tick {tick}"
        );
    }
    // A new Q: detected by comparison; the promise holds the old factors
    // (a different answer) until reset().
    p.Q *= 2.0;
    let c = DynActiveSetSolver::new(n, m, k, Settings::default())
        .unwrap()
        .solve(&p, Start::Cold);
    let a = detect.solve(&p, Start::Warm);
    assert!(close(a.objective, c.objective, 1e-9));
    let stale = trust.solve(&p, Start::Warm);
    assert!(
        !close(stale.objective, c.objective, 1e-6),
        "stale factors give the old problem's point"
    );
    trust.reset();
    let b = trust.solve(&p, Start::Warm);
    assert!(close(b.objective, c.objective, 1e-9));
}

/// Rows of `G` that change alone (the contour MPC's feed and contour rows
/// turn with the path; its other rows stay): each tick turns a few rows,
/// alternately ones in the working set (whose factors must then be
/// rebuilt) and ones outside it (whose factors hold), once every row, once
/// a row to zero and once to NaN and back, and twice a row's nonzeros move
/// (filled in: it may start earlier than the place of the solver's sorted
/// copy of `M`, which is then sorted anew; half emptied: it starts later).
/// Every warm solve equals a fresh cold one.
fn rows_sequence<N: Dim, M: Dim, P: Dim>(base: &DynProblem)
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let mut prob = Problem::<N, M, P>::try_from_problem::<Dyn, Dyn, Dyn>(base).unwrap();
    let (n, m, p) = prob.dims();
    let mut warm = Box::new(ActiveSetSolver::<N, M, P>::new(n, m, p, Settings::default()).unwrap());
    let mut g = Gen(0x2545_f491_4f6c_dd1d);
    let turn = |prob: &mut Problem<N, M, P>, i: usize, g: &mut Gen| {
        for j in 0..n {
            prob.G[(i, j)] += 0.05 * g.next() * prob.G[(i, j)].abs().max(0.1);
        }
    };
    for tick in 0..24 {
        let ws: Vec<usize> = warm.working_set().collect();
        match tick {
            0 => {}
            7 => (0..m).for_each(|i| turn(&mut prob, i, &mut g)),
            11 => {
                (0..n).for_each(|j| prob.G[(m - 1, j)] = 0.0);
                prob.h[m - 1] = prob.h[m - 1].abs();
            }
            15 => prob.G[(m / 2, 0)] = f64::NAN,
            16 => prob.G[(m / 2, 0)] = 0.5,
            19 => (0..n).for_each(|j| prob.G[(m / 3, j)] += 0.1 + 0.01 * j as f64),
            21 => (0..n / 2).for_each(|j| prob.G[(m / 3, j)] = 0.0),
            _ if tick % 2 == 0 && !ws.is_empty() => {
                for &i in ws.iter().take(2) {
                    turn(&mut prob, i, &mut g);
                }
            }
            _ => {
                let outside: Vec<usize> = (0..m).filter(|i| !ws.contains(i)).collect();
                for _ in 0..3.min(outside.len()) {
                    let pick = (g.next().abs() * outside.len() as f64) as usize;
                    turn(&mut prob, outside[pick % outside.len()], &mut g);
                }
            }
        }
        for v in prob.h.iter_mut() {
            *v *= 1.0 + 0.002 * g.next();
        }
        let w = warm.solve(&prob, Start::Warm);
        let c = ActiveSetSolver::<N, M, P>::new(n, m, p, Settings::default())
            .unwrap()
            .solve(&prob, Start::Cold);
        if tick == 15 {
            assert_eq!(
                (w.status, c.status),
                (Status::InvalidInput, Status::InvalidInput)
            );
            continue;
        }
        assert_same_solution(tick, &w, &c);
    }
}

#[test]
fn rows_of_g_that_change_alone_are_refactored_alone() {
    rows_sequence::<Dyn, Dyn, Dyn>(&load("WHLIPBAL1"));
    rows_sequence::<Const<16>, Const<32>, Const<0>>(&load("LIPMWALK1"));
    rows_sequence::<Dyn, Dyn, Dyn>(&load("HS53"));
}

/// A chain like the full-horizon contour MPC's: positions `y = F z` of a
/// first-order low-pass loop driven by the plan `z` (`T` stages), the
/// velocity bound `|y_t+1 - y_t| <= v` on every step (rows `2t`, `2t + 1`),
/// and an end target that moves back and forth, so the bound is active
/// along part of the chain and its multipliers are coupled from stage to
/// stage. (Measured: shifted warm 42 changes over 39 ticks, cold 749. This
/// chain is milder than the contour's: the entering rule of
/// `enter_violated` gives 42 with it and without it. The contour's
/// figures are in `docs/solver.md`.)
fn chain(T: usize, tick: usize) -> DynProblem {
    let (a, v) = (0.6f64, 1.0f64);
    let mut f = nalgebra::DMatrix::zeros(T, T);
    for t in 0..T {
        for k in 0..=t {
            f[(t, k)] = (1.0 - a) * a.powi((t - k) as i32);
        }
    }
    let mut p = DynProblem::zeros(T, 2 * (T - 1), 0).unwrap();
    let target = 0.8 * v * T as f64 + 4.0 * (0.3 * tick as f64).sin();
    let last = f.row(T - 1).transpose();
    // 10 (y_T-1 - target)^2 + 1e-3 |z|^2 + 1e-2 sum (z_t+1 - z_t)^2.
    p.Q.copy_from(&(&last * last.transpose() * 20.0));
    p.q.copy_from(&(&last * (-20.0 * target)));
    for t in 0..T {
        p.Q[(t, t)] += 2e-3;
        if t + 1 < T {
            for (i, j, w) in [
                (t, t, 1.0),
                (t + 1, t + 1, 1.0),
                (t, t + 1, -1.0),
                (t + 1, t, -1.0),
            ] {
                p.Q[(i, j)] += 2e-2 * w;
            }
        }
    }
    for t in 0..T - 1 {
        let d = f.row(t + 1) - f.row(t);
        for c in 0..T {
            p.G[(2 * t, c)] = d[c];
            p.G[(2 * t + 1, c)] = -d[c];
        }
        p.h[2 * t] = v;
        p.h[2 * t + 1] = v;
    }
    p
}

#[test]
fn a_shifted_working_set_on_a_coupled_chain_is_solved_in_few_changes() {
    let T = 30;
    let m = 2 * (T - 1);
    let shift = Shift::of(
        &[Series {
            start: 0,
            stride: 2,
            stages: T - 1,
            blocks: 1,
        }],
        m,
    )
    .unwrap();
    let mut warm = DynActiveSetSolver::new(T, m, 0, Settings::default()).unwrap();
    let (mut it_warm, mut it_cold, mut active) = (0, 0, 0);
    for tick in 0..40 {
        let p = chain(T, tick);
        if tick > 0 {
            warm.shift_working_set(&shift).unwrap();
        }
        let a = warm.solve(&p, if tick == 0 { Start::Cold } else { Start::Warm });
        let c = DynActiveSetSolver::new(T, m, 0, Settings::default())
            .unwrap()
            .solve(&p, Start::Cold);
        assert_eq!(a.status, Status::Solved, "tick {tick}: {a:?}");
        assert_eq!(c.status, Status::Solved, "tick {tick}: {c:?}");
        assert!(
            close(a.objective, c.objective, 1e-9),
            "tick {tick}: {} vs {}",
            a.objective,
            c.objective
        );
        if tick > 0 {
            it_warm += a.iterations;
            it_cold += c.iterations;
            active += warm.working_set().count();
        }
    }
    println!(
        "chain: shifted warm {it_warm}, cold {it_cold} changes, {active} active rows over 39 ticks"
    );
    assert!(
        active > 39 * T / 2,
        "the bound was active on {active} rows only"
    );
    assert!(3 * it_warm <= it_cold, "warm {it_warm} vs cold {it_cold}");
}

/// A warm solve that ends at the deadline before its first change keeps
/// its set (one such tick is often a pre-emption); two in a row, and the
/// next solve starts cold (a set whose own factors take the whole deadline
/// would never change again).
#[test]
fn a_warm_set_that_stalls_at_the_deadline_twice_gives_way_to_a_cold_start() {
    let p = load("LIPMWALK1");
    let (n, m, k) = p.dims();
    let mut s = DynActiveSetSolver::new(n, m, k, Settings::default()).unwrap();
    let cold = s.solve(&p, Start::Cold);
    assert_eq!(cold.status, Status::Solved);
    assert!(cold.iterations > 0, "LIPMWALK1 has active rows");
    let late = Settings {
        deadline_ns: Some(1),
        ..Settings::default()
    };
    let stall = |s: &mut DynActiveSetSolver| {
        s.update_settings(late).unwrap();
        let d = s.solve(&p, Start::Warm);
        assert_eq!((d.status, d.iterations), (Status::Deadline, 0));
        s.update_settings(Settings::default()).unwrap();
    };
    stall(&mut s);
    let kept = s.solve(&p, Start::Warm);
    assert_eq!((kept.status, kept.iterations), (Status::Solved, 0));
    stall(&mut s);
    stall(&mut s);
    let again = s.solve(&p, Start::Warm);
    assert_eq!(again.status, Status::Solved);
    assert_eq!(again.iterations, cold.iterations, "started cold");
}

/// Rows of `G` given as combinations of constant rows (as the contour MPC
/// gives its feed and contour rows): on a chain whose upper velocity rows
/// turn with coefficients that change every tick (some ticks not at all,
/// one with a row turned to zero, and near the end a row refused, which
/// turns the combinations off), the solver
/// taking the combinations solves every tick as one reading `G` and as a
/// fresh cold one.
fn combinations_sequence<N: Dim, M: Dim>(T: usize)
where
    DefaultAllocator: QpAllocator<N, M, Const<0>>,
{
    let m = 2 * (T - 1);
    let f = {
        let base = chain(T, 0);
        // `chain`'s rows are F_t+1 - F_t: recover F from their sums.
        let mut f = nalgebra::DMatrix::<f64>::zeros(T, T);
        let a = 0.6f64;
        for t in 0..T {
            for k in 0..=t {
                f[(t, k)] = (1.0 - a) * a.powi((t - k) as i32);
            }
        }
        assert!((base.G.row(0) - (f.row(1) - f.row(0))).amax() < 1e-15);
        f
    };
    let rows: Vec<usize> = (0..T - 1).map(|t| 2 * t).collect();
    let combos = Combinations::new(f.clone(), rows.clone(), 2).unwrap();
    let settings = Settings::default();
    let mut with = ActiveSetSolver::<N, M, Const<0>>::new(T, m, 0, settings).unwrap();
    with.set_combinations(combos).unwrap();
    let mut without = ActiveSetSolver::<N, M, Const<0>>::new(T, m, 0, settings).unwrap();
    let mut g = Gen(0x9e37_79b9_7f4a_7c15);
    let mut coef: Vec<(f64, f64)> = vec![(1.0, 1.0); T - 1];
    for tick in 0..30 {
        let base = chain(T, tick);
        match tick {
            10 | 11 => {}
            18 => coef[4] = (0.0, 0.0),
            _ => {
                for _ in 0..3 {
                    let t = (g.next().abs() * (T - 1) as f64) as usize % (T - 1);
                    coef[t] = (1.0 + 0.2 * g.next(), 1.0 + 0.2 * g.next());
                }
            }
        }
        let mut prob = Problem::<N, M, Const<0>>::try_from_problem::<Dyn, Dyn, Dyn>(&base).unwrap();
        let terms = with.combinations_mut().expect("installed");
        for (k, &(a, b)) in coef.iter().enumerate() {
            for c in 0..T {
                prob.G[(2 * k, c)] = a * f[(k + 1, c)] - b * f[(k, c)];
            }
            assert!(terms.set(k, &[(k + 1, a), (k, -b)]));
        }
        if tick == 26 {
            // Refused (a basis row that does not exist, three terms):
            // nothing written, and from now on the solves read `G`.
            assert!(!terms.refused());
            assert!(!terms.set(3, &[(T, 1.0)]));
            assert!(
                !terms.set(3, &[(1, 1.0), (2, 1.0), (3, 1.0)]),
                "three terms"
            );
            assert!(terms.refused());
        }
        let a = with.solve(&prob, Start::Warm);
        let b = without.solve(&prob, Start::Warm);
        let c = ActiveSetSolver::<N, M, Const<0>>::new(T, m, 0, settings)
            .unwrap()
            .solve(&prob, Start::Cold);
        assert_same_solution(tick, &a, &c);
        assert_same_solution(tick, &b, &c);
        let dx = (with.x() - without.x()).amax();
        assert!(dx < 1e-7, "tick {tick}: |x - x reading G| = {dx:e}");
        if tick == 18 {
            assert!(with.working_set().all(|i| i != 8), "a zero row never binds");
        }
    }
}

#[test]
fn rows_given_as_combinations_of_constant_rows_solve_as_rows_read_from_g() {
    combinations_sequence::<Dyn, Dyn>(30);
    combinations_sequence::<Const<20>, Const<38>>(20);
}

#[test]
fn combinations_that_do_not_fit_are_refused_with_what_fits() {
    let basis = nalgebra::DMatrix::<f64>::identity(4, 4);
    let e = Combinations::new(basis.clone(), vec![3, 1], 2)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("combinations.rows") && e.contains("ascending"),
        "{e}"
    );
    let e = Combinations::new(basis.clone(), vec![1], 0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("combinations.terms") && e.contains("at least 1"),
        "{e}"
    );
    let mut s = DynActiveSetSolver::new(5, 6, 0, Settings::default()).unwrap();
    let c = Combinations::new(basis.clone(), vec![1, 2], 2).unwrap();
    let e = s.set_combinations(c).unwrap_err().to_string();
    assert!(
        e.contains("combinations.basis") && e.contains("5 columns"),
        "{e}"
    );
    let mut s = DynActiveSetSolver::new(4, 6, 0, Settings::default()).unwrap();
    let c = Combinations::new(basis, vec![1, 6], 2).unwrap();
    let e = s.set_combinations(c).unwrap_err().to_string();
    assert!(
        e.contains("combinations.rows") && e.contains("below 6"),
        "{e}"
    );
    assert!(s.combinations_mut().is_none());
}
