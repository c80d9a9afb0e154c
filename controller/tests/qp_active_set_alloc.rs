//! The active-set `solve()` allocates nothing, on `Const` and `Dyn`
//! sizes: cold, warm, warm from a shifted and from a given working set,
//! with refactored and with reused factors, with equalities, and on the
//! failure paths (iteration cap, infeasible, invalid input).

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::qp::active_set::{ActiveSetSolver, Settings, Shift};
use controller::qp::problem_file;
use controller::qp::{Problem, QpAllocator, Start, Status};
use nalgebra::{Const, DefaultAllocator, Dim, Dyn};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn load<N: Dim, M: Dim, P: Dim>(name: &str) -> Problem<N, M, P>
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let dir = problem_file::shared_dir().expect("shared/qp-problems");
    let f = problem_file::read(&dir.join(format!("{name}.json"))).unwrap();
    Problem::<N, M, P>::try_from_problem::<Dyn, Dyn, Dyn>(&f.problem).unwrap()
}

fn no_alloc<N: Dim, M: Dim, P: Dim>(name: &str)
where
    DefaultAllocator: QpAllocator<N, M, P>,
{
    let mut prob = load::<N, M, P>(name);
    let (n, m, p) = prob.dims();
    let mut solver =
        Box::new(ActiveSetSolver::<N, M, P>::new(n, m, p, Settings::default()).unwrap());
    let shift = Shift::new(1, m / 2, m).unwrap();
    for k in 0..6 {
        // Perturb the data between solves, in place, like the loop does;
        // every other solve also changes Q (factors rebuilt).
        for v in prob.h.iter_mut() {
            *v *= 1.0 + 1e-3;
        }
        if k % 2 == 1 {
            prob.Q *= 1.0 + 1e-3;
        }
        let start = if k == 0 { Start::Cold } else { Start::Warm };
        let (allocs, info) = count_allocations(|| {
            if k == 3 {
                solver.shift_working_set(&shift).unwrap();
            }
            solver.solve(&prob, start)
        });
        assert_eq!(allocs, 0, "{name} solve {k} {start:?} allocated");
        assert_eq!(info.status, Status::Solved, "{name} solve {k}");
    }
    let (allocs, info) = count_allocations(|| {
        solver.set_working_set(&[0]).unwrap();
        solver.solve(&prob, Start::Warm)
    });
    assert_eq!((allocs, info.status), (0, Status::Solved));
    // Failure paths allocate nothing either.
    let mut bad = prob.clone();
    bad.h[0] = f64::NAN;
    let (allocs, info) = count_allocations(|| solver.solve(&bad, Start::Warm));
    assert_eq!((allocs, info.status), (0, Status::InvalidInput));
    let mut tight = prob.clone();
    tight.h.fill(-1e3);
    let (allocs, info) = count_allocations(|| solver.solve(&tight, Start::Cold));
    assert_eq!(allocs, 0);
    assert_ne!(info.status, Status::Solved);
    solver
        .update_settings(Settings {
            max_iter: 1,
            ..Settings::default()
        })
        .unwrap();
    let (allocs, info) = count_allocations(|| solver.solve(&prob, Start::Cold));
    assert_eq!((allocs, info.status), (0, Status::MaxIterations));
}

#[test]
fn lipmwalk_allocates_nothing_on_const_and_dyn() {
    no_alloc::<Const<16>, Const<32>, Const<0>>("LIPMWALK0");
    no_alloc::<Dyn, Dyn, Dyn>("LIPMWALK0");
}

#[test]
fn whlipbal_allocates_nothing_on_const_and_dyn() {
    no_alloc::<Const<50>, Const<100>, Const<0>>("WHLIPBAL0");
    no_alloc::<Dyn, Dyn, Dyn>("WHLIPBAL0");
}

#[test]
fn equality_constrained_hs53_allocates_nothing() {
    no_alloc::<Const<5>, Const<10>, Const<3>>("HS53");
    no_alloc::<Dyn, Dyn, Dyn>("HS53");
}

#[test]
fn semidefinite_lotschd_allocates_nothing() {
    no_alloc::<Dyn, Dyn, Dyn>("LOTSCHD");
}
