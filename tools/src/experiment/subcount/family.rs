//! A seeded family of generated stages for the robustness sweep (issue 16):
//! `tools experiment subcount --family N --seed S`.
//!
//! Stage `i` of seed `S` is drawn from its own generator (seed
//! `S * 1000 + i`), so a stage does not change when `N` does. Each stage:
//!
//! * 1 to 3 axes, each a mass `m` (1 to 10 kg, log-uniform) with its own
//!   spring: `k/m = +-(2 pi f)^2`, `f` 1 to 20 Hz; 30 % of the axes have a
//!   negative spring (PILM-like, open-loop unstable, `f` 1 to 5 Hz) that
//!   only the feedback stabilises; damping ratio 0.01 to 0.8 (log-uniform);
//! * coupling: off-diagonal springs of up to 15 % of the geometric mean of
//!   the diagonal ones, and each motor pushing the other axes by up to 10 %;
//! * one encoder per axis, all of one resolution, 0.1 to 10 um
//!   (log-uniform); frames at 1 to 20 kHz (log-uniform); timestamp jitter
//!   0 to 100 ns; 1 nm head noise;
//! * the stage the sim-plant emulates differs from the model the
//!   estimators and the PID get: every spring, damper and motor constant
//!   off by up to 3 %, and an input disturbance of 0.1 % of the input
//!   limit (correlation 20 ms).
//!
//! **The PID rule** (per axis, decoupling none, continuous gains as in
//! `[feedback]`): with `b` the axis's acceleration per volt, `s = k/m` and
//! the crossover `wc = 2 pi 30 Hz` (a tenth of the 1 kHz loop's Nyquist
//! rate, three times the fastest unstable pole),
//! `kp = (wc^2 + max(0, -s)) / b` (the proportional spring first cancels a
//! negative one), `kd = 1.4 wc / b` (damping ratio 0.7 at the crossover)
//! and `ki = kp wc / 10` (integral corner a decade below).

use controller::config::ControllerConfig;
use nalgebra::DMatrix;
use shared_msgs::plant::{InputSpec, OutputSpec, PlantDescription, SimSettings, StateSpace};

use super::{Setup, SubcountError};

/// Most stages one `--family` run may ask for.
pub const MAX_FAMILY: usize = 1000;

/// The PID's crossover, rad/s (see the module docs).
const CROSSOVER: f64 = 2.0 * core::f64::consts::PI * 30.0;

/// Input limit of every generated motor, V.
const INPUT_LIMIT: f64 = 10.0;

/// splitmix64: small, seeded, good enough to draw stage parameters.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform on [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    fn log_uniform(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.unit()).exp()
    }
}

/// What one generated stage is, for the table and the JSON.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StageSummary {
    /// `family-S-i`.
    pub name: String,
    /// Axes (degrees of freedom).
    pub axes: usize,
    /// Encoder resolution, um.
    pub resolution_um: f64,
    /// Encoder frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Per axis, `k/m` in 1/s^2 (negative: open-loop unstable).
    pub stiffness_per_mass: Vec<f64>,
    /// Per axis, the damping ratio.
    pub damping_ratio: Vec<f64>,
}

/// Stage `index` of the family of `seed`: the model, the stage as built
/// and its PID, and what it is.
pub fn generate(seed: u64, index: usize) -> Result<(Setup, StageSummary), SubcountError> {
    let mut rng = Rng(seed.wrapping_mul(1000).wrapping_add(index as u64));
    let n = 1 + (rng.next_u64() % 3) as usize;
    let mass: Vec<f64> = (0..n).map(|_| rng.log_uniform(1.0, 10.0)).collect();
    let s: Vec<f64> = (0..n)
        .map(|_| {
            if rng.unit() < 0.3 {
                -(2.0 * core::f64::consts::PI * rng.log_uniform(1.0, 5.0)).powi(2)
            } else {
                (2.0 * core::f64::consts::PI * rng.log_uniform(1.0, 20.0)).powi(2)
            }
        })
        .collect();
    let zeta: Vec<f64> = (0..n).map(|_| rng.log_uniform(0.01, 0.8)).collect();
    // Acceleration per volt: 200 to 500 m/s^2 at the limit.
    let accel: Vec<f64> = (0..n)
        .map(|_| rng.uniform(200.0, 500.0) / INPUT_LIMIT)
        .collect();
    let mut k = DMatrix::<f64>::zeros(n, n);
    let mut d = DMatrix::<f64>::zeros(n, n);
    let mut g = DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        k[(i, i)] = s[i] * mass[i];
        d[(i, i)] = 2.0 * zeta[i] * s[i].abs().sqrt() * mass[i];
        g[(i, i)] = accel[i] * mass[i];
    }
    for i in 0..n {
        for j in 0..n {
            if i != j {
                let kk = (k[(i, i)] * k[(j, j)]).abs().sqrt();
                k[(i, j)] = rng.uniform(-0.15, 0.15) * kk;
                g[(i, j)] = rng.uniform(-0.1, 0.1) * g[(j, j)];
            }
        }
    }
    // Symmetric coupling springs.
    let k = (&k + k.transpose()) * 0.5;
    let resolution = rng.log_uniform(0.1e-6, 10e-6);
    let frame_rate_hz = rng.log_uniform(1e3, 2e4);
    let jitter = rng.uniform(0.0, 100.0);
    let model = description(
        format!("family-{seed}-{index}"),
        &mass,
        &k,
        &d,
        &g,
        resolution,
        SimSettings {
            frame_rate_hz,
            position_noise: 1e-9,
            timestamp_jitter_ns: jitter,
            seed: seed.wrapping_add(index as u64),
            ..SimSettings::default()
        },
    );
    let mut err = |m: &DMatrix<f64>| m.map(|v| v * (1.0 + rng.uniform(-0.03, 0.03)));
    let (ks, ds, gs) = (err(&k), err(&d), err(&g));
    let mut stage = description(
        format!("family-{seed}-{index} (as built)"),
        &mass,
        &ks,
        &ds,
        &gs,
        resolution,
        model.sim.clone(),
    );
    stage.sim.input_disturbance = 1e-3 * INPUT_LIMIT;
    let controller = ControllerConfig::from_toml_str(&pid_toml(&s, &accel)).map_err(|e| {
        SubcountError::Family(format!("stage {index}: the generated PID is invalid: {e}"))
    })?;
    let summary = StageSummary {
        name: model.name.clone(),
        axes: n,
        resolution_um: resolution * 1e6,
        frame_rate_hz,
        stiffness_per_mass: s,
        damping_ratio: zeta,
    };
    let setup = Setup {
        model,
        stage,
        controller,
        controller_path: format!("generated PID of {}", summary.name),
    };
    Ok((setup, summary))
}

/// `M q'' + D q' + K q = G u`, `y = q`.
fn description(
    name: String,
    mass: &[f64],
    k: &DMatrix<f64>,
    d: &DMatrix<f64>,
    g: &DMatrix<f64>,
    resolution: f64,
    sim: SimSettings,
) -> PlantDescription {
    let n = mass.len();
    let mut a = DMatrix::<f64>::zeros(2 * n, 2 * n);
    let mut b = DMatrix::<f64>::zeros(2 * n, n);
    let mut c = DMatrix::<f64>::zeros(n, 2 * n);
    for i in 0..n {
        a[(i, n + i)] = 1.0;
        c[(i, i)] = 1.0;
        for j in 0..n {
            a[(n + i, j)] = -k[(i, j)] / mass[i];
            a[(n + i, n + j)] = -d[(i, j)] / mass[i];
            b[(n + i, j)] = g[(i, j)] / mass[i];
        }
    }
    PlantDescription {
        name,
        length_unit: "m".into(),
        input_unit: "V".into(),
        model: StateSpace {
            a,
            b,
            c,
            d: DMatrix::zeros(n, n),
        },
        inputs: (0..n)
            .map(|i| InputSpec {
                name: format!("motor{i}"),
                limit: INPUT_LIMIT,
            })
            .collect(),
        outputs: (0..n)
            .map(|i| OutputSpec {
                name: format!("encoder{i}"),
                resolution,
                max_velocity: None,
            })
            .collect(),
        sim,
    }
}

/// The controller configuration with the module docs' PID per axis.
fn pid_toml(s: &[f64], accel: &[f64]) -> String {
    let wc = CROSSOVER;
    let mut t = String::from(
        "[loop]\nrate-hz = 1000.0\n\n[estimator]\nkind = \"continuity_pos_vel\"\n\n[feedback]\ndecoupling = \"none\"\n",
    );
    for (s, b) in s.iter().zip(accel) {
        let kp = (wc * wc + (-s).max(0.0)) / b;
        let kd = 1.4 * wc / b;
        let ki = kp * wc / 10.0;
        t.push_str(&format!(
            "\n[[feedback.axis]]\nkp = {kp:e}\nki = {ki:e}\nkd = {kd:e}\n"
        ));
    }
    t
}
