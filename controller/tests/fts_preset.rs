//! The `fts` preset (chapter 3, section 3.1) as the daemon builds it from
//! `config/controller-fts.toml` and `config/fts.toml`: the piezo's unstable
//! zeros, the limits, the loops' margins, the whole system of eq. 3.2
//! against the cascade, and named errors for bad settings.

use std::path::Path;

use controller::config::ControllerConfig;
use controller::factory;
use controller::feedback::{Pid, PidGains};
use controller::mpc::fts::{FtsConfig, ProfileSource, Quantity, siso_zeros};
use nalgebra::{DMatrix, DVector};
use shared_msgs::plant::PlantDescription;

fn root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn preset() -> FtsConfig {
    let c = ControllerConfig::from_file(&root().join("controller-fts.toml")).unwrap();
    let p = PlantDescription::from_file(&root().join("fts.toml")).unwrap();
    factory::fts_config(&c, &p).unwrap()
}

#[test]
fn fts_preset_has_two_unstable_piezo_zeros() {
    let cfg = preset();
    let plant = cfg.discrete_plant();
    let z = siso_zeros(&plant, 1, 1).unwrap();
    let unstable: Vec<_> = z.iter().filter(|z| z.norm() > 1.0).collect();
    assert_eq!(unstable.len(), 2, "piezo zeros {z:?}");
    // Both on the negative real axis (sampling zeros of relative degree 5).
    for u in unstable {
        assert!(u.re < -1.0 && u.im.abs() < 1e-6, "{u}");
    }
    assert_eq!(
        z.len(),
        4,
        "relative degree 5 in a 5-state channel: 4 zeros"
    );
    // The linear motor is minimum phase: its one sampling zero is inside.
    let zm = siso_zeros(&plant, 0, 0).unwrap();
    assert_eq!(zm.len(), 1);
    assert!(zm[0].norm() < 1.0 && zm[0].re < -0.9, "{zm:?}");
}

#[test]
fn preset_limits_follow_section_3_1() {
    let cfg = preset();
    let get = |s, q| {
        cfg.limits(s)
            .into_iter()
            .find(|l| l.quantity == q)
            .unwrap()
            .value
    };
    assert_eq!(get(0, Quantity::Acceleration), 100.0);
    assert_eq!(get(0, Quantity::Velocity), 0.25);
    assert_eq!(get(0, Quantity::Drive), 10.0);
    assert_eq!(get(1, Quantity::Stroke), 10e-6);
    assert_eq!(get(1, Quantity::Drive), 5.0);
    assert!((get(1, Quantity::DriveRate) - 0.1 / (100.0 * 30e-9)).abs() < 1e-6);
    assert_eq!(cfg.ffmpc.horizon, 20);
    assert_eq!(cfg.ffmpc.look_ahead, 2);
    assert_eq!(cfg.dt, 1e-4);
}

/// Gain crossover and phase margin of the loop `law * plant(axis)`.
fn margins(cfg: &FtsConfig, s: usize) -> (f64, f64) {
    use nalgebra::Complex;
    let plant = cfg.discrete_plant();
    let st = &cfg.loop_stages(&[s])[0];
    let n = plant.ad.nrows();
    let p = |f: f64| {
        let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * cfg.dt);
        let m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
            (if i == j { z } else { Complex::new(0.0, 0.0) }) - Complex::new(plant.ad[(i, j)], 0.0)
        });
        let b =
            DVector::<Complex<f64>>::from_fn(n, |i, _| Complex::new(plant.bd[(i, st.axis)], 0.0));
        let x = m.lu().solve(&b).unwrap();
        (0..n).fold(Complex::new(0.0, 0.0), |a, i| {
            a + Complex::new(plant.c[(st.axis, i)], 0.0) * x[i]
        })
    };
    let l = |f: f64| st.law.response(f, cfg.dt) * p(f);
    let (mut lo, mut hi) = (1.0_f64, 4000.0_f64);
    for _ in 0..60 {
        let mid = (lo * hi).sqrt();
        if l(mid).norm() > 1.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    let pm = 180.0 + l(lo).arg().to_degrees();
    (lo, pm)
}

#[test]
fn preset_loops_are_stable_with_the_stated_margins() {
    let cfg = preset();
    let ws = cfg.whole_system(&[0, 1]);
    let rho =
        ws.a.complex_eigenvalues()
            .iter()
            .fold(0.0_f64, |a, e| a.max(e.norm()));
    assert!(rho < 1.0, "closed-loop spectral radius {rho}");
    let (fc, pm) = margins(&cfg, 0);
    assert!(
        (120.0..180.0).contains(&fc) && pm > 60.0,
        "motor: {fc} Hz, {pm} deg"
    );
    let (fc, pm) = margins(&cfg, 1);
    assert!(
        (200.0..300.0).contains(&fc) && pm > 55.0,
        "piezo: {fc} Hz, {pm} deg"
    );
}

#[test]
fn whole_system_matches_the_cascade_run_on_the_plant() {
    // The cascade as the daemon runs it: PID per axis, the piezo loop's
    // reference the motor loop's error (module docs of `loops`).
    let cfg = preset();
    let plant = cfg.discrete_plant();
    let ws = cfg.whole_system(&[0, 1]);
    // The model is the law without its anti-windup clamp.
    let linear: Vec<PidGains> = cfg
        .gains
        .iter()
        .map(|g| PidGains {
            integrator_limit: f64::INFINITY,
            ..*g
        })
        .collect();
    let mut pid = Pid::new(&linear, cfg.dt);
    let mut xp = DVector::zeros(plant.ad.nrows());
    let mut xw = DVector::zeros(ws.n());
    let mut u = [0.0; 2];
    for k in 0..300 {
        let r = 20e-6 * (k as f64 * 0.02).sin();
        let ff = [0.3 * (k as f64 * 0.1).cos(), 0.2 * (k as f64 * 0.05).sin()];
        let y = &plant.c * &xp;
        let e = [r - y[0], r - y[0] - y[1]];
        pid.step(&e, &mut u);
        u[0] += ff[0];
        u[1] += ff[1];
        let w = DVector::from_column_slice(&[ff[0], ff[1], r, 0.0, 0.0]);
        let yw = &ws.c * &xw + &ws.d * &w;
        for i in 0..2 {
            assert!(
                (yw[i] - y[i]).abs() < 1e-15 + 1e-9 * y[i].abs(),
                "k {k} y{i}"
            );
            assert!(
                (yw[2 + i] - u[i]).abs() < 1e-12 + 1e-9 * u[i].abs(),
                "k {k} u{i}"
            );
        }
        xp = &plant.ad * &xp + &plant.bd * DVector::from_column_slice(&u);
        xw = &ws.a * &xw + &ws.b * &w;
    }
}

#[test]
fn bad_settings_are_named() {
    let plant = PlantDescription::from_file(&root().join("fts.toml")).unwrap();
    let text = std::fs::read_to_string(root().join("controller-fts.toml")).unwrap();
    // Refused at load where no plant is needed, else when built for it.
    let err = |from: &str, to: &str| {
        assert!(text.contains(from), "preset has {from:?}");
        match ControllerConfig::from_toml_str(&text.replacen(from, to, 1)) {
            Err(e) => e.to_string(),
            Ok(c) => factory::fts_config(&c, &plant).unwrap_err().to_string(),
        }
    };
    assert!(
        ControllerConfig::from_toml_str(&text.replacen("look-ahead = 2", "look-ahead = 40", 1))
            .is_err()
    );
    let e = err("look-ahead = 2", "look-ahead = 40");
    assert!(
        e.contains("governor.fts.ffmpc.look-ahead") && e.contains("40"),
        "{e}"
    );
    let e = err("axis = 1", "axis = 7");
    assert!(
        e.contains("governor.fts.stage[1].axis") && e.contains('7'),
        "{e}"
    );
    let e = err("stroke-limit = 10.0e-6", "stroke-limit = -1.0");
    assert!(e.contains("stroke-limit") && e.contains("> 0"), "{e}");
    let e = err(
        "slack-penalty = 1000.0",
        "slack-penalty = 1000.0\ntolerance = 1.0e-9",
    );
    assert!(
        e.contains("governor.fts.ffmpc.tolerance") && e.contains("[governor.fts.ffmpc.solver]"),
        "{e}"
    );
    let mut c = ControllerConfig::from_toml_str(&text).unwrap();
    c.governor.fts.profile = ProfileSource::File("/nonexistent/profile.txt".into());
    let ctx = factory::BuildContext {
        config: &c,
        plant: &plant,
        period_s: 1e-4,
        lockstep: true,
    };
    let e = factory::build_governor(&ctx).err().unwrap().to_string();
    assert!(
        e.contains("governor.fts.profile") && e.contains("piston"),
        "{e}"
    );
}
