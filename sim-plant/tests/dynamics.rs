//! Exact ZOH propagation against an independent fine-step integration.

mod common;

use common::*;
use shared_msgs::plant::SimSettings;
use shared_msgs::{EncoderFrame, PlantTruth};
use sim_plant::Plant;

/// Classical RK4 of x' = A x + B u with a held input.
fn rk4(a: &[&[f64]], b: &[&[f64]], x: &mut [f64], u: &[f64], h: f64, steps: usize) {
    let n = x.len();
    let f = |x: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|i| {
                (0..n).map(|j| a[i][j] * x[j]).sum::<f64>()
                    + (0..u.len()).map(|j| b[i][j] * u[j]).sum::<f64>()
            })
            .collect()
    };
    for _ in 0..steps {
        let k1 = f(x);
        let x2: Vec<f64> = (0..n).map(|i| x[i] + 0.5 * h * k1[i]).collect();
        let k2 = f(&x2);
        let x3: Vec<f64> = (0..n).map(|i| x[i] + 0.5 * h * k2[i]).collect();
        let k3 = f(&x3);
        let x4: Vec<f64> = (0..n).map(|i| x[i] + h * k3[i]).collect();
        let k4 = f(&x4);
        for i in 0..n {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

#[test]
fn zoh_matches_a_fine_step_integration_with_irregular_steps() {
    // Two coupled lightly damped masses, one with negative stiffness: the
    // character of the PILM preset, in round numbers.
    let a: &[&[f64]] = &[
        &[0.0, 0.0, 1.0, 0.0],
        &[0.0, 0.0, 0.0, 1.0],
        &[30.0, -10.0, -20.0, 2.0],
        &[-10.0, -900.0, 2.0, -15.0],
    ];
    let b: &[&[f64]] = &[&[0.0, 0.0], &[0.0, 0.0], &[4.0, -2.0], &[-2.0, 4.0]];
    let c: &[&[f64]] = &[&[1.0, 0.0, 0.0, 0.0], &[0.0, 1.0, 0.0, 0.0]];
    let x0 = vec![1.0e-6, -2.0e-6, 3.0e-5, 1.0e-5];
    let d = desc(
        a,
        b,
        c,
        &[5e-9, 5e-9],
        1.0,
        SimSettings {
            initial_state: x0.clone(),
            ..Default::default()
        },
    );
    let mut plant = Plant::new(&d).unwrap();
    let mut x = x0;
    let mut frame = EncoderFrame::default();
    // Steps of 1 ns to 3 ms (exact multiples of 100 ns for the reference
    // integrator), the input changing at every step.
    let steps_ns = [
        100u64, 3_000_000, 700, 123_400, 1_000_000, 2_500, 999_900, 50_000,
    ];
    let mut t = 0;
    for (k, &h) in steps_ns.iter().cycle().take(40).enumerate() {
        let u = [0.3 * (k as f64).sin(), -0.2 * (k as f64 * 0.7).cos()];
        plant.set_input(&u);
        t += h;
        plant.advance_to(t, &mut frame);
        for ax in &mut frame.axes {
            ax.clear_edges();
        }
        rk4(a, b, &mut x, &u, 100e-9, (h / 100) as usize);
        let xp = plant.state();
        let scale = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for i in 0..4 {
            assert!(
                (xp[i] - x[i]).abs() <= 1e-9 * scale,
                "step {k}: state {i}: {} vs RK4 {}",
                xp[i],
                x[i]
            );
        }
    }
    assert_eq!(plant.time_ns(), t);
    // Counts follow the exact output.
    let mut truth = PlantTruth::default();
    plant.truth(&mut truth);
    for i in 0..2 {
        assert_eq!(plant.counts()[i], (truth.y[i] / 5e-9).floor() as i64);
        assert_eq!(truth.y[i], plant.state()[i]);
    }
    // v = C (A x + B u): here the velocity states.
    let xs = plant.state();
    assert_eq!(truth.v[0], xs[2]);
    assert_eq!(truth.v[1], xs[3]);
    assert_eq!(&truth.u[..2], plant.input());
    assert_eq!(truth.n_states, 4);
    assert_eq!(truth.n_axes, 2);
}

#[test]
fn stiff_companion_form_is_propagated_accurately() {
    // A 10 kHz resonance in physical units (A has an entry of 4e9): the
    // balanced norm keeps the pieces short enough and the result exact.
    let w = 2.0 * std::f64::consts::PI * 1.0e4;
    let a: &[&[f64]] = &[&[0.0, 1.0], &[-w * w, -0.05 * w]];
    let b: &[&[f64]] = &[&[0.0], &[w * w * 1e-6]];
    let c: &[&[f64]] = &[&[1.0, 0.0]];
    let d = desc(a, b, c, &[1e-9], 1.0, SimSettings::default());
    let mut plant = Plant::new(&d).unwrap();
    assert!(plant.max_piece_ns() >= 1024 && plant.max_piece_ns() <= 16384);
    plant.set_input(&[1.0]);
    let mut frame = EncoderFrame::default();
    plant.advance_to(1_000_000, &mut frame);
    let mut x = vec![0.0, 0.0];
    rk4(a, b, &mut x, &[1.0], 1e-9, 1_000_000);
    let xp = plant.state();
    assert!((xp[0] - x[0]).abs() < 1e-6 * 1e-6, "{} vs {}", xp[0], x[0]);
    // Every one of the many reversals of the ringing is counted.
    assert_eq!(frame.validate(1), Err(shared_msgs::MsgError::Version));
    assert_eq!(frame.axes[0].count, (xp[0] / 1e-9).floor() as i64);
    assert!(frame.axes[0].edge_total > 1000);
}
