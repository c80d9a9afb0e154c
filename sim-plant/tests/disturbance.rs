//! The optional input disturbance (`sim.input-disturbance`): a Gauss-Markov
//! process held constant on a grid of an eighth of its correlation time,
//! added to the clamped input. The propagation under it is exact (edges at
//! the times the piecewise-constant acceleration gives), its statistics are
//! the configured ones, it is reproducible per seed, and zero leaves a plant
//! bit-identical to one without the key.

mod common;

use common::double_integrator;
use shared_msgs::plant::{PlantDescription, SimSettings};
use shared_msgs::{EncoderFrame, PlantTruth};
use sim_plant::Plant;

const RES: f64 = 1e-6;

fn disturbed(sigma: f64, tau: f64, seed: u64) -> SimSettings {
    SimSettings {
        input_disturbance: sigma,
        input_disturbance_correlation_s: tau,
        seed,
        ..Default::default()
    }
}

#[test]
fn propagation_under_the_held_disturbance_is_exact() {
    // y'' = 2 (u + d); tau = 8 ms gives a 1 ms grid.
    let g = 2.0;
    let desc = double_integrator(RES, g, 0.0, 0.0, disturbed(0.05, 8e-3, 5));
    let mut plant = Plant::new(&desc).unwrap();
    let mut frame = EncoderFrame::default();
    let mut truth = PlantTruth::default();
    let u = 0.01;
    plant.set_input(&[u]);
    let (mut y, mut v) = (0.0f64, 0.0f64);
    let h = 1e-3;
    let mut seen_edges = 0;
    for k in 1..=400u64 {
        // The value held over [k-1, k) ms, read at the start of the interval.
        let a = g * (u + plant.input_disturbance()[0]);
        let y_start = y;
        // Advance in two uneven frames: the grid, not the frames, sets the
        // pieces.
        for a_ in frame.axes.iter_mut() {
            a_.clear_edges();
        }
        plant.advance_to((k - 1) * 1_000_000 + 370_001, &mut frame);
        plant.advance_to(k * 1_000_000, &mut frame);
        y += v * h + 0.5 * a * h * h;
        v += a * h;
        plant.truth(&mut truth);
        assert!(
            (truth.y[0] - y).abs() <= 1e-12 * (1.0 + y.abs() / RES) * RES,
            "tick {k}: {} vs {y}",
            truth.y[0]
        );
        assert!((truth.v[0] - v).abs() <= 1e-12 + 1e-9 * v.abs());
        // Every edge of this interval sits where the parabola crosses its
        // boundary.
        for e in frame.axes[0].edges() {
            let t = e.t_ns as f64 * 1e-9 - (k - 1) as f64 * h;
            let pos = y_start + (v - a * h) * t + 0.5 * a * t * t;
            let boundary = if pos > y_start {
                e.count as f64 * RES
            } else {
                (e.count + 1) as f64 * RES
            };
            assert!(
                (pos - boundary).abs() < 1e-3 * RES,
                "tick {k}: edge to {} at {} ns, parabola {pos}",
                e.count,
                e.t_ns
            );
            seen_edges += 1;
        }
    }
    assert!(
        seen_edges > 20,
        "the disturbance moved the stage: {seen_edges} edges"
    );
}

#[test]
fn statistics_are_the_configured_std_and_correlation_time() {
    let (sigma, tau) = (0.02, 8e-3);
    let desc = double_integrator(RES, 1.0, 0.0, 0.0, disturbed(sigma, tau, 11));
    let mut plant = Plant::new(&desc).unwrap();
    let mut frame = EncoderFrame::default();
    let n = 80_000;
    let mut d = Vec::with_capacity(n);
    for k in 1..=n as u64 {
        // Keep the stage near 0 so the run stays cheap.
        plant.set_state(&[0.0, 0.0]);
        plant.advance_to(k * 1_000_000, &mut frame);
        d.push(plant.input_disturbance()[0]);
    }
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
    let lag = 8; // one correlation time of 1 ms grid steps
    let cov = d
        .windows(lag + 1)
        .map(|w| (w[0] - mean) * (w[lag] - mean))
        .sum::<f64>()
        / (n - lag) as f64;
    // 80k samples, 10k correlation times: a few per cent of sampling error.
    assert!(
        (var.sqrt() / sigma - 1.0).abs() < 0.05,
        "std {}",
        var.sqrt()
    );
    assert!(mean.abs() < 0.05 * sigma, "mean {mean}");
    let rho = cov / var;
    assert!(
        (rho - (-1.0f64).exp()).abs() < 0.05,
        "correlation at tau {rho}"
    );
    // Held: constant inside a grid interval.
    let before = plant.input_disturbance()[0];
    plant.advance_to(n as u64 * 1_000_000 + 999_999, &mut frame);
    assert_eq!(plant.input_disturbance()[0], before);
}

fn run(desc: &PlantDescription) -> Vec<(u64, i64)> {
    let mut plant = Plant::new(desc).unwrap();
    let mut frame = EncoderFrame::default();
    let mut out = Vec::new();
    for k in 1..=300u64 {
        plant.set_input(&[0.02 * ((k as f64) * 0.02).sin()]);
        for a in frame.axes.iter_mut() {
            a.clear_edges();
        }
        plant.advance_to(k * 1_000_000, &mut frame);
        out.extend(frame.axes[0].edges().iter().map(|e| (e.t_ns, e.count)));
    }
    out
}

#[test]
fn reproducible_per_seed_and_off_at_zero() {
    let mass = |sim| run(&double_integrator(RES, 1.0, 0.0, 0.0, sim));
    let a = mass(disturbed(0.01, 5e-3, 7));
    let b = mass(disturbed(0.01, 5e-3, 7));
    let c = mass(disturbed(0.01, 5e-3, 8));
    assert!(!a.is_empty());
    assert_eq!(a, b);
    assert_ne!(a, c);
    // Zero disturbance is the plant without the key, edge for edge.
    let off = mass(disturbed(0.0, 5e-3, 7));
    let plain = mass(SimSettings {
        seed: 7,
        ..Default::default()
    });
    assert_eq!(off, plain);
    assert_ne!(off, a);
}

#[test]
fn bad_disturbance_settings_are_named() {
    let base = r#"
        name = "mass"
        [model]
        a = [[0.0, 1.0], [0.0, 0.0]]
        b = [[0.0], [1.0]]
        c = [[1.0, 0.0]]
        [[input]]
        name = "u"
        limit = 1.0
        [[output]]
        name = "x"
        resolution = 1e-6
        [sim]
    "#;
    let ok = PlantDescription::from_toml_str(&format!(
        "{base}input-disturbance = 0.01\ninput-disturbance-correlation-s = 0.02\n"
    ))
    .unwrap();
    assert_eq!(ok.sim.input_disturbance, 0.01);
    let e = PlantDescription::from_toml_str(&format!("{base}input-disturbance = -1.0\n"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sim.input-disturbance") && e.contains(">= 0"),
        "{e}"
    );
    let e =
        PlantDescription::from_toml_str(&format!("{base}input-disturbance-correlation-s = 0.0\n"))
            .unwrap_err()
            .to_string();
    assert!(
        e.contains("sim.input-disturbance-correlation-s") && e.contains("1e-5"),
        "{e}"
    );
}
