//! `tools identify` on sim-plant stages, lockstep (deterministic, short):
//! the identified model's frequency response against the true one over the
//! excited band, the excitation and travel inside the limits and the window
//! (from the recording), and the written files loadable by `tools launch`,
//! whose run with the proposed gains on the true stage holds.

use std::path::{Path, PathBuf};

use motion_tests::{TestDomain, WorkDir, launch, tools};
use nalgebra::{Complex, DMatrix};
use shared_msgs::plant::PlantDescription;

fn response(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, f: f64) -> DMatrix<Complex<f64>> {
    let n = a.nrows();
    let s = Complex::new(0.0, 2.0 * std::f64::consts::PI * f);
    let m: DMatrix<Complex<f64>> = DMatrix::identity(n, n) * s - a.map(|x| Complex::new(x, 0.0));
    let x = m
        .lu()
        .solve(&b.map(|x| Complex::new(x, 0.0)))
        .expect("s I - A is regular off its poles");
    c.map(|x| Complex::new(x, 0.0)) * x
}

/// Largest error of the identified response over the band, per output
/// relative to the largest true entry of that output's row (a weak coupling
/// term is judged against the main channel it rides on).
fn worst_error(truth: &PlantDescription, id: &PlantDescription, band: [f64; 2]) -> f64 {
    let mut worst = 0.0f64;
    for k in 0..=30 {
        let f = band[0] * (band[1] / band[0]).powf(k as f64 / 30.0);
        let g = response(&truth.model.a, &truth.model.b, &truth.model.c, f);
        let h = response(&id.model.a, &id.model.b, &id.model.c, f);
        for o in 0..g.nrows() {
            let scale = (0..g.ncols()).map(|i| g[(o, i)].norm()).fold(0.0, f64::max);
            for i in 0..g.ncols() {
                worst = worst.max((h[(o, i)] - g[(o, i)]).norm() / scale);
            }
        }
    }
    worst
}

struct Identified {
    report: serde_json::Value,
    model: PlantDescription,
    out: PathBuf,
    _work: WorkDir,
}

fn identify(tag: &str, plant: &Path, extra: &[&str]) -> Identified {
    let d = TestDomain::new(tag);
    let work = WorkDir::new(&format!("identify-{tag}"));
    let out = work.join(format!("{tag}.toml"));
    let json = work.join("report.json");
    let plots = work.join("plots");
    let mut args = vec![
        "identify",
        "--plant",
        plant.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--domain",
        d.name(),
        "--json",
        json.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = tools(&args);
    assert!(
        o.status.success(),
        "tools identify {tag}: {:?}\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(plots.join("bode.png").is_file() && plots.join("bode.svg").is_file());
    let model = PlantDescription::from_file(&out).expect("the written plant file loads");
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("# Written by `tools identify`"), "{text}");
    Identified {
        report,
        model,
        out,
        _work: work,
    }
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The recording's peaks against the limits, the amplitude and the window.
fn check_bounds(r: &serde_json::Value) {
    let (exc, amp) = (f64s(&r["excitation_peak"]), f64s(&r["amplitude"]));
    let (cmd, lim) = (f64s(&r["command_peak"]), f64s(&r["limits"]));
    let (travel, window) = (f64s(&r["travel_peak"]), f64s(&r["window"]));
    for i in 0..exc.len() {
        assert!(
            exc[i] <= amp[i] * (1.0 + 1e-12) && exc[i] > 0.5 * amp[i],
            "{r}"
        );
        assert!(
            cmd[i] <= lim[i],
            "command {} beyond limit {}",
            cmd[i],
            lim[i]
        );
    }
    for i in 0..travel.len() {
        assert!(
            travel[i] < window[i],
            "travel {} window {}",
            travel[i],
            window[i]
        );
    }
    assert_eq!(r["missing_ticks"], 0, "lockstep misses no tick");
}

#[test]
fn maps_open_loop_matches_the_true_stage_and_its_proposed_gains_hold_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let truth_path = root.join("config/maps.toml");
    let truth = PlantDescription::from_file(&truth_path).unwrap();
    // 10 % of the 0.2 V limits: at the default 1 % the 100 Hz end of the
    // band moves the stage by less than its 0.3 nm count.
    let id = identify("idmaps", &truth_path, &["--amplitude", "0.02"]);
    check_bounds(&id.report);
    let band = [
        id.report["band_hz"][0].as_f64().unwrap(),
        id.report["band_hz"][1].as_f64().unwrap(),
    ];
    let e = worst_error(&truth, &id.model, band);
    // The 5 Hz yaw mode reaches the outputs at ~1 % of the translations:
    // a 4th-order model without it is within 5 %.
    assert!(e < 0.05, "maps: worst error {e} over {band:?} Hz");
    let fits = f64s(&id.report["validation_fit_percent"]);
    assert!(fits.iter().all(|f| *f > 95.0), "{fits:?}");
    // The proposal: margins met, and the gains hold the true stage.
    proposal_holds(&id, &truth_path, "idmapsrun");
    // And the identified file runs as the plant with the controller found
    // beside it.
    let d = TestDomain::new("idmapsown");
    let o = id.out.to_str().unwrap();
    let r = launch(&d, "lockstep", 1.0, &["--plant", o]);
    assert_eq!(r.code, Some(0), "{}\n{}", r.stdout, r.stderr);
}

#[test]
fn pilm_closed_loop_recovers_the_unstable_stage() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let truth_path = root.join("config/pilm.toml");
    let truth = PlantDescription::from_file(&truth_path).unwrap();
    let id = identify("idpilm", &truth_path, &["--closed-loop"]);
    check_bounds(&id.report);
    let band = [
        id.report["band_hz"][0].as_f64().unwrap(),
        id.report["band_hz"][1].as_f64().unwrap(),
    ];
    let e = worst_error(&truth, &id.model, band);
    assert!(e < 0.02, "pilm: worst error {e} over {band:?} Hz");
    // The unstable pole (the negative spring) is in the model.
    let unstable = id.report["model"]["poles"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["re"].as_f64().unwrap() > 0.0)
        .count();
    assert_eq!(unstable, 1, "{}", id.report["model"]);
    proposal_holds(&id, &truth_path, "idpilmrun");
    // The chapter 2 experiment runs on the written files as they are (the
    // estimators on the identified model, the proposed PID beside it).
    let o = tools(&[
        "experiment",
        "subcount",
        "--plant",
        id.out.to_str().unwrap(),
        "--quick",
        "--quiet",
    ]);
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Spectral radius of the discrete closed loop of the true plant (zero-order
/// hold, the command applied at its tick) under the PID of the controller
/// file `ctrl` (the controller's own exact state space of it): computed here,
/// independently of the tool's own check.
fn true_closed_loop_radius(truth: &PlantDescription, ctrl: &Path) -> f64 {
    let c = controller::config::ControllerConfig::from_file(ctrl).unwrap();
    let dt = 1.0 / c.loop_.rate_hz;
    let pid =
        controller::feedback::Pid::new(&c.feedback.axis, dt).with_decoupling(c.feedback.decoupling);
    let (ac, bc, cc, dc) = pid.state_space();
    let d = truth.model.zoh(dt);
    let (n, q) = (d.ad.nrows(), ac.nrows());
    let mut m = DMatrix::zeros(n + q, n + q);
    // e = -C x (reference 0), u = Cc xc + Dc e.
    m.view_mut((0, 0), (n, n))
        .copy_from(&(&d.ad - &d.bd * &dc * &d.c));
    m.view_mut((0, n), (n, q)).copy_from(&(&d.bd * &cc));
    m.view_mut((n, 0), (q, n)).copy_from(&(-(&bc * &d.c)));
    m.view_mut((n, n), (q, q)).copy_from(&ac);
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The proposal meets its margins on the identified model, the closed-loop
/// eigenvalues of the true plant under it are inside the unit circle, and
/// the written controller holds the true stage (sim-plant emulating
/// `truth`).
fn proposal_holds(id: &Identified, truth: &Path, tag: &str) {
    let radius = true_closed_loop_radius(
        &PlantDescription::from_file(truth).unwrap(),
        &id.out.with_extension("controller.toml"),
    );
    assert!(
        radius < 1.0,
        "the true closed loop: spectral radius {radius}"
    );
    let p = &id.report["proposal"];
    assert!(
        p["closed_loop_spectral_radius"].as_f64().unwrap() < 1.0,
        "{p}"
    );
    for a in p["axes"].as_array().unwrap() {
        assert!(a["phase_margin_deg"].as_f64().unwrap() >= 44.0, "{a}");
        assert!(a["gain_margin_db"].as_f64().is_none_or(|g| g >= 6.0), "{a}");
    }
    let ctrl = id.out.with_extension("controller.toml");
    let d = TestDomain::new(tag);
    let t = truth.to_str().unwrap();
    let c = ctrl.to_str().unwrap();
    let r = launch(&d, "lockstep", 3.0, &["--plant", t, "--controller", c]);
    assert_eq!(r.code, Some(0), "{}\n{}", r.stdout, r.stderr);
    assert_eq!(r.report["controller"]["faults"], 0, "{}", r.report);
}

/// A stage nobody wrote a model for: 1 or 2 axes, each a mass on a spring
/// (3 to 15 Hz, damping ratio 0.05 to 0.5, 0.5 to 5 m/s^2 per V), coupled
/// by springs (up to 10 %) and motors (up to 5 %), an encoder of 0.1 to
/// 1 um, frames at 5 to 10 kHz, 0.2 counts of noise; seeded.
fn generated_stage(seed: u64, dir: &Path) -> PathBuf {
    let mut z = seed;
    let mut unit = move || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((x ^ (x >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = 1 + (unit() * 2.0) as usize;
    let lerp = |u: f64, a: f64, b: f64| a * (b / a).powf(u);
    let w: Vec<f64> = (0..n)
        .map(|_| 2.0 * std::f64::consts::PI * lerp(unit(), 3.0, 15.0))
        .collect();
    let zeta: Vec<f64> = (0..n).map(|_| lerp(unit(), 0.05, 0.5)).collect();
    let gain: Vec<f64> = (0..n).map(|_| lerp(unit(), 0.5, 5.0)).collect();
    let res = lerp(unit(), 1e-7, 1e-6);
    let mut a = vec![vec![0.0; 2 * n]; 2 * n];
    let mut b = vec![vec![0.0; n]; 2 * n];
    for i in 0..n {
        a[i][n + i] = 1.0;
        a[n + i][i] = -w[i] * w[i];
        a[n + i][n + i] = -2.0 * zeta[i] * w[i];
        for j in 0..n {
            if j != i {
                a[n + i][j] = 0.1 * unit() * w[i] * w[j];
                b[n + i][j] = 0.05 * unit() * gain[i];
            }
        }
        b[n + i][i] = gain[i];
    }
    let c: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..2 * n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    let rows = |m: &Vec<Vec<f64>>| {
        let r: Vec<String> = m
            .iter()
            .map(|r| {
                let v: Vec<String> = r.iter().map(|x| format!("{x:?}")).collect();
                format!("[{}]", v.join(", "))
            })
            .collect();
        format!("[{}]", r.join(", "))
    };
    let mut t = format!(
        "name = \"gen{seed}\"\n[model]\na = {}\nb = {}\nc = {}\n",
        rows(&a),
        rows(&b),
        rows(&c)
    );
    for i in 0..n {
        t += &format!("[[input]]\nname = \"u{i}\"\nlimit = 5.0\n");
    }
    for i in 0..n {
        t += &format!("[[output]]\nname = \"y{i}\"\nresolution = {res:?}\n");
    }
    t += &format!(
        "[sim]\nframe-rate-hz = {:?}\nposition-noise = {:?}\nseed = {seed}\n",
        lerp(unit(), 5000.0, 10000.0).round(),
        0.2 * res
    );
    let p = dir.join(format!("gen{seed}.toml"));
    std::fs::write(&p, t).unwrap();
    p
}

#[test]
fn generated_stages_are_identified_within_5_percent_and_their_gains_hold_them() {
    let work = WorkDir::new("identify-idgen");
    for seed in [11u64, 12] {
        let truth_path = generated_stage(seed, work.path());
        let truth = PlantDescription::from_file(&truth_path).unwrap();
        // A user's first try: 10 % of the limits, a 1 cm window.
        let tag = format!("idgen{seed}");
        let id = identify(
            &tag,
            &truth_path,
            &["--amplitude", "0.5", "--window", "0.01"],
        );
        check_bounds(&id.report);
        let band = [
            id.report["band_hz"][0].as_f64().unwrap(),
            id.report["band_hz"][1].as_f64().unwrap(),
        ];
        let e = worst_error(&truth, &id.model, band);
        assert!(e < 0.05, "gen{seed}: worst error {e} over {band:?} Hz");
        proposal_holds(&id, &truth_path, &format!("idgenrun{seed}"));
    }
}

#[test]
fn bad_flags_are_named_and_a_stage_that_leaves_its_window_aborts() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let pilm = root.join("config/pilm.toml");
    let work = WorkDir::new("identify-idbad");
    let out = work.join("x.toml");
    let p = pilm.to_str().unwrap();
    let o = out.to_str().unwrap();
    for (flags, says) in [
        (vec!["--band", "5:1"], "LO:HI"),
        (vec!["--amplitude", "9"], "amplitude[0]"),
        (vec!["--order", "0"], "1 <= LO"),
        (vec!["--excite", "sine"], "prbs, chirp, multisine"),
    ] {
        let mut args = vec!["identify", "--plant", p, "--out", o, "--mode", "lockstep"];
        args.extend(flags.iter());
        let r = tools(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{flags:?}: {err}");
        assert!(err.contains(says), "{flags:?}: {err}");
    }
    // PILM open loop: its negative spring runs away, the window stops it.
    let d = TestDomain::new("idrun");
    let r = tools(&[
        "identify",
        "--plant",
        p,
        "--out",
        o,
        "--mode",
        "lockstep",
        "--domain",
        d.name(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("following_error") && err.contains("--closed-loop"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written after an aborted run");
}
