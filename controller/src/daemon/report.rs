//! The final statistics, printed as one JSON line on stdout at exit.
//!
//! Stable keys: `mode`, `ticks`, `period_ns`, `overruns`, `missed_ticks`,
//! `wake_latency_ns` / `compute_ns` / `e2e_latency_ns` (each `count`, `min`,
//! `p50`, `p99`, `p999`, `max`, `mean`, `overflow`), `loop_allocations`,
//! `loop_allocated_bytes`, `messages` (`received`, `lost`, `invalid`,
//! `edges_lost`, `receive_errors`, `invalid_by_reason`), `telemetry`
//! (`received`, `published`, `dropped`, `publish_errors`, `digest`),
//! `tracking_rms_estimate` (per axis: reference minus *estimated* position;
//! `tools launch` reports the true tracking error from the plant's truth),
//! `rt` (each set-up step with its errno), `estimator`, `governor`,
//! `domain`, `exit`, `histograms` (non-empty 1 us bins `[us, count]` of wake
//! latency and compute time, with their overflow counts).

use shared_msgs::rt::setup::{Outcome, RtReport};

use super::telemetry::DrainSummary;
use super::{LoopOutcome, Options};

/// The report of one run.
#[derive(Debug)]
pub struct Report {
    json: serde_json::Value,
    loop_allocations: u64,
}

fn fault_json(f: super::core::Fault) -> serde_json::Value {
    serde_json::json!({"code": f.code, "name": f.name(), "tick": f.tick, "t_ns": f.t_ns})
}

impl Report {
    /// Assemble from the loop's and the telemetry thread's results.
    pub fn new(opts: &Options, period_ns: u64, o: LoopOutcome, d: DrainSummary) -> Self {
        let mut by_reason = serde_json::Map::new();
        for (name, n) in shared_msgs::MsgError::ALL
            .iter()
            .map(|e| e.name())
            .zip(o.counters.invalid_by_reason)
        {
            if n > 0 {
                by_reason.insert(name.into(), n.into());
            }
        }
        let bins = |h: &crate::rt::stats::LatencyHistogram| {
            let (b, over) = h.nonzero_bins();
            serde_json::json!({"bins": b, "overflow": over})
        };
        let json = serde_json::json!({
            "mode": opts.mode.as_str(),
            "ticks": o.ticks,
            "period_ns": period_ns,
            "overruns": o.overruns,
            "missed_ticks": o.missed_ticks,
            "wake_latency_ns": o.wake_latency.summary().to_json(),
            "compute_ns": o.compute.summary().to_json(),
            "e2e_latency_ns": o.e2e.summary().to_json(),
            "loop_allocations": o.loop_allocations,
            "loop_allocated_bytes": o.loop_allocated_bytes,
            "messages": {
                "received": o.counters.frames_received,
                "lost": o.counters.frames_lost,
                "invalid": o.counters.frames_invalid,
                "edges_lost": o.counters.edges_lost,
                "receive_errors": o.counters.receive_errors,
                "invalid_by_reason": by_reason,
            },
            "telemetry": {
                "received": d.received,
                "published": d.published,
                "dropped": o.telemetry_dropped,
                "publish_errors": d.publish_errors,
                "digest": format!("{:016x}", d.digest),
            },
            "tracking_rms_estimate": d.tracking_rms(),
            "rt": o.rt.as_ref().map(rt_json).unwrap_or(serde_json::json!({"status": "not applied (lockstep)"})),
            "notify_errors": o.notify_errors,
            "sleep_errors": o.sleep_errors,
            "estimator": o.parts.0,
            "estimator_stats": {
                "divergences": o.estimator_stats.divergences,
                "fallbacks": o.estimator_stats.fallbacks,
                "restarts": o.estimator_stats.restarts,
            },
            "governor": o.parts.1,
            "plant": opts.plant.name,
            "domain": opts.domain.as_str(),
            "exit": o.exit,
            "fault": o.counters.first_fault.map(fault_json),
            "fault_at_exit": o.fault_at_exit.map(fault_json),
            "faults": o.counters.faults,
            "rearms": o.counters.rearms,
            "rearms_refused": o.counters.rearms_refused,
            "histograms": {
                "wake_latency_us": bins(&o.wake_latency),
                "compute_us": bins(&o.compute),
            },
        });
        Self {
            json,
            loop_allocations: o.loop_allocations,
        }
    }

    /// Add what the trace buffer wrote (key `trace`).
    pub fn add_trace(&mut self, t: &super::flight::trace::TraceSummary) {
        self.json["trace"] = t.json();
    }

    /// Add what the flight recorder wrote (key `flight`).
    pub fn add_flight(&mut self, f: &super::flight::file::FlightSummary) {
        self.json["flight"] = f.json();
    }

    /// The report as JSON.
    pub fn json(&self) -> &serde_json::Value {
        &self.json
    }

    /// Allocations of the loop thread.
    pub fn loop_allocations(&self) -> u64 {
        self.loop_allocations
    }
}

/// `{"status": "ok"|"skipped"|"failed", "errno": n, "error": "..."}`.
pub fn outcome_json(o: Outcome) -> serde_json::Value {
    match o {
        Outcome::Skipped => serde_json::json!({"status": "skipped"}),
        Outcome::Ok => serde_json::json!({"status": "ok"}),
        Outcome::Failed(e) => serde_json::json!({
            "status": "failed",
            "errno": e,
            "error": std::io::Error::from_raw_os_error(e).to_string(),
        }),
    }
}

/// Every real-time set-up step with its outcome.
pub fn rt_json(r: &RtReport) -> serde_json::Value {
    serde_json::json!({
        "mlockall": outcome_json(r.lock_memory),
        "sched_fifo": outcome_json(r.sched_fifo),
        "priority": r.priority,
        "affinity": outcome_json(r.affinity),
        "timer_slack": outcome_json(r.timer_slack),
        "cpu": r.cpu,
        "prefaulted_stack_bytes": r.prefaulted_stack_bytes,
    })
}
