//! `[governor.fts]`: the fast tool servo's cascade, limits, profile and
//! FF-MPC settings (section 3.1), as read from the controller configuration
//! (see `config/controller-fts.toml`), and every check that needs no plant.
//! The checks against a plant are in [`super::FtsConfig::new`].

use std::path::PathBuf;

use serde::Deserialize;

use super::loops::Repetitive;
use crate::mpc::backend::{Method, SolverConfig, SolverDefaults, SolverValues, StartConfig};
use crate::validate::{Checked, Invalid, check, fraction, in_range, positive};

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

impl RepetitiveConfig {
    /// The compensator at rest, for a horizon of `horizon` samples.
    pub fn build(&self, horizon: usize) -> Result<Repetitive, super::loops::RepetitiveError> {
        Repetitive::new(self.period, self.lead, self.gain, &self.q, horizon)
    }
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

/// The defaults of the FF-MPC's `[governor.fts.ffmpc.solver]`: the
/// problems are scaled (errors in micrometres, every row divided by its
/// limit), so the tolerances apply as they are; a capped solve applies its
/// best iterate (the nominal model stays consistent with what was applied)
/// and is flagged, so any finite point is followed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FfMpcSolver;

impl SolverDefaults for FfMpcSolver {
    const DEFAULT: SolverValues = SolverValues {
        method: Method::Auto,
        max_changes: 200,
        max_iterations: 50,
        deadline_us: 0,
        tolerance: 1e-8,
        relative_gap: None,
        gap_ratio: 1.0,
        refine_steps: 0,
        start: StartConfig::Warm,
        accept_tolerance: f64::INFINITY,
    };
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
    /// The on-line solver (`[governor.fts.ffmpc.solver]`).
    pub solver: SolverConfig<FfMpcSolver>,
    /// Moved to `solver.max-iterations`; refused with a pointer there.
    #[serde(rename = "max-iterations")]
    pub moved_max_iterations: Option<toml::Value>,
    /// Moved to `solver.tolerance`; refused with a pointer there.
    #[serde(rename = "tolerance")]
    pub moved_tolerance: Option<toml::Value>,
    /// Moved to `solver.refine-steps`; refused with a pointer there.
    #[serde(rename = "refine-steps")]
    pub moved_refine_steps: Option<toml::Value>,
}

impl Default for FfMpcConfig {
    fn default() -> Self {
        Self {
            horizon: 20,
            look_ahead: 2,
            margin: 0.02,
            input_weight: 0.1,
            slack_penalty: 1e3,
            solver: SolverConfig::default(),
            moved_max_iterations: None,
            moved_tolerance: None,
            moved_refine_steps: None,
        }
    }
}

impl FfMpcConfig {
    /// Check the keys (relative to `[governor.fts.ffmpc]`).
    pub fn validate(&self) -> Checked {
        for (key, v) in [
            ("max-iterations", &self.moved_max_iterations),
            ("tolerance", &self.moved_tolerance),
            ("refine-steps", &self.moved_refine_steps),
        ] {
            if let Some(v) = v {
                return Err(Invalid::new(
                    key,
                    v,
                    format!("moved: write `{key}` in [governor.fts.ffmpc.solver]"),
                ));
            }
        }
        in_range("horizon", self.horizon, 2..=200)?;
        check(
            self.look_ahead < self.horizon,
            "look-ahead",
            self.look_ahead,
            "0 to horizon - 1",
        )?;
        fraction("margin", self.margin, 0.0, 0.5, "a share of each limit")?;
        positive("input-weight", self.input_weight)?;
        positive("slack-penalty", self.slack_penalty)?;
        self.solver.validate().map_err(|e| e.under("solver"))
    }
}

/// Where the FTS reference comes from (`governor.fts.profile`).
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(from = "String")]
pub enum ProfileSource {
    /// `"piston"`: figure 3.4, 0.4 s.
    Piston,
    /// `"short"`: its 40 ms test form.
    Short,
    /// Any other string: a file of samples at the loop period (see
    /// [`super::profile::read_profile`]; relative to the working directory).
    File(PathBuf),
}

impl From<String> for ProfileSource {
    fn from(s: String) -> Self {
        match s.as_str() {
            "piston" => Self::Piston,
            "short" => Self::Short,
            _ => Self::File(s.into()),
        }
    }
}

impl std::fmt::Display for ProfileSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Piston => f.write_str("piston"),
            Self::Short => f.write_str("short"),
            Self::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// `[governor.fts]`: the fast tool servo's cascade, limits, profile and
/// FF-MPC (read by the governor kinds `fts-feedback` and `ffmpc`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct FtsSettings {
    /// The reference profile.
    pub profile: ProfileSource,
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
            profile: ProfileSource::Piston,
            mean_window: 1000,
            stage: Vec::new(),
            ffmpc: FfMpcConfig::default(),
        }
    }
}

impl FtsSettings {
    /// Every check that needs no plant (keys relative to `[governor.fts]`).
    /// An empty stage list is accepted here (the section is optional for
    /// other governors) and refused when an FTS governor is built.
    pub fn validate(&self) -> Checked {
        check(
            self.stage.len() <= 2,
            "stage",
            format!("{} tables", self.stage.len()),
            "one or two [[governor.fts.stage]] tables (single or dual stage)",
        )?;
        for (i, s) in self.stage.iter().enumerate() {
            s.validate(self.ffmpc.horizon)
                .map_err(|e| e.under(&format!("stage[{i}]")))?;
        }
        check(
            self.mean_window >= 2,
            "mean-window",
            self.mean_window,
            ">= 2 samples",
        )?;
        self.ffmpc.validate().map_err(|e| e.under("ffmpc"))
    }
}

impl StageConfig {
    /// Check the stage's limits and compensator (keys relative to the stage).
    pub fn validate(&self, horizon: usize) -> Checked {
        for (k, v) in [
            ("acceleration-limit", self.acceleration_limit),
            ("velocity-limit", self.velocity_limit),
            ("stroke-limit", self.stroke_limit),
            ("mean-limit", self.mean_limit),
            ("current-limit", self.current_limit),
            ("amplifier-gain", self.amplifier_gain),
            ("capacitance", self.capacitance),
        ] {
            if let Some(v) = v {
                positive(k, v)?;
            }
        }
        check(
            self.current_limit.is_none()
                || (self.amplifier_gain.is_some() && self.capacitance.is_some()),
            "current-limit",
            "set",
            "needs amplifier-gain and capacitance too (v2 = i2 / (Kp Cp))",
        )?;
        if let Some(r) = &self.repetitive
            && let Err(e) = r.build(horizon + 1)
        {
            return Err(Invalid::new("repetitive", e, "a causal compensator"));
        }
        Ok(())
    }
}
