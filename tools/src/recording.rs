//! Reading a telemetry recording (`tools launch --record FILE.csv`,
//! `controller --telemetry-out FILE.csv`) back into [`Telemetry`] samples,
//! with its sidecar `FILE.csv.meta.json` when there is one.
//!
//! Columns are matched by their name before any `[unit]`
//! ([`controller::daemon::telemetry::column_name`]), so recordings with and
//! without units in the header read alike; columns this reader does not know
//! are ignored, missing optional ones read as 0.

use std::path::{Path, PathBuf};

use controller::config::ControllerConfig;
use controller::daemon::telemetry::{column_name, sidecar_path};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{MAX_AXES, Telemetry};

use crate::signals::Limits;

/// A recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be read.
    #[error("cannot read the recording {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// The file is not a telemetry recording, or a value is not a number.
    #[error(
        "{path}: {reason} (expected a telemetry CSV of `tools launch --record` or \
         `controller --telemetry-out`)"
    )]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The sidecar exists but does not parse.
    #[error("{path}: {reason}")]
    Sidecar {
        /// The sidecar file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// Writes a column's value into a sample (axis index, value).
type Setter = fn(&mut Telemetry, usize, f64);

/// A recording read into memory.
#[derive(Clone, Debug)]
pub struct Recording {
    /// The CSV file.
    pub path: PathBuf,
    /// One sample per line.
    pub samples: Vec<Telemetry>,
    /// Axes (the `position_<i>` columns).
    pub n_axes: usize,
    /// Inputs (the `command_<i>` columns).
    pub n_inputs: usize,
    /// The sidecar's content, if the file has one.
    pub meta: Option<serde_json::Value>,
}

/// Which field of [`Telemetry`] a column fills.
fn setter(name: &str) -> Option<fn(&mut Telemetry, usize, f64)> {
    if let Some((base, i)) = name.rsplit_once('_')
        && i.parse::<usize>().is_ok_and(|i| i < MAX_AXES)
    {
        // The axis index comes with the column (`axis_of`).
        let f: fn(&mut Telemetry, usize, f64) = match base {
            "measured" => |t, i, v| t.measured[i] = v,
            "position" => |t, i, v| t.position[i] = v,
            "velocity" => |t, i, v| t.velocity[i] = v,
            "reference" => |t, i, v| t.reference[i] = v,
            "command" => |t, i, v| t.command[i] = v,
            _ => return None,
        };
        return Some(f);
    }
    let f: fn(&mut Telemetry, usize, f64) = match name {
        "seq" => |t, _, v| t.header.seq = v as u64,
        "tick" => |t, _, v| t.tick = v as u64,
        "t_ns" => |t, _, v| t.header.t_ns = v as u64,
        "wake_latency_ns" => |t, _, v| t.wake_latency_ns = v as i64,
        "compute_ns" => |t, _, v| t.compute_ns = v as u64,
        "e2e_latency_ns" => |t, _, v| t.e2e_latency_ns = v as u64,
        "overruns" => |t, _, v| t.overruns = v as u64,
        "missed_ticks" => |t, _, v| t.missed_ticks = v as u64,
        "loop_allocations" => |t, _, v| t.loop_allocations = v as u64,
        "frames_received" => |t, _, v| t.frames_received = v as u64,
        "frames_lost" => |t, _, v| t.frames_lost = v as u64,
        "frames_invalid" => |t, _, v| t.frames_invalid = v as u64,
        "status" => |t, _, v| t.status = v as u32,
        "estimator_status" => |t, _, v| t.estimator_status = v as u32,
        "qp_status" => |t, _, v| t.qp_status = v as u32,
        "qp_iterations" => |t, _, v| t.qp_iterations = v as u32,
        "qp_active" => |t, _, v| t.qp_active = v as u32,
        "qp_solve_ns" => |t, _, v| t.qp_solve_ns = v as u64,
        "path_param" => |t, _, v| t.path_param = v,
        "contour_error" => |t, _, v| t.contour_error = v,
        _ => return None,
    };
    Some(f)
}

/// The axis index of a per-axis column (`position_1` -> 1).
fn axis_of(name: &str) -> usize {
    name.rsplit_once('_')
        .and_then(|(_, i)| i.parse().ok())
        .unwrap_or(0)
}

impl Recording {
    /// Read `path` and its sidecar.
    pub fn read(path: &Path) -> Result<Self, RecordingError> {
        let text = std::fs::read_to_string(path).map_err(|e| RecordingError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let format = |reason: String| RecordingError::Format {
            path: path.display().to_string(),
            reason,
        };
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .ok_or_else(|| format("empty file".into()))?
            .split(',')
            .map(column_name)
            .collect();
        for required in ["t_ns", "position_0"] {
            if !header.contains(&required) {
                return Err(format(format!(
                    "no `{required}` column (columns: {})",
                    header.join(",")
                )));
            }
        }
        let count = |base: &str| {
            (0..MAX_AXES)
                .take_while(|i| header.contains(&format!("{base}_{i}").as_str()))
                .count()
        };
        let (n_axes, n_inputs) = (count("position"), count("command"));
        let cols: Vec<Option<(Setter, usize)>> = header
            .iter()
            .map(|h| setter(h).map(|f| (f, axis_of(h))))
            .collect();
        let mut samples = Vec::new();
        for (k, line) in lines.enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let mut t = Telemetry {
                n_axes: n_axes as u32,
                ..Default::default()
            };
            for (c, field) in line.split(',').enumerate() {
                let Some(Some((set, i))) = cols.get(c) else {
                    continue;
                };
                let v: f64 = field.trim().parse().map_err(|_| {
                    format(format!(
                        "line {}: column `{}` is {field:?}, not a number",
                        k + 2,
                        header[c]
                    ))
                })?;
                set(&mut t, *i, v);
            }
            samples.push(t);
        }
        let side = sidecar_path(path);
        let meta = match std::fs::read_to_string(&side) {
            Ok(s) => Some(
                serde_json::from_str(&s).map_err(|e| RecordingError::Sidecar {
                    path: side.display().to_string(),
                    reason: format!("not JSON: {e}"),
                })?,
            ),
            Err(_) => None,
        };
        Ok(Self {
            path: path.to_path_buf(),
            samples,
            n_axes,
            n_inputs,
            meta,
        })
    }

    /// Limits from the sidecar's plant and controller texts (units `m` and
    /// `V` and no limits without a sidecar).
    pub fn limits(&self) -> Limits {
        let Some(meta) = &self.meta else {
            return Limits::new(None, None, "no sidecar file".into());
        };
        let text = |k: &str| meta[k]["text"].as_str().map(str::to_string);
        let plant = text("plant").and_then(|t| PlantDescription::from_toml_str(&t).ok());
        let ctrl = text("controller").and_then(|t| ControllerConfig::from_toml_str(&t).ok());
        let mut l = Limits::new(plant.as_ref(), ctrl.as_ref(), "sidecar".into());
        // The sidecar names the units even if the plant text is unusable.
        if let Some(u) = meta["length_unit"].as_str() {
            l.length_unit = u.into();
        }
        if let Some(u) = meta["input_unit"].as_str() {
            l.input_unit = u.into();
        }
        l
    }

    /// Control period, ns: from the sidecar, else from the tick times.
    pub fn period_ns(&self) -> f64 {
        if let Some(p) = self.meta.as_ref().and_then(|m| m["period_ns"].as_f64()) {
            return p;
        }
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) if b.tick > a.tick => {
                (b.header.t_ns - a.header.t_ns) as f64 / (b.tick - a.tick) as f64
            }
            _ => 1e6,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_headers_with_and_without_units_and_names_bad_values() {
        let dir = std::env::temp_dir().join(format!("recording-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.csv");
        let body = "0,5,1000000,7,2.5e-9,1e-9,-3,9\n1,6,2000000,8,2e-9,1.5e-9,4,9\n";
        for header in [
            "seq,tick,t_ns[ns],status[bits],position_0[m],position_1[m],command_0[V],extra\n",
            "seq,tick,t_ns,status,position_0,position_1,command_0,extra\n",
        ] {
            std::fs::write(&p, format!("{header}{body}")).unwrap();
            let r = Recording::read(&p).unwrap();
            assert_eq!((r.n_axes, r.n_inputs, r.samples.len()), (2, 1, 2));
            let s = &r.samples[1];
            assert_eq!((s.tick, s.header.t_ns, s.status), (6, 2_000_000, 8));
            assert_eq!(
                (s.position[0], s.position[1], s.command[0]),
                (2e-9, 1.5e-9, 4.0)
            );
            assert_eq!(r.period_ns(), 1e6);
            assert!(r.meta.is_none() && r.limits().input.is_none());
        }
        std::fs::write(&p, "seq,t_ns,position_0\n0,x,1\n").unwrap();
        let e = Recording::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("`t_ns`") && e.contains("\"x\""),
            "{e}"
        );
        std::fs::write(&p, "x,y\n1,2\n").unwrap();
        let e = Recording::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("no `t_ns` column") && e.contains("tools launch --record"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
