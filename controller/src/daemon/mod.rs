//! The controller daemon: start-up, the real-time loop, shutdown, report.
//!
//! Threads:
//!
//! * **loop** (`controller-rt`): builds its own iceoryx2 node and ports
//!   (they are not `Send`), waits for the plant's first frame, applies the
//!   real-time set-up to itself (real-time mode), records its allocation
//!   count and runs the loop; see [`crate::rt`] for why each call in it is
//!   allocation-free;
//! * **telemetry** (`controller-telemetry`, normal priority): drains the
//!   SPSC queue and publishes ([`telemetry`]);
//! * **main**: builds everything from the configuration, joins both, prints
//!   the report.
//!
//! Modes:
//!
//! * **real time**: ticks on absolute deadlines of `CLOCK_MONOTONIC`
//!   ([`crate::rt::ticker`]: overruns counted, missed ticks skipped, phase
//!   kept); each tick takes whatever frames arrived since the previous one;
//! * **lockstep**: the plant's frames drive the loop. The loop latches a
//!   command whose `next_t_ns` is one period on, notifies `controller/wake`,
//!   and waits on `plant/heartbeat` (listener `timed_wait`) for the frame
//!   that ends the period; tick time is the frame's time. Deterministic: a
//!   run depends only on the configuration and the plant seed. Telemetry is
//!   lossless (the loop waits for queue space; lockstep has no deadline).
//!
//! Start: in lockstep the loop first latches command 0 (`STARTING`, zero
//! output, `next_t_ns = 0`) and notifies until the plant answers with its
//! frame at time 0; in real time it waits for the first frame. Stop: on
//! SIGINT/SIGTERM (the `stop` flag), after `max_ticks`, or when frames stop
//! (lockstep: an error) the loop latches a `SAFE_STOP` command (zero output)
//! and returns its statistics.

pub mod core;
pub mod report;
pub mod telemetry;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shared_msgs::ipc::{Bus, IpcError};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{ActuatorCommand, Domain, ServiceKind, Telemetry, command_flags, status_bits};

use crate::alloc_count::{thread_allocated_bytes, thread_allocations};
use crate::config::{ConfigError, ControllerConfig};
use crate::factory::{self, BuildContext};
use crate::rt::clock::now_ns;
use crate::rt::setup::{self, RtError, RtReport, RtRequest};
use crate::rt::stats::LatencyHistogram;
use crate::rt::ticker::Ticker;

use self::core::{ControlCore, Counters};
use self::telemetry::{DrainSettings, DrainSummary, TelemetryQueue};

pub use shared_msgs::rt::ClockMode as Mode;

/// Everything a run needs.
#[derive(Clone, Debug)]
pub struct Options {
    /// Validated controller configuration.
    pub config: ControllerConfig,
    /// Validated plant description.
    pub plant: PlantDescription,
    /// Bus domain.
    pub domain: Domain,
    /// Clock mode.
    pub mode: Mode,
    /// Stop after this many ticks (`None`: until a signal).
    pub max_ticks: Option<u64>,
    /// CSV recording of the telemetry.
    pub record: Option<PathBuf>,
}

/// Why the daemon could not run (or stopped with an error).
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Configuration refused (names the key).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// iceoryx2 set-up failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A refused real-time step with `rt.fatal = true`.
    #[error(transparent)]
    Rt(#[from] RtError),
    /// No frame arrived in time at start.
    #[error(
        "no valid encoder frame from the plant in domain {domain:?} within {seconds} s \
         (is sim-plant or the bridge running with the same --domain and --mode {mode}?)"
    )]
    NoPlant {
        /// Domain.
        domain: String,
        /// Mode.
        mode: &'static str,
        /// The timeout.
        seconds: f64,
    },
    /// Lockstep: the plant stopped answering.
    #[error(
        "lockstep: the plant stopped answering (no frame {seconds} s after command {seq}); \
         {received} frames received, {invalid} refused"
    )]
    PlantStopped {
        /// The unanswered command.
        seq: u64,
        /// The timeout.
        seconds: f64,
        /// Frames received so far.
        received: u64,
        /// Frames refused so far.
        invalid: u64,
    },
    /// The telemetry recording could not be written.
    #[error("cannot write the telemetry recording {path}: {reason}")]
    Record {
        /// File.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// A thread panicked.
    #[error("the {0} thread panicked")]
    Panic(&'static str),
}

/// What the loop thread hands back.
#[derive(Debug)]
pub struct LoopOutcome {
    /// Ticks executed.
    pub ticks: u64,
    /// Overrun wake-ups.
    pub overruns: u64,
    /// Deadlines skipped.
    pub missed_ticks: u64,
    /// Wake-up minus deadline, ns (real time only).
    pub wake_latency: Box<LatencyHistogram>,
    /// Wake-up to command latched, ns.
    pub compute: Box<LatencyHistogram>,
    /// Newest edge (or frame) time to command latched, ns.
    pub e2e: Box<LatencyHistogram>,
    /// Allocations by the loop thread after the loop started.
    pub loop_allocations: u64,
    /// Bytes of those allocations.
    pub loop_allocated_bytes: u64,
    /// Message counters.
    pub counters: Counters,
    /// Telemetry samples the queue had no room for.
    pub telemetry_dropped: u64,
    /// Real-time set-up outcome (real time only).
    pub rt: Option<RtReport>,
    /// Notify calls that failed.
    pub notify_errors: u64,
    /// Failed absolute sleeps.
    pub sleep_errors: u64,
    /// Why the loop ended.
    pub exit: &'static str,
    /// Estimator and governor names.
    pub parts: (&'static str, &'static str),
}

/// Largest number of frames drained per tick (bounded loop): the subscriber
/// buffer and some.
const MAX_DRAIN: usize = shared_msgs::ipc::ENCODER_BUFFER + 16;

/// Lockstep: listener wait slice (the stop flag is checked between slices).
const WAIT_SLICE: Duration = Duration::from_millis(10);

/// Lockstep start: re-notify the plant this often until it answers.
const KICK_INTERVAL_NS: u64 = 50_000_000;

struct Ports {
    frames: iceoryx2::port::subscriber::Subscriber<
        shared_msgs::ipc::Ipc,
        shared_msgs::EncoderFrame,
        (),
    >,
    command: shared_msgs::ipc::CommandWriter,
    wake: iceoryx2::port::notifier::Notifier<shared_msgs::ipc::Ipc>,
    heartbeat: iceoryx2::port::listener::Listener<shared_msgs::ipc::Ipc>,
    _bus: Bus,
}

impl Ports {
    fn new(domain: &Domain) -> Result<Self, DaemonError> {
        let bus = Bus::new(domain, "controller")?;
        Ok(Self {
            frames: bus.encoder_subscriber()?,
            command: bus.command_writer()?,
            wake: bus.notifier(ServiceKind::CommandReady)?,
            heartbeat: bus.listener(ServiceKind::Heartbeat)?,
            _bus: bus,
        })
    }

    /// Take every frame that arrived into `core` (bounded).
    #[inline]
    fn drain(&self, core: &mut ControlCore) {
        for _ in 0..MAX_DRAIN {
            match self.frames.receive() {
                Ok(Some(sample)) => {
                    // Refusals are counted inside.
                    let _ = core.ingest(&sample);
                }
                Ok(None) => break,
                Err(_) => {
                    core.counters.receive_errors += 1;
                    break;
                }
            }
        }
    }

    fn latch(&self, cmd: &ActuatorCommand, notify: bool, errors: &mut u64) {
        self.command.write(cmd);
        if notify && self.wake.notify().is_err() {
            *errors += 1;
        }
    }
}

struct LoopInput<'q> {
    core: ControlCore,
    queue: heapless::spsc::Producer<'q, Telemetry>,
    mode: Mode,
    period_ns: u64,
    max_ticks: u64,
    frame_timeout_ns: u64,
    start_timeout_s: f64,
    rt_request: RtRequest,
    domain: Domain,
}

/// Build, run until stopped, return the report.
pub fn run(opts: Options, stop: &AtomicBool) -> Result<report::Report, DaemonError> {
    let cfg = &opts.config;
    cfg.validate()?;
    let period_ns = cfg.loop_.period_ns();
    let ctx = BuildContext {
        config: cfg,
        plant: &opts.plant,
        period_s: period_ns as f64 * 1e-9,
        lockstep: opts.mode == Mode::Lockstep,
    };
    let estimator = factory::build_estimator(&ctx)?;
    let governor = factory::build_governor(&ctx)?;
    let pid = factory::build_feedback(&ctx)?;
    let (_, _, p) = opts.plant.dims();
    let resolution: Vec<f64> = opts.plant.outputs.iter().map(|o| o.resolution).collect();
    let limits: Vec<f64> = opts.plant.inputs.iter().map(|i| i.limit).collect();
    let core = ControlCore::new(p, period_ns, &resolution, &limits, estimator, governor, pid);
    let rt_request = cfg.rt.request(setup::online_cpus());
    let mut queue: Box<TelemetryQueue> = Box::default();
    let (producer, consumer) = queue.split();
    let done = AtomicBool::new(false);
    let drain_settings = DrainSettings {
        domain: opts.domain.clone(),
        publish: cfg.telemetry.publish,
        record: opts.record.clone(),
    };
    let input = LoopInput {
        core,
        queue: producer,
        mode: opts.mode,
        period_ns,
        max_ticks: opts.max_ticks.unwrap_or(u64::MAX),
        frame_timeout_ns: (cfg.loop_.frame_timeout_ms * 1e6) as u64,
        start_timeout_s: cfg.loop_.start_timeout_s,
        rt_request,
        domain: opts.domain.clone(),
    };
    let (outcome, drained) = std::thread::scope(|s| {
        let rt = std::thread::Builder::new()
            .name("controller-rt".into())
            .stack_size(8 << 20)
            .spawn_scoped(s, || {
                let r = run_loop(input, stop);
                done.store(true, Ordering::Release);
                r
            })
            .expect("spawn the loop thread");
        let tel = std::thread::Builder::new()
            .name("controller-telemetry".into())
            .spawn_scoped(s, || telemetry::drain(consumer, &done, &drain_settings, p))
            .expect("spawn the telemetry thread");
        let outcome = rt.join().map_err(|_| DaemonError::Panic("loop"));
        let drained = tel.join().map_err(|_| DaemonError::Panic("telemetry"));
        (outcome, drained)
    });
    let outcome = outcome??;
    let drained: DrainSummary = drained??;
    Ok(report::Report::new(&opts, period_ns, outcome, drained))
}

fn run_loop(mut inp: LoopInput<'_>, stop: &AtomicBool) -> Result<LoopOutcome, DaemonError> {
    let lockstep = inp.mode == Mode::Lockstep;
    // Real-time set-up before the ports exist: mlockall and pre-faulting
    // take tens of ms, during which the plant's frames would pile up in the
    // subscriber and overflow it.
    let rt = if lockstep {
        // Lockstep has no deadlines; SCHED_FIFO would only starve the
        // telemetry thread while the loop waits for queue space.
        None
    } else {
        Some(setup::apply(&inp.rt_request)?)
    };
    if let Some(r) = &rt {
        eprintln!("controller: real-time set-up: {r}");
    }
    let ports = Ports::new(&inp.domain)?;
    let mut wake_latency = LatencyHistogram::boxed();
    let mut compute = LatencyHistogram::boxed();
    let mut e2e = LatencyHistogram::boxed();
    let mut cmd = ActuatorCommand::default();
    let mut tel = Telemetry::default();
    let mut notify_errors = 0u64;
    let start_timeout_ns = (inp.start_timeout_s * 1e9) as u64;

    // Start: get the first frame (and, in lockstep, have the plant connect
    // to our notifier) before anything is measured.
    let t_start = now_ns();
    let mut last_kick = 0u64;
    if lockstep {
        cmd = inp.core.starting_command();
    }
    while !inp.core.have_frame() {
        if stop.load(Ordering::Relaxed) {
            return Ok(empty_outcome(
                &inp,
                "stopped before the plant answered",
                wake_latency,
                compute,
                e2e,
            ));
        }
        let now = now_ns();
        if now - t_start > start_timeout_ns {
            return Err(DaemonError::NoPlant {
                domain: inp.domain.to_string(),
                mode: inp.mode.as_str(),
                seconds: inp.start_timeout_s,
            });
        }
        if lockstep && now - last_kick > KICK_INTERVAL_NS {
            ports.latch(&cmd, true, &mut notify_errors);
            last_kick = now;
        }
        let _ = ports.heartbeat.timed_wait(|_| {}, WAIT_SLICE);
        ports.drain(&mut inp.core);
    }
    // Warm-up of the hot-path calls.
    let _ = ports.wake.notify();
    let _ = ports.heartbeat.try_wait(|_| {});
    let first_frame_t = inp.core.frame_t_ns();

    let allocs0 = thread_allocations();
    let bytes0 = thread_allocated_bytes();
    let mut ticks = 0u64;
    let mut telemetry_dropped = 0u64;
    let mut exit = "tick limit reached";
    let mut ticker = Ticker::new(
        inp.period_ns,
        (now_ns() / inp.period_ns + 2) * inp.period_ns,
    );
    let mut tick = 0u64;
    let mut t_tick = first_frame_t;
    let mut last_frame_seen_ns = now_ns();
    loop {
        if stop.load(Ordering::Relaxed) {
            exit = "stopped by signal";
            break;
        }
        if tick >= inp.max_ticks {
            break;
        }
        let (woke, latency) = if lockstep {
            (now_ns(), 0)
        } else {
            let w = ticker.wait();
            tick = w.tick;
            t_tick = w.deadline_ns;
            if tick >= inp.max_ticks {
                break;
            }
            wake_latency.record(w.latency_ns);
            ports.drain(&mut inp.core);
            (w.woke_ns, w.latency_ns)
        };
        if inp.core.fresh_frames() > 0 {
            last_frame_seen_ns = woke;
        }
        let stale = !lockstep && woke - last_frame_seen_ns > inp.frame_timeout_ns;
        if stale {
            inp.core.restart();
            inp.core.idle(
                tick,
                t_tick,
                command_flags::SAFE_STOP,
                status_bits::NO_FRAMES,
                &mut cmd,
                &mut tel,
            );
        } else if !inp.core.have_frame() {
            inp.core.idle(
                tick,
                t_tick,
                command_flags::STARTING,
                status_bits::NO_FRAMES,
                &mut cmd,
                &mut tel,
            );
        } else {
            if lockstep {
                t_tick = inp.core.frame_t_ns();
            }
            // Real time: estimate at the wake-up (every edge so far is older);
            // lockstep: at the simulated frame time, never the wall clock.
            let t_est = if lockstep { t_tick } else { woke.max(t_tick) };
            inp.core.compute(tick, t_tick, t_est, &mut cmd, &mut tel);
        }
        ports.latch(&cmd, lockstep, &mut notify_errors);
        let published = now_ns();
        let newest = inp.core.newest_input_ns();
        inp.core
            .after_publish(if lockstep { t_tick } else { published });
        let c = published - woke;
        compute.record(c);
        // End-to-end latency needs the plant's stamps on our clock: real time only.
        let e = if lockstep || newest == 0 {
            0
        } else {
            let e = published.saturating_sub(newest);
            e2e.record(e);
            e
        };
        tel.wake_latency_ns = latency as i64;
        tel.compute_ns = c;
        tel.e2e_latency_ns = e;
        tel.overruns = ticker.overruns;
        tel.missed_ticks = ticker.missed_ticks;
        tel.loop_allocations = thread_allocations() - allocs0;
        if inp.queue.enqueue(tel).is_err() {
            if lockstep {
                // No deadline in lockstep: wait for the telemetry thread
                // (bounded) rather than lose a sample.
                let mut sent = false;
                for _ in 0..20_000 {
                    std::thread::sleep(Duration::from_micros(50));
                    if inp.queue.enqueue(tel).is_ok() {
                        sent = true;
                        break;
                    }
                }
                if !sent {
                    telemetry_dropped += 1;
                }
            } else {
                telemetry_dropped += 1;
            }
        }
        ticks += 1;
        tick += 1;
        if lockstep {
            // Wait for the frame that ends this period (also after the last
            // tick, so the last command is applied before the safe stop).
            let sent_at = now_ns();
            loop {
                ports.drain(&mut inp.core);
                if inp.core.fresh_frames() > 0 || stop.load(Ordering::Relaxed) {
                    break;
                }
                if now_ns() - sent_at > start_timeout_ns {
                    let c = inp.core.counters;
                    return Err(DaemonError::PlantStopped {
                        seq: cmd.header.seq,
                        seconds: inp.start_timeout_s,
                        received: c.frames_received,
                        invalid: c.frames_invalid,
                    });
                }
                let _ = ports.heartbeat.timed_wait(|_| {}, WAIT_SLICE);
            }
        }
    }
    let loop_allocations = thread_allocations() - allocs0;
    let loop_allocated_bytes = thread_allocated_bytes() - bytes0;
    // Stamped at the end of the last period (lockstep: where the plant is).
    let stop_cmd = inp.core.safe_stop_command(tick, cmd.next_t_ns.max(t_tick));
    ports.latch(&stop_cmd, lockstep, &mut notify_errors);
    Ok(LoopOutcome {
        ticks,
        overruns: ticker.overruns,
        missed_ticks: ticker.missed_ticks,
        wake_latency,
        compute,
        e2e,
        loop_allocations,
        loop_allocated_bytes,
        counters: inp.core.counters,
        telemetry_dropped,
        rt,
        notify_errors,
        sleep_errors: ticker.sleep_errors,
        exit,
        parts: inp.core.part_names(),
    })
}

fn empty_outcome(
    inp: &LoopInput<'_>,
    exit: &'static str,
    wake_latency: Box<LatencyHistogram>,
    compute: Box<LatencyHistogram>,
    e2e: Box<LatencyHistogram>,
) -> LoopOutcome {
    LoopOutcome {
        ticks: 0,
        overruns: 0,
        missed_ticks: 0,
        wake_latency,
        compute,
        e2e,
        loop_allocations: 0,
        loop_allocated_bytes: 0,
        counters: inp.core.counters,
        telemetry_dropped: 0,
        rt: None,
        notify_errors: 0,
        sleep_errors: 0,
        exit,
        parts: inp.core.part_names(),
    }
}
