//! Scratch: minimum solve time of the preset's contour QP.
use controller::config::ControllerConfig;
use controller::factory::{self, BuildContext};
use controller::mpc::contour_governor::{ContourBackend, FixedQp, ContourMpc};
use controller::qp::{ConstProblem, ConstSolver, Kkt, Start, Settings};
use shared_msgs::plant::PlantDescription;
use std::time::Instant;

fn main() {
    let c = ControllerConfig::from_file(std::path::Path::new("config/controller-maps.toml")).unwrap();
    let p = PlantDescription::from_file(std::path::Path::new("config/maps.toml")).unwrap();
    let ctx = BuildContext { config: &c, plant: &p, period_s: 1e-3, lockstep: true };
    let (ac, bc, cc, dc) = factory::build_feedback(&ctx).unwrap().state_space();
    let mpc = &c.governor.contour_mpc;
    let mut planner = mpc.planner(&p, (&ac, &bc, &cc, &dc), 1e-3).unwrap();
    let (n, m) = planner.qp().dims();
    let mut b = FixedQp::<nalgebra::Dyn, nalgebra::Dyn>::new(n, m, mpc.solver.settings(Kkt::Reduced), Start::Warm).unwrap();
    b.init(&planner);
    let _ = &mut planner;
    b.begin(&mut planner, &[0.0, 0.0]);
    let prob: ConstProblem<13, 78, 0> = ConstProblem::try_from_problem(b.problem()).unwrap();
    for refine in [0u32, 1, 3] {
    let settings = Settings { deadline_ns: None, refine_steps: refine, ..mpc.solver.settings(Kkt::Reduced) };
    let mut s: Box<ConstSolver<13, 78, 0>> = Box::new(ConstSolver::new(n, m, 0, settings).unwrap());
    let mut best = u128::MAX; let mut its = 0; let mut st = controller::qp::Status::Solved;
    for _ in 0..5000 {
        let t = Instant::now();
        let info = s.solve(&prob, Start::Cold);
        best = best.min(t.elapsed().as_nanos());
        its = info.iterations; st = info.status;
    }
    println!("refine {refine}: cold: min {:.1} us, {} iterations {:?}, {:.2} us/iteration", best as f64 / 1e3, its, st, best as f64 / 1e3 / its as f64);
    }
    let _ = ContourMpc::new(planner, b, 1e-3);
}
