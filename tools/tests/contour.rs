//! The short form of `tools experiment contour` (CI): the MAPS preset's
//! contour MPC on the real sim-plant code, through the daemon's own tick,
//! on a smaller diamond so the cycle takes about a second.

use std::path::PathBuf;

use controller::alloc_count::CountingAllocator;
use indicatif::ProgressBar;
use tools::experiment::contour::{self, Args, Setup, SolverChoice, sim};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn setup() -> Setup {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let args = Args {
        contour: None,
        config: root.join("config/controller-maps.toml"),
        plant: root.join("config/maps.toml"),
        json: None,
        plots: None,
        seed: 1,
        quick: true,
        solver: SolverChoice::Qp,
        only: Vec::new(),
    };
    let mut s = Setup::load(&args).unwrap();
    // A 0.15 um diamond (0.8 um around); no solver deadline: the CI
    // machine is shared with builds, and the fallback has its own test.
    s.config.governor.contour_mpc.size = 1.5e-7;
    s.config.governor.contour_mpc.solver.deadline_us = 0;
    s.spline = s.config.governor.contour_mpc.spline().unwrap();
    s
}

#[test]
fn nominal_run_keeps_every_bound_beats_the_constant_feed_and_does_not_allocate() {
    let s = setup();
    let nominal = contour::nominal_plant(&s.model, 1);
    let bar = ProgressBar::hidden();
    let mpc = s.config.governor.contour_mpc.clone();
    let (mut trace, shift, allocations) =
        contour::run_mpc(&s, &mpc, &nominal, SolverChoice::Qp, &bar).unwrap();
    sim::evaluate(
        &mut trace,
        &sim::Evaluation {
            spline: &s.spline,
            shift,
            contour_bound: mpc.contour_bound,
        },
    );
    let drive = s.model.inputs[0].limit;
    let sum = contour::summarise(&trace, &mpc, drive);
    let cycle = sum
        .cycle_time_s
        .expect("the contour MPC finishes the diamond");
    assert_eq!(sum.violations.contour, 0, "{sum:?}");
    assert_eq!(sum.violations.velocity, 0, "{sum:?}");
    assert_eq!(sum.violations.drive, 0, "{sum:?}");
    assert!(sum.max_contour_error <= mpc.contour_bound);
    assert_eq!(sum.qp.failures, 0, "no fallback in a nominal run");
    assert_eq!(allocations, 0, "the loop allocated with the MPC running");

    let (feed, _, base) = contour::baseline(&s, &nominal, true, 6, &bar);
    let base_cycle = base.cycle_time_s.expect("the baseline finishes");
    assert_eq!(
        base.violations.contour + base.violations.velocity + base.violations.drive,
        0
    );
    assert!(feed > 0.0);
    // Clearly shorter: the MPC runs the sides at sqrt(2) times the axis
    // limit and slows only where the corners turn through an axis.
    assert!(
        cycle < 0.9 * base_cycle,
        "contour MPC {cycle} s vs constant feed {base_cycle} s"
    );
}

#[test]
fn projection_and_exact_contour_error_agree_on_the_run() {
    // The governor's own (linearised, eq. 4.8) contour error of the
    // measured position against the exact distance of the true one: the
    // same to within the sensor (0.3 nm counts) and the linearisation.
    let s = setup();
    let nominal = contour::nominal_plant(&s.model, 1);
    let mpc = s.config.governor.contour_mpc.clone();
    let (mut trace, shift, _) =
        contour::run_mpc(&s, &mpc, &nominal, SolverChoice::Qp, &ProgressBar::hidden()).unwrap();
    sim::evaluate(
        &mut trace,
        &sim::Evaluation {
            spline: &s.spline,
            shift,
            contour_bound: mpc.contour_bound,
        },
    );
    let worst = trace
        .ticks
        .iter()
        .skip(1)
        .map(|r| (r.governor_contour_error - r.contour_error).abs())
        .fold(0.0f64, f64::max);
    assert!(
        worst < 1e-9,
        "linearised vs exact contour error differ by {worst:e}"
    );
}
