//! FF-MPC of chapter 3 on the `fts` preset: prediction, limits, convergence,
//! allocation-free ticks.

use std::path::Path;

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::mpc::ffmpc::{ClarabelBackend, FfMpc, QpBackend, UnconstrainedBackend};
use controller::mpc::fts::FtsConfig;
use controller::mpc::fts_sim::{FeedforwardRun, check_limits, run};
use controller::mpc::profile::PistonProfile;
use nalgebra::DVector;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn preset() -> FtsConfig {
    FtsConfig::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/fts-controller.toml"),
    )
    .unwrap()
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

#[test]
fn short_profile_ffmpc_meets_every_limit_and_beats_feedback_only() {
    let cfg = preset();
    let profile = PistonProfile::short().sample(cfg.dt);
    let fb = run(&cfg, &[0, 1], &profile, None);
    let mut mpc = FfMpc::new(&cfg, &[0, 1], cfg.ffmpc.look_ahead);
    let mut clarabel = ClarabelBackend::new(&mpc.qp);
    let tr = run(
        &cfg,
        &[0, 1],
        &profile,
        Some(FeedforwardRun {
            mpc: &mut mpc,
            primary: &mut clarabel,
            reference: None,
        }),
    );
    let bad: Vec<_> = tr
        .solves
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.ok)
        .map(|(k, s)| (k, s.iterations))
        .collect();
    assert!(bad.is_empty(), "every QP solved: {bad:?}");
    for c in check_limits(&cfg, &[0, 1], &tr) {
        assert_eq!(
            c.count, 0,
            "{} {:?}: peak {} limit {}",
            c.stage, c.quantity, c.peak, c.limit
        );
    }
    let fb_checks = check_limits(&cfg, &[0, 1], &fb);
    let violated = |q| fb_checks.iter().any(|c| c.quantity == q && c.count > 0);
    assert!(
        violated(controller::mpc::fts::Quantity::Stroke),
        "feedback-only breaks the stroke"
    );
    assert!(
        tr.error_2norm() < 0.1 * fb.error_2norm(),
        "ffmpc {} vs feedback {}",
        tr.error_2norm(),
        fb.error_2norm()
    );
}

/// Section 3.2 on the piezo loop alone (its plant has the two unstable
/// zeros): the unconstrained FF-MPC inverts the plant and diverges for
/// `n_d < 2`, and converges for `n_d >= 2`.
#[test]
fn look_ahead_below_the_unstable_zero_count_diverges() {
    let mut cfg = preset();
    // The pure eq. 3.6 optimum: regularised only enough to be unique.
    cfg.ffmpc.input_weight = 1e-9;
    let profile: Vec<f64> = PistonProfile::short()
        .sample(cfg.dt)
        .iter()
        .map(|r| 0.05 * r)
        .collect();
    let profile = &profile[..250];
    let peak = |nd: usize| {
        let mut mpc = FfMpc::new(&cfg, &[1], nd);
        let nu = mpc.horizon();
        let mut solver = UnconstrainedBackend::new(&mpc.qp, nu);
        let tr = run(
            &cfg,
            &[1],
            profile,
            Some(FeedforwardRun {
                mpc: &mut mpc,
                primary: &mut solver,
                reference: None,
            }),
        );
        let late = tr.ff[0][200..].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        (
            late,
            tr.error[200..].iter().fold(0.0_f64, |a, v| a.max(v.abs())),
        )
    };
    let (u1, _) = peak(1);
    let (u2, e2) = peak(2);
    assert!(u1 > 1e6 || !u1.is_finite(), "n_d = 1 diverges: {u1}");
    assert!(u2 < 10.0, "n_d = 2 converges: {u2}");
    assert!(e2 < 1e-7, "and tracks: {e2}");
}

#[test]
fn ffmpc_tick_allocates_nothing() {
    let cfg = preset();
    let mut mpc = FfMpc::new(&cfg, &[0, 1], 2);
    let mut solver = UnconstrainedBackend::new(&mpc.qp, 2 * mpc.horizon());
    let mut cascade = cfg.cascade(&[0, 1]);
    let profile = PistonProfile::short().sample(cfg.dt);
    let mut z = DVector::zeros(mpc.qp.q.len());
    let (mut ff, mut u) = ([0.0; 2], [0.0; 2]);
    let mut tick = |k: usize| {
        mpc.prepare(&profile[k..k + 21]);
        solver.solve(&mpc.qp, &mut z);
        mpc.advance(&z, &mut ff);
        cascade.step(profile[k], &[0.0, 0.0], &ff, &mut u);
    };
    for k in 0..10 {
        tick(k);
    }
    let (n, _) = count_allocations(|| {
        for k in 10..200 {
            tick(k);
        }
    });
    assert_eq!(n, 0);
}

#[test]
fn governor_feeds_forward_the_plan_without_allocating() {
    use controller::governor::{Governor, Setpoint};
    use controller::mpc::ffmpc::FfMpcGovernor;
    let cfg = preset();
    let profile = PistonProfile::short().sample(cfg.dt);
    let mpc = FfMpc::new(&cfg, &[0, 1], 2);
    let solver = UnconstrainedBackend::new(&mpc.qp, 2 * mpc.horizon());
    let mut gov = FfMpcGovernor::new(&cfg, &[0, 1], &profile, solver);
    let est = Default::default();
    gov.reset(0, &est);
    let mut sp = Setpoint::default();
    for k in 0..10 {
        gov.step(k, k * 100_000, &est, &mut sp);
    }
    let (n, _) = count_allocations(|| {
        for k in 10..300 {
            gov.step(k, k * 100_000, &est, &mut sp);
        }
    });
    assert_eq!(n, 0);
    assert_eq!(sp.position[0], profile[299]);
    assert!(sp.feedforward[0] != 0.0 && sp.feedforward[1].is_finite());
    assert!(!sp.done && !sp.fallback);
}
