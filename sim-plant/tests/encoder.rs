//! Encoder emulation against analytic trajectories: edge times within 1 ns
//! of the formula, reversals, several edges per step, overflow, noise
//! chatter, jitter, reproducibility.

mod common;

use common::*;
use shared_msgs::plant::SimSettings;
use shared_msgs::{EncoderFrame, MAX_EDGES};
use sim_plant::Plant;

const RES: f64 = 5.0e-9;

/// Formula time (ns) of each edge of `count` sequence against `edges`.
fn assert_times(edges: &[shared_msgs::Edge], expected: &[(i64, f64)]) {
    assert_eq!(edges.len(), expected.len(), "number of edges");
    for (e, &(count, t)) in edges.iter().zip(expected) {
        assert_eq!(e.count, count);
        assert!(
            (e.t_ns as f64 - t).abs() <= 1.0,
            "edge to {count} at {} ns, formula {t:.3} ns",
            e.t_ns
        );
    }
}

#[test]
fn constant_velocity_edges_at_the_formula_times() {
    // y = y0 + v t, 5 nm counts, v = 1.234567 mm/s: an edge every 4.05 us,
    // irregular steps of 30-170 us, so 7 to 42 edges per step.
    let (y0, v) = (1.3e-9, 1.234567e-3);
    let mut plant =
        Plant::new(&double_integrator(RES, 1.0, y0, v, SimSettings::default())).unwrap();
    let times = irregular_times(20_000_000, 30_000, 170_000);
    let frames = run_frames(&mut plant, &times);
    let expected: Vec<(i64, f64)> = (1..)
        .map(|k| (k, (k as f64 * RES - y0) / v * 1e9))
        .take_while(|&(_, t)| t <= 20e6)
        .collect();
    assert_times(&edges(&frames, 0), &expected);
    assert!(
        frames.iter().any(|f| f.axes[0].n_edges >= 30),
        "several edges per step"
    );
    assert_eq!(plant.counts()[0], ((y0 + v * 0.02) / RES).floor() as i64);
}

#[test]
fn negative_velocity_counts_down_with_the_floor_convention() {
    // Moving down through k res the count becomes k - 1 at the crossing.
    let (y0, v) = (2.0e-9, -0.8e-3);
    let mut plant =
        Plant::new(&double_integrator(RES, 1.0, y0, v, SimSettings::default())).unwrap();
    assert_eq!(plant.counts()[0], 0);
    let frames = run_frames(&mut plant, &irregular_times(1_000_000, 50_000, 150_000));
    // Levels 0, -res, -2 res, ...; the count after level j res is j - 1.
    let expected: Vec<(i64, f64)> = (0..)
        .map(|j: i64| (-j - 1, -(j as f64) * RES))
        .map(|(c, level)| (c, (level - y0) / v * 1e9))
        .take_while(|&(_, t)| t <= 1e6)
        .collect();
    assert_times(&edges(&frames, 0), &expected);
}

#[test]
fn constant_acceleration_edges_at_the_formula_times() {
    // y = y0 + v0 t + a t^2 / 2 from rest-ish: edge spacing shrinks.
    let (y0, v0, g, u) = (0.7e-9, 2.0e-5, 2.0, 0.25); // a = 0.5 m/s^2
    let a = g * u;
    let mut plant = Plant::new(&double_integrator(RES, g, y0, v0, SimSettings::default())).unwrap();
    plant.set_input(&[u]);
    let frames = run_frames(&mut plant, &irregular_times(2_000_000, 40_000, 260_000));
    let expected: Vec<(i64, f64)> = (1..)
        .map(|k| {
            let dy = k as f64 * RES - y0;
            (k, (-v0 + (v0 * v0 + 2.0 * a * dy).sqrt()) / a * 1e9)
        })
        .take_while(|&(_, t)| t <= 2e6)
        .collect();
    assert!(expected.len() > 100);
    assert_times(&edges(&frames, 0), &expected);
}

/// Edge times of y = y0 + v0 t - a t^2 / 2 (up, then down), up to `t_end`.
fn reversal_expectation(y0: f64, v0: f64, a: f64, t_end_ns: f64) -> Vec<(i64, f64)> {
    let peak = y0 + v0 * v0 / (2.0 * a);
    let t_peak = v0 / a;
    let k0 = (y0 / RES).floor() as i64;
    let kp = (peak / RES).floor() as i64;
    let mut out = Vec::new();
    for k in (k0 + 1)..=kp {
        let root = (2.0 * (peak - k as f64 * RES) / a).sqrt();
        out.push((k, (t_peak - root) * 1e9));
    }
    for k in ((i64::MIN / 2)..=kp).rev() {
        let root = (2.0 * (peak - k as f64 * RES) / a).sqrt();
        let t = (t_peak + root) * 1e9;
        if t > t_end_ns {
            break;
        }
        out.push((k - 1, t));
    }
    out
}

#[test]
fn reversal_inside_one_step_counts_up_then_down() {
    // Up 9.x counts and back down past the start, all in one 200 us step.
    let (y0, v0, a) = (1.0e-9, 1.0e-3, 20.0);
    let mut plant = Plant::new(&double_integrator(RES, a, y0, v0, SimSettings::default())).unwrap();
    plant.set_input(&[-1.0]);
    let frames = run_frames(&mut plant, &[200_000]);
    let expected = reversal_expectation(y0, v0, a, 200_000.0);
    let peak_count = ((y0 + v0 * v0 / (2.0 * a)) / RES).floor() as i64;
    assert_eq!(peak_count, 5);
    assert_times(&edges(&frames, 0), &expected);
    let y_end = y0 + v0 * 2e-4 - a * 2e-4 * 2e-4 / 2.0;
    assert_eq!(plant.counts()[0], (y_end / RES).floor() as i64);
    assert!(plant.counts()[0] < 0);
}

#[test]
fn reversal_just_past_a_level_finds_both_crossings() {
    // The peak overshoots level 4 by 1e-8 count: the two crossings are
    // 2 sqrt(2 * 5e-17 m / a) = 20 ns apart, inside one 1 ms step.
    let a = 1.0;
    let peak = 4.0 * RES + 1.0e-8 * RES;
    let t_peak = 0.4e-3;
    let v0 = a * t_peak;
    let y0 = peak - v0 * v0 / (2.0 * a);
    let mut plant =
        Plant::new(&double_integrator(RES, 1.0, y0, v0, SimSettings::default())).unwrap();
    plant.set_input(&[-a]);
    let frames = run_frames(&mut plant, &[1_000_000]);
    let e = edges(&frames, 0);
    assert!(frames[0].axes[0].overflow == 0);
    let top: Vec<_> = e.iter().filter(|e| e.count == 4).collect();
    assert_eq!(top.len(), 1, "{e:?}");
    let i = e.iter().position(|e| e.count == 4).unwrap();
    let gap = e[i + 1].t_ns - e[i].t_ns;
    assert!((19..=21).contains(&gap), "gap {gap} ns");
    assert_times(&e, &reversal_expectation(y0, v0, a, 1e6));
}

#[test]
fn one_long_step_equals_many_short_ones() {
    // Damped mass with a held drive: no closed form, so compare step sizes.
    let d = desc(
        &[&[0.0, 1.0], &[-400.0, -8.0]],
        &[&[0.0], &[1.0e-3]],
        &[&[1.0, 0.0]],
        &[RES],
        1.0,
        SimSettings {
            initial_state: vec![0.0, 2.0e-4],
            ..Default::default()
        },
    );
    let mut one = Plant::new(&d).unwrap();
    let mut many = Plant::new(&d).unwrap();
    one.set_input(&[0.5]);
    many.set_input(&[0.5]);
    let f1 = run_frames(&mut one, &[300_000_000]);
    let fm = run_frames(&mut many, &irregular_times(300_000_000, 10_000, 900_000));
    assert_eq!(f1[0].axes[0].overflow, 1);
    // The long step overflowed; compare its kept (newest) edges and count.
    let em = edges(&fm, 0);
    let kept = f1[0].axes[0].edges();
    assert_eq!(one.counts(), many.counts());
    assert_eq!(f1[0].axes[0].edge_total as usize, em.len());
    for (a, b) in kept.iter().zip(&em[em.len() - kept.len()..]) {
        assert_eq!(a.count, b.count);
        assert!(a.t_ns.abs_diff(b.t_ns) <= 1, "{a:?} vs {b:?}");
    }
    // The oscillation reverses many times: both directions occur.
    assert!(em.windows(2).any(|w| w[1].count < w[0].count));
    assert!(em.windows(2).any(|w| w[1].count > w[0].count));
}

#[test]
fn more_edges_than_a_frame_holds_keep_the_exact_count() {
    // 1 mm/s over 5 nm: 200 edges/ms; one 1 ms frame holds 64.
    let (y0, v) = (0.2e-9, 1.0e-3);
    let mut plant =
        Plant::new(&double_integrator(RES, 1.0, y0, v, SimSettings::default())).unwrap();
    let frames = run_frames(&mut plant, &[1_000_000, 1_010_000]);
    let a = &frames[0].axes[0];
    assert_eq!(a.overflow, 1);
    assert_eq!(a.n_edges as usize, MAX_EDGES);
    let n = ((y0 + v * 1e-3) / RES).floor() as i64;
    assert_eq!(a.count, n);
    assert_eq!(a.edge_total, n as u64);
    // The kept edges are the newest, at their exact times.
    let expected: Vec<(i64, f64)> = ((n - MAX_EDGES as i64 + 1)..=n)
        .map(|k| (k, (k as f64 * RES - y0) / v * 1e9))
        .collect();
    assert_times(a.edges(), &expected);
    // The next frame continues the chain without overflow.
    let b = &frames[1].axes[0];
    assert_eq!(b.overflow, 0);
    assert_eq!(b.edges()[0].count, n + 1);
    assert_eq!(b.edge_total, b.count as u64);
}

fn noisy(seed: u64, noise: f64, jitter: f64) -> SimSettings {
    SimSettings {
        position_noise: noise,
        noise_correlation_s: 2.0e-5,
        timestamp_jitter_ns: jitter,
        seed,
        ..Default::default()
    }
}

#[test]
fn noise_chatters_near_a_level_and_returns_to_the_truth_count() {
    // A damped mass coasting to rest at 7.5 counts from 0.2 counts, with
    // 0.08-count noise: chatter at every level it creeps past, and at rest
    // (3 sigma from the nearest level... 6 sigma) the count is the truth.
    let damping = 50.0;
    let (y0, y_rest) = (0.2 * RES, 7.5 * RES);
    let v0 = (y_rest - y0) * damping;
    let d = desc(
        &[&[0.0, 1.0], &[0.0, -damping]],
        &[&[0.0], &[1.0]],
        &[&[1.0, 0.0]],
        &[RES],
        1.0,
        SimSettings {
            initial_state: vec![y0, v0],
            ..noisy(3, 0.08 * RES, 0.0)
        },
    );
    let mut plant = Plant::new(&d).unwrap();
    let frames = run_frames(&mut plant, &irregular_times(400_000_000, 50_000, 150_000));
    let e = edges(&frames, 0);
    let total: u64 = frames.last().unwrap().axes[0].edge_total;
    assert_eq!(total as usize, e.len(), "no overflow expected");
    // Net motion is 7 counts; chatter makes many more edges, and reversals.
    assert!(e.len() > 7 * 5, "only {} edges", e.len());
    assert!(e.windows(2).filter(|w| w[1].count < w[0].count).count() > 10);
    for (f, t) in frames
        .iter()
        .zip(irregular_times(400_000_000, 50_000, 150_000))
    {
        assert_eq!(f.header.t_ns, t);
    }
    // Count consistent with the measured (noisy) position, and back at the
    // truth count once at rest mid-level.
    assert_eq!(
        plant.counts()[0],
        (plant.measured()[0] / RES).floor() as i64
    );
    assert_eq!(plant.counts()[0], 7);
    let mut truth = shared_msgs::PlantTruth::default();
    plant.truth(&mut truth);
    assert!((truth.y[0] - y_rest).abs() < 1e-3 * RES);
}

#[test]
fn noise_and_jitter_are_reproducible_per_seed() {
    let run = |seed| {
        let d = double_integrator(RES, 1.0, 0.0, 2.0e-6, noisy(seed, 0.3 * RES, 40.0));
        let mut plant = Plant::new(&d).unwrap();
        let frames = run_frames(&mut plant, &irregular_times(20_000_000, 60_000, 140_000));
        (edges(&frames, 0), plant.counts())
    };
    let (a, ca) = run(11);
    let (b, cb) = run(11);
    let (c, _) = run(12);
    assert!(a.len() > 20);
    assert_eq!(a, b);
    assert_eq!(ca, cb);
    assert_ne!(a, c);
}

#[test]
fn jitter_never_reorders_edges_or_leaves_the_frame() {
    // Edges every 50 ns, jitter 2 us: clamping keeps order and frame.
    let d = double_integrator(RES, 1.0, 0.5 * RES, 0.1, noisy(5, 0.0, 2_000.0));
    let mut plant = Plant::new(&d).unwrap();
    let times: Vec<u64> = (1..=40).map(|k| k * 1_000).collect();
    let frames = run_frames(&mut plant, &times);
    let mut prev = 0;
    let mut shifted = 0;
    for (f, &t) in frames.iter().zip(&times) {
        for e in f.axes[0].edges() {
            assert!(e.t_ns >= prev && e.t_ns <= t && e.t_ns + 1_000 >= t);
            prev = e.t_ns;
            let exact = (e.count as f64 - 0.5) * RES / 0.1 * 1e9;
            if (e.t_ns as f64 - exact).abs() > 2.0 {
                shifted += 1;
            }
        }
    }
    assert_eq!(plant.counts()[0], 800);
    assert!(shifted > 400, "jitter was applied to {shifted} edges");
}

#[test]
fn realtime_origin_shifts_time_without_motion() {
    let (y0, v) = (1.0e-9, 1.0e-3);
    let t0 = 5_000_000_000_000u64;
    let mut plant =
        Plant::new(&double_integrator(RES, 1.0, y0, v, SimSettings::default())).unwrap();
    plant.set_time_origin(t0);
    assert_eq!(plant.time_ns(), t0);
    let times: Vec<u64> = irregular_times(100_000, 7_000, 13_000)
        .iter()
        .map(|t| t + t0)
        .collect();
    let frames = run_frames(&mut plant, &times);
    let expected: Vec<(i64, f64)> = (1..=20)
        .map(|k| (k, t0 as f64 + (k as f64 * RES - y0) / v * 1e9))
        .collect();
    assert_times(&edges(&frames, 0), &expected);
}

#[test]
fn input_is_clamped_like_a_saturating_amplifier() {
    let mut plant = Plant::new(&double_integrator(
        RES,
        1.0,
        0.0,
        0.0,
        SimSettings::default(),
    ))
    .unwrap();
    plant.set_input(&[25.0]);
    assert_eq!(plant.input(), &[10.0]);
    plant.set_input(&[-25.0, 3.0]);
    assert_eq!(plant.input(), &[-10.0]);
    plant.set_input(&[f64::NAN]);
    assert_eq!(plant.input(), &[0.0]);
    plant.set_input(&[]);
    assert_eq!(plant.input(), &[0.0]);
}

#[test]
fn a_feedthrough_step_shows_as_edges_at_the_step_time() {
    let mut d = double_integrator(RES, 0.0, 0.5 * RES, 0.0, SimSettings::default());
    d.model.d[(0, 0)] = 3.0 * RES; // y = x1 + 3 res u
    let mut plant = Plant::new(&d).unwrap();
    let mut f = EncoderFrame::default();
    plant.advance_to(1_000, &mut f);
    plant.set_input(&[2.0]);
    f.axes[0].clear_edges();
    plant.advance_to(2_000, &mut f);
    let e = f.axes[0].edges();
    assert_eq!(e.len(), 6);
    assert!(e.iter().all(|e| e.t_ns == 1_000));
    assert_eq!(f.axes[0].count, 6);
}

#[test]
fn edges_match_a_dense_sampling_of_an_oscillating_coupled_plant() {
    // Two coupled resonances (8 kHz lightly damped, 3.1 kHz) ringing a few
    // counts around their levels: dozens of reversals, many just past a
    // level. Reference: RK4 at 0.5 ns and the cell of every sample.
    let (w1, w2) = (
        2.0 * std::f64::consts::PI * 8.0e3,
        2.0 * std::f64::consts::PI * 3.1e3,
    );
    let a: Vec<Vec<f64>> = vec![
        vec![0.0, 0.0, 1.0, 0.0],
        vec![0.0, 0.0, 0.0, 1.0],
        vec![-w1 * w1, 0.1 * w1 * w1, -0.02 * w1, 0.0],
        vec![0.2 * w2 * w2, -w2 * w2, 0.0, -0.05 * w2],
    ];
    let res = 1.0e-9;
    let x0 = vec![3.7e-9, -2.2e-9, 1.0e-4, 2.0e-5];
    let rows: Vec<&[f64]> = a.iter().map(|r| r.as_slice()).collect();
    let d = desc(
        &rows,
        &[&[0.0], &[0.0], &[0.0], &[0.0]],
        &[&[1.0, 0.0, 0.0, 0.0], &[0.0, 1.0, 0.0, 0.0]],
        &[res, res],
        1.0,
        SimSettings {
            initial_state: x0.clone(),
            ..Default::default()
        },
    );
    let mut plant = Plant::new(&d).unwrap();
    let t_end = 2_000_000u64;
    let frames = run_frames(&mut plant, &irregular_times(t_end, 70_000, 130_000));
    // Reference.
    let h = 0.5e-9;
    let f = |x: &[f64; 4]| -> [f64; 4] {
        core::array::from_fn(|i| (0..4).map(|j| a[i][j] * x[j]).sum())
    };
    let mut x: [f64; 4] = x0.try_into().unwrap();
    let mut cells = [(x[0] / res).floor() as i64, (x[1] / res).floor() as i64];
    let mut reference: [Vec<(i64, f64)>; 2] = [Vec::new(), Vec::new()];
    let steps = (t_end as f64 * 1e-9 / h).round() as usize;
    for k in 1..=steps {
        let k1 = f(&x);
        let k2 = f(&core::array::from_fn(|i| x[i] + 0.5 * h * k1[i]));
        let k3 = f(&core::array::from_fn(|i| x[i] + 0.5 * h * k2[i]));
        let k4 = f(&core::array::from_fn(|i| x[i] + h * k3[i]));
        for i in 0..4 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        for ax in 0..2 {
            let c = (x[ax] / res).floor() as i64;
            while cells[ax] != c {
                cells[ax] += (c - cells[ax]).signum();
                reference[ax].push((cells[ax], k as f64 * h * 1e9));
            }
        }
    }
    for ax in 0..2 {
        let got = edges(&frames, ax);
        let reversals = got
            .windows(3)
            .filter(|w| (w[2].count - w[1].count) != (w[1].count - w[0].count))
            .count();
        println!("axis {ax}: {} edges, {reversals} reversals", got.len());
        assert!(reversals > 10, "axis {ax}: only {reversals} reversals");
        assert_eq!(got.len(), reference[ax].len(), "axis {ax}");
        for (g, &(count, t)) in got.iter().zip(&reference[ax]) {
            assert_eq!(g.count, count, "axis {ax}");
            // The sample after the crossing is at most h late.
            assert!((g.t_ns as f64 - t).abs() <= 1.5, "axis {ax}: {g:?} vs {t}");
        }
    }
}

#[test]
fn a_step_to_now_or_the_past_changes_nothing() {
    let (y0, v) = (1.0e-9, 1.0e-3);
    let mut plant =
        Plant::new(&double_integrator(RES, 1.0, y0, v, SimSettings::default())).unwrap();
    let frames = run_frames(&mut plant, &[100_000, 100_000]);
    assert_eq!(frames[1].axes[0].n_edges, 0);
    let state = plant.state().to_vec();
    let mut f = EncoderFrame::default();
    plant.advance_to(50_000, &mut f);
    assert_eq!(plant.time_ns(), 100_000);
    assert_eq!(plant.state(), &state[..]);
    assert_eq!((f.n_axes, f.axes[0].n_edges), (1, 0));
    assert_eq!(f.axes[0].count, plant.counts()[0]);
    assert_eq!(f.axes[0].edge_total, plant.edge_totals()[0]);
}

#[test]
fn bad_models_are_refused_with_a_clear_error() {
    // A 1e9 rad/s mode cannot be resolved with 1 ns steps.
    let d = desc(
        &[&[-1.0e9]],
        &[&[1.0]],
        &[&[1.0]],
        &[RES],
        1.0,
        SimSettings::default(),
    );
    let e = Plant::new(&d).unwrap_err();
    assert!(
        e.to_string().contains("model.a") && e.to_string().contains("too fast"),
        "{e}"
    );
    // An invalid description is refused through its own validation.
    let mut d = double_integrator(RES, 1.0, 0.0, 0.0, SimSettings::default());
    d.outputs[0].resolution = 0.0;
    let e = Plant::new(&d).unwrap_err();
    assert!(e.to_string().contains("output[0].resolution"), "{e}");
}
