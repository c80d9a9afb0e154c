//! The controller configuration: one TOML file, validated once at load.
//!
//! ```toml
//! [loop]
//! rate-hz = 1000.0          # control rate
//! frame-timeout-ms = 50.0   # real time: no valid frame this long -> zero output, NO_FRAMES
//! start-timeout-s = 10.0    # how long to wait for the plant's first frame
//!
//! [rt]                      # real-time mode only; each step is reported with its errno
//! lock-memory = true        # mlockall(MCL_CURRENT | MCL_FUTURE)
//! sched-fifo = true
//! priority = 80             # SCHED_FIFO priority, 1..=99
//! cpu = "last"              # "last" (last online CPU), "none", or a CPU index
//! fatal = false             # true: a refused step stops the controller
//! prefault-stack-kb = 256
//!
//! [estimator]
//! kind = "quantized"        # see controller::factory::ESTIMATORS
//!
//! [governor]
//! kind = "demo-path"        # see controller::factory::GOVERNORS
//! [governor.demo-path]
//! shape = "circle"          # "circle" | "lissajous"
//! amplitude = [2e-6, 2e-6]  # per output, length unit; [] = largest within the input limits
//! period-s = 2.0            # one lap (of the base frequency)
//! ramp-s = 0.5              # smooth start: the path speed ramps up over this time
//! lissajous = [1, 2]        # frequency ratios of the axes for "lissajous"
//! max-input-fraction = 0.5  # the path's steady-state input stays below this share of each limit
//!
//! [feedback]
//! decoupling = "none"       # or "translation-rotation" (two motors, two encoders: axes = mean, half difference)
//! [[feedback.axis]]         # one per plant output; axis i reads output i and drives input i
//! kp = 1.0e5
//! ki = 2.0e6
//! kd = 300.0
//! derivative-filter-s = 2.0e-4
//! integrator-limit = inf    # largest |ki * integral|, input unit
//!
//! [telemetry]
//! publish = true            # publish on <domain>/controller/telemetry
//! ```
//!
//! Every table and key is optional except `[[feedback.axis]]` (the gains
//! depend on the plant); unknown keys are refused. Errors name the key, the
//! value and what is allowed. Values that depend on the plant (axis counts,
//! path amplitude against the input limits) are checked when the loop is
//! built, see [`crate::factory`].
//!
//! Other helpers add their own section struct in their own module and one
//! field here (for instance a `subcount` field in [`EstimatorConfig`] for
//! `[estimator.subcount]`).

use serde::Deserialize;

use crate::feedback::PidGains;

/// The whole file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct ControllerConfig {
    /// `[loop]`.
    #[serde(rename = "loop")]
    pub loop_: LoopConfig,
    /// `[rt]`.
    pub rt: RtConfig,
    /// `[estimator]`.
    pub estimator: EstimatorConfig,
    /// `[governor]`.
    pub governor: GovernorConfig,
    /// `[feedback]`.
    pub feedback: FeedbackConfig,
    /// `[telemetry]`.
    pub telemetry: TelemetryConfig,
}

/// `[loop]`: rate and timeouts.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct LoopConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Real-time mode: no valid frame for this long zeroes the output.
    pub frame_timeout_ms: f64,
    /// How long to wait for the plant's first frame (and, in lockstep, for
    /// any frame).
    pub start_timeout_s: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            frame_timeout_ms: 50.0,
            start_timeout_s: 10.0,
        }
    }
}

impl LoopConfig {
    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// Which CPU the real-time thread is pinned to.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum CpuSetting {
    /// A CPU index.
    Index(usize),
    /// `"last"` or `"none"`.
    Name(String),
}

impl Default for CpuSetting {
    fn default() -> Self {
        CpuSetting::Name("last".into())
    }
}

impl CpuSetting {
    /// The CPU to pin to, given `online` CPUs; `None` for no pinning.
    pub fn resolve(&self, online: usize) -> Option<usize> {
        match self {
            CpuSetting::Index(i) => Some(*i),
            CpuSetting::Name(n) if n == "last" => Some(online.saturating_sub(1)),
            CpuSetting::Name(_) => None,
        }
    }
}

/// `[rt]`: real-time set-up of the loop thread (real-time mode only).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct RtConfig {
    /// `mlockall`.
    pub lock_memory: bool,
    /// Ask for `SCHED_FIFO`.
    pub sched_fifo: bool,
    /// Its priority, 1..=99.
    pub priority: i32,
    /// CPU affinity.
    pub cpu: CpuSetting,
    /// A refused step is fatal.
    pub fatal: bool,
    /// Stack to pre-fault, KiB.
    pub prefault_stack_kb: usize,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            lock_memory: true,
            sched_fifo: true,
            priority: 80,
            cpu: CpuSetting::default(),
            fatal: false,
            prefault_stack_kb: 256,
        }
    }
}

impl RtConfig {
    /// What to ask the OS for, on a machine with `online` CPUs.
    pub fn request(&self, online: usize) -> shared_msgs::rt::setup::RtRequest {
        shared_msgs::rt::setup::RtRequest {
            lock_memory: self.lock_memory,
            fifo_priority: self.sched_fifo.then_some(self.priority),
            cpu: self.cpu.resolve(online),
            prefault_stack_bytes: self.prefault_stack_kb * 1024,
            fatal: self.fatal,
        }
    }
}

/// `[estimator]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct EstimatorConfig {
    /// Registered name, see `controller::factory::ESTIMATORS`.
    pub kind: String,
    /// `[estimator.subcount]`: settings of the chapter 2 estimators
    /// (`controller::estimator::EstimatorConfig`; its own `kind` is
    /// replaced by `estimator.kind`).
    pub subcount: crate::estimator::EstimatorConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            kind: "quantized".into(),
            subcount: crate::estimator::EstimatorConfig::default(),
        }
    }
}

/// `[governor]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct GovernorConfig {
    /// Registered name, see `controller::factory::GOVERNORS`.
    pub kind: String,
    /// `[governor.demo-path]`.
    pub demo_path: DemoPathConfig,
    /// `[governor.fts]`: the chapter 3 fast tool servo (kinds
    /// `fts-feedback` and `ffmpc`, see `crate::mpc::fts`).
    pub fts: crate::mpc::fts::FtsSettings,
    /// `[governor.contour-mpc]`: the chapter 4 contour MPC
    /// (see [`crate::mpc::contour_governor`]).
    pub contour_mpc: crate::mpc::contour_governor::ContourMpcConfig,
}

impl Default for GovernorConfig {
    fn default() -> Self {
        Self {
            kind: "demo-path".into(),
            demo_path: DemoPathConfig::default(),
            fts: Default::default(),
            contour_mpc: Default::default(),
        }
    }
}

/// Shape of the demo path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathShape {
    /// Axis 0 `sin`, axis 1 `1 - cos`: a circle through the start point.
    Circle,
    /// Axis `i` `sin(n_i theta)` with the ratios of `lissajous`.
    Lissajous,
}

/// `[governor.demo-path]`: a smooth closed path through the start position.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct DemoPathConfig {
    /// Shape.
    pub shape: PathShape,
    /// Amplitude per output, length unit; empty: the largest within
    /// `max-input-fraction` of the input limits.
    pub amplitude: Vec<f64>,
    /// Period of the base frequency, s.
    pub period_s: f64,
    /// Smooth start: the phase speed ramps from 0 with a quintic over this
    /// time, s.
    pub ramp_s: f64,
    /// Frequency ratio per axis for [`PathShape::Lissajous`].
    pub lissajous: Vec<u32>,
    /// Share of each input limit the path's steady-state input may use.
    pub max_input_fraction: f64,
}

impl Default for DemoPathConfig {
    fn default() -> Self {
        Self {
            shape: PathShape::Circle,
            amplitude: Vec::new(),
            period_s: 2.0,
            ramp_s: 0.5,
            lissajous: vec![1, 2, 3, 4],
            max_input_fraction: 0.5,
        }
    }
}

/// `[feedback]`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct FeedbackConfig {
    /// `[[feedback.axis]]`, one per plant output (per control axis with a
    /// decoupling).
    pub axis: Vec<PidGains>,
    /// `decoupling = "none" | "translation-rotation"`: how the control axes
    /// map to outputs and inputs (`crate::feedback::Decoupling`).
    pub decoupling: crate::feedback::Decoupling,
}

/// `[telemetry]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct TelemetryConfig {
    /// Publish telemetry on `<domain>/controller/telemetry`.
    pub publish: bool,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self { publish: true }
    }
}

/// What is wrong with a controller configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The TOML does not parse, or a key is unknown or of the wrong type
    /// (the message names it).
    #[error("{0}")]
    Syntax(String),
    /// A key holds a value outside what is allowed.
    #[error("`{key}` = {value}: {allowed}")]
    Invalid {
        /// Dotted key, e.g. `loop.rate-hz` or `feedback.axis[1].kp`.
        key: String,
        /// The value as given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

/// A configuration file could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigFileError {
    /// The file could not be read.
    #[error("cannot read controller config {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// Its content is wrong.
    #[error("controller config {path}: {source}")]
    Config {
        /// The file.
        path: String,
        /// What is wrong.
        source: ConfigError,
    },
}

/// Shorthand for [`ConfigError::Invalid`].
pub fn invalid(
    key: impl Into<String>,
    value: impl ToString,
    allowed: impl Into<String>,
) -> ConfigError {
    ConfigError::Invalid {
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

fn check(ok: bool, key: &str, value: impl ToString, allowed: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(invalid(key, value, allowed))
    }
}

impl ControllerConfig {
    /// Parse and validate.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| ConfigError::Syntax(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Read, parse and validate a file; errors name the file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigFileError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text).map_err(|e| ConfigFileError::Config {
            path: path.display().to_string(),
            source: e,
        })
    }

    /// Checks that need no plant. Called by the loaders; call it again after
    /// changing a configuration in code.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let l = &self.loop_;
        check(
            l.rate_hz.is_finite() && (1.0..=100_000.0).contains(&l.rate_hz),
            "loop.rate-hz",
            l.rate_hz,
            "1 to 100000",
        )?;
        check(
            l.frame_timeout_ms.is_finite() && l.frame_timeout_ms > 0.0,
            "loop.frame-timeout-ms",
            l.frame_timeout_ms,
            "a finite number > 0",
        )?;
        check(
            l.start_timeout_s.is_finite() && l.start_timeout_s > 0.0,
            "loop.start-timeout-s",
            l.start_timeout_s,
            "a finite number > 0",
        )?;
        let r = &self.rt;
        check(
            (1..=99).contains(&r.priority),
            "rt.priority",
            r.priority,
            "1 to 99 (SCHED_FIFO priorities)",
        )?;
        if let CpuSetting::Name(n) = &r.cpu {
            check(
                n == "last" || n == "none",
                "rt.cpu",
                format!("{n:?}"),
                "\"last\", \"none\" or a CPU index",
            )?;
        }
        check(
            r.prefault_stack_kb <= 64 * 1024,
            "rt.prefault-stack-kb",
            r.prefault_stack_kb,
            "0 to 65536 (the loop thread's stack is 8 MiB)",
        )?;
        let d = &self.governor.demo_path;
        for (i, a) in d.amplitude.iter().enumerate() {
            check(
                a.is_finite() && *a >= 0.0,
                &format!("governor.demo-path.amplitude[{i}]"),
                a,
                "a finite number >= 0",
            )?;
        }
        check(
            d.period_s.is_finite() && d.period_s >= 0.01,
            "governor.demo-path.period-s",
            d.period_s,
            "a finite number >= 0.01",
        )?;
        check(
            d.ramp_s.is_finite() && d.ramp_s >= 0.0,
            "governor.demo-path.ramp-s",
            d.ramp_s,
            "a finite number >= 0",
        )?;
        for (i, n) in d.lissajous.iter().enumerate() {
            check(
                (1..=20).contains(n),
                &format!("governor.demo-path.lissajous[{i}]"),
                n,
                "1 to 20",
            )?;
        }
        check(
            d.max_input_fraction.is_finite()
                && d.max_input_fraction > 0.0
                && d.max_input_fraction <= 1.0,
            "governor.demo-path.max-input-fraction",
            d.max_input_fraction,
            "greater than 0 and at most 1",
        )?;
        check(
            self.feedback.axis.len() <= shared_msgs::MAX_AXES,
            "feedback.axis",
            format!("{} tables", self.feedback.axis.len()),
            &format!("at most {} (one per plant output)", shared_msgs::MAX_AXES),
        )?;
        for (i, g) in self.feedback.axis.iter().enumerate() {
            if let Some((field, value, allowed)) = g.invalid_field() {
                return Err(invalid(
                    format!("feedback.axis[{i}].{field}"),
                    value,
                    allowed,
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
        [loop]
        rate-hz = 2000.0
        [rt]
        cpu = 0
        [[feedback.axis]]
        kp = 1.0
        ki = 2.0
        [[feedback.axis]]
        kp = 3.0
        integrator-limit = inf
    "#;

    #[test]
    fn parses_with_defaults_for_what_is_missing() {
        let c = ControllerConfig::from_toml_str(GOOD).unwrap();
        assert_eq!(c.loop_.period_ns(), 500_000);
        assert_eq!(c.rt.cpu.resolve(2), Some(0));
        assert_eq!(RtConfig::default().cpu.resolve(2), Some(1));
        assert_eq!(c.feedback.axis.len(), 2);
        assert_eq!(c.feedback.axis[1].kp, 3.0);
        assert_eq!(c.feedback.axis[1].integrator_limit, f64::INFINITY);
        assert_eq!(c.estimator.kind, "quantized");
        assert_eq!(c.governor.demo_path.shape, PathShape::Circle);
    }

    #[test]
    fn errors_name_key_value_and_allowed_range() {
        let msg = |text: &str| {
            ControllerConfig::from_toml_str(text)
                .unwrap_err()
                .to_string()
        };
        let m = msg("[loop]\nrate-hz = 0.5\n");
        assert!(
            m.contains("loop.rate-hz") && m.contains("0.5") && m.contains("1 to 100000"),
            "{m}"
        );
        let m = msg("[loop]\nrate-hertz = 5.0\n");
        assert!(m.contains("rate-hertz") && m.contains("rate-hz"), "{m}");
        let m = msg("[rt]\ncpu = \"first\"\n");
        assert!(
            m.contains("rt.cpu") && m.contains("first") && m.contains("last"),
            "{m}"
        );
        let m = msg("[[feedback.axis]]\nkp = 1.0\n[[feedback.axis]]\nkd = -2.0\n");
        assert!(m.contains("feedback.axis[1].kd") && m.contains("-2"), "{m}");
        let m = msg("[governor.demo-path]\nshape = \"square\"\n");
        assert!(m.contains("square") && m.contains("circle"), "{m}");
        let m = msg("[rt]\npriority = 120\n");
        assert!(m.contains("rt.priority") && m.contains("120"), "{m}");
    }
}
