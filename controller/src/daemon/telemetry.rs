//! The non-real-time side of telemetry: a normal-priority thread drains the
//! fixed-size lock-free SPSC queue the loop fills, publishes every sample on
//! `<domain>/controller/telemetry` (publishing allocates in iceoryx2 0.10,
//! which is why it happens here and not on the loop thread), optionally
//! writes a CSV recording, and keeps a digest and tracking statistics for the
//! final report.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use heapless::spsc::Consumer;
use shared_msgs::ipc::Bus;
use shared_msgs::{Domain, MAX_AXES, Telemetry, status_bits};

use super::DaemonError;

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
    /// Write every sample as a CSV line to this file.
    pub record: Option<PathBuf>,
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

/// Header of the CSV recording.
pub fn csv_header(n: usize) -> String {
    let mut s = String::from(
        "seq,tick,t_ns,wake_latency_ns,compute_ns,e2e_latency_ns,overruns,missed_ticks,\
         loop_allocations,frames_received,frames_lost,frames_invalid,status",
    );
    for name in ["measured", "position", "velocity", "reference", "command"] {
        for i in 0..n {
            s.push_str(&format!(",{name}_{i}"));
        }
    }
    s.push_str(
        ",estimator_status,qp_status,qp_iterations,qp_active,qp_solve_ns,path_param,contour_error",
    );
    s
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
        ",{},{},{},{},{},{:e},{:e}",
        t.estimator_status,
        t.qp_status,
        t.qp_iterations,
        t.qp_active,
        t.qp_solve_ns,
        t.path_param,
        t.contour_error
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
    let mut record = match &settings.record {
        Some(path) => {
            let f = std::fs::File::create(path).map_err(|e| DaemonError::Record {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(w, "{}", csv_header(n_axes)).map_err(|e| DaemonError::Record {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
            Some(w)
        }
        None => None,
    };
    let mut s = DrainSummary {
        digest: FNV_OFFSET,
        n_axes,
        ..Default::default()
    };
    let record_err = |e: std::io::Error| DaemonError::Record {
        path: settings
            .record
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
        reason: e.to_string(),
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
}
