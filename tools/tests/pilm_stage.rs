//! The emulated PILM stage (config/pilm-coarse-stage.toml) is the physics of
//! config/pilm.toml with the parameter errors its header documents, and the
//! table 2.2 PID of config/controller-pilm-subcount.toml (decoupled, built
//! as the daemon builds it) stabilises both the model and the stage.

use std::path::PathBuf;

use controller::config::ControllerConfig;
use controller::factory::{BuildContext, build_feedback};
use nalgebra::DMatrix;
use shared_msgs::plant::PlantDescription;

fn config(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(name)
}

/// Physical parameters of the PILM stator (config/pilm.toml's notation).
struct Pilm {
    m: f64,
    j: f64,
    a1: f64,
    a2: f64,
    k1: f64,
    k2: f64,
    c: f64,
    kn: f64,
    k_theta: f64,
    c_theta: f64,
}

impl Pilm {
    fn a(&self) -> DMatrix<f64> {
        let (m, j, a1) = (self.m, self.j, self.a1);
        DMatrix::from_row_slice(
            4,
            4,
            &[
                0.0,
                0.0,
                1.0,
                0.0,
                0.0,
                0.0,
                0.0,
                1.0,
                self.kn / m,
                self.kn * a1 / m,
                -self.c / m,
                0.0,
                a1 * self.kn / j,
                a1 * a1 * self.kn / j - self.k_theta / j,
                0.0,
                -self.c_theta / j,
            ],
        )
    }

    fn b(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(
            4,
            2,
            &[
                0.0,
                0.0,
                0.0,
                0.0,
                self.k1 / self.m,
                self.k2 / self.m,
                self.a1 * self.k1 / self.j,
                -self.a2 * self.k2 / self.j,
            ],
        )
    }
}

fn nominal() -> Pilm {
    let w = 2.0 * std::f64::consts::PI * 60.0;
    Pilm {
        m: 2.0,
        j: 0.04,
        a1: 0.145,
        a2: 0.155,
        k1: 40.0,
        k2: 36.0,
        c: 5.0,
        kn: 900.0,
        k_theta: 0.04 * w * w,
        c_theta: 2.0 * 0.3 * w * 0.04,
    }
}

fn close(a: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
    (a - b).iter().all(|d| d.abs() <= 1e-9 * (1.0 + a.amax()))
}

#[test]
fn the_stage_is_the_documented_physics_with_the_documented_errors() {
    let model = PlantDescription::from_file(&config("pilm-coarse.toml")).unwrap();
    let stage = PlantDescription::from_file(&config("pilm-coarse-stage.toml")).unwrap();
    let p = nominal();
    assert!(close(&model.model.a, &p.a()) && close(&model.model.b, &p.b()));
    let s = Pilm {
        m: 2.08,
        j: 0.042,
        k1: 38.8,
        k2: 36.7,
        c: 6.0,
        kn: 1080.0,
        k_theta: 0.97 * p.k_theta,
        ..nominal()
    };
    assert!(close(&stage.model.a, &s.a()), "{}", stage.model.a);
    assert!(close(&stage.model.b, &s.b()), "{}", stage.model.b);
    assert_eq!(stage.model.c, model.model.c);
    assert_eq!(stage.inputs, model.inputs);
    assert_eq!(stage.outputs, model.outputs);
    // The documented poles: +21.4 (model +20.0) and yaw at 57.7 Hz.
    let ev = stage.model.a.complex_eigenvalues();
    assert!(
        ev.iter()
            .any(|z| (z.re - 21.435).abs() < 0.01 && z.im == 0.0),
        "{ev:?}"
    );
    assert!(
        ev.iter()
            .any(|z| (z.norm() / (2.0 * std::f64::consts::PI) - 57.6).abs() < 0.2 && z.im > 0.0),
        "{ev:?}"
    );
    // The disturbance the header describes; the model has none.
    assert_eq!(stage.sim.input_disturbance, 0.005);
    assert_eq!(stage.sim.input_disturbance_correlation_s, 0.02);
    assert_eq!(model.sim.input_disturbance, 0.0);
}

/// Largest |z| of the discrete closed loop of `desc` with the PID of `cfg`,
/// reference 0.
fn closed_loop_radius(desc: &PlantDescription, cfg: &ControllerConfig) -> f64 {
    let pid = build_feedback(&BuildContext {
        config: cfg,
        plant: desc,
        period_s: 1e-3,
        lockstep: true,
    })
    .unwrap();
    let (ac, bc, cc, dc) = pid.state_space();
    let zoh = desc.model.zoh(1e-3);
    let c = &desc.model.c;
    let (n, q) = (zoh.ad.nrows(), ac.nrows());
    // e = -C x; u = Cc xc + Dc e.
    let mut a = DMatrix::zeros(n + q, n + q);
    a.view_mut((0, 0), (n, n))
        .copy_from(&(&zoh.ad - &zoh.bd * &dc * c));
    a.view_mut((0, n), (n, q)).copy_from(&(&zoh.bd * &cc));
    a.view_mut((n, 0), (q, n)).copy_from(&(-(&bc * c)));
    a.view_mut((n, n), (q, q)).copy_from(&ac);
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

#[test]
fn the_decoupled_table_2_2_pid_stabilises_model_and_stage() {
    let mut cfg = ControllerConfig::from_file(&config("controller-pilm-subcount.toml")).unwrap();
    for name in ["pilm-coarse.toml", "pilm-coarse-stage.toml"] {
        let desc = PlantDescription::from_file(&config(name)).unwrap();
        let r = closed_loop_radius(&desc, &cfg);
        assert!(r < 0.99, "{name}: closed-loop |z| {r}");
    }
    // The same gains without the decoupling mean something else: the
    // rotational gains then act on encoder 2 alone, and the loop is not
    // the stable one above.
    let desc = PlantDescription::from_file(&config("pilm-coarse.toml")).unwrap();
    cfg.feedback.decoupling = controller::feedback::Decoupling::None;
    let r = closed_loop_radius(&desc, &cfg);
    assert!(r >= 0.99, "without decoupling: closed-loop |z| {r}");
}
