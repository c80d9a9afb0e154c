//! The signals people look at in a run's telemetry, shared by `tools scope`
//! (live) and `tools plot` (a recording): what each one is, its unit, how it
//! is shown, and the limits it is held against (input limits from the plant
//! description, the contour bound from the controller configuration).
//!
//! Values stay in the plant's units (`m`, `V`, `ns`) in JSON; [`Signal::show`]
//! scales them for people (errors in nm, positions in um, times in us).

use std::path::{Path, PathBuf};

use controller::config::{ControllerConfig, GovernorKind};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{MAX_AXES, Telemetry, status_bits};

use crate::launch::{self, LaunchError};
use crate::procs;

/// What a signal is about; one panel of the scope, one figure of a plot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    /// Tracking error per axis and the contour error, against the bound.
    Error,
    /// Commands per input, against the input limits.
    Command,
    /// Estimated position against the raw count (`measured`).
    Estimate,
    /// QP iterations and solve time.
    Qp,
    /// Wake latency and tick compute time.
    Timing,
}

impl Group {
    /// Every group, in display order.
    pub const ALL: [Group; 5] = [
        Group::Error,
        Group::Command,
        Group::Estimate,
        Group::Qp,
        Group::Timing,
    ];

    /// Title for people.
    pub fn title(self) -> &'static str {
        match self {
            Group::Error => "errors",
            Group::Command => "commands",
            Group::Estimate => "estimate vs count",
            Group::Qp => "QP",
            Group::Timing => "timing",
        }
    }
}

/// How a signal is read from a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    TrackingError(usize),
    ContourError,
    Command(usize),
    Position(usize),
    Measured(usize),
    QpIterations,
    QpSolve,
    WakeLatency,
    Compute,
}

/// One signal of the telemetry.
#[derive(Clone, Debug, PartialEq)]
pub struct Signal {
    /// Stable name (JSON key): `tracking_error_0`, `command_1`, ...
    pub name: String,
    /// Unit of [`Signal::value`].
    pub unit: String,
    /// Unit of [`Signal::show`].
    pub shown_unit: String,
    /// Factor from value to shown value.
    pub scale: f64,
    /// Its group.
    pub group: Group,
    source: Source,
}

/// Shown factor and unit for a quantity in `unit`: errors in nm, positions
/// in um when the plant's length unit is metres, times in us.
fn shown(unit: &str, fine: bool) -> (f64, String) {
    match (unit, fine) {
        ("m", true) => (1e9, "nm".into()),
        ("m", false) => (1e6, "um".into()),
        ("ns", _) => (1e-3, "us".into()),
        (u, _) => (1.0, u.into()),
    }
}

impl Signal {
    fn new(name: String, unit: &str, fine: bool, group: Group, source: Source) -> Self {
        let (scale, shown_unit) = shown(unit, fine);
        Self {
            name,
            unit: unit.into(),
            shown_unit,
            scale,
            group,
            source,
        }
    }

    /// The value in a sample, in [`Signal::unit`].
    pub fn value(&self, t: &Telemetry) -> f64 {
        match self.source {
            Source::TrackingError(i) => t.reference[i] - t.position[i],
            Source::ContourError => t.contour_error,
            Source::Command(i) => t.command[i],
            Source::Position(i) => t.position[i],
            Source::Measured(i) => t.measured[i],
            Source::QpIterations => t.qp_iterations as f64,
            Source::QpSolve => t.qp_solve_ns as f64,
            Source::WakeLatency => t.wake_latency_ns as f64,
            Source::Compute => t.compute_ns as f64,
        }
    }

    /// The value scaled for people, in [`Signal::shown_unit`].
    pub fn show(&self, t: &Telemetry) -> f64 {
        self.value(t) * self.scale
    }

    /// The axis (or input) the signal belongs to, if any.
    pub fn axis(&self) -> Option<usize> {
        match self.source {
            Source::TrackingError(i)
            | Source::Command(i)
            | Source::Position(i)
            | Source::Measured(i) => Some(i),
            _ => None,
        }
    }
}

/// Every signal of a run with `n_axes` outputs and `n_inputs` inputs.
pub fn signals(n_axes: usize, n_inputs: usize, length_unit: &str, input_unit: &str) -> Vec<Signal> {
    use Source::*;
    let (n, m, lu) = (n_axes.min(MAX_AXES), n_inputs.min(MAX_AXES), length_unit);
    let mut v = Vec::new();
    let mut add = |name: String, unit: &str, fine: bool, group: Group, source: Source| {
        v.push(Signal::new(name, unit, fine, group, source));
    };
    for i in 0..n {
        add(
            format!("tracking_error_{i}"),
            lu,
            true,
            Group::Error,
            TrackingError(i),
        );
    }
    add("contour_error".into(), lu, true, Group::Error, ContourError);
    for i in 0..m {
        add(
            format!("command_{i}"),
            input_unit,
            false,
            Group::Command,
            Command(i),
        );
    }
    for i in 0..n {
        add(
            format!("position_{i}"),
            lu,
            false,
            Group::Estimate,
            Position(i),
        );
        add(
            format!("measured_{i}"),
            lu,
            false,
            Group::Estimate,
            Measured(i),
        );
    }
    for (name, unit, group, source) in [
        ("qp_iterations", "", Group::Qp, QpIterations),
        ("qp_solve_ns", "ns", Group::Qp, QpSolve),
        ("wake_latency_ns", "ns", Group::Timing, WakeLatency),
        ("compute_ns", "ns", Group::Timing, Compute),
    ] {
        add(name.into(), unit, false, group, source);
    }
    v
}

/// What a run is held against, and the units it is in.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Limits {
    /// Plant length unit (`m` when unknown).
    pub length_unit: String,
    /// Plant input unit (`V` when unknown).
    pub input_unit: String,
    /// `|command_i| <= input[i]`, input unit; `None`: no plant file known.
    pub input: Option<Vec<f64>>,
    /// `|contour error| <= contour`, length unit (contour-MPC runs only).
    pub contour: Option<f64>,
    /// Where they came from, for the status line.
    pub source: String,
}

impl Limits {
    /// From a plant description and a controller configuration, either
    /// possibly unknown.
    pub fn new(
        plant: Option<&PlantDescription>,
        ctrl: Option<&ControllerConfig>,
        source: String,
    ) -> Self {
        Self {
            length_unit: plant.map_or("m".into(), |p| p.length_unit.clone()),
            input_unit: plant.map_or("V".into(), |p| p.input_unit.clone()),
            input: plant.map(|p| p.inputs.iter().map(|i| i.limit).collect()),
            contour: ctrl
                .filter(|c| c.governor.kind == GovernorKind::ContourMpc)
                .map(|c| c.governor.contour_mpc.contour_bound),
            source,
        }
    }

    /// The limits of a run on the plant file `plant` (default: the preset
    /// `tools launch` uses) with the controller file `controller` (default:
    /// the plant's, as `tools launch` picks it). A missing default controller
    /// only leaves the contour bound unknown.
    pub fn from_files(
        plant: Option<&Path>,
        controller: Option<&Path>,
    ) -> Result<Self, LaunchError> {
        let plant_path: PathBuf = match plant {
            Some(p) => p.to_path_buf(),
            None => procs::config_file("plant description", "maps.toml")?,
        };
        let p = PlantDescription::from_file(&plant_path)
            .map_err(|e| LaunchError::File(e.to_string()))?;
        let ctrl_path = match controller {
            Some(c) => Some(c.to_path_buf()),
            None => launch::default_controller_for(&p.name).ok(),
        };
        let c = match &ctrl_path {
            Some(path) => Some(
                ControllerConfig::from_file(path).map_err(|e| LaunchError::File(e.to_string()))?,
            ),
            None => None,
        };
        let mut source = plant_path.display().to_string();
        if let Some(path) = &ctrl_path {
            source += &format!(", {}", path.display());
        }
        Ok(Self::new(Some(&p), c.as_ref(), source))
    }

    /// The limit of `s` (symmetric: `|value| <= limit`), in its unit.
    pub fn of(&self, s: &Signal) -> Option<f64> {
        match s.source {
            Source::Command(i) => self.input.as_ref().and_then(|l| l.get(i).copied()),
            Source::ContourError => self.contour,
            _ => None,
        }
    }
}

/// min / max / mean / last of one signal over some samples.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Stat {
    /// [`Signal::name`].
    pub name: String,
    /// [`Signal::unit`].
    pub unit: String,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// The newest sample's value.
    pub last: f64,
    /// The limit it is held against, if known.
    pub limit: Option<f64>,
}

/// Statistics of every signal over `samples` (none when empty).
pub fn stats<'a>(
    samples: impl Iterator<Item = &'a Telemetry> + Clone,
    signals: &[Signal],
    limits: &Limits,
) -> Vec<Stat> {
    signals
        .iter()
        .filter_map(|s| {
            let (mut lo, mut hi, mut sum, mut n, mut last) =
                (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize, f64::NAN);
            for t in samples.clone() {
                let v = s.value(t);
                lo = lo.min(v);
                hi = hi.max(v);
                sum += v;
                n += 1;
                last = v;
            }
            (n > 0).then(|| Stat {
                name: s.name.clone(),
                unit: s.unit.clone(),
                min: lo,
                max: hi,
                mean: sum / n as f64,
                last,
                limit: limits.of(s),
            })
        })
        .collect()
}

/// Ticks with each status bit set, by bit name, over `samples`.
pub fn status_counts<'a>(samples: impl Iterator<Item = &'a Telemetry>) -> Vec<(&'static str, u64)> {
    let mut n = [0u64; status_bits::ALL.len()];
    for t in samples {
        for (k, (bit, _, _)) in status_bits::ALL.iter().enumerate() {
            n[k] += (t.status & bit != 0) as u64;
        }
    }
    status_bits::ALL
        .iter()
        .zip(n)
        .map(|((_, name, _), c)| (*name, c))
        .collect()
}

/// The loop state a status word says, in words: `running`, `safe stop`,
/// `no frames`, `done`, then every bit set.
pub fn state_text(status: u32) -> String {
    let state = if status & status_bits::SAFE_STOP != 0 {
        "safe stop"
    } else if status & status_bits::NO_FRAMES != 0 {
        "no frames"
    } else if status & status_bits::DONE != 0 {
        "done"
    } else {
        "running"
    };
    let bits: Vec<&str> = status_bits::names(status).collect();
    if bits.is_empty() {
        state.into()
    } else {
        format!("{state} [{}]", bits.join(" "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_read_their_fields_and_limits_apply_to_commands_and_contour() {
        let mut t = Telemetry {
            n_axes: 2,
            ..Default::default()
        };
        t.reference[1] = 3e-9;
        t.position[1] = 1e-9;
        t.command[0] = -2.5;
        t.wake_latency_ns = 1500;
        let sig = signals(2, 2, "m", "V");
        let by = |n: &str| sig.iter().find(|s| s.name == n).unwrap();
        assert!((by("tracking_error_1").value(&t) - 2e-9).abs() < 1e-20);
        assert!((by("tracking_error_1").show(&t) - 2.0).abs() < 1e-9);
        assert_eq!(by("tracking_error_1").shown_unit, "nm");
        assert_eq!(by("command_0").value(&t), -2.5);
        assert_eq!(by("wake_latency_ns").show(&t), 1.5);
        let lim = Limits {
            input: Some(vec![10.0, 4.0]),
            contour: Some(1e-8),
            ..Default::default()
        };
        assert_eq!(lim.of(by("command_1")), Some(4.0));
        assert_eq!(lim.of(by("contour_error")), Some(1e-8));
        assert_eq!(lim.of(by("position_0")), None);
        assert_eq!(Limits::default().of(by("command_1")), None);

        let mut u = t;
        u.command[0] = 1.5;
        let st = stats([t, u].iter(), &sig, &lim);
        let c0 = st.iter().find(|s| s.name == "command_0").unwrap();
        assert_eq!((c0.min, c0.max, c0.mean, c0.last), (-2.5, 1.5, -0.5, 1.5));
        assert_eq!(c0.limit, Some(10.0));
        assert!(stats([].iter(), &sig, &lim).is_empty());
    }

    #[test]
    fn status_words_read_as_states() {
        assert_eq!(state_text(0), "running");
        let w = status_bits::SAFE_STOP | status_bits::DONE;
        assert_eq!(state_text(w), "safe stop [SAFE_STOP DONE]");
        let t = Telemetry {
            status: status_bits::QP_FALLBACK,
            ..Default::default()
        };
        let c = status_counts([t, t, Telemetry::default()].iter());
        assert!(c.contains(&("QP_FALLBACK", 2)) && c.contains(&("DONE", 0)));
    }
}
