//! Every estimator on analytic encoder signals (constant velocity, constant
//! acceleration, known and unknown to the model), and the defining property
//! of the continuity constraint: after the correction at an edge the
//! trajectory still passes through the anchor's position (order 1) and
//! velocity (order 2).

mod common;

use common::{AnalyticEncoder, Sample, TICK_NS, coupled_pair, double_integrator, run};
use controller::estimator::CoarseGain;
use controller::estimator::continuity::Continuity;
use controller::estimator::model::Model;
use controller::estimator::{
    ContinuitySettings, EdgeBatch, Estimate, Estimator, EstimatorConfig, EstimatorKind, build,
    status,
};
use nalgebra::SVector;

const RES: f64 = 1e-6;

fn config(kind: EstimatorKind) -> EstimatorConfig {
    EstimatorConfig {
        // The analytic signals have no disturbance: process noise of a
        // disturbance-free stage, 2 % of pilm's (in m/s^2, the test plant's
        // input unit: pilm's volts times its 38 m/s^2 per volt).
        disturbance_sigma: Some(0.04),
        input_noise_sigma: Some(0.004),
        ..EstimatorConfig::of(kind)
    }
}

fn constant_velocity(v_counts_per_ms: f64) -> AnalyticEncoder {
    let v = v_counts_per_ms * RES * 1e3;
    AnalyticEncoder::new(vec![Box::new(move |t| 0.3 * RES + v * t)], vec![RES])
}

/// Worst |position error| (counts) and |velocity error| (relative) over the
/// samples after `from` s.
fn worst(samples: &[Sample], from: f64) -> (f64, f64) {
    let mut ep: f64 = 0.0;
    let mut ev: f64 = 0.0;
    for s in samples.iter().filter(|s| s.t >= from) {
        ep = ep.max((s.est.position[0] - s.y[0]).abs() / RES);
        ev = ev.max((s.est.velocity[0] - s.v[0]).abs() / s.v[0].abs().max(1e-12));
    }
    (ep, ev)
}

#[test]
fn every_estimator_tracks_constant_velocity_within_its_class() {
    // (kind, position error bound in counts, relative velocity error bound).
    // The model-based bounds are those of the default truncation coarse
    // observer: every tenth tick of this signal lands exactly on a count
    // boundary, and the band update then moves the estimate about 0.8 prior
    // standard deviations into the band (the Bayesian answer under the
    // assumed disturbance), 0.03 counts here; the covariance projection is
    // exact (next test).
    let cases = [
        (EstimatorKind::Quantized, 1.0, 0.5),
        (EstimatorKind::Kalman, 0.5, 0.2),
        (EstimatorKind::CurveFitR1, 0.02, 1e-3),
        (EstimatorKind::CurveFitR3, 0.02, 1e-3),
        (EstimatorKind::EventBased, 0.05, 0.05),
        (EstimatorKind::ContinuityPos, 0.05, 0.05),
        (EstimatorKind::ContinuityPosVel, 0.05, 0.05),
        (EstimatorKind::ContinuityPosVelR3, 0.05, 0.05),
    ];
    let plant = double_integrator(RES);
    for (kind, bp, bv) in cases {
        let mut est = build(&config(kind), &plant).unwrap();
        let mut enc = constant_velocity(2.3);
        let samples = run(est.as_mut(), &mut enc, 400, &|_| vec![0.0]);
        let (ep, ev) = worst(&samples, 0.2);
        assert!(
            ep < bp && ev < bv,
            "{}: position {ep} counts, velocity {ev} relative",
            kind.name()
        );
        assert!(
            samples.iter().all(|s| s.est.status & status::DIVERGED == 0),
            "{}",
            kind.name()
        );
    }
}

#[test]
fn with_the_covariance_projection_an_exact_model_is_exact_at_constant_velocity() {
    let plant = double_integrator(RES);
    for kind in [
        EstimatorKind::EventBased,
        EstimatorKind::ContinuityPos,
        EstimatorKind::ContinuityPosVel,
        EstimatorKind::ContinuityPosVelR3,
    ] {
        let cfg = EstimatorConfig {
            coarse_gain: Some(CoarseGain::Covariance),
            ..config(kind)
        };
        let mut est = build(&cfg, &plant).unwrap();
        let mut enc = constant_velocity(2.3);
        let samples = run(est.as_mut(), &mut enc, 400, &|_| vec![0.0]);
        let (ep, ev) = worst(&samples, 0.2);
        assert!(
            ep < 1e-3 && ev < 1e-3,
            "{}: position {ep} counts, velocity {ev} relative",
            kind.name()
        );
    }
}

#[test]
fn model_based_estimates_stay_within_one_count_between_edges_at_slow_speed() {
    // 0.15 counts per tick: many ticks between edges, where only the model
    // carries the estimate. The stage starts at rest (as `reset` assumes)
    // and reaches that speed with a known acceleration over 50 ms.
    // Every model-based estimate stays within one count. With the
    // covariance projection as the coarse observer they also settle to 0.05
    // counts; the default truncation does not on this disturbance-free
    // signal (its prior assumes a disturbance, and with 7 ms between edges
    // the band then says more than the model: it pulls towards the band's
    // middle, which is right on a disturbed stage and 0.4 counts off here).
    let plant = double_integrator(RES);
    let v = 0.15 * RES * 1e3;
    let (t1, a) = (0.05, 0.15 * RES * 1e3 / 0.05);
    for kind in [
        EstimatorKind::EventBased,
        EstimatorKind::ContinuityPos,
        EstimatorKind::ContinuityPosVel,
        EstimatorKind::ContinuityPosVelR3,
    ] {
        for gain in [CoarseGain::Truncation, CoarseGain::Covariance] {
            let cfg = EstimatorConfig {
                coarse_gain: Some(gain),
                ..config(kind)
            };
            let mut est = build(&cfg, &plant).unwrap();
            let mut enc = AnalyticEncoder::new(
                vec![Box::new(move |t: f64| {
                    let tc = t.min(t1);
                    0.3 * RES + 0.5 * a * tc * tc + v * (t - tc)
                })],
                vec![RES],
            );
            let samples = run(est.as_mut(), &mut enc, 600, &|t| {
                vec![if t < t1 { a } else { 0.0 }]
            });
            let (ep, _) = worst(&samples, 0.0);
            assert!(ep < 1.0, "{} {gain:?}: {ep} counts", kind.name());
            if gain == CoarseGain::Covariance {
                let (ep, ev) = worst(&samples, 0.3);
                assert!(
                    ep < 0.05 && ev < 0.02,
                    "{} {gain:?}: {ep} counts, {ev} relative",
                    kind.name()
                );
            }
        }
    }
}

#[test]
fn known_constant_acceleration_is_followed_through_the_input() {
    let a = 0.02;
    let plant = double_integrator(RES);
    for kind in [
        EstimatorKind::Kalman,
        EstimatorKind::EventBased,
        EstimatorKind::ContinuityPosVel,
    ] {
        let mut est = build(&config(kind), &plant).unwrap();
        let mut enc = AnalyticEncoder::new(vec![Box::new(move |t| 0.5 * a * t * t)], vec![RES]);
        let samples = run(est.as_mut(), &mut enc, 300, &|_| vec![a]);
        let (ep, ev) = worst(&samples, 0.15);
        // The fixed-rate filter sees only the count: about half a count.
        let (bp, bv) = if kind == EstimatorKind::Kalman {
            (0.75, 0.1)
        } else {
            (0.03, 0.01)
        };
        assert!(
            ep < bp && ev < bv,
            "{}: {ep} counts, {ev} relative",
            kind.name()
        );
    }
}

#[test]
fn unknown_acceleration_is_learnt_by_the_disturbance_state() {
    // The truth accelerates, the applied input says it does not.
    let a = 0.02;
    let plant = double_integrator(RES);
    let mut est = build(&config(EstimatorKind::ContinuityPosVel), &plant).unwrap();
    let mut enc = AnalyticEncoder::new(vec![Box::new(move |t| 0.5 * a * t * t)], vec![RES]);
    let samples = run(est.as_mut(), &mut enc, 300, &|_| vec![0.0]);
    let (ep, ev) = worst(&samples, 0.15);
    assert!(ep < 0.1 && ev < 0.02, "{ep} counts, {ev} relative");
    // Without the disturbance state the model cannot follow: worse.
    let cfg = EstimatorConfig {
        disturbance: false,
        order: Some(1),
        ..config(EstimatorKind::ContinuityPos)
    };
    let mut est = build(&cfg, &plant).unwrap();
    let mut enc = AnalyticEncoder::new(vec![Box::new(move |t| 0.5 * a * t * t)], vec![RES]);
    let samples = run(est.as_mut(), &mut enc, 300, &|_| vec![0.0]);
    let (_, ev_plain) = worst(&samples, 0.15);
    assert!(ev_plain > ev, "without disturbance {ev_plain} <= with {ev}");
}

/// Run ticks of constant velocity until the tick that contains exactly one
/// edge, far from both ticks; return the state before and after that tick and
/// the edge.
fn one_edge_tick(order: usize) -> (SVector<f64, 3>, SVector<f64, 3>, u64, f64, Model<3, 1, 1>) {
    one_edge_tick_with(ContinuitySettings::with_order(order))
}

/// [`one_edge_tick`] with any settings (coarse observer off).
fn one_edge_tick_with(
    settings: ContinuitySettings,
) -> (SVector<f64, 3>, SVector<f64, 3>, u64, f64, Model<3, 1, 1>) {
    let plant = double_integrator(RES);
    let s = ContinuitySettings {
        disturbance_sigma: 0.04,
        input_noise_sigma: 0.004,
        coarse_observer: false,
        ..settings
    };
    let mut est = Continuity::<3, 1, 1>::new("t", &plant, true, s).unwrap();
    let model = Model::<3, 1, 1>::from_description(&plant, true).unwrap();
    // 0.4 counts per tick, plus a slow unmodelled acceleration so the
    // correction has something to do.
    let v = 0.4 * RES * 1e3;
    let mut enc = AnalyticEncoder::new(
        vec![Box::new(move |t: f64| 0.1 * RES + v * t + 0.004 * t * t)],
        vec![RES],
    );
    let mut batch = EdgeBatch::default();
    let mut e = Estimate::default();
    est.reset(0, enc.counts());
    est.apply_input(0, &[0.0]);
    for k in 1..2000u64 {
        let before = *est.state();
        // A tick in the continuity form: not inside the event-based
        // fallback that follows a divergence (R = 0 diverges now and then,
        // table 2.3), and none in it.
        let (stats_before, fallback_before) = (est.stats(), est.in_fallback());
        let t_ns = k * TICK_NS;
        enc.advance(t_ns, &mut batch);
        est.update(t_ns, &batch, &mut e);
        est.apply_input(t_ns, &[0.0]);
        let edges = &batch.edges[0];
        let continuity_form = !fallback_before && !est.in_fallback() && est.stats() == stats_before;
        if k > 100 && edges.len() == 1 && continuity_form {
            let te = edges[0].t_ns;
            if te > t_ns - TICK_NS + 200_000 && te < t_ns - 200_000 {
                let y = edges[0].count as f64 * RES;
                return (before, *est.state(), te - (t_ns - TICK_NS), y, model);
            }
        }
    }
    panic!("no isolated edge found");
}

#[test]
fn order_two_correction_keeps_position_and_velocity_continuous_at_the_anchor() {
    let (x_prev, x_next, dt_edge_ns, y_edge, model) = one_edge_tick(2);
    // No input: the corrected trajectory is e^(A t) x; take x_next back to
    // the previous tick (the anchor).
    let back = model.transition(-1e-3, 8) * x_next;
    let ca = model.c * model.a;
    let (dp, dv) = ((model.c * (back - x_prev))[0], (ca * (back - x_prev))[0]);
    assert!(dp.abs() < 1e-6 * RES, "position jump at the anchor {dp}");
    assert!(dv.abs() < 1e-9, "velocity jump at the anchor {dv}");
    // ...and it passes through the edge.
    let at_edge = model.transition(dt_edge_ns as f64 * 1e-9 - 1e-3, 8) * x_next;
    assert!(((model.c * at_edge)[0] - y_edge).abs() < 1e-6 * RES);
    // The disturbance (acceleration) is what changed.
    assert!((x_next[2] - (model.transition(1e-3, 8) * x_prev)[2]).abs() > 0.0);
}

#[test]
fn covariance_r_relaxes_continuity_between_exact_and_none() {
    // Position and velocity jump at the anchor (previous tick) after the
    // edge's correction: zero with R = 0, largest without continuity rows,
    // in between with eq. 2.8's R as the anchor's own uncertainty.
    let jump = |s: ContinuitySettings| {
        let (x_prev, x_next, _, _, model) = one_edge_tick_with(s);
        let back = model.transition(-1e-3, 8) * x_next;
        let d = back - x_prev;
        ((model.c * d)[0].abs(), (model.c * model.a * d)[0].abs())
    };
    let exact = jump(ContinuitySettings::with_order(2));
    let relaxed = jump(ContinuitySettings {
        edge_sigma: 0.0,
        edge_noise: 0.0,
        ..ContinuitySettings::pos_vel()
    });
    let free = jump(ContinuitySettings {
        order: 0,
        edge_sigma: 0.0,
        edge_noise: 0.0,
        ..ContinuitySettings::pos_vel()
    });
    assert!(exact.0 < 1e-6 * RES && exact.1 < 1e-9, "{exact:?}");
    assert!(
        relaxed.0 > exact.0 && relaxed.0 < free.0 && relaxed.1 < free.1,
        "R = 0 {exact:?}, covariance {relaxed:?}, none {free:?}"
    );
}

#[test]
fn order_one_keeps_position_but_not_velocity_at_the_anchor() {
    let (x_prev, x_next, _, _, model) = one_edge_tick(1);
    let back = model.transition(-1e-3, 8) * x_next;
    let ca = model.c * model.a;
    let (dp, dv) = ((model.c * (back - x_prev))[0], (ca * (back - x_prev))[0]);
    assert!(dp.abs() < 1e-6 * RES, "position jump at the anchor {dp}");
    assert!(
        dv.abs() > 1e-9,
        "order 1 should move the velocity, moved {dv}"
    );
}

#[test]
fn order_three_over_constrains_relative_degree_two_and_is_flagged_not_nan() {
    let plant = double_integrator(RES);
    let mut est = build(&config(EstimatorKind::ContinuityPosVelAcc), &plant).unwrap();
    let mut enc = AnalyticEncoder::new(
        vec![Box::new(move |t: f64| 2.0e-3 * t + 0.01 * t * t)],
        vec![RES],
    );
    let samples = run(est.as_mut(), &mut enc, 300, &|_| vec![0.0]);
    let flagged = samples
        .iter()
        .filter(|s| s.est.status & (status::DIVERGED | status::SINGULAR) != 0)
        .count();
    assert!(flagged > 0, "order 3 was never flagged");
    assert!(
        samples
            .iter()
            .all(|s| s.est.position[0].is_finite() && s.est.velocity[0].is_finite())
    );
}

#[test]
fn coupled_two_axis_plant_is_estimated_on_both_axes() {
    // Both masses at constant velocity; the inputs cancel spring and damping.
    let k = 2000.0;
    let v = 1.7 * RES * 1e3;
    let (o1, o2) = (0.3 * RES, 0.6 * RES);
    let plant = coupled_pair(RES);
    for kind in [
        EstimatorKind::Kalman,
        EstimatorKind::ContinuityPosVel,
        EstimatorKind::ContinuityPosVelR3,
    ] {
        let mut est = build(&config(kind), &plant).unwrap();
        let mut enc = AnalyticEncoder::new(
            vec![Box::new(move |t| o1 + v * t), Box::new(move |t| o2 + v * t)],
            vec![RES, RES],
        );
        let u = move |t: f64| {
            let (x1, x2) = (o1 + v * t, o2 + v * t);
            vec![k * (x1 - x2) + 5.0 * v, k * (x2 - x1) + 5.0 * v]
        };
        let samples = run(est.as_mut(), &mut enc, 400, &u);
        let bound = if kind == EstimatorKind::Kalman {
            0.5
        } else {
            0.05
        };
        for axis in 0..2 {
            let worst = samples
                .iter()
                .filter(|s| s.t > 0.2)
                .map(|s| (s.est.position[axis] - s.y[axis]).abs() / RES)
                .fold(0.0, f64::max);
            assert!(worst < bound, "{} axis {axis}: {worst} counts", kind.name());
        }
    }
}

#[test]
fn curve_fit_r1_gets_constant_velocity_exactly_after_two_edges() {
    let plant = double_integrator(RES);
    let mut est = build(&config(EstimatorKind::CurveFitR1), &plant).unwrap();
    let mut enc = constant_velocity(2.3);
    let samples = run(est.as_mut(), &mut enc, 20, &|_| vec![0.0]);
    let s = samples.last().unwrap();
    assert!((s.est.velocity[0] / s.v[0] - 1.0).abs() < 1e-5, "{:?}", s);
    assert!((s.est.position[0] - s.y[0]).abs() < 1e-3 * RES);
}

#[test]
fn factory_errors_name_what_is_wrong() {
    let e = EstimatorKind::from_name("kalmann").unwrap_err().to_string();
    assert!(
        e.contains("kalmann") && e.contains("continuity_pos_vel"),
        "{e}"
    );
    let mut big = double_integrator(RES);
    big.model.a = nalgebra::DMatrix::zeros(7, 7);
    big.model.b = nalgebra::DMatrix::zeros(7, 1);
    big.model.c = nalgebra::DMatrix::from_fn(1, 7, |_, j| if j == 0 { 1.0 } else { 0.0 });
    let e = build(&EstimatorConfig::default(), &big)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("8 estimator states") && e.contains("supported"),
        "{e}"
    );
    let cfg = EstimatorConfig {
        triggers: Some(9),
        ..EstimatorConfig::default()
    };
    let e = cfg.validate().unwrap_err().to_string();
    assert!(
        e.contains("triggers") && e.contains("9") && e.contains("1 to 4"),
        "{e}"
    );
    let e =
        toml::from_str::<EstimatorConfig>("kind = \"continuity_pos_vel\"\nordr = 2").unwrap_err();
    assert!(e.to_string().contains("ordr"), "{e}");
    let c: EstimatorConfig =
        toml::from_str("kind = \"continuity_pos_vel_r3\"\ntaylor-order = 3").unwrap();
    assert_eq!(c.continuity_settings().unwrap().unwrap().taylor_order, 3);
}

#[test]
fn with_r_zero_the_anchor_error_becomes_a_velocity_over_tau() {
    // Why table 2.3 (tools experiment subcount) diverges with R = 0 beyond
    // order 1, and why the presets use eq. 2.8's covariance R: with R = 0
    // on a double integrator the edge row and the position row fix both
    // states, K = A_e^-1 whatever M is, and the residual r between the edge
    // and the anchor's (propagated, uncertain) position becomes a velocity
    // r / tau, tau the time from the anchor (the previous tick) to the
    // edge. An edge just after a tick amplifies the anchor's error without
    // bound; order 2 turns the same residual into an acceleration 2 r / tau^2.
    let plant = double_integrator(RES);
    // At rest at the band centre of count 0; the anchor is the tick at
    // 1 ms; the edge to count 1 comes tau later; the state at 2 ms.
    let run = |tau_ns: u64| -> (f64, f64) {
        let s = ContinuitySettings {
            coarse_observer: false,
            ..ContinuitySettings::with_order(1)
        };
        let mut est = Continuity::<2, 1, 1>::new("t", &plant, false, s).unwrap();
        let mut b = EdgeBatch {
            n_axes: 1,
            ..Default::default()
        };
        let mut e = Estimate::default();
        est.reset(0, &[0]);
        est.apply_input(0, &[0.0]);
        est.update(TICK_NS, &b, &mut e);
        let p_a = e.position[0];
        b.push(
            0,
            shared_msgs::Edge {
                t_ns: TICK_NS + tau_ns,
                count: 1,
            },
        );
        est.update(2 * TICK_NS, &b, &mut e);
        (p_a, est.state()[1])
    };
    let y_e = RES; // the boundary between counts 0 and 1
    for tau_ns in [100_000u64, 400_000, 900_000] {
        let tau = tau_ns as f64 * 1e-9;
        let (p_a, v) = run(tau_ns);
        assert!((p_a - 0.5 * RES).abs() < 1e-12, "anchor at {p_a}");
        let r = y_e - p_a;
        assert!(
            (v * tau - r).abs() < 1e-6 * r,
            "tau {tau}: v tau {} r {r}",
            v * tau
        );
    }
}
