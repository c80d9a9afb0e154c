//! `solve()` on `Const` sizes allocates nothing: cold, warm and naive warm
//! starts, both KKT methods, with and without equalities, and on the
//! failure paths (infeasible, invalid input).

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::qp::problem_file;
use controller::qp::{ConstProblem, ConstSolver, Kkt, Settings, Start, Status};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn load<const N: usize, const M: usize, const P: usize>(name: &str) -> ConstProblem<N, M, P> {
    let dir = problem_file::shared_dir().expect("shared/qp-problems");
    let f = problem_file::read(&dir.join(format!("{name}.json"))).unwrap();
    ConstProblem::<N, M, P>::try_from_problem(&f.problem).unwrap()
}

fn no_alloc<const N: usize, const M: usize, const P: usize>(name: &str) {
    let mut prob = load::<N, M, P>(name);
    for kkt in [Kkt::Reduced, Kkt::Full] {
        let settings = Settings {
            kkt,
            ..Settings::default()
        };
        let mut solver = Box::new(ConstSolver::<N, M, P>::new(N, M, P, settings).unwrap());
        for start in [Start::Cold, Start::Warm, Start::NaiveWarm, Start::Warm] {
            // Perturb the data between solves, in place, like the loop does.
            for v in prob.h.iter_mut() {
                *v *= 1.0 + 1e-3;
            }
            let (allocs, info) = count_allocations(|| solver.solve(&prob, start));
            assert_eq!(allocs, 0, "{name} {kkt:?} {start:?} allocated");
            assert_eq!(info.status, Status::Solved, "{name} {kkt:?} {start:?}");
        }
        // Failure paths allocate nothing either.
        let mut bad = prob.clone();
        bad.h[0] = f64::NAN;
        let (allocs, info) = count_allocations(|| solver.solve(&bad, Start::Warm));
        assert_eq!((allocs, info.status), (0, Status::InvalidInput));
        let mut tight = prob.clone();
        tight.h.fill(-1e3);
        let mut capped = settings;
        capped.max_iter = 3;
        solver.update_settings(capped).unwrap();
        let (allocs, info) = count_allocations(|| solver.solve(&tight, Start::Cold));
        assert_eq!(allocs, 0);
        assert_ne!(info.status, Status::Solved);
    }
}

#[test]
fn lipmwalk_16x32_allocates_nothing() {
    no_alloc::<16, 32, 0>("LIPMWALK0");
}

#[test]
fn whlipbal_50x100_allocates_nothing() {
    no_alloc::<50, 100, 0>("WHLIPBAL0");
}

#[test]
fn equality_constrained_hs53_allocates_nothing() {
    no_alloc::<5, 10, 3>("HS53");
}
