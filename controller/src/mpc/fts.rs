//! The dual-stage fast tool servo of chapter 3: its controller preset
//! (`config/fts-controller.toml`), the loops built from it, and the
//! closed-loop "whole system" of eq. 3.2 that the FF-MPC predicts.
//!
//! Whole system, per sample, for the active stages `s = 0..S` (slowest
//! first):
//!
//! ```text
//! inputs  w = [ff_0 .. ff_S-1, r, d_0 .. d_S-1]   (u3, u4, r of eq. 3.2 and
//!                                                   the repetitive outputs)
//! outputs y = [y_0 .. y_S-1, u_0 .. u_S-1]        (y1, y2, y3, y4 of eq. 3.2:
//!                                                   positions, then drives)
//! ```
//!
//! with `e_s = r - sum_(t<=s) y_t`, `u_s = K_s(e_s) + d_s + ff_s`, the plant
//! discretised exactly (zero-order hold) and the laws by Tustin.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};
use serde::Deserialize;
use shared_msgs::plant::{Discrete, PlantDescription};

use super::loops::{Cascade, Repetitive, Siso, Stage};

/// Anything wrong with the FTS controller preset.
#[derive(Debug, thiserror::Error)]
pub enum FtsConfigError {
    /// File could not be read.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// File.
        path: String,
        /// OS message.
        reason: String,
    },
    /// TOML syntax, unknown key or wrong type.
    #[error("{path}: {reason}")]
    Syntax {
        /// File.
        path: String,
        /// Parser message.
        reason: String,
    },
    /// A value outside its range.
    #[error("{path}: `{key}` = {value}: {allowed}")]
    Invalid {
        /// File.
        path: String,
        /// Dotted key.
        key: String,
        /// Value as given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The plant description named by `plant` is wrong.
    #[error(transparent)]
    Plant(#[from] shared_msgs::plant::PlantFileError),
}

/// Optional repetitive compensator of a stage.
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

/// One loop of the cascade and the limits of its actuator.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct StageConfig {
    /// Name in reports.
    pub name: String,
    /// Plant input driven.
    pub input: usize,
    /// Plant output measured.
    pub output: usize,
    /// Robust law numerator, descending powers of s (V per length unit).
    pub num: Vec<f64>,
    /// Robust law denominator, descending powers of s.
    pub den: Vec<f64>,
    /// Acceleration limit `a`, length/s^2.
    #[serde(default)]
    pub acceleration_limit: Option<f64>,
    /// Velocity limit `v`, length/s.
    #[serde(default)]
    pub velocity_limit: Option<f64>,
    /// Stroke limit `d`, length.
    #[serde(default)]
    pub stroke_limit: Option<f64>,
    /// Mean-position limit `m`, length.
    #[serde(default)]
    pub mean_limit: Option<f64>,
    /// Drive current limit `i2`, A (needs `amplifier-gain`, `capacitance`).
    #[serde(default)]
    pub current_limit: Option<f64>,
    /// Amplifier gain `Kp`.
    #[serde(default)]
    pub amplifier_gain: Option<f64>,
    /// Actuator capacitance `Cp`, F.
    #[serde(default)]
    pub capacitance: Option<f64>,
    /// Optional repetitive compensator.
    #[serde(default)]
    pub repetitive: Option<RepetitiveConfig>,
}

/// FF-MPC settings (section 3.2).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct FfMpcConfig {
    /// Horizon `n`.
    pub horizon: usize,
    /// Look-ahead delay `n_d` of eq. 3.7.
    pub look_ahead: usize,
    /// Window of the mean-position filter `H_m`, samples.
    pub mean_window: usize,
    /// Fraction by which the QP tightens every limit.
    pub margin: f64,
    /// Input regularisation (cost units per V^2; errors are in um).
    pub input_weight: f64,
    /// Linear penalty of a unit slack (one limit's worth of violation).
    pub slack_penalty: f64,
}

impl Default for FfMpcConfig {
    fn default() -> Self {
        Self {
            horizon: 20,
            look_ahead: 2,
            mean_window: 1000,
            margin: 0.02,
            input_weight: 1e-6,
            slack_penalty: 1e7,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
struct FtsFile {
    plant: PathBuf,
    sample_rate_hz: f64,
    stage: Vec<StageConfig>,
    #[serde(default)]
    ffmpc: FfMpcConfig,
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
    /// Stage index (in the preset).
    pub stage: usize,
    /// What is limited.
    pub quantity: Quantity,
    /// `|quantity| <= value`.
    pub value: f64,
}

/// A validated FTS preset with its plant.
#[derive(Clone, Debug)]
pub struct FtsConfig {
    /// The plant.
    pub plant: PlantDescription,
    /// Sampling period, s.
    pub dt: f64,
    /// Loops, slowest first.
    pub stages: Vec<StageConfig>,
    /// FF-MPC settings.
    pub ffmpc: FfMpcConfig,
}

impl FtsConfig {
    /// Read and validate a preset; its `plant` path is relative to the file.
    pub fn from_file(path: &Path) -> Result<Self, FtsConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| FtsConfigError::Io {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        let file: FtsFile = toml::from_str(&text).map_err(|e| FtsConfigError::Syntax {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        let plant_path = path.parent().unwrap_or(Path::new(".")).join(&file.plant);
        let plant = PlantDescription::from_file(&plant_path)?;
        let cfg = Self {
            plant,
            dt: 1.0 / file.sample_rate_hz,
            stages: file.stage,
            ffmpc: file.ffmpc,
        };
        cfg.validate(&p, file.sample_rate_hz)?;
        Ok(cfg)
    }

    fn validate(&self, path: &str, rate: f64) -> Result<(), FtsConfigError> {
        let bad = |key: String, value: String, allowed: &str| FtsConfigError::Invalid {
            path: path.to_string(),
            key,
            value,
            allowed: allowed.to_string(),
        };
        if !(rate.is_finite() && (10.0..=1e6).contains(&rate)) {
            return Err(bad("sample-rate-hz".into(), rate.to_string(), "10 to 1e6"));
        }
        let (_, m, p) = self.plant.dims();
        if self.stages.is_empty() || self.stages.len() > 2 {
            return Err(bad(
                "stage".into(),
                format!("{} tables", self.stages.len()),
                "one or two [[stage]] tables (single or dual stage)",
            ));
        }
        for (i, s) in self.stages.iter().enumerate() {
            if s.input >= m {
                return Err(bad(
                    format!("stage[{i}].input"),
                    s.input.to_string(),
                    &format!("a plant input index below {m}"),
                ));
            }
            if s.output >= p {
                return Err(bad(
                    format!("stage[{i}].output"),
                    s.output.to_string(),
                    &format!("a plant output index below {p}"),
                ));
            }
            if let Err(e) = Siso::tustin(&s.num, &s.den, self.dt) {
                return Err(bad(
                    format!("stage[{i}].num/den"),
                    e.to_string(),
                    "a proper transfer function",
                ));
            }
            for (key, v) in [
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
                    return Err(bad(
                        format!("stage[{i}].{key}"),
                        v.to_string(),
                        "a finite number > 0",
                    ));
                }
            }
            if s.current_limit.is_some() && (s.amplifier_gain.is_none() || s.capacitance.is_none())
            {
                return Err(bad(
                    format!("stage[{i}].current-limit"),
                    "set".into(),
                    "needs amplifier-gain and capacitance too (v2 = i2 / (Kp Cp))",
                ));
            }
            if let Some(r) = &s.repetitive
                && let Err(e) =
                    Repetitive::new(r.period, r.lead, r.gain, &r.q, self.ffmpc.horizon + 1)
            {
                return Err(bad(
                    format!("stage[{i}].repetitive"),
                    e.to_string(),
                    "a causal compensator",
                ));
            }
        }
        let f = &self.ffmpc;
        if !(2..=200).contains(&f.horizon) {
            return Err(bad(
                "ffmpc.horizon".into(),
                f.horizon.to_string(),
                "2 to 200",
            ));
        }
        if f.look_ahead >= f.horizon {
            return Err(bad(
                "ffmpc.look-ahead".into(),
                f.look_ahead.to_string(),
                "0 to horizon - 1",
            ));
        }
        if f.mean_window < 2 {
            return Err(bad(
                "ffmpc.mean-window".into(),
                f.mean_window.to_string(),
                ">= 2 samples",
            ));
        }
        if !(f.margin.is_finite() && (0.0..0.5).contains(&f.margin)) {
            return Err(bad(
                "ffmpc.margin".into(),
                f.margin.to_string(),
                "0 <= margin < 0.5",
            ));
        }
        for (key, v) in [
            ("ffmpc.input-weight", f.input_weight),
            ("ffmpc.slack-penalty", f.slack_penalty),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key.into(), v.to_string(), "a finite number > 0"));
            }
        }
        Ok(())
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
        push(Quantity::Drive, Some(self.plant.inputs[st.input].limit));
        // eq. 3.4: v2 = i2 / (Kp Cp), a limit on the drive's rate of change.
        push(
            Quantity::DriveRate,
            st.current_limit
                .zip(st.amplifier_gain.zip(st.capacitance))
                .map(|(i, (k, c))| i / (k * c)),
        );
        out
    }

    /// The feedback cascade over the selected stages (indices into
    /// `stages`, slowest first).
    pub fn cascade(&self, active: &[usize]) -> Cascade {
        Cascade {
            stages: active
                .iter()
                .map(|&s| {
                    let c = &self.stages[s];
                    Stage {
                        input: c.input,
                        output: c.output,
                        law: Siso::tustin(&c.num, &c.den, self.dt).expect("validated at load"),
                        repetitive: c.repetitive.as_ref().map(|r| {
                            Repetitive::new(r.period, r.lead, r.gain, &r.q, self.ffmpc.horizon + 1)
                                .expect("validated at load")
                        }),
                    }
                })
                .collect(),
        }
    }

    /// The closed-loop whole system of eq. 3.2 for the selected stages.
    pub fn whole_system(&self, active: &[usize]) -> WholeSystem {
        WholeSystem::new(&self.discrete_plant(), &self.cascade(active))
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
    pub fn new(plant: &Discrete, cascade: &Cascade) -> Self {
        let np = plant.ad.nrows();
        let ns = cascade.stages.len();
        let orders: Vec<usize> = cascade.stages.iter().map(|s| s.law.order()).collect();
        let n = np + orders.iter().sum::<usize>();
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
        for (s, st) in cascade.stages.iter().enumerate() {
            for j in 0..np {
                ex[j] -= plant.c[(st.output, j)];
            }
            let (law, k) = (&st.law, orders[s]);
            // u_s = C_s xc_s + D_s e_s + d_s + ff_s
            let mut ux = &ex * law.d;
            for j in 0..k {
                ux[off + j] += law.c[j];
            }
            let mut uw = &ew * law.d;
            uw[s] += 1.0;
            uw[ns + 1 + s] += 1.0;
            // plant: x+ += B_(input) u_s
            let bcol = plant.bd.column(st.input);
            a.view_mut((0, 0), (np, n)).ger(1.0, &bcol, &ux, 1.0);
            b.view_mut((0, 0), (np, mw)).ger(1.0, &bcol, &uw, 1.0);
            // law: xc+ = A_s xc + B_s e_s
            if k > 0 {
                a.view_mut((off, off), (k, k)).copy_from(&law.a);
                a.view_mut((off, 0), (k, n)).ger(1.0, &law.b, &ex, 1.0);
                b.view_mut((off, 0), (k, mw)).ger(1.0, &law.b, &ew, 1.0);
            }
            for j in 0..np {
                c[(s, j)] = plant.c[(st.output, j)];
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

    pub(crate) fn preset() -> FtsConfig {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/fts-controller.toml");
        FtsConfig::from_file(&root).unwrap()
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
    }

    #[test]
    fn whole_system_matches_the_cascade_run_on_the_plant() {
        let cfg = preset();
        let plant = cfg.discrete_plant();
        let mut cascade = cfg.cascade(&[0, 1]);
        let ws = WholeSystem::new(&plant, &cascade);
        let mut xp = DVector::zeros(plant.ad.nrows());
        let mut xw = DVector::zeros(ws.n());
        let mut u = [0.0; 2];
        for k in 0..300 {
            let r = 20e-6 * (k as f64 * 0.02).sin();
            let ff = [0.3 * (k as f64 * 0.1).cos(), 0.2 * (k as f64 * 0.05).sin()];
            let y = &plant.c * &xp;
            cascade.step(r, y.as_slice(), &ff, &mut u);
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
    fn bad_preset_values_are_named() {
        let dir = std::env::temp_dir().join(format!("fts-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        std::fs::copy(root.join("fts.toml"), dir.join("fts.toml")).unwrap();
        let text = std::fs::read_to_string(root.join("fts-controller.toml")).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, text.replace("look-ahead = 2", "look-ahead = 40")).unwrap();
        let e = FtsConfig::from_file(&f).unwrap_err().to_string();
        assert!(e.contains("ffmpc.look-ahead") && e.contains("40"), "{e}");
        std::fs::write(&f, text.replace("input = 1", "input = 7")).unwrap();
        let e = FtsConfig::from_file(&f).unwrap_err().to_string();
        assert!(e.contains("stage[1].input"), "{e}");
    }
}
