//! The shipped plant presets: every `config/*.toml` plant description loads
//! and builds, and the PID documented in each preset stabilises it at 1 kHz
//! (closed-loop discrete eigenvalues, and a lockstep run on the quantised
//! counts).

use std::path::PathBuf;

use nalgebra::DMatrix;
use shared_msgs::EncoderFrame;
use shared_msgs::plant::PlantDescription;
use sim_plant::Plant;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn load(name: &str) -> PlantDescription {
    PlantDescription::from_file(&config_dir().join(format!("{name}.toml"))).unwrap()
}

/// A discrete PID per control axis as the presets document it:
/// `e = Mout (r - y)`, `s_k = s_(k-1) + e_k`,
/// `v = P e + I s + D (e_k - e_(k-1))`, `u = clamp(Min v)`.
struct Pid {
    p: Vec<f64>,
    i: Vec<f64>,
    d: Vec<f64>,
    m_out: DMatrix<f64>,
    m_in: DMatrix<f64>,
}

/// The gains and decoupling written in config/pilm.toml (table 2.2 in V/m).
fn pilm_pid() -> Pid {
    Pid {
        p: vec![5.0e3, 1.0e3],
        i: vec![1.0e2, 1.0e2],
        d: vec![1.0e4, 1.0e2],
        m_out: DMatrix::from_row_slice(2, 2, &[0.5, 0.5, 0.5, -0.5]),
        m_in: DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, -1.0]),
    }
}

/// The per-axis gains written in config/maps.toml.
fn maps_pid() -> Pid {
    Pid {
        p: vec![1.2e6; 2],
        i: vec![2.4e4; 2],
        d: vec![1.0e7; 2],
        m_out: DMatrix::identity(2, 2),
        m_in: DMatrix::identity(2, 2),
    }
}

/// Closed loop of the ZOH plant (period `t`) with the PID, state
/// `[x_k, s_(k-1), e_(k-1)]`, reference 0, no saturation.
fn closed_loop(desc: &PlantDescription, pid: &Pid, t: f64) -> DMatrix<f64> {
    let zoh = desc.model.zoh(t);
    let (n, _, _) = desc.dims();
    let q = pid.p.len();
    let diag = |v: &[f64]| DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(v));
    let (p, i, d) = (diag(&pid.p), diag(&pid.i), diag(&pid.d));
    // e_k = E x_k, E = -Mout C; v_k = (P + I + D) e_k + I s_(k-1) - D e_(k-1).
    let e = -(&pid.m_out * &desc.model.c);
    let kx = &pid.m_in * (&p + &i + &d) * &e;
    let ks = &pid.m_in * &i;
    let ke = -(&pid.m_in * &d);
    let mut a = DMatrix::zeros(n + 2 * q, n + 2 * q);
    a.view_mut((0, 0), (n, n))
        .copy_from(&(&zoh.ad + &zoh.bd * &kx));
    a.view_mut((0, n), (n, q)).copy_from(&(&zoh.bd * &ks));
    a.view_mut((0, n + q), (n, q)).copy_from(&(&zoh.bd * &ke));
    // s_k = s_(k-1) + e_k, e_(k) becomes the next e_(k-1).
    a.view_mut((n, 0), (q, n)).copy_from(&e);
    a.view_mut((n, n), (q, q)).fill_with_identity();
    a.view_mut((n + q, 0), (q, n)).copy_from(&e);
    a
}

/// (largest |z|, smallest damping ratio of the complex pairs).
fn spectrum(a: &DMatrix<f64>, t: f64) -> (f64, f64) {
    let ev = a.complex_eigenvalues();
    let rmax = ev.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let zeta_min = ev
        .iter()
        .filter(|z| z.im.abs() > 1e-9 && z.norm() > 1e-9)
        .map(|z| {
            let s = z.ln() / t;
            -s.re / s.norm()
        })
        .fold(1.0, f64::min);
    (rmax, zeta_min)
}

#[test]
fn every_plant_preset_in_config_loads_and_builds() {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(config_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let table: toml::Table = text
            .parse()
            .unwrap_or_else(|e| panic!("{} is not TOML: {e}", path.display()));
        // Controller and other configurations share the directory; a plant
        // description is the one with a [model] table.
        if !table.contains_key("model") {
            continue;
        }
        let desc = PlantDescription::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let plant = Plant::new(&desc).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(plant.dims(), desc.dims());
        found.push(desc.name.clone());
    }
    for name in ["maps", "pilm", "pilm-coarse"] {
        assert!(
            found.iter().any(|f| f == name),
            "{name} missing from {found:?}"
        );
    }
}

#[test]
fn pilm_coarse_is_pilm_with_5_um_counts() {
    let (fine, coarse) = (load("pilm"), load("pilm-coarse"));
    assert_eq!(fine.model, coarse.model);
    assert_eq!(fine.inputs, coarse.inputs);
    for (f, c) in fine.outputs.iter().zip(&coarse.outputs) {
        assert_eq!(f.name, c.name);
        assert_eq!(f.resolution, 5.0e-9);
        assert_eq!(c.resolution, 5.0e-6);
    }
    let mut sim = coarse.sim.clone();
    sim.seed = fine.sim.seed;
    assert_eq!(sim, fine.sim);
}

#[test]
fn pilm_is_open_loop_unstable_and_the_table_2_2_pid_stabilises_it() {
    let desc = load("pilm");
    let ol = desc.model.a.complex_eigenvalues();
    let unstable: Vec<_> = ol.iter().filter(|z| z.re > 0.0).collect();
    assert_eq!(unstable.len(), 1, "{ol:?}");
    assert!((unstable[0].re - 20.0).abs() < 0.5 && unstable[0].im == 0.0);
    let (rmax, zeta) = spectrum(&closed_loop(&desc, &pilm_pid(), 1e-3), 1e-3);
    println!("pilm, table 2.2 PID with decoupling: max |z| = {rmax:.4}, min zeta = {zeta:.3}");
    assert!(rmax < 0.99 && zeta > 0.15, "max |z| {rmax}, zeta {zeta}");
    // Without the decoupling, the translational gains on each encoder.
    let per_axis = Pid {
        p: vec![5.0e3; 2],
        i: vec![1.0e2; 2],
        d: vec![1.0e4; 2],
        m_out: DMatrix::identity(2, 2),
        m_in: DMatrix::identity(2, 2),
    };
    let (rmax, zeta) = spectrum(&closed_loop(&desc, &per_axis, 1e-3), 1e-3);
    println!("pilm, translational PID per encoder: max |z| = {rmax:.4}, min zeta = {zeta:.3}");
    assert!(rmax < 0.995 && zeta > 0.15);
    // The gains act per tick, so they belong to the 1 kHz period: the same
    // numbers run at 500 Hz destabilise the stage.
    let (rmax, _) = spectrum(&closed_loop(&desc, &pilm_pid(), 2e-3), 2e-3);
    assert!(rmax > 1.0, "the gains are tied to 1 kHz: |z| = {rmax}");
}

#[test]
fn maps_pid_stabilises_the_stage() {
    let desc = load("maps");
    assert!(
        desc.model
            .a
            .complex_eigenvalues()
            .iter()
            .all(|z| z.re < 0.0)
    );
    let (rmax, zeta) = spectrum(&closed_loop(&desc, &maps_pid(), 1e-3), 1e-3);
    println!("maps PID: max |z| = {rmax:.4}, min zeta = {zeta:.3}");
    assert!(rmax < 0.99 && zeta > 0.4, "max |z| {rmax}, zeta {zeta}");
    // DC gain 100 um/V per axis and 0.2 V limits, as documented.
    let g0 = -(&desc.model.c * desc.model.a.clone().lu().solve(&desc.model.b).unwrap());
    assert!((g0[(0, 0)] / 1.0e-4 - 1.0).abs() < 0.01, "{g0}");
    assert!(g0[(1, 0)].abs() > 1e-3 * g0[(0, 0)], "x drive shows in y");
    assert!(desc.inputs.iter().all(|i| i.limit == 0.2));
}

/// Lockstep closed loop on the quantised counts (count times resolution) at
/// 1 kHz from an initial offset; returns the final measured error per axis
/// in counts and the largest |u| seen after the first 100 ms.
fn regulate(desc: &PlantDescription, pid: &Pid, x0: &[f64], seconds: f64) -> (Vec<f64>, f64) {
    let mut plant = Plant::new(desc).unwrap();
    plant.set_state(x0);
    let (_, m, p) = desc.dims();
    let q = pid.p.len();
    let res: Vec<f64> = desc.outputs.iter().map(|o| o.resolution).collect();
    let mut s = vec![0.0; q];
    let mut e_prev = vec![0.0; q];
    let mut frame = EncoderFrame::default();
    plant.advance_to(0, &mut frame); // counts follow the set state
    let ticks = (seconds * 1e3) as u64;
    let mut u_max: f64 = 0.0;
    for k in 0..ticks {
        let counts = plant.counts();
        let err: Vec<f64> = (0..p).map(|j| -(counts[j] as f64) * res[j]).collect();
        let e = &pid.m_out * nalgebra::DVector::from_vec(err);
        let mut v = nalgebra::DVector::zeros(q);
        for j in 0..q {
            s[j] += e[j];
            v[j] = pid.p[j] * e[j] + pid.i[j] * s[j] + pid.d[j] * (e[j] - e_prev[j]);
            e_prev[j] = e[j];
        }
        let u = &pid.m_in * v;
        plant.set_input(u.as_slice());
        if k >= 100 {
            u_max = plant.input().iter().fold(u_max, |a, v| a.max(v.abs()));
        }
        for a in &mut frame.axes {
            a.clear_edges();
        }
        plant.advance_to((k + 1) * 1_000_000, &mut frame);
        assert_eq!(
            frame.validate(m.max(p)).err(),
            Some(shared_msgs::MsgError::Version)
        );
    }
    let c = plant.counts();
    ((0..p).map(|j| c[j] as f64).collect(), u_max)
}

#[test]
fn presets_regulate_on_their_own_quantised_counts() {
    // PILM: 20 um offset on both motors plus 2 urad yaw, 5 nm counts.
    let pilm = load("pilm");
    let (c, u) = regulate(&pilm, &pilm_pid(), &[20e-6, 2e-6, 0.0, 0.0], 2.0);
    println!("pilm after 2 s: counts {c:?}, max |u| after 0.1 s {u:.2e} V");
    assert!(c.iter().all(|c| c.abs() <= 3.0), "{c:?}");
    // PILM coarse: the same loop on 5 um counts holds within a few counts.
    let coarse = load("pilm-coarse");
    let (c, _) = regulate(&coarse, &pilm_pid(), &[20e-6, 2e-6, 0.0, 0.0], 2.0);
    println!("pilm-coarse after 2 s: counts {c:?}");
    assert!(c.iter().all(|c| c.abs() <= 2.0), "{c:?}");
    // MAPS: 100 nm offset in x and y, 0.31 nm counts.
    let maps = load("maps");
    let (c, u) = regulate(
        &maps,
        &maps_pid(),
        &[100e-9, -100e-9, 0.0, 0.0, 0.0, 0.0],
        1.0,
    );
    println!("maps after 1 s: counts {c:?}, max |u| after 0.1 s {u:.4} V");
    assert!(c.iter().all(|c| c.abs() <= 10.0), "{c:?}");
}
