//! The contour MPC governor as the daemon builds it from the MAPS preset:
//! fixed sizes, no allocation per tick, the fallback to the last plan, and
//! configuration errors that name the key.
//!
//! The loop here is the discrete model under the daemon's own PID (the
//! controller crate cannot use the sim-plant); the end-to-end runs on the
//! real sim-plant are in `tools/tests/contour.rs`.

use std::path::Path;

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::config::ControllerConfig;
use controller::config::GovernorKind;
use controller::estimator::Estimate;
use controller::factory::{self, BuildContext};
use controller::governor::{Governor, Setpoint};
use controller::mpc::backend::{COMPILED, QpBackend, QpView, SolveReport, fixed};
use controller::mpc::contour::{ContourMpc, build};
use controller::qp::{Kkt, Start};
use nalgebra::DVector;
use shared_msgs::plant::PlantDescription;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn root(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

/// The preset, without the solver's deadline: a test machine shared with
/// builds would otherwise miss it now and then, and the fallback is tested
/// on its own below.
fn preset() -> (ControllerConfig, PlantDescription) {
    let mut c = ControllerConfig::from_file(&root("config/controller-maps.toml")).unwrap();
    c.governor.contour_mpc.solver.deadline_us = 0;
    let p = PlantDescription::from_file(&root("config/maps.toml")).unwrap();
    (c, p)
}

/// The factory's context for `cfg` on `plant` at the preset's 1 kHz, as the
/// realtime daemon builds it.
fn context<'a>(cfg: &'a ControllerConfig, plant: &'a PlantDescription) -> BuildContext<'a> {
    BuildContext {
        config: cfg,
        plant,
        period_s: 1e-3,
        lockstep: false,
    }
}

/// The discrete plant under the PID, driven by a governor: the loop's
/// arithmetic without transport or sensor.
struct Loop {
    ad: nalgebra::DMatrix<f64>,
    bd: nalgebra::DMatrix<f64>,
    c: nalgebra::DMatrix<f64>,
    x: DVector<f64>,
    xn: DVector<f64>,
    y: DVector<f64>,
    pid: controller::feedback::Pid,
    est: Estimate,
    sp: Setpoint,
    u: [f64; 2],
    uv: DVector<f64>,
}

impl Loop {
    fn new(cfg: &ControllerConfig, plant: &PlantDescription) -> Self {
        let ctx = context(cfg, plant);
        let d = plant.model.zoh(1e-3);
        Self {
            x: DVector::zeros(d.ad.nrows()),
            xn: DVector::zeros(d.ad.nrows()),
            y: DVector::zeros(2),
            ad: d.ad,
            bd: d.bd,
            c: d.c,
            pid: factory::build_feedback(&ctx).unwrap(),
            est: Estimate::default(),
            sp: Setpoint::default(),
            u: [0.0; 2],
            uv: DVector::zeros(2),
        }
    }

    fn tick(&mut self, k: u64, g: &mut dyn Governor) {
        self.y.gemv(1.0, &self.c, &self.x, 0.0);
        self.est.position[..2].copy_from_slice(self.y.as_slice());
        g.step(k, k * 1_000_000, &self.est, &mut self.sp);
        let e = [
            self.sp.position[0] - self.est.position[0],
            self.sp.position[1] - self.est.position[1],
        ];
        self.pid.step(&e, &mut self.u);
        self.uv.copy_from_slice(&self.u);
        self.xn.gemv(1.0, &self.ad, &self.x, 0.0);
        self.xn.gemv(1.0, &self.bd, &self.uv, 1.0);
        std::mem::swap(&mut self.x, &mut self.xn);
    }
}

fn feedback(cfg: &ControllerConfig, plant: &PlantDescription) -> controller::feedback::Pid {
    let ctx = context(cfg, plant);
    factory::build_feedback(&ctx).unwrap()
}

#[test]
fn the_preset_builds_the_contour_mpc_with_fixed_sizes() {
    let (cfg, plant) = preset();
    let ctx = context(&cfg, &plant);
    assert_eq!(cfg.governor.kind, GovernorKind::ContourMpc);
    assert_eq!(factory::build_governor(&ctx).unwrap().name(), "contour-mpc");
    let (ac, bc, cc, dc) = feedback(&cfg, &plant).state_space();
    let g = build(
        &cfg.governor.contour_mpc,
        &plant,
        (&ac, &bc, &cc, &dc),
        1e-3,
        true,
    )
    .unwrap();
    let (n, m) = g.planner().qp().dims();
    assert!(
        COMPILED.iter().any(|c| (c.n, c.m) == (n, m)),
        "the preset's QP ({n} x {m}) runs on compiled sizes"
    );
    assert_eq!(g.planner().qp().samples_and_nodes(), (51, 5));
    assert_eq!(g.backend().name(), "qp");
}

#[test]
fn zero_allocations_per_tick_with_the_mpc_running() {
    let (cfg, plant) = preset();
    let ctx = context(&cfg, &plant);
    let mut g = factory::build_governor(&ctx).unwrap();
    let mut lp = Loop::new(&cfg, &plant);
    g.reset(0, &lp.est);
    for k in 0..20 {
        lp.tick(k, g.as_mut());
    }
    let mut solved = 0;
    for k in 20..1500 {
        let (n, ()) = count_allocations(|| lp.tick(k, g.as_mut()));
        assert_eq!(n, 0, "tick {k} allocated");
        solved += (lp.sp.qp.status == 1) as u32;
        assert!(!lp.sp.fallback, "tick {k} fell back: {:?}", lp.sp.qp);
    }
    // The MPC really ran (and moved the stage along the contour).
    assert!(solved > 1400, "{solved} solved ticks");
    assert!(lp.sp.path_param > 1.0, "tau {}", lp.sp.path_param);
}

/// The fixed-size solver, failing on chosen ticks.
#[derive(Debug)]
struct Failing {
    inner: Box<dyn QpBackend>,
    tick: u64,
    fail: std::ops::Range<u64>,
}

impl QpBackend for Failing {
    fn name(&self) -> &'static str {
        "failing"
    }
    fn dims(&self) -> (usize, usize) {
        self.inner.dims()
    }
    fn data(&mut self) -> QpView<'_> {
        self.inner.data()
    }
    fn solve(&mut self) -> SolveReport {
        let r = self.inner.solve();
        let t = self.tick;
        self.tick += 1;
        if self.fail.contains(&t) {
            // A numerical error: nothing usable.
            SolveReport {
                status: 6,
                solved: false,
                violation: f64::INFINITY,
                ..r
            }
        } else {
            r
        }
    }
    fn solution(&self) -> &[f64] {
        self.inner.solution()
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
}

#[test]
fn a_failed_solve_follows_the_last_plan_shifted_and_says_so() {
    let (cfg, plant) = preset();
    let (ac, bc, cc, dc) = feedback(&cfg, &plant).state_space();
    let mpc = &cfg.governor.contour_mpc;
    let planner = mpc.planner(&plant, (&ac, &bc, &cc, &dc), 1e-3).unwrap();
    let (n, m) = planner.qp().dims();
    let inner = fixed(
        n,
        m,
        mpc.solver.settings(Kkt::Reduced, false),
        Start::Warm,
        None,
    )
    .unwrap();
    let backend = Failing {
        inner,
        tick: 0,
        fail: 300..310,
    };
    let mut g = ContourMpc::new(planner, Box::new(backend), mpc.solver.accept_tolerance);
    let mut lp = Loop::new(&cfg, &plant);
    g.reset(0, &lp.est);
    for k in 0..300 {
        lp.tick(k, &mut g);
        assert!(!lp.sp.fallback);
    }
    // The plan of tick 299, sample by sample from then.
    let plan: Vec<_> = g.planner().plan().0.to_vec();
    for k in 300..310 {
        lp.tick(k, &mut g);
        assert!(lp.sp.fallback, "tick {k} should fall back");
        assert_eq!(lp.sp.qp.status, 6);
        let want = plan[(k - 299) as usize];
        assert_eq!(
            [lp.sp.position[0], lp.sp.position[1]],
            [want.x, want.y],
            "tick {k}"
        );
    }
    let before = lp.sp.path_param;
    for k in 310..400 {
        lp.tick(k, &mut g);
        assert!(!lp.sp.fallback, "tick {k}: recovered");
    }
    assert!(lp.sp.path_param > before, "progress after the recovery");
    assert_eq!(g.planner().fallbacks(), 10);
}

#[test]
fn configuration_errors_name_the_key_and_the_allowed_range() {
    let (cfg, plant) = preset();
    let check = |edit: &dyn Fn(&mut ControllerConfig), key: &str| {
        let mut c = cfg.clone();
        edit(&mut c);
        let ctx = context(&c, &plant);
        let e = factory::build_governor(&ctx)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains(key), "{e} should name {key}");
    };
    check(
        &|c| c.governor.contour_mpc.horizon_s = -1.0,
        "governor.contour-mpc.horizon-s",
    );
    check(
        &|c| c.governor.contour_mpc.contour_bound = 0.0,
        "governor.contour-mpc.contour-bound",
    );
    check(
        &|c| c.governor.contour_mpc.downsample = 0,
        "governor.contour-mpc.downsample",
    );
    check(
        &|c| c.governor.contour_mpc.drive_bound = vec![0.1],
        "governor.contour-mpc.drive-bound",
    );
    check(
        &|c| c.governor.contour_mpc.margin.velocity = 1.5,
        "governor.contour-mpc.margin.velocity",
    );
    check(
        &|c| c.governor.contour_mpc.contour = "square".into(),
        "governor.contour-mpc.contour",
    );
    check(
        &|c| c.governor.contour_mpc.contour_file = "/nonexistent/knots.csv".into(),
        "/nonexistent/knots.csv",
    );
    // And unknown keys are refused by the loader.
    let text = std::fs::read_to_string(root("config/controller-maps.toml")).unwrap();
    let bad = text.replace("size = 5.0e-7", "size = 5.0e-7\nbogus = 1");
    let e = ControllerConfig::from_toml_str(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bogus"), "{e}");
}
