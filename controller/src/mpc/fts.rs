//! The dual-stage fast tool servo of chapter 3 (section 3.1): its settings
//! (`[governor.fts]` in the controller configuration, see
//! `config/controller-fts.toml`), the limits of eq. 3.4, and the closed-loop
//! "whole system" of eq. 3.2 that the FF-MPC predicts.
//!
//! Stage `s` of `[[governor.fts.stage]]` is one loop of the master-slave
//! cascade (slowest first) on plant axis `axis` (input = output = axis, as
//! the daemon's PID pairs them), with robust law `[[feedback.axis]]` of that
//! axis and the stage's limits.
//!
//! Whole system, per sample, for the active stages `s = 0..S`:
//!
//! ```text
//! inputs  w = [ff_0 .. ff_S-1, r, d_0 .. d_S-1]   (u3, u4, r of eq. 3.2 and
//!                                                   the repetitive outputs)
//! outputs y = [y_0 .. y_S-1, u_0 .. u_S-1]        (y1, y2, y3, y4 of eq. 3.2:
//!                                                   positions, then drives)
//! ```
//!
//! with `e_s = r - sum_(t<=s) y_t`, `u_s = K_s(e_s + d_s) + ff_s` (the
//! repetitive output `d_s` enters the law's input, plug-in repetitive
//! control), the plant discretised exactly (zero-order hold, as the
//! sim-plant propagates it) and `K_s` the daemon's discrete PID
//! ([`super::loops::StageLaw`]).

use std::path::Path;

use nalgebra::{DMatrix, DVector};
use serde::Deserialize;
use shared_msgs::plant::{Discrete, PlantDescription};

use super::loops::{Repetitive, StageLaw};
use super::profile::{PistonProfile, read_profile};
use crate::config::{ConfigError, ControllerConfig, invalid};
use crate::feedback::PidGains;

/// Optional repetitive compensator of a stage (`[governor.fts.stage.repetitive]`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RepetitiveConfig {
    /// Samples per period (spindle revolution).
    pub period: usize,
    /// Learning gain, 0 < gain < 2.
    pub gain: f64,
    /// Phase lead, samples.
    #[serde(default)]
    pub lead: usize,
    /// Zero-phase FIR robustness filter, odd length, unit sum.
    #[serde(default = "default_q")]
    pub q: Vec<f64>,
}

fn default_q() -> Vec<f64> {
    vec![0.25, 0.5, 0.25]
}

/// One loop of the cascade and the limits of its actuator
/// (`[[governor.fts.stage]]`).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct StageConfig {
    /// Name in reports.
    pub name: String,
    /// Plant axis: the input this loop drives and the output it measures.
    pub axis: usize,
    /// Acceleration limit `a`, length/s^2.
    pub acceleration_limit: Option<f64>,
    /// Velocity limit `v`, length/s.
    pub velocity_limit: Option<f64>,
    /// Stroke limit `d`, length.
    pub stroke_limit: Option<f64>,
    /// Mean-position limit `m`, length.
    pub mean_limit: Option<f64>,
    /// Drive current limit `i2`, A (needs `amplifier-gain`, `capacitance`).
    pub current_limit: Option<f64>,
    /// Amplifier gain `Kp`.
    pub amplifier_gain: Option<f64>,
    /// Actuator capacitance `Cp`, F.
    pub capacitance: Option<f64>,
    /// Optional repetitive compensator.
    pub repetitive: Option<RepetitiveConfig>,
}

/// FF-MPC settings (section 3.2), `[governor.fts.ffmpc]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct FfMpcConfig {
    /// Horizon `n`.
    pub horizon: usize,
    /// Look-ahead delay `n_d` of eq. 3.7.
    pub look_ahead: usize,
    /// Fraction by which the QP tightens every limit.
    pub margin: f64,
    /// Input regularisation (cost units per V^2; errors are in um).
    pub input_weight: f64,
    /// Linear penalty of a unit slack (one limit's worth of violation).
    pub slack_penalty: f64,
    /// Iteration cap of the on-line solver per tick.
    pub max_iterations: u32,
    /// Feasibility and gap tolerance of the on-line solver (scaled QP).
    pub tolerance: f64,
    /// Iterative-refinement steps per Newton solve of the on-line solver.
    pub refine_steps: u32,
}

impl Default for FfMpcConfig {
    fn default() -> Self {
        Self {
            horizon: 20,
            look_ahead: 2,
            margin: 0.02,
            input_weight: 0.1,
            slack_penalty: 1e3,
            max_iterations: 50,
            tolerance: 1e-8,
            refine_steps: 0,
        }
    }
}

/// `[governor.fts]`: the fast tool servo's cascade, limits, profile and
/// FF-MPC (read by the governor kinds `fts-feedback` and `ffmpc`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct FtsSettings {
    /// `"piston"` (figure 3.4, 0.4 s), `"short"` (its 40 ms test form) or a
    /// file of samples at the loop period (see
    /// [`super::profile::read_profile`]; relative to the working directory).
    pub profile: String,
    /// Window of the mean-position filter `H_m`, samples.
    pub mean_window: usize,
    /// The loops, slowest first.
    pub stage: Vec<StageConfig>,
    /// FF-MPC settings.
    pub ffmpc: FfMpcConfig,
}

impl Default for FtsSettings {
    fn default() -> Self {
        Self {
            profile: "piston".into(),
            mean_window: 1000,
            stage: Vec::new(),
            ffmpc: FfMpcConfig::default(),
        }
    }
}

/// A limited quantity of one stage (the rows of eq. 3.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// Second difference of the position / dt^2 (`H_a`).
    Acceleration,
    /// First difference of the position / dt (`H_v`).
    Velocity,
    /// Position.
    Stroke,
    /// Moving mean of the position (`H_m`).
    Mean,
    /// Drive signal before the clamp.
    Drive,
    /// First difference of the drive / dt (`v2 = i2 / (Kp Cp)`).
    DriveRate,
}

impl Quantity {
    /// Stable key for reports.
    pub fn key(self) -> &'static str {
        match self {
            Self::Acceleration => "acceleration",
            Self::Velocity => "velocity",
            Self::Stroke => "stroke",
            Self::Mean => "mean",
            Self::Drive => "drive",
            Self::DriveRate => "drive_rate",
        }
    }
}

/// A limit on one stage's quantity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limit {
    /// Stage index (in the settings).
    pub stage: usize,
    /// What is limited.
    pub quantity: Quantity,
    /// `|quantity| <= value`.
    pub value: f64,
}

/// One active loop: its plant axis and its law.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopStage {
    /// Plant axis (input = output).
    pub axis: usize,
    /// Robust law.
    pub law: StageLaw,
}

/// Validated FTS settings with the plant, the loop period and the robust
/// laws of the controller configuration.
#[derive(Clone, Debug)]
pub struct FtsConfig {
    /// The plant.
    pub plant: PlantDescription,
    /// Sampling period, s.
    pub dt: f64,
    /// Loops, slowest first.
    pub stages: Vec<StageConfig>,
    /// `[[feedback.axis]]`, one per plant axis.
    pub gains: Vec<PidGains>,
    /// The profile source (`governor.fts.profile`).
    pub profile: String,
    /// Window of the mean filter, samples.
    pub mean_window: usize,
    /// FF-MPC settings.
    pub ffmpc: FfMpcConfig,
}

/// A controller and a plant file could not be used together.
#[derive(Debug, thiserror::Error)]
pub enum FtsFileError {
    /// The controller configuration file.
    #[error(transparent)]
    Controller(#[from] crate::config::ConfigFileError),
    /// The plant description file.
    #[error(transparent)]
    Plant(#[from] shared_msgs::plant::PlantFileError),
    /// The `[governor.fts]` settings against that plant.
    #[error("{path}: {source}")]
    Settings {
        /// Controller file.
        path: String,
        /// What is wrong.
        source: ConfigError,
    },
}

impl FtsConfig {
    /// Check `[governor.fts]` of `ctrl` against `plant`; errors name the key.
    pub fn new(ctrl: &ControllerConfig, plant: &PlantDescription) -> Result<Self, ConfigError> {
        let f = &ctrl.governor.fts;
        let (_, m, p) = plant.dims();
        let bad = |key: String, value: String, allowed: &str| invalid(key, value, allowed);
        if m != p {
            return Err(bad(
                "governor.fts".into(),
                format!("plant {:?} with {m} inputs and {p} outputs", plant.name),
                "a plant with one input per output (stage axis i drives input i, measures output i)",
            ));
        }
        if ctrl.feedback.axis.len() != p {
            return Err(bad(
                "feedback.axis".into(),
                format!("{} tables", ctrl.feedback.axis.len()),
                &format!("one per plant output ({p})"),
            ));
        }
        if f.stage.is_empty() || f.stage.len() > 2 {
            return Err(bad(
                "governor.fts.stage".into(),
                format!("{} tables", f.stage.len()),
                "one or two [[governor.fts.stage]] tables (single or dual stage)",
            ));
        }
        for (i, s) in f.stage.iter().enumerate() {
            let key = |k: &str| format!("governor.fts.stage[{i}].{k}");
            if s.axis >= p || f.stage[..i].iter().any(|o| o.axis == s.axis) {
                return Err(bad(
                    key("axis"),
                    s.axis.to_string(),
                    &format!("a plant axis below {p}, one per stage"),
                ));
            }
            for (k, v) in [
                ("acceleration-limit", s.acceleration_limit),
                ("velocity-limit", s.velocity_limit),
                ("stroke-limit", s.stroke_limit),
                ("mean-limit", s.mean_limit),
                ("current-limit", s.current_limit),
                ("amplifier-gain", s.amplifier_gain),
                ("capacitance", s.capacitance),
            ] {
                if let Some(v) = v
                    && !(v.is_finite() && v > 0.0)
                {
                    return Err(bad(key(k), v.to_string(), "a finite number > 0"));
                }
            }
            if s.current_limit.is_some() && (s.amplifier_gain.is_none() || s.capacitance.is_none())
            {
                return Err(bad(
                    key("current-limit"),
                    "set".into(),
                    "needs amplifier-gain and capacitance too (v2 = i2 / (Kp Cp))",
                ));
            }
            if let Some(r) = &s.repetitive
                && let Err(e) = Repetitive::new(r.period, r.lead, r.gain, &r.q, f.ffmpc.horizon + 1)
            {
                return Err(bad(
                    key("repetitive"),
                    e.to_string(),
                    "a causal compensator",
                ));
            }
        }
        if f.mean_window < 2 {
            return Err(bad(
                "governor.fts.mean-window".into(),
                f.mean_window.to_string(),
                ">= 2 samples",
            ));
        }
        let c = &f.ffmpc;
        let key = |k: &str| format!("governor.fts.ffmpc.{k}");
        if !(2..=200).contains(&c.horizon) {
            return Err(bad(key("horizon"), c.horizon.to_string(), "2 to 200"));
        }
        if c.look_ahead >= c.horizon {
            return Err(bad(
                key("look-ahead"),
                c.look_ahead.to_string(),
                "0 to horizon - 1",
            ));
        }
        if !(c.margin.is_finite() && (0.0..0.5).contains(&c.margin)) {
            return Err(bad(
                key("margin"),
                c.margin.to_string(),
                "0 <= margin < 0.5",
            ));
        }
        for (k, v) in [
            ("input-weight", c.input_weight),
            ("slack-penalty", c.slack_penalty),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key(k), v.to_string(), "a finite number > 0"));
            }
        }
        if !(1..=1000).contains(&c.max_iterations) {
            return Err(bad(
                key("max-iterations"),
                c.max_iterations.to_string(),
                "1 to 1000",
            ));
        }
        if c.refine_steps > 20 {
            return Err(bad(
                key("refine-steps"),
                c.refine_steps.to_string(),
                "0 to 20",
            ));
        }
        if !(c.tolerance.is_finite() && c.tolerance > 0.0 && c.tolerance < 1e-2) {
            return Err(bad(
                key("tolerance"),
                c.tolerance.to_string(),
                "0 < tolerance < 0.01",
            ));
        }
        Ok(Self {
            plant: plant.clone(),
            dt: 1.0 / ctrl.loop_.rate_hz,
            stages: f.stage.clone(),
            gains: ctrl.feedback.axis.clone(),
            profile: f.profile.clone(),
            mean_window: f.mean_window,
            ffmpc: c.clone(),
        })
    }

    /// Read a controller configuration and a plant description and check
    /// them together.
    pub fn from_files(controller: &Path, plant: &Path) -> Result<Self, FtsFileError> {
        let ctrl = ControllerConfig::from_file(controller)?;
        let plant = PlantDescription::from_file(plant)?;
        Self::new(&ctrl, &plant).map_err(|source| FtsFileError::Settings {
            path: controller.display().to_string(),
            source,
        })
    }

    /// The profile, one sample per period.
    pub fn profile(&self) -> Result<Vec<f64>, ConfigError> {
        match self.profile.as_str() {
            "piston" => Ok(PistonProfile::piston().sample(self.dt)),
            "short" => Ok(PistonProfile::short().sample(self.dt)),
            file => read_profile(Path::new(file), self.dt).map_err(|e| {
                invalid(
                    "governor.fts.profile",
                    format!("{file:?}"),
                    format!("\"piston\", \"short\" or a readable profile file ({e})"),
                )
            }),
        }
    }

    /// Exact ZOH discretisation of the plant at the loop rate.
    pub fn discrete_plant(&self) -> Discrete {
        self.plant.model.zoh(self.dt)
    }

    /// Every limit of stage `s`, the drive limit from the plant description.
    pub fn limits(&self, s: usize) -> Vec<Limit> {
        let st = &self.stages[s];
        let mut out = Vec::new();
        let mut push = |quantity, v: Option<f64>| {
            if let Some(value) = v {
                out.push(Limit {
                    stage: s,
                    quantity,
                    value,
                });
            }
        };
        push(Quantity::Acceleration, st.acceleration_limit);
        push(Quantity::Velocity, st.velocity_limit);
        push(Quantity::Stroke, st.stroke_limit);
        push(Quantity::Mean, st.mean_limit);
        push(Quantity::Drive, Some(self.plant.inputs[st.axis].limit));
        // eq. 3.4: v2 = i2 / (Kp Cp), a limit on the drive's rate of change.
        push(
            Quantity::DriveRate,
            st.current_limit
                .zip(st.amplifier_gain.zip(st.capacitance))
                .map(|(i, (k, c))| i / (k * c)),
        );
        out
    }

    /// The loops of the selected stages (indices into `stages`, slowest
    /// first).
    pub fn loop_stages(&self, active: &[usize]) -> Vec<LoopStage> {
        active
            .iter()
            .map(|&s| {
                let axis = self.stages[s].axis;
                LoopStage {
                    axis,
                    law: StageLaw::pid(&self.gains[axis], self.dt),
                }
            })
            .collect()
    }

    /// The repetitive compensators of the selected stages, at rest.
    pub fn repetitive(&self, active: &[usize]) -> Vec<Option<Repetitive>> {
        active
            .iter()
            .map(|&s| {
                self.stages[s].repetitive.as_ref().map(|r| {
                    Repetitive::new(r.period, r.lead, r.gain, &r.q, self.ffmpc.horizon + 1)
                        .expect("validated at load")
                })
            })
            .collect()
    }

    /// The closed-loop whole system of eq. 3.2 for the selected stages.
    pub fn whole_system(&self, active: &[usize]) -> WholeSystem {
        WholeSystem::new(&self.discrete_plant(), &self.loop_stages(active))
    }
}

/// The discrete closed loop (plant + cascade) with inputs
/// `[ff_0.., r, d_0..]` and outputs `[y_0.., u_0..]` (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct WholeSystem {
    /// State matrix (plant states first, then each law's).
    pub a: DMatrix<f64>,
    /// Input matrix.
    pub b: DMatrix<f64>,
    /// Output matrix.
    pub c: DMatrix<f64>,
    /// Feedthrough.
    pub d: DMatrix<f64>,
    /// Active stages.
    pub stages: usize,
    /// Plant states (the first rows of the state).
    pub plant_states: usize,
}

impl WholeSystem {
    /// Compose plant and cascade (the repetitive parts enter as inputs `d`).
    pub fn new(plant: &Discrete, stages: &[LoopStage]) -> Self {
        let np = plant.ad.nrows();
        let ns = stages.len();
        let n = np + stages.iter().map(|s| s.law.order()).sum::<usize>();
        let mw = 2 * ns + 1;
        let r_col = ns;
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, mw);
        let mut c = DMatrix::zeros(2 * ns, n);
        let mut d = DMatrix::zeros(2 * ns, mw);
        a.view_mut((0, 0), (np, np)).copy_from(&plant.ad);
        // Error rows over [x; w], accumulated stage by stage.
        let mut ex = DVector::<f64>::zeros(n);
        let mut ew = DVector::<f64>::zeros(mw);
        ew[r_col] = 1.0;
        let mut off = np;
        for (s, st) in stages.iter().enumerate() {
            for j in 0..np {
                ex[j] -= plant.c[(st.axis, j)];
            }
            let (law, k) = (&st.law, st.law.order());
            // The law sees e_s + d_s (plug-in repetitive control):
            // u_s = C_s xc_s + D_s (e_s + d_s) + ff_s
            let mut inw = ew.clone();
            inw[ns + 1 + s] += 1.0;
            let mut ux = &ex * law.d;
            for j in 0..k {
                ux[off + j] += law.c[j];
            }
            let mut uw = &inw * law.d;
            uw[s] += 1.0;
            // plant: x+ += B_(axis) u_s
            let bcol = plant.bd.column(st.axis);
            a.view_mut((0, 0), (np, n)).ger(1.0, &bcol, &ux, 1.0);
            b.view_mut((0, 0), (np, mw)).ger(1.0, &bcol, &uw, 1.0);
            // law: xc+ = A_s xc + B_s (e_s + d_s)
            if k > 0 {
                a.view_mut((off, off), (k, k)).copy_from(&law.a);
                a.view_mut((off, 0), (k, n)).ger(1.0, &law.b, &ex, 1.0);
                b.view_mut((off, 0), (k, mw)).ger(1.0, &law.b, &inw, 1.0);
            }
            for j in 0..np {
                c[(s, j)] = plant.c[(st.axis, j)];
            }
            c.row_mut(ns + s).copy_from(&ux.transpose());
            d.row_mut(ns + s).copy_from(&uw.transpose());
            off += k;
        }
        Self {
            a,
            b,
            c,
            d,
            stages: ns,
            plant_states: np,
        }
    }

    /// States.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
}

/// Transmission zeros of the SISO discrete channel `input -> output` of a
/// strictly proper system with `C B != 0`: the non-zero eigenvalues of
/// `A - B (C B)^-1 C A` (whose spectrum is the zeros plus one at 0, `C` being
/// a left eigenvector for 0). Returns `None` if `C B` vanishes.
pub fn siso_zeros(
    plant: &Discrete,
    input: usize,
    output: usize,
) -> Option<Vec<nalgebra::Complex<f64>>> {
    let b = plant.bd.column(input).into_owned();
    let c = plant.c.row(output).into_owned();
    let cb = (&c * &b)[(0, 0)];
    let ca = &c * &plant.ad;
    if cb.abs() < f64::MIN_POSITIVE {
        return None;
    }
    // Restrict to the controllable and observable part: drop states the
    // channel never touches (block-diagonal plants) by keeping those reached
    // from B and seen by C through A's sparsity pattern.
    let n = plant.ad.nrows();
    let mut keep = vec![false; n];
    for i in 0..n {
        if b[i] != 0.0 {
            keep[i] = true;
        }
    }
    for _ in 0..n {
        for i in 0..n {
            for j in 0..n {
                if keep[j] && plant.ad[(i, j)] != 0.0 {
                    keep[i] = true;
                }
            }
        }
    }
    let idx: Vec<usize> = (0..n).filter(|i| keep[*i]).collect();
    let k = idx.len();
    let m = DMatrix::from_fn(k, k, |i, j| {
        plant.ad[(idx[i], idx[j])] - b[idx[i]] * ca[(0, idx[j])] / cb
    });
    let mut z: Vec<_> = m.complex_eigenvalues().iter().copied().collect();
    // Drop the structural eigenvalue at 0 (the smallest in magnitude).
    z.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
    z.remove(0);
    Some(z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::feedback::Pid;

    pub(crate) fn preset() -> FtsConfig {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        FtsConfig::from_files(&root.join("controller-fts.toml"), &root.join("fts.toml")).unwrap()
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
                (if i == j { z } else { Complex::new(0.0, 0.0) })
                    - Complex::new(plant.ad[(i, j)], 0.0)
            });
            let b = DVector::<Complex<f64>>::from_fn(n, |i, _| {
                Complex::new(plant.bd[(i, st.axis)], 0.0)
            });
            let x = m.lu().solve(&b).unwrap();
            (0..n).fold(Complex::new(0.0, 0.0), |a, i| {
                a + Complex::new(plant.c[(st.axis, i)], 0.0) * x[i]
            })
        };
        let l = |f: f64| st.law.response(f, cfg.dt) * p(f);
        let (mut lo, mut hi) = (1.0, 4000.0);
        for _ in 0..60 {
            let mid = (lo * hi as f64).sqrt();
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
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let plant = PlantDescription::from_file(&root.join("fts.toml")).unwrap();
        let text = std::fs::read_to_string(root.join("controller-fts.toml")).unwrap();
        let err = |from: &str, to: &str| {
            assert!(text.contains(from), "preset has {from:?}");
            let c = ControllerConfig::from_toml_str(&text.replacen(from, to, 1)).unwrap();
            FtsConfig::new(&c, &plant).unwrap_err().to_string()
        };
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
        let mut c = ControllerConfig::from_toml_str(&text).unwrap();
        c.governor.fts.profile = "/nonexistent/profile.txt".into();
        let e = FtsConfig::new(&c, &plant)
            .unwrap()
            .profile()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("governor.fts.profile") && e.contains("piston"),
            "{e}"
        );
    }
}
