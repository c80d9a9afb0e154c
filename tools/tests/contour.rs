//! The short form of `tools experiment contour` (CI): the MAPS preset's
//! contour MPC on the real sim-plant code, through the daemon's own tick,
//! on a smaller diamond so the cycle takes about a second.

use std::path::PathBuf;
use std::sync::OnceLock;

use controller::alloc_count::CountingAllocator;
use indicatif::ProgressBar;
use shared_msgs::plant::PlantDescription;
use tools::experiment::common::{ConfigArgs, OutputArgs};
use tools::experiment::contour::{self, Args, Setup, SolverChoice, sim};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn setup() -> Setup {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let args = Args {
        contour: None,
        inputs: ConfigArgs {
            controller: Some(root.join("config/controller-maps.toml")),
            plant: Some(root.join("config/maps.toml")),
        },
        output: OutputArgs {
            quick: true,
            ..Default::default()
        },
        seed: 1,
        solver: SolverChoice::Qp,
        only: Vec::new(),
        telemetry: None,
    };
    let mut s = Setup::load(&args).unwrap();
    // A 0.15 um diamond (0.8 um around); no solver deadline: the CI
    // machine is shared with builds, and the fallback has its own test.
    s.config.governor.contour_mpc.size = 1.5e-7;
    s.config.governor.contour_mpc.solver.deadline_us = 0;
    s.spline = s.config.governor.contour_mpc.spline().unwrap();
    s
}

/// The nominal diamond run on the short preset, evaluated against the exact
/// contour, with the loop's allocation count. Run once and shared by the
/// tests that inspect it.
struct NominalRun {
    s: Setup,
    nominal: PlantDescription,
    trace: sim::Trace,
    allocations: u64,
}

fn nominal_run() -> &'static NominalRun {
    static RUN: OnceLock<NominalRun> = OnceLock::new();
    RUN.get_or_init(|| {
        let s = setup();
        let nominal = contour::nominal_plant(&s.model, 1);
        let mpc = &s.config.governor.contour_mpc;
        let (mut trace, shift, allocations) =
            contour::run_mpc(&s, mpc, &nominal, SolverChoice::Qp, &ProgressBar::hidden()).unwrap();
        sim::evaluate(
            &mut trace,
            &sim::Evaluation {
                spline: &s.spline,
                shift,
                contour_bound: mpc.contour_bound,
            },
        );
        NominalRun {
            s,
            nominal,
            trace,
            allocations,
        }
    })
}

#[test]
fn nominal_run_keeps_every_bound_beats_the_constant_feed_and_does_not_allocate() {
    let NominalRun {
        s,
        nominal,
        trace,
        allocations,
    } = nominal_run();
    let allocations = *allocations;
    let bar = ProgressBar::hidden();
    let mpc = &s.config.governor.contour_mpc;
    let drive = s.model.inputs[0].limit;
    let sum = contour::summarise(trace, mpc, drive);
    let cycle = sum
        .cycle_time_s
        .expect("the contour MPC finishes the diamond");
    assert_eq!(sum.violations.contour, 0, "{sum:?}");
    assert_eq!(sum.violations.velocity, 0, "{sum:?}");
    assert_eq!(sum.violations.drive, 0, "{sum:?}");
    assert!(sum.max_contour_error <= mpc.contour_bound);
    assert_eq!(sum.qp.failures, 0, "no fallback in a nominal run");
    assert_eq!(allocations, 0, "the loop allocated with the MPC running");

    let (feed, _, base) = contour::baseline(s, nominal, true, 6, &bar);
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
    let worst = nominal_run()
        .trace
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

#[test]
fn a_recorded_launch_is_summarised_and_a_foreign_csv_refused() {
    use shared_msgs::status_bits::{DONE, QP_FALLBACK};
    let dir = std::env::temp_dir().join(format!("contour-telemetry-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.csv");
    // 1 ms ticks: two MPC ticks (one a fallback, one over 20 % of the
    // period), then done at tick 3.
    let mut text = String::from(
        "seq,tick,t_ns,compute_ns,status,qp_status,qp_iterations,qp_solve_ns,contour_error\n",
    );
    let rows = [
        (0u64, 50_000u64, 0u32, 1u32, 7u32, 40_000u64, 1e-9),
        (1, 250_000, QP_FALLBACK, 2, 30, 240_000, -3e-9),
        (2, 10_000, 0, 0, 0, 0, 0.0),
        (3, 10_000, DONE, 0, 0, 0, 0.0),
    ];
    for (k, c, st, qs, it, ns, e) in rows {
        text += &format!(
            "{k},{k},{},{c},{st},{qs},{it},{ns},{e}\n",
            5_000_000 + k * 1_000_000
        );
    }
    std::fs::write(&path, text).unwrap();
    let r = contour::telemetry::summarise(&path, 1_000_000).unwrap();
    assert_eq!((r.ticks, r.mpc_ticks, r.fallbacks), (4, 2, 1));
    assert!((r.cycle_time_s.unwrap() - 3e-3).abs() < 1e-12);
    assert_eq!((r.over_target, r.over_period), (1, 0));
    assert_eq!(r.iterations_max, 30.0);
    assert!((r.max_contour_error_estimate - 3e-9).abs() < 1e-18);

    std::fs::write(&path, "x,y\n1,2\n").unwrap();
    let e = contour::telemetry::summarise(&path, 1_000_000)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("t_ns") && e.contains("tools launch --record"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
