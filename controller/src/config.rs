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
//! kind = "quantized"        # one of controller::estimator::EstimatorKind::ALL (names in snake_case)
//!
//! [governor]
//! kind = "demo-path"        # "demo-path", "hold", "fts-feedback", "ffmpc", "contour-mpc"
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
//! value and what is allowed. Every key that needs no plant is checked at
//! load ([`ControllerConfig::validate`], which calls each section's own
//! `validate()`); values that depend on the plant (axis counts, path
//! amplitude against the input limits) are checked when the loop is built,
//! see [`crate::factory`].
//!
//! Each part's settings live next to its code (`[governor.contour-mpc]` in
//! [`crate::mpc::contour::settings`], `[governor.fts]` in
//! [`crate::mpc::fts::settings`], `[governor.demo-path]` in
//! [`crate::demo_path`], `[estimator.subcount]` in
//! [`crate::estimator::select`]); this file holds one field per section.

use serde::Deserialize;

pub use crate::demo_path::{DemoPathConfig, PathShape};
use crate::estimator::EstimatorKind;
use crate::feedback::{Decoupling, PidGains};
use crate::mpc::contour::ContourMpcConfig;
use crate::mpc::fts::FtsSettings;
pub use crate::validate::Invalid;
use crate::validate::{check, in_range, positive};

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

/// `[loop]`: rate, timeouts and the fault supervision (what latches the
/// fault state: zero output with `SAFE_STOP` until re-armed).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct LoopConfig {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Real-time mode: no valid frame for this long latches the fault
    /// `frame_timeout`. Default 20 ms: 20 ticks at 1 kHz. On a PREEMPT_RT
    /// machine a few frame periods is right; on a shared virtual machine,
    /// whose host pre-empts a process for 1-10 ms at times, less than about
    /// 15 ms trips on healthy runs.
    pub frame_timeout_ms: f64,
    /// How long to wait for the plant's first frame (and, in lockstep, for
    /// any frame).
    pub start_timeout_s: f64,
    /// Real-time mode: a frame stamped later than the controller's clock
    /// plus this is refused (`future`). Both sides read the same
    /// `CLOCK_MONOTONIC`, so a genuine frame is never ahead; the window
    /// covers a bridge whose latch time is taken from its own hardware clock.
    pub frame_window_ms: f64,
    /// This many refused frames in a row latch the fault `invalid_frames`.
    pub max_invalid_frames: u32,
    /// Per plant output, the largest |reference - estimate| before the
    /// fault `following_error` latches (LinuxCNC's `FERROR`), in the plant's
    /// length unit. One value for every axis, or one per output. Default:
    /// [`LoopConfig::default_following_error`] (a runaway guard).
    pub following_error: Option<PerAxis>,
    /// Real-time mode: more deadlines than this missed in one go latch the
    /// fault `deadlines` (the plant held a stale command that long).
    /// Default: the frame timeout in periods.
    pub max_missed_consecutive: Option<u64>,
    /// Real-time mode: a larger share of missed deadlines over one second
    /// latches the fault `deadlines`: a loop that cannot keep its period must
    /// not keep driving.
    pub max_missed_share: f64,
    /// Re-arm on its own this long after the cause of a fault is gone;
    /// 0 (the default) = never, only `tools arm` re-arms.
    pub auto_rearm_ms: f64,
}

/// One value for every axis, or one per axis.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PerAxis {
    /// The same for every axis.
    All(f64),
    /// One per axis, in the plant's output order.
    Each(Vec<f64>),
}

impl PerAxis {
    /// The value of axis `i` (the last given for axes past the list).
    pub fn get(&self, i: usize) -> f64 {
        match self {
            PerAxis::All(v) => *v,
            PerAxis::Each(v) => v.get(i).or(v.last()).copied().unwrap_or(f64::NAN),
        }
    }

    fn values(&self) -> &[f64] {
        match self {
            PerAxis::All(v) => core::slice::from_ref(v),
            PerAxis::Each(v) => v,
        }
    }
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            frame_timeout_ms: 20.0,
            start_timeout_s: 10.0,
            frame_window_ms: 1.0,
            max_invalid_frames: 3,
            following_error: None,
            max_missed_consecutive: None,
            max_missed_share: 0.5,
            auto_rearm_ms: 0.0,
        }
    }
}

impl LoopConfig {
    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }

    /// Following-error limit of an output of resolution `resolution` when
    /// `loop.following-error` is not given: 2000 counts, kept between
    /// 0.1 mm and 10 mm. A runaway guard, not a tracking bound: the presets'
    /// own trajectories run up to ~10 um from their references in real
    /// time on a loaded machine (the `pilm` demo at start, the `fts`
    /// profile's motor), so anything tighter is the user's to set; 0.1 mm is
    /// still ten times inside the 1.16 mm the `fts` preset reached when its
    /// loop could not keep its period.
    pub fn default_following_error(resolution: f64) -> f64 {
        (2000.0 * resolution).clamp(1e-4, 1e-2)
    }

    /// The following-error limit of output `i`.
    pub fn following_error(&self, i: usize, resolution: f64) -> f64 {
        match &self.following_error {
            Some(p) => p.get(i),
            None => Self::default_following_error(resolution),
        }
    }

    /// Consecutive missed deadlines that latch the fault `deadlines`.
    pub fn max_missed_consecutive(&self) -> u64 {
        self.max_missed_consecutive
            .unwrap_or_else(|| ((self.frame_timeout_ms * self.rate_hz * 1e-3).ceil() as u64).max(1))
    }
}

/// Which CPU the real-time thread is pinned to (`rt.cpu`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CpuSetting {
    /// `"last"`: the last online CPU.
    #[default]
    Last,
    /// `"none"`: no pinning.
    None,
    /// A CPU index.
    Index(usize),
}

/// Largest CPU index `rt.cpu` accepts (the kernel's `CPU_SETSIZE` is 1024).
pub const MAX_CPU: usize = 1023;

impl<'de> Deserialize<'de> for CpuSetting {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = CpuSetting;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "\"last\", \"none\" or a CPU index 0 to {MAX_CPU}")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<CpuSetting, E> {
                usize::try_from(v)
                    .ok()
                    .filter(|i| *i <= MAX_CPU)
                    .map(CpuSetting::Index)
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<CpuSetting, E> {
                self.visit_i64(i64::try_from(v).unwrap_or(i64::MAX))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<CpuSetting, E> {
                match v {
                    "last" => Ok(CpuSetting::Last),
                    "none" => Ok(CpuSetting::None),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

impl CpuSetting {
    /// The CPU to pin to, given `online` CPUs; `None` for no pinning.
    pub fn resolve(&self, online: usize) -> Option<usize> {
        match self {
            CpuSetting::Index(i) => Some(*i),
            CpuSetting::Last => Some(online.saturating_sub(1)),
            CpuSetting::None => None,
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
    /// Which estimator is the feedback source.
    pub kind: EstimatorKind,
    /// `[estimator.subcount]`: settings of the chapter 2 estimators
    /// (`controller::estimator::EstimatorConfig`; its own `kind` is
    /// replaced by `estimator.kind`).
    pub subcount: crate::estimator::EstimatorConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Quantized,
            subcount: crate::estimator::EstimatorConfig::default(),
        }
    }
}

impl EstimatorConfig {
    /// The chapter 2 estimator settings with the section's kind.
    pub fn selected(&self) -> crate::estimator::EstimatorConfig {
        crate::estimator::EstimatorConfig {
            kind: self.kind,
            ..self.subcount.clone()
        }
    }
}

/// The reference governors, by `governor.kind`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GovernorKind {
    /// A smooth closed path through the start position (`[governor.demo-path]`).
    #[default]
    DemoPath,
    /// Hold the start position.
    Hold,
    /// Chapter 3's master-slave feedback without feedforward (`[governor.fts]`).
    FtsFeedback,
    /// Chapter 3's FF-MPC feedforward on the same loops (`[governor.fts]`).
    Ffmpc,
    /// Chapter 4's time-optimal contour MPC (`[governor.contour-mpc]`).
    ContourMpc,
    /// Hold the start position and excite every input, for `tools
    /// identify` (`[governor.identify]`).
    Identify,
}

impl GovernorKind {
    /// Every kind.
    pub const ALL: [Self; 6] = [
        Self::DemoPath,
        Self::Hold,
        Self::FtsFeedback,
        Self::Ffmpc,
        Self::ContourMpc,
        Self::Identify,
    ];

    /// The stable name used in configs and reports.
    pub const fn name(self) -> &'static str {
        match self {
            Self::DemoPath => "demo-path",
            Self::Hold => "hold",
            Self::FtsFeedback => "fts-feedback",
            Self::Ffmpc => "ffmpc",
            Self::ContourMpc => "contour-mpc",
            Self::Identify => "identify",
        }
    }
}

/// `[governor]`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct GovernorConfig {
    /// Which governor runs.
    pub kind: GovernorKind,
    /// `[governor.demo-path]`.
    pub demo_path: DemoPathConfig,
    /// `[governor.fts]`: the chapter 3 fast tool servo (kinds
    /// `fts-feedback` and `ffmpc`).
    pub fts: FtsSettings,
    /// `[governor.contour-mpc]`: the chapter 4 contour MPC.
    pub contour_mpc: ContourMpcConfig,
    /// `[governor.identify]`: the excitation of `tools identify`.
    pub identify: crate::identify::IdentifyConfig,
}

/// `[feedback]`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct FeedbackConfig {
    /// `[[feedback.axis]]`, one per plant output (per control axis with a
    /// decoupling).
    pub axis: Vec<PidGains>,
    /// `decoupling = "none" | "translation-rotation"`: how the control axes
    /// map to outputs and inputs.
    pub decoupling: Decoupling,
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
    /// A key holds a value outside what is allowed (the full dotted key).
    #[error(transparent)]
    Invalid(#[from] Invalid),
    /// The estimator cannot be built for the plant (no instantiation for
    /// its dimensions, or a model it cannot use).
    #[error("estimator.kind = {kind:?}: {source}")]
    Estimator {
        /// The estimator.
        kind: &'static str,
        /// Why.
        source: crate::estimator::EstimatorError,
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

/// The dotted key (`rt.cpu`, `feedback.axis[1].kd`) of the `key = value`
/// line holding byte `offset` of a TOML text, from the table header above
/// it; `None` where the offset is not on such a line.
fn dotted_key_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next()?;
    let eq = line.find('=')?;
    if start + eq > offset {
        return None;
    }
    let key = line[..eq].trim().trim_matches('"');
    let mut table = None;
    for l in text[..start].lines().rev() {
        let l = l.trim();
        if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
            let name = name.trim();
            let index = text[..start]
                .lines()
                .filter(|x| {
                    x.trim()
                        .strip_prefix("[[")
                        .and_then(|r| r.split("]]").next())
                        .map(str::trim)
                        == Some(name)
                })
                .count()
                - 1;
            table = Some(format!("{name}[{index}]"));
            break;
        }
        if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
            table = Some(name.trim().to_string());
            break;
        }
    }
    Some(match table {
        Some(t) => format!("{t}.{key}"),
        None => key.to_string(),
    })
}

impl ControllerConfig {
    /// Parse and validate.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| {
            let key = e.span().and_then(|s| dotted_key_at(text, s.start));
            ConfigError::Syntax(match key {
                Some(k) => format!("`{k}`: {e}"),
                None => e.to_string(),
            })
        })?;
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

    /// Every check that needs no plant, section by section. Called by the
    /// loaders; call it again after changing a configuration in code.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let l = &self.loop_;
        check(
            l.rate_hz.is_finite() && (1.0..=100_000.0).contains(&l.rate_hz),
            "loop.rate-hz",
            l.rate_hz,
            "1 to 100000",
        )?;
        positive("loop.frame-timeout-ms", l.frame_timeout_ms)?;
        positive("loop.start-timeout-s", l.start_timeout_s)?;
        check(
            l.frame_window_ms.is_finite() && (0.0..=1000.0).contains(&l.frame_window_ms),
            "loop.frame-window-ms",
            l.frame_window_ms,
            "0 to 1000",
        )?;
        in_range(
            "loop.max-invalid-frames",
            l.max_invalid_frames,
            1..=1_000_000,
        )?;
        if let Some(f) = &l.following_error {
            let v = f.values();
            check(
                !v.is_empty() && v.iter().all(|x| x.is_finite() && *x > 0.0),
                "loop.following-error",
                format!("{v:?}"),
                "a positive length (plant length unit), or a list of one per output",
            )?;
        }
        if let Some(n) = l.max_missed_consecutive {
            in_range("loop.max-missed-consecutive", n, 1..=1_000_000)?;
        }
        check(
            l.max_missed_share.is_finite() && l.max_missed_share > 0.0 && l.max_missed_share <= 1.0,
            "loop.max-missed-share",
            l.max_missed_share,
            "more than 0, at most 1 (1 = never)",
        )?;
        check(
            l.auto_rearm_ms.is_finite() && l.auto_rearm_ms >= 0.0,
            "loop.auto-rearm-ms",
            l.auto_rearm_ms,
            "0 (off) or a hold-off in ms",
        )?;
        let r = &self.rt;
        in_range("rt.priority", r.priority, 1..=99).map_err(|e| Invalid {
            allowed: "1 to 99 (SCHED_FIFO priorities)".into(),
            ..e
        })?;
        check(
            r.prefault_stack_kb <= 64 * 1024,
            "rt.prefault-stack-kb",
            r.prefault_stack_kb,
            "0 to 65536 (the loop thread's stack is 8 MiB)",
        )?;
        self.estimator.selected().validate().map_err(|e| match e {
            crate::estimator::EstimatorError::Setting(i) => i.under("estimator.subcount"),
            other => Invalid::new("estimator.subcount", "", other.to_string()),
        })?;
        let g = &self.governor;
        g.demo_path
            .validate()
            .map_err(|e| e.under("governor.demo-path"))?;
        g.fts.validate().map_err(|e| e.under("governor.fts"))?;
        g.identify
            .validate()
            .map_err(|e| e.under("governor.identify"))?;
        g.contour_mpc
            .validate()
            .map_err(|e| e.under("governor.contour-mpc"))?;
        check(
            self.feedback.axis.len() <= shared_msgs::MAX_AXES,
            "feedback.axis",
            format!("{} tables", self.feedback.axis.len()),
            &format!("at most {} (one per plant output)", shared_msgs::MAX_AXES),
        )?;
        for (i, gains) in self.feedback.axis.iter().enumerate() {
            gains
                .validate()
                .map_err(|e| e.under(&format!("feedback.axis[{i}]")))?;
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
        assert_eq!(c.estimator.kind, EstimatorKind::Quantized);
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
        let m = msg("[rt]\ncpu = -1\n");
        assert!(
            m.contains("cpu")
                && m.contains("-1")
                && m.contains("\"last\", \"none\" or a CPU index"),
            "{m}"
        );
        let m = msg("[estimator]\nkind = \"kalmann\"\n");
        assert!(
            m.contains("estimator.kind") && m.contains("kalmann") && m.contains("quantized"),
            "{m}"
        );
        let m = msg("[[feedback.axis]]\nkp = 1.0\n[[feedback.axis]]\nkp = \"x\"\n");
        assert!(m.contains("`feedback.axis[1].kp`"), "{m}");
        let m = msg("[governor]\nkind = \"mpc\"\n");
        assert!(m.contains("mpc") && m.contains("contour-mpc"), "{m}");
        // Governor sections are checked at load, whichever governor runs.
        let m = msg("[governor.contour-mpc]\nf-max = -1.0\n");
        assert!(
            m.contains("governor.contour-mpc.f-max") && m.contains("-1"),
            "{m}"
        );
        let m = msg("[governor.fts.ffmpc.solver]\nmax-iterations = 0\n");
        assert!(
            m.contains("governor.fts.ffmpc.solver.max-iterations") && m.contains("1 to 1000"),
            "{m}"
        );
        let m = msg("[governor.contour-mpc.solver]\nmethod = \"simplex\"\n");
        assert!(
            m.contains("governor.contour-mpc.solver.method")
                && m.contains("simplex")
                && m.contains("active-set"),
            "{m}"
        );
        let m = msg("[governor.fts.ffmpc.solver]\nmethod = \"auto\"\nmax-changes = 0\n");
        assert!(
            m.contains("governor.fts.ffmpc.solver.max-changes") && m.contains('0'),
            "{m}"
        );
        let m = msg("[estimator.subcount]\norder = 9\n");
        assert!(
            m.contains("estimator.subcount.order") && m.contains('9'),
            "{m}"
        );
    }
}
