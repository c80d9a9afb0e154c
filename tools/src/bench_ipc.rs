//! `tools bench ipc`: the controller-plant round trip over the services the
//! loop really uses, busy-polled and event-driven.
//!
//! The "controller" side (this process) latches an [`ActuatorCommand`] on
//! `controller/command` (blackboard) and waits for the [`EncoderFrame`]
//! with the same sequence number on `plant/encoder` (publish-subscribe, a
//! full 4 KiB frame as the plant sends). The "plant" side is a separate
//! process (`tools bench ipc --echo ...`, spawned by the benchmark) that
//! answers each new command with a frame.
//!
//! * **busy-poll**: both sides spin (`get()` / `receive()` in a loop), at
//!   normal priority, on different CPUs: the transport's own cost.
//! * **event-driven**: both sides block, as the lockstep loop does: the
//!   controller notifies `controller/wake` after latching, the echo waits on
//!   its listener (`timed_wait`), answers and notifies `plant/heartbeat`, on
//!   which the controller waits. Both under `SCHED_FIFO` (the controller's
//!   priority and CPU; the echo at 70 on CPU 0) where allowed: the cost
//!   includes two wake-ups.
//!
//! Printed: min / median / p99 / p99.9 / max of the round trip, ns.

use std::time::Duration;

use shared_msgs::ipc::{self, Bus};
use shared_msgs::rt::clock::now_ns;
use shared_msgs::rt::setup::{self, RtRequest};
use shared_msgs::{
    ActuatorCommand, Domain, EncoderFrame, Header, ServiceKind, Source, command_flags,
};

use crate::launch::{self, LaunchError};
use crate::procs;

/// Which side/strategy the echo process runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Strategy {
    /// Spin on the ports.
    Busy,
    /// Block on event listeners.
    Event,
}

/// `tools bench ipc` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct IpcBenchArgs {
    /// Round trips measured per strategy (after 500 warm-up ones).
    #[arg(long, default_value_t = 20_000)]
    pub samples: usize,
    /// Bus domain of the benchmark.
    #[arg(long, default_value = "bench-ipc")]
    pub domain: String,
    /// Also write the figures as JSON to this file.
    #[arg(long = "json", value_name = "FILE.json", alias = "report")]
    pub report: Option<std::path::PathBuf>,
    /// Internal: run as the plant-side echo process.
    #[arg(long, value_enum, hide = true)]
    pub echo: Option<Strategy>,
}

const WARMUP: usize = 500;
const TIMEOUT_NS: u64 = 1_000_000_000;

fn err(e: ipc::IpcError) -> LaunchError {
    LaunchError::Ipc(e)
}

/// The plant-side echo (a separate process).
fn echo(domain: &Domain, strategy: Strategy) -> Result<(), LaunchError> {
    if strategy == Strategy::Event {
        let _ = setup::apply(&RtRequest {
            lock_memory: false,
            fifo_priority: Some(70),
            cpu: Some(0),
            prefault_stack_bytes: 0,
            fatal: false,
        });
    } else {
        let _ = setup::pin_to_cpu(0);
    }
    let bus = Bus::new(domain, "bench-echo").map_err(err)?;
    let reader = bus.command_reader().map_err(err)?;
    let frames = bus.encoder_publisher().map_err(err)?;
    let wake = bus.listener(ServiceKind::CommandReady).map_err(err)?;
    let beat = bus.notifier(ServiceKind::Heartbeat).map_err(err)?;
    let mut frame = EncoderFrame {
        n_axes: 2,
        ..Default::default()
    };
    let mut last = u64::MAX;
    let mut idle_since = now_ns();
    loop {
        if strategy == Strategy::Event {
            let _ = wake.timed_wait(|_| {}, Duration::from_millis(100));
        }
        let c = reader.read();
        if c.header.version != 0 && c.header.seq != last {
            last = c.header.seq;
            if c.safe_stop() {
                return Ok(());
            }
            frame.header = Header::new(Source::SimPlant, 1, c.header.seq, c.header.t_ns);
            let _ = frames.send_copy(frame);
            if strategy == Strategy::Event {
                let _ = beat.notify();
            }
            idle_since = now_ns();
        } else if now_ns() - idle_since > 10 * TIMEOUT_NS {
            // The benchmark is gone.
            return Ok(());
        }
    }
}

/// Round-trip statistics, exact (sorted samples), ns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RoundTrip {
    /// Samples.
    pub count: usize,
    /// Min, median, p99, p99.9, max.
    pub min: u64,
    /// See `min`.
    pub p50: u64,
    /// See `min`.
    pub p99: u64,
    /// See `min`.
    pub p999: u64,
    /// See `min`.
    pub max: u64,
    /// Round trips that got no answer within 1 s.
    pub timeouts: usize,
}

impl RoundTrip {
    /// From raw samples.
    pub fn from_samples(mut v: Vec<u64>, timeouts: usize) -> Self {
        v.sort_unstable();
        let q = |p: f64| {
            if v.is_empty() {
                0
            } else {
                v[(((p * v.len() as f64).ceil() as usize).max(1) - 1).min(v.len() - 1)]
            }
        };
        Self {
            count: v.len(),
            min: v.first().copied().unwrap_or(0),
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: v.last().copied().unwrap_or(0),
            timeouts,
        }
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "count": self.count, "min": self.min, "p50": self.p50, "p99": self.p99,
            "p999": self.p999, "max": self.max, "timeouts": self.timeouts,
        })
    }
}

fn measure(domain: &Domain, strategy: Strategy, samples: usize) -> Result<RoundTrip, LaunchError> {
    let exe = std::env::current_exe().map_err(|e| LaunchError::File(e.to_string()))?;
    let strat = match strategy {
        Strategy::Busy => "busy",
        Strategy::Event => "event",
    };
    let child = procs::spawn(
        "bench echo",
        &exe,
        &[
            "bench".into(),
            "ipc".into(),
            "--echo".into(),
            strat.into(),
            "--domain".into(),
            domain.to_string(),
        ],
    )?;
    let result = (|| {
        let bus = Bus::new(domain, "bench").map_err(err)?;
        let writer = bus.command_writer().map_err(err)?;
        let frames = bus.encoder_subscriber().map_err(err)?;
        let wake = bus.notifier(ServiceKind::CommandReady).map_err(err)?;
        let beat = bus.listener(ServiceKind::Heartbeat).map_err(err)?;
        let cpu = setup::online_cpus().saturating_sub(1);
        if strategy == Strategy::Event {
            let _ = setup::apply(&RtRequest {
                lock_memory: false,
                fifo_priority: Some(80),
                cpu: Some(cpu),
                prefault_stack_bytes: 0,
                fatal: false,
            });
        } else {
            let _ = setup::pin_to_cpu(cpu);
        }
        let mut cmd = ActuatorCommand {
            n_axes: 2,
            ..Default::default()
        };
        let mut out = Vec::with_capacity(samples);
        let mut timeouts = 0;
        // The echo needs a moment to connect: retry the first command.
        let mut seq = 0u64;
        for k in 0..(WARMUP + samples) {
            seq += 1;
            cmd.header = Header::new(Source::Controller, 1, seq, now_ns());
            let t0 = now_ns();
            writer.write(&cmd);
            if strategy == Strategy::Event {
                let _ = wake.notify();
            }
            let answered = loop {
                let mut hit = false;
                while let Ok(Some(f)) = frames.receive() {
                    if f.header.seq == seq {
                        hit = true;
                    }
                }
                if hit {
                    break true;
                }
                if now_ns() - t0 > TIMEOUT_NS {
                    break false;
                }
                if strategy == Strategy::Event {
                    let _ = beat.timed_wait(|_| {}, Duration::from_millis(10));
                    if k < WARMUP {
                        let _ = wake.notify();
                    }
                }
            };
            let t1 = now_ns();
            if k >= WARMUP {
                if answered {
                    out.push(t1 - t0);
                } else {
                    timeouts += 1;
                }
            }
        }
        cmd.header = Header::new(Source::Controller, 1, seq + 1, now_ns());
        cmd.flags = command_flags::SAFE_STOP;
        writer.write(&cmd);
        let _ = wake.notify();
        Ok(RoundTrip::from_samples(out, timeouts))
    })();
    let done = child.wait(Duration::from_secs(15));
    if done.code() != 0 && result.is_ok() {
        return Err(LaunchError::Child(format!(
            "the echo process exited with code {}",
            done.code()
        )));
    }
    result
}

/// Run the subcommand.
pub fn run(args: &IpcBenchArgs) -> Result<(), LaunchError> {
    let domain = Domain::new(&args.domain).map_err(|e| LaunchError::Flag {
        flag: "domain",
        value: format!("{:?}", args.domain),
        allowed: e.to_string(),
    })?;
    if let Some(s) = args.echo {
        return echo(&domain, s);
    }
    if args.samples == 0 {
        return Err(LaunchError::Flag {
            flag: "samples",
            value: "0".into(),
            allowed: "at least 1".into(),
        });
    }
    ipc::cleanup_dead_nodes(&domain).map_err(err)?;
    let live = ipc::live_nodes(&domain).map_err(err)?;
    if live > 0 {
        return Err(LaunchError::DomainInUse {
            domain: domain.to_string(),
            nodes: live,
        });
    }
    let _ = ipc::remove_domain_files(&domain);
    let busy = measure(&domain, Strategy::Busy, args.samples)?;
    let _ = ipc::remove_domain_files(&domain);
    let event = measure(&domain, Strategy::Event, args.samples)?;
    let _ = ipc::remove_domain_files(&domain);
    println!(
        "bench ipc: command ({} B, blackboard) -> frame ({} B, publish-subscribe) round trip, ns",
        core::mem::size_of::<ActuatorCommand>(),
        core::mem::size_of::<EncoderFrame>()
    );
    println!(
        "{:<14} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
        "", "min", "median", "p99", "p99.9", "max", "timeouts"
    );
    for (name, r) in [("busy-poll", &busy), ("event-driven", &event)] {
        println!(
            "{name:<14} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
            r.min, r.p50, r.p99, r.p999, r.max, r.timeouts
        );
    }
    let json = serde_json::json!({
        "samples": args.samples,
        "command_bytes": core::mem::size_of::<ActuatorCommand>(),
        "frame_bytes": core::mem::size_of::<EncoderFrame>(),
        "busy_poll_ns": busy.json(),
        "event_driven_ns": event.json(),
    });
    if let Some(path) = &args.report {
        launch::write_report(path, &json)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_percentiles_of_sorted_samples() {
        let r = RoundTrip::from_samples((1..=1000).rev().collect(), 2);
        assert_eq!(
            (r.min, r.p50, r.p99, r.p999, r.max),
            (1, 500, 990, 999, 1000)
        );
        assert_eq!((r.count, r.timeouts), (1000, 2));
        assert_eq!(RoundTrip::from_samples(vec![], 0).p50, 0);
    }
}
