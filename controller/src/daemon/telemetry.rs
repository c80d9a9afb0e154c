//! The non-real-time side of telemetry: a normal-priority thread drains the
//! fixed-size lock-free SPSC queue the loop fills, publishes every sample on
//! `<domain>/controller/telemetry` (publishing allocates in iceoryx2 0.10,
//! which is why it happens here and not on the loop thread), optionally
//! writes a CSV recording, and keeps a digest and tracking statistics for the
//! final report.
//!
//! # Recordings
//!
//! A recording is a CSV file (one line per tick, header first) that numpy,
//! pandas and MATLAB read as is, plus a sidecar JSON file
//! [`sidecar_path`] (`<file>.meta.json`) written when the recording starts:
//! the plant and controller files used (path, FNV-1a digest, text), rates,
//! units, the meaning of every status bit and QP status code, versions and
//! the start time ([`RecordingInfo`]). Each header column carries its unit
//! in brackets, `position_0[m]`, `command_0[V]`, `t_ns[ns]`, `status[bits]`;
//! the name before the bracket is the column's name ([`column_name`]), so
//! readers match on that. The file is flushed at least every
//! [`FLUSH_EVERY`] and at the end of the run, also one ended by
//! SIGINT/SIGTERM.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use heapless::spsc::Consumer;
use shared_msgs::ipc::Bus;
use shared_msgs::plant::PlantDescription;
use shared_msgs::{Domain, MAX_AXES, PROTOCOL_VERSION, Telemetry, status_bits};

use super::{DaemonError, Mode};
use crate::config::ControllerConfig;
use crate::qp::Status;

/// Capacity of the queue between the loop and this thread (one slot stays
/// free in heapless 0.9's SPSC queue): 1 s of telemetry at 1 kHz.
pub const QUEUE_LEN: usize = 1024;

/// The queue type.
pub type TelemetryQueue = heapless::spsc::Queue<Telemetry, QUEUE_LEN>;

/// What the drain thread does besides draining.
#[derive(Clone, Debug)]
pub struct DrainSettings {
    /// Domain of the publisher.
    pub domain: Domain,
    /// Publish on iceoryx2.
    pub publish: bool,
    /// Write every sample as a CSV line.
    pub record: Option<Recording>,
}

/// What the drain thread saw.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DrainSummary {
    /// Samples taken from the queue.
    pub received: u64,
    /// Samples published.
    pub published: u64,
    /// Publish calls that failed.
    pub publish_errors: u64,
    /// FNV-1a digest of every sample's deterministic fields (everything but
    /// the wall-clock timings); equal digests mean equal runs.
    pub digest: u64,
    /// Axes.
    pub n_axes: usize,
    /// Sum of squared (reference - estimated position) per axis over the
    /// controlled ticks.
    pub tracking_sumsq: [f64; MAX_AXES],
    /// Controlled ticks in `tracking_sumsq`.
    pub tracking_ticks: u64,
}

impl DrainSummary {
    /// RMS of (reference - estimated position) per axis.
    pub fn tracking_rms(&self) -> Vec<f64> {
        let n = self.tracking_ticks.max(1) as f64;
        self.tracking_sumsq[..self.n_axes]
            .iter()
            .map(|s| (s / n).sqrt())
            .collect()
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

fn fnv(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(FNV_PRIME);
    }
    h
}

/// Digest of the deterministic fields of one sample, chained onto `h`.
pub fn digest_sample(mut h: u64, t: &Telemetry) -> u64 {
    let n = (t.n_axes as usize).min(MAX_AXES);
    for v in [
        t.tick,
        t.header.t_ns,
        t.frames_received,
        t.frames_lost,
        t.frames_invalid,
        t.status as u64,
        t.estimator_status as u64,
        t.qp_status as u64,
        t.qp_iterations as u64,
        t.qp_active as u64,
    ] {
        h = fnv(h, &v.to_le_bytes());
    }
    for arr in [
        &t.measured,
        &t.position,
        &t.velocity,
        &t.reference,
        &t.command,
    ] {
        for v in &arr[..n] {
            h = fnv(h, &v.to_bits().to_le_bytes());
        }
    }
    for v in [t.path_param, t.contour_error] {
        h = fnv(h, &v.to_bits().to_le_bytes());
    }
    h
}

/// What a column measures, for its unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Quantity {
    /// A count or a number without unit.
    Count,
    /// Nanoseconds.
    Ns,
    /// A word of flag bits.
    Bits,
    /// An enumerated code.
    Code,
    /// Plant length unit.
    Length,
    /// Plant length unit per second.
    Velocity,
    /// Plant input unit.
    Input,
}

/// The columns of a recording of `n` axes, in order.
fn columns(n: usize) -> Vec<(String, Quantity)> {
    use Quantity::*;
    let mut c: Vec<(String, Quantity)> = [
        ("seq", Count),
        ("tick", Count),
        ("t_ns", Ns),
        ("wake_latency_ns", Ns),
        ("compute_ns", Ns),
        ("e2e_latency_ns", Ns),
        ("overruns", Count),
        ("missed_ticks", Count),
        ("loop_allocations", Count),
        ("frames_received", Count),
        ("frames_lost", Count),
        ("frames_invalid", Count),
        ("status", Bits),
    ]
    .into_iter()
    .map(|(n, q)| (n.to_string(), q))
    .collect();
    for (name, q) in [
        ("measured", Length),
        ("position", Length),
        ("velocity", Velocity),
        ("reference", Length),
        ("command", Input),
    ] {
        c.extend((0..n).map(|i| (format!("{name}_{i}"), q)));
    }
    c.extend(
        [
            ("estimator_status", Bits),
            ("qp_status", Code),
            ("qp_iterations", Count),
            ("qp_active", Count),
            ("qp_solve_ns", Ns),
            // tau: segments along the contour, or the trajectory time.
            ("path_param", Count),
            ("contour_error", Length),
            // The latched fault (shared_msgs::fault_codes), re-arms so far.
            ("fault", Code),
            ("rearms", Count),
        ]
        .map(|(n, q)| (n.to_string(), q)),
    );
    c
}

fn unit(q: Quantity, length_unit: &str, input_unit: &str) -> Option<String> {
    match q {
        Quantity::Count => None,
        Quantity::Ns => Some("ns".into()),
        Quantity::Bits => Some("bits".into()),
        Quantity::Code => Some("code".into()),
        Quantity::Length => Some(length_unit.into()),
        Quantity::Velocity => Some(format!("{length_unit}/s")),
        Quantity::Input => Some(input_unit.into()),
    }
}

/// Header of the CSV recording, column names only.
pub fn csv_header(n: usize) -> String {
    let names: Vec<String> = columns(n).into_iter().map(|(c, _)| c).collect();
    names.join(",")
}

/// Header of the CSV recording with each unit in brackets:
/// `t_ns[ns]`, `position_0[<length unit>]`, `command_0[<input unit>]`,
/// `status[bits]`, `qp_status[code]`; counts have none.
pub fn csv_header_with_units(n: usize, length_unit: &str, input_unit: &str) -> String {
    let cols: Vec<String> = columns(n)
        .into_iter()
        .map(|(c, q)| match unit(q, length_unit, input_unit) {
            Some(u) => format!("{c}[{u}]"),
            None => c,
        })
        .collect();
    cols.join(",")
}

/// The name of a header column without its unit: `position_0[m]` ->
/// `position_0`; a column without a unit is its own name.
pub fn column_name(header_column: &str) -> &str {
    let h = header_column.trim();
    match h.find('[') {
        Some(i) if h.ends_with(']') => &h[..i],
        _ => h,
    }
}

/// The sidecar of the recording `csv`: `<csv>.meta.json` (`run.csv` ->
/// `run.csv.meta.json`, which no `--report FILE.json` can be).
pub fn sidecar_path(csv: &Path) -> PathBuf {
    let mut s = csv.as_os_str().to_owned();
    s.push(".meta.json");
    PathBuf::from(s)
}

/// The recording is flushed at least this often while the run goes on.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// A recording to write: the CSV file and what its header and sidecar
/// say about the run.
#[derive(Clone, Debug)]
pub struct Recording {
    /// The CSV file (the sidecar goes next to it, [`sidecar_path`]).
    pub path: PathBuf,
    /// What it documents.
    pub info: RecordingInfo,
}

/// What the header and sidecar of a recording say about the run.
#[derive(Clone, Debug)]
pub struct RecordingInfo {
    /// Plant length unit.
    pub length_unit: String,
    /// Plant input unit.
    pub input_unit: String,
    /// The sidecar's content; the start time and the columns are added when
    /// the recording starts.
    pub meta: serde_json::Value,
}

/// FNV-1a digest of a file's bytes as 16 hex digits, and its text.
fn file_fingerprint(path: &Path) -> serde_json::Value {
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    match std::fs::read(path) {
        Ok(bytes) => serde_json::json!({
            "path": abs.display().to_string(),
            "fnv1a64": format!("{:016x}", fnv(FNV_OFFSET, &bytes)),
            "text": String::from_utf8_lossy(&bytes),
        }),
        Err(e) => serde_json::json!({
            "path": abs.display().to_string(),
            "error": e.to_string(),
        }),
    }
}

impl RecordingInfo {
    /// Everything a recording of a run of `ctrl` (read from `ctrl_path`) on
    /// `plant` (from `plant_path`) documents.
    pub fn new(
        plant_path: &Path,
        plant: &PlantDescription,
        ctrl_path: &Path,
        ctrl: &ControllerConfig,
        mode: Mode,
        domain: &Domain,
    ) -> Self {
        let mut qp = serde_json::Map::new();
        qp.insert("0".into(), "none (no QP this tick)".into());
        for s in (1..).map_while(Status::from_code) {
            qp.insert(s.code().to_string(), s.name().into());
        }
        let bits: Vec<serde_json::Value> = status_bits::ALL
            .iter()
            .map(|(value, name, meaning)| {
                serde_json::json!({
                    "bit": value.trailing_zeros(),
                    "value": value,
                    "name": name,
                    "meaning": meaning,
                })
            })
            .collect();
        let mut plant_file = file_fingerprint(plant_path);
        plant_file["name"] = plant.name.clone().into();
        plant_file["inputs"] = plant
            .inputs
            .iter()
            .map(|i| serde_json::json!({"name": i.name, "limit": i.limit}))
            .collect();
        plant_file["outputs"] = plant
            .outputs
            .iter()
            .map(|o| serde_json::json!({"name": o.name, "resolution": o.resolution}))
            .collect();
        let mut ctrl_file = file_fingerprint(ctrl_path);
        ctrl_file["governor"] = ctrl.governor.kind.name().into();
        ctrl_file["estimator"] = ctrl.estimator.kind.name().into();
        if ctrl.governor.kind == crate::config::GovernorKind::ContourMpc {
            ctrl_file["contour_bound"] = ctrl.governor.contour_mpc.contour_bound.into();
        }
        let meta = serde_json::json!({
            "format": "motion telemetry recording: CSV, one line per tick, units in brackets",
            "mode": mode.as_str(),
            "domain": domain.as_str(),
            "rate_hz": ctrl.loop_.rate_hz,
            "period_ns": ctrl.loop_.period_ns(),
            "plant_frame_rate_hz": plant.sim.frame_rate_hz,
            "length_unit": plant.length_unit,
            "input_unit": plant.input_unit,
            "plant": plant_file,
            "controller": ctrl_file,
            "status_bits": bits,
            "fault_codes": shared_msgs::fault_codes::ALL
                .iter()
                .map(|(code, name, meaning)| {
                    serde_json::json!({"code": code, "name": name, "meaning": meaning})
                })
                .collect::<Vec<_>>(),
            "qp_status": qp,
            "estimator_status": "estimator-specific status word, 0 = nominal",
            "versions": {
                "controller": env!("CARGO_PKG_VERSION"),
                "protocol": PROTOCOL_VERSION,
            },
        });
        Self {
            length_unit: plant.length_unit.clone(),
            input_unit: plant.input_unit.clone(),
            meta,
        }
    }

    /// The sidecar of a recording of `n_axes` axes started at `start`.
    fn sidecar(&self, n_axes: usize, start: SystemTime) -> serde_json::Value {
        let unix = start
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let mut m = self.meta.clone();
        m["start_unix_s"] = unix.into();
        m["start_utc"] = utc(unix as i64).into();
        m["columns"] = columns(n_axes)
            .into_iter()
            .map(|(c, q)| serde_json::json!({"name": c, "unit": unit(q, &self.length_unit, &self.input_unit)}))
            .collect();
        m
    }
}

/// `YYYY-MM-DDThh:mm:ssZ` of a Unix time (proleptic Gregorian calendar).
fn utc(unix_s: i64) -> String {
    let (days, secs) = (unix_s.div_euclid(86_400), unix_s.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// Create the recording: the sidecar and the CSV header with units.
fn start_recording(
    rec: &Recording,
    n_axes: usize,
) -> std::io::Result<std::io::BufWriter<std::fs::File>> {
    let f = std::fs::File::create(&rec.path)?;
    let mut w = std::io::BufWriter::new(f);
    let info = &rec.info;
    let meta = info.sidecar(n_axes, SystemTime::now());
    let text = serde_json::to_string_pretty(&meta).expect("a JSON value serialises");
    std::fs::write(sidecar_path(&rec.path), text + "\n")?;
    writeln!(
        w,
        "{}",
        csv_header_with_units(n_axes, &info.length_unit, &info.input_unit)
    )?;
    Ok(w)
}

/// The CSV columns that hold wall-clock timings (differ between identical
/// runs).
pub const TIMING_COLUMNS: [&str; 6] = [
    "wake_latency_ns",
    "compute_ns",
    "e2e_latency_ns",
    "overruns",
    "missed_ticks",
    "qp_solve_ns",
];

fn csv_line(w: &mut impl Write, t: &Telemetry) -> std::io::Result<()> {
    let n = (t.n_axes as usize).min(MAX_AXES);
    write!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{}",
        t.header.seq,
        t.tick,
        t.header.t_ns,
        t.wake_latency_ns,
        t.compute_ns,
        t.e2e_latency_ns,
        t.overruns,
        t.missed_ticks,
        t.loop_allocations,
        t.frames_received,
        t.frames_lost,
        t.frames_invalid,
        t.status
    )?;
    for arr in [
        &t.measured,
        &t.position,
        &t.velocity,
        &t.reference,
        &t.command,
    ] {
        for v in &arr[..n] {
            // `{:e}` round-trips f64 exactly.
            write!(w, ",{v:e}")?;
        }
    }
    writeln!(
        w,
        ",{},{},{},{},{},{:e},{:e},{},{}",
        t.estimator_status,
        t.qp_status,
        t.qp_iterations,
        t.qp_active,
        t.qp_solve_ns,
        t.path_param,
        t.contour_error,
        t.fault,
        t.rearms
    )
}

/// Drain `queue` until `done` is set and the queue is empty.
pub fn drain(
    mut queue: Consumer<'_, Telemetry>,
    done: &AtomicBool,
    settings: &DrainSettings,
    n_axes: usize,
) -> Result<DrainSummary, DaemonError> {
    let bus = Bus::new(&settings.domain, "controller-telemetry")?;
    let publisher = if settings.publish {
        Some(bus.telemetry_publisher()?)
    } else {
        None
    };
    let record_err = |e: std::io::Error| DaemonError::Record {
        path: settings
            .record
            .as_ref()
            .map(|r| r.path.display().to_string())
            .unwrap_or_default(),
        reason: e.to_string(),
    };
    let mut record = match &settings.record {
        Some(rec) => Some(start_recording(rec, n_axes).map_err(record_err)?),
        None => None,
    };
    let mut flushed = Instant::now();
    let mut s = DrainSummary {
        digest: FNV_OFFSET,
        n_axes,
        ..Default::default()
    };
    loop {
        // Read `done` before draining: samples queued before it was set are
        // all drained by this pass.
        let finished = done.load(Ordering::Acquire);
        while let Some(t) = queue.dequeue() {
            s.received += 1;
            s.digest = digest_sample(s.digest, &t);
            if t.status & (status_bits::NO_FRAMES | status_bits::SAFE_STOP) == 0 {
                for i in 0..n_axes {
                    let e = t.reference[i] - t.position[i];
                    s.tracking_sumsq[i] += e * e;
                }
                s.tracking_ticks += 1;
            }
            if let Some(p) = &publisher {
                match p.send_copy(t) {
                    Ok(_) => s.published += 1,
                    Err(_) => s.publish_errors += 1,
                }
            }
            if let Some(w) = &mut record {
                csv_line(w, &t).map_err(record_err)?;
            }
        }
        if finished {
            break;
        }
        // Caught up: a good moment to flush, so a reader (or a crash) sees
        // all but the last half second.
        if let Some(w) = &mut record
            && flushed.elapsed() >= FLUSH_EVERY
        {
            w.flush().map_err(record_err)?;
            flushed = Instant::now();
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    if let Some(mut w) = record {
        w.flush().map_err(record_err)?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digest_ignores_timings_but_not_values() {
        let mut a = Telemetry {
            n_axes: 2,
            ..Default::default()
        };
        a.position[1] = 1e-6;
        let mut b = a;
        b.compute_ns = 12345;
        b.wake_latency_ns = 99;
        assert_eq!(digest_sample(FNV_OFFSET, &a), digest_sample(FNV_OFFSET, &b));
        b.position[1] = 1.0000001e-6;
        assert_ne!(digest_sample(FNV_OFFSET, &a), digest_sample(FNV_OFFSET, &b));
        // Unused axes do not count.
        let mut c = a;
        c.position[3] = 5.0;
        assert_eq!(digest_sample(FNV_OFFSET, &a), digest_sample(FNV_OFFSET, &c));
    }

    #[test]
    fn csv_lines_have_the_header_columns() {
        let t = Telemetry {
            n_axes: 2,
            ..Default::default()
        };
        let mut out = Vec::new();
        csv_line(&mut out, &t).unwrap();
        let line = String::from_utf8(out).unwrap();
        assert_eq!(
            line.trim_end().split(',').count(),
            csv_header(2).split(',').count()
        );
        for c in TIMING_COLUMNS {
            assert!(csv_header(2).split(',').any(|h| h == c), "{c}");
        }
    }

    #[test]
    fn units_follow_the_plant_and_stripping_them_gives_the_plain_header() {
        let h = csv_header_with_units(2, "um", "A");
        let cols: Vec<&str> = h.split(',').collect();
        for c in [
            "seq",
            "t_ns[ns]",
            "status[bits]",
            "position_1[um]",
            "velocity_0[um/s]",
            "command_0[A]",
            "qp_status[code]",
            "qp_solve_ns[ns]",
            "contour_error[um]",
        ] {
            assert!(cols.contains(&c), "{c} in {h}");
        }
        let plain: Vec<&str> = cols.iter().map(|c| column_name(c)).collect();
        assert_eq!(plain.join(","), csv_header(2));
        assert_eq!(column_name("x[unclosed"), "x[unclosed");
        assert_eq!(
            sidecar_path(Path::new("out/run.csv")),
            Path::new("out/run.csv.meta.json")
        );
    }

    #[test]
    fn utc_dates_are_civil_dates() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(951_782_400 + 86_399), "2000-02-29T23:59:59Z");
        assert_eq!(utc(1_700_000_000), "2023-11-14T22:13:20Z");
    }
}
