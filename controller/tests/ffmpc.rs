//! FF-MPC of chapter 3 on the `fts` preset: prediction, convergence, the
//! on-line solver against Clarabel, and allocation-free governor ticks.
//! (The closed-loop runs on the sim-plant are in `tools/tests/ffmpc.rs`.)

use std::path::Path;

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::config::ControllerConfig;
use controller::config::GovernorKind;
use controller::factory::{self, BuildContext};
use controller::governor::Setpoint;
use controller::mpc::backend::{ActiveSet, COMPILED, Fixed, Method, StartConfig};
use controller::mpc::fts::profile::PistonProfile;
use controller::mpc::fts::{FfMpc, FtsConfig, QpData, UnconstrainedBackend};
use controller::qp::{Kkt, Start};
use controller::reference::{ClarabelBackend, tolerance_settings};
use nalgebra::{DVector, Dyn};
use shared_msgs::plant::PlantDescription;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn files() -> (ControllerConfig, PlantDescription) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    (
        ControllerConfig::from_file(&root.join("controller-fts.toml")).unwrap(),
        PlantDescription::from_file(&root.join("fts.toml")).unwrap(),
    )
}

fn preset() -> FtsConfig {
    let (c, p) = files();
    factory::fts_config(&c, &p).unwrap()
}

#[test]
fn lifted_whole_system_prediction_matches_direct_simulation() {
    let cfg = preset();
    let mut mpc = FfMpc::new(&cfg, &[0, 1], 2);
    let n = mpc.horizon();
    let profile = PistonProfile::short().sample(cfg.dt);
    // Move the nominal model somewhere non-trivial first.
    let mut z = DVector::from_fn(mpc.qp.q.len(), |i, _| 0.3 * ((i as f64) * 0.7).sin());
    let mut ff = [0.0; 2];
    for k in 0..150 {
        mpc.prepare(&profile[k..k + n + 1]);
        mpc.advance(&z, &mut ff);
    }
    let k0 = 150;
    mpc.prepare(&profile[k0..k0 + n + 1]);
    z = DVector::from_fn(z.len(), |i, _| 0.5 * ((i as f64) * 1.3).cos());
    let mut pred = vec![0.0; n + 1];
    let ws = mpc.whole_system().clone();
    for s in 0..2 {
        mpc.predicted_positions(s, &z, &mut pred);
        let mut x = mpc.state().clone();
        for k in 0..=n {
            let mut w = DVector::zeros(5);
            if k < n {
                w[0] = z[k];
                w[1] = z[n + k];
            }
            w[2] = profile[k0 + k];
            let y = &ws.c * &x + &ws.d * &w;
            let scale = 1e-12 + 1e-9 * y[s].abs();
            assert!(
                (y[s] - pred[k]).abs() < scale,
                "stage {s} step {k}: {} vs {}",
                y[s],
                pred[k]
            );
            x = &ws.a * &x + &ws.b * &w;
        }
    }
}

/// The daemon's QP sequence on the short profile, solved by the daemon's
/// solver (our plan applied; the QPs do not depend on the plant), every
/// 8th solved again from a cold start by
/// both solvers to tolerance 1e-11: the plans agree to 1e-6 relative to
/// their size (`|dz| <= 1e-6 (1 + |z|)`, volts) and the objectives to 1e-9.
/// (At 1e-12 our solver's reduced system loses the last digits on one of
/// these QPs and it stops with a numerical error.)
/// The dual active set on the FF-MPC's QP sequence (factors once, warm
/// from the last tick's working set): every sample solved, the same
/// optimum as a tight interior point (objective to 1e-6 relative), and the
/// warm starts need at most a third of the working-set changes of cold
/// solves of the same QPs.
#[test]
fn the_active_set_method_solves_the_sequence_as_the_interior_point() {
    let cfg = preset();
    let profile = PistonProfile::short().sample(cfg.dt);
    let mut mpc = FfMpc::new(&cfg, &[0, 1], cfg.ffmpc.look_ahead);
    let mut method = cfg.ffmpc.solver;
    method.method = Method::ActiveSet;
    let mut warm = mpc
        .qp
        .backend(&method, false, Some(mpc.horizon_layout()))
        .unwrap();
    assert_eq!(warm.name(), "active-set");
    method.start = StartConfig::Cold;
    let mut cold = mpc.qp.backend(&method, false, None).unwrap();
    let mut tight = cfg.ffmpc.solver;
    tight.method = Method::Ipm;
    tight.tolerance = 1e-11;
    tight.refine_steps = 3;
    tight.start = StartConfig::Cold;
    let mut ipm = mpc.qp.backend(&tight, false, None).unwrap();
    assert_eq!(ipm.name(), "qp");
    let nz = mpc.qp.q.len();
    let (mut z, mut zc, mut zi) = (DVector::zeros(nz), DVector::zeros(nz), DVector::zeros(nz));
    let mut ff = [0.0; 2];
    let objective = |qp: &QpData, z: &DVector<f64>| 0.5 * z.dot(&(&qp.Q * z)) + qp.q.dot(z);
    let (mut warm_changes, mut cold_changes, mut active) = (0u64, 0u64, 0usize);
    for k in 0..profile.len() - 21 {
        mpc.prepare(&profile[k..k + 21]);
        let w = mpc.qp.solve_on(warm.as_mut(), &mut z);
        let c = mpc.qp.solve_on(cold.as_mut(), &mut zc);
        assert!(w.solved && c.solved, "sample {k}: warm {w:?}, cold {c:?}");
        warm_changes += u64::from(w.iterations);
        cold_changes += u64::from(c.iterations);
        active += usize::from(w.active > 0);
        if k % 8 == 0 {
            let i = mpc.qp.solve_on(ipm.as_mut(), &mut zi);
            assert!(i.solved, "sample {k}: interior point {i:?}");
            let (fa, fi) = (objective(&mpc.qp, &z), objective(&mpc.qp, &zi));
            assert!(
                (fa - fi).abs() <= 1e-6 * (1.0 + fi.abs()),
                "sample {k}: active set {fa} vs interior point {fi}"
            );
        }
        mpc.advance(&z, &mut ff);
    }
    assert!(
        active > 10,
        "constraints were active on {active} samples only"
    );
    // Warm starts need at most a third of the cold solves' changes
    // (measured: 315 against 3858 on this sequence).
    assert!(
        3 * warm_changes <= cold_changes,
        "warm {warm_changes} vs cold {cold_changes} working-set changes"
    );
    eprintln!("working-set changes: warm {warm_changes}, cold {cold_changes}");
}

#[test]
fn our_solver_agrees_with_clarabel() {
    let cfg = preset();
    let profile = PistonProfile::short().sample(cfg.dt);
    let mut mpc = FfMpc::new(&cfg, &[0, 1], cfg.ffmpc.look_ahead);
    // The interior point as the daemon runs it with `method = "ipm"`:
    // fixed sizes for the preset, shifted warm starts (the preset's
    // `auto` runs the active set, checked against Clarabel above).
    let (n, m) = (mpc.qp.q.len(), mpc.qp.h.len());
    assert!(COMPILED.iter().any(|c| (c.n, c.m) == (n, m)));
    let mut ipm = cfg.ffmpc.solver;
    ipm.method = Method::Ipm;
    let mut online = mpc
        .qp
        .backend(&ipm, false, Some(mpc.horizon_layout()))
        .unwrap();
    let mut tight = cfg.ffmpc.solver;
    tight.tolerance = 1e-11;
    // The preset's relative gap (1e-8) would stop the reference early.
    tight.relative_gap = None;
    tight.refine_steps = 3;
    tight.start = StartConfig::Cold;
    // The tight reference on run-time sizes, independent of the compiled
    // `Const` path the on-line solver runs on.
    let settings = tight.settings(Kkt::Reduced, false);
    let mut ours = Fixed::<Dyn, Dyn>::new(n, m, settings, Start::Cold, None).unwrap();
    mpc.qp.load(&mut ours);
    let mut clarabel = ClarabelBackend::new(n, m, tolerance_settings(1e-11));
    mpc.qp.load(&mut clarabel);
    clarabel.prebuild();
    let nz = mpc.qp.q.len();
    let (mut z, mut za, mut zb) = (DVector::zeros(nz), DVector::zeros(nz), DVector::zeros(nz));
    let mut ff = [0.0; 2];
    let objective = |qp: &QpData, z: &DVector<f64>| 0.5 * z.dot(&(&qp.Q * z)) + qp.q.dot(z);
    let (mut compared, mut worst, mut worst_abs, mut active) = (0, 0.0_f64, 0.0_f64, 0);
    for k in 0..profile.len() - 21 {
        mpc.prepare(&profile[k..k + 21]);
        let s = mpc.qp.solve_on(online.as_mut(), &mut z);
        assert!(s.solved, "on-line solve {k}: {s:?}");
        if k % 8 == 0 {
            let a = mpc.qp.solve_on(&mut ours, &mut za);
            let b = mpc.qp.solve_on(&mut clarabel, &mut zb);
            assert!(
                a.solved && b.solved,
                "sample {k}: ours {a:?}, clarabel {b:?}"
            );
            let d = (&za - &zb).amax();
            worst_abs = worst_abs.max(d);
            worst = worst.max(d / (1.0 + zb.amax()));
            let (fa, fb) = (objective(&mpc.qp, &za), objective(&mpc.qp, &zb));
            assert!(
                (fa - fb).abs() <= 1e-9 * (1.0 + fb.abs()),
                "sample {k}: objective {fa} vs {fb}"
            );
            compared += 1;
            active += usize::from(a.active > 7);
        }
        mpc.advance(&z, &mut ff);
    }
    assert!(
        compared >= 40 && active > 0,
        "{compared} QPs, {active} with active limits"
    );
    eprintln!("{compared} QPs: largest |dz| {worst_abs:.2e} V, relative {worst:.2e}");
    assert!(worst < 1e-6, "largest |dz| / (1 + |z|) = {worst:e}");
}

/// Section 3.2 on the piezo loop alone (its plant has the two unstable
/// zeros): the unconstrained FF-MPC inverts the plant and its feedforward
/// diverges for `n_d < 2`, and stays bounded for `n_d >= 2`. (The nominal
/// model is what the feedforward comes from; the plant only follows.)
#[test]
fn look_ahead_below_the_unstable_zero_count_diverges() {
    let (mut c, plant) = files();
    c.governor.fts.stage.remove(0);
    // The pure eq. 3.6 optimum: regularised only enough to be unique.
    c.governor.fts.ffmpc.input_weight = 1e-9;
    let cfg = factory::fts_config(&c, &plant).unwrap();
    let profile: Vec<f64> = PistonProfile::short()
        .sample(cfg.dt)
        .iter()
        .map(|r| 0.05 * r)
        .collect();
    let late_peak = |nd: usize| {
        let mut mpc = FfMpc::new(&cfg, &[0], nd);
        let mut solver = UnconstrainedBackend::new(&mpc.qp, mpc.horizon());
        mpc.qp.load(&mut solver);
        let mut z = DVector::zeros(mpc.qp.q.len());
        let mut ff = [0.0];
        let mut peak = 0.0_f64;
        for k in 0..250 {
            mpc.prepare(&profile[k..k + 21]);
            mpc.qp.solve_on(&mut solver, &mut z);
            mpc.advance(&z, &mut ff);
            if k >= 200 {
                peak = peak.max(ff[0].abs());
            }
        }
        peak
    };
    let u1 = late_peak(1);
    let u2 = late_peak(2);
    assert!(u1 > 1e6 || !u1.is_finite(), "n_d = 1 diverges: {u1}");
    assert!(u2 < 10.0, "n_d = 2 converges: {u2}");
}

/// The `ffmpc` governor as the factory builds it for the daemon (on-line
/// solver, warm-started): ticks allocate nothing.
#[test]
fn ffmpc_governor_ticks_allocate_nothing() {
    let (c, plant) = files();
    let ctx = BuildContext {
        config: &c,
        plant: &plant,
        period_s: 1e-4,
        lockstep: true,
    };
    let mut gov = factory::build_governor(&ctx).unwrap();
    assert_eq!(gov.name(), "ffmpc");
    let mut est = Default::default();
    gov.reset(0, &est);
    let mut sp = Setpoint::default();
    for k in 0..10 {
        gov.step(k, k * 100_000, &est, &mut sp);
    }
    let (n, _) = count_allocations(|| {
        for k in 10..300 {
            // The estimate follows the reference, as in the loop.
            est.position[0] = sp.position[0];
            gov.step(k, k * 100_000, &est, &mut sp);
        }
    });
    assert_eq!(n, 0);
    let profile = PistonProfile::piston().sample(1e-4);
    assert!((sp.path_param - 299e-4).abs() < 1e-12);
    // The motor loop's reference is the profile plus its repetitive
    // compensator's correction.
    assert!((sp.position[0] - profile[299]).abs() < 2e-6);
    assert_eq!(sp.qp.status, 1, "{:?}", sp.qp);
    assert!(sp.feedforward[0] != 0.0 && sp.feedforward[1].is_finite());
    assert!(!sp.done && !sp.fallback);
    // A real-time tick skipped after an overrun (tick 300 never ran): the
    // profile moves on by one sample per step, in step with the repetitive
    // compensators and the FF-MPC's model, not by the tick count.
    est.position[0] = sp.position[0];
    gov.step(301, 301 * 100_000, &est, &mut sp);
    assert!((sp.path_param - 300e-4).abs() < 1e-12, "{}", sp.path_param);
}

#[test]
fn preset_builds_both_governor_kinds_and_refuses_bad_settings() {
    let (mut c, plant) = files();
    for kind in [GovernorKind::FtsFeedback, GovernorKind::Ffmpc] {
        c.governor.kind = kind;
        let ctx = BuildContext {
            config: &c,
            plant: &plant,
            period_s: 1e-4,
            lockstep: true,
        };
        assert_eq!(factory::build_governor(&ctx).unwrap().name(), kind.name());
    }
    c.governor.fts.ffmpc.horizon = 1;
    let e = c.validate().unwrap_err().to_string();
    assert!(
        e.contains("governor.fts.ffmpc.horizon") && e.contains("2 to 200"),
        "{e}"
    );
}

/// The piston profile's hard stretch (samples 2400-3300 of the daemon's
/// profile, where 20-31 rows are active and two rows nearly dependent on
/// the working set swapped in and out on round-off until the 200-change cap
/// sent sample 2495 to the interior point, 1 ms in a 100 us tick): every
/// QP solved by the active set itself, warm and cold, on run-time sizes.
#[test]
fn the_active_set_solves_the_piston_profile_without_its_fallback() {
    let cfg = preset();
    let profile = cfg.profile().unwrap();
    let mut mpc = FfMpc::new(&cfg, &[0, 1], cfg.ffmpc.look_ahead);
    let (n, m) = (mpc.qp.q.len(), mpc.qp.h.len());
    let mut solver = cfg.ffmpc.solver;
    solver.method = Method::ActiveSet;
    let build = |start| {
        let mut b = ActiveSet::<Dyn, Dyn>::new(
            n,
            m,
            solver.active_set_settings(false, true),
            solver.settings(Kkt::Reduced, false),
            start,
            None,
        )
        .unwrap();
        mpc.qp.load(&mut b);
        b
    };
    let (mut warm, mut cold) = (build(Start::Warm), build(Start::Cold));
    let mut z = DVector::zeros(n);
    let mut zc = DVector::zeros(n);
    let mut ff = [0.0; 2];
    let (mut most, mut hard) = (0, 0);
    for k in 0..3300.min(profile.len() - 21) {
        mpc.prepare(&profile[k..k + 21]);
        let w = mpc.qp.solve_on(&mut warm, &mut z);
        if k >= 2400 {
            let c = mpc.qp.solve_on(&mut cold, &mut zc);
            assert!(c.solved && w.solved, "sample {k}: warm {w:?}, cold {c:?}");
            most = most.max(w.active);
            hard += usize::from(c.iterations > 20);
        }
        mpc.advance(&z, &mut ff);
    }
    assert_eq!((warm.fallbacks(), cold.fallbacks()), (0, 0));
    assert!(
        most >= 20 && hard > 0,
        "not the hard stretch: {most} active at most, {hard} hard QPs"
    );
}
