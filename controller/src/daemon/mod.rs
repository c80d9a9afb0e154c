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
//! Modes: [`clock::Realtime`] (absolute deadlines) and [`clock::Lockstep`]
//! (the plant's frames drive the loop, deterministic); the loop is written
//! once over the [`clock::Clock`] strategy, without mode branches inside
//! the tick.
//!
//! Start: in lockstep the loop first latches command 0 (`STARTING`, zero
//! output, `next_t_ns = 0`) and notifies until the plant answers with its
//! frame at time 0; in real time it waits for the first frame. Stop: on
//! SIGINT/SIGTERM (the `stop` flag), after `max_ticks`, or when frames stop
//! (lockstep: an error) the loop latches a `SAFE_STOP` command (zero output)
//! and returns its statistics.

pub mod clock;
pub mod core;
pub mod flight;
pub mod replay;
pub mod report;
pub mod telemetry;

use std::sync::atomic::{AtomicBool, Ordering};

use shared_msgs::ipc::IpcError;
use shared_msgs::plant::PlantDescription;
use shared_msgs::{ActuatorCommand, Domain, Telemetry};

use crate::alloc_count::{thread_allocated_bytes, thread_allocations};
use crate::config::{ConfigError, ControllerConfig};
use crate::factory::{self, BuildContext};
use crate::rt::clock::now_ns;
use crate::rt::setup::{self, RtError, RtReport, RtRequest};
use crate::rt::stats::LatencyHistogram;

use self::clock::{Clock, Lockstep, Ports, Realtime, Tick};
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
    pub record: Option<telemetry::Recording>,
    /// Flight recording of the loop's inputs ([`flight`]).
    pub flight: Option<std::path::PathBuf>,
    /// The trace buffer ([`flight::trace`]; `None`: off).
    pub trace: Option<flight::trace::TraceSettings>,
    /// The files the configuration and plant came from (copied into the
    /// header of recordings and traces).
    pub sources: Sources,
}

/// The files a run's configuration came from.
#[derive(Clone, Debug, Default)]
pub struct Sources {
    /// The controller configuration file.
    pub config_path: std::path::PathBuf,
    /// The plant file.
    pub plant_path: std::path::PathBuf,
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
    /// The flight recording could not be written or read.
    #[error(transparent)]
    Flight(#[from] flight::file::FlightError),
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
    /// The estimator's divergences, fallbacks and restarts.
    pub estimator_stats: crate::estimator::EstimatorStats,
    /// The fault latched when the loop ended.
    pub fault_at_exit: Option<self::core::Fault>,
}

struct LoopInput<'q> {
    core: ControlCore,
    queue: heapless::spsc::Producer<'q, Telemetry>,
    mode: Mode,
    period_ns: u64,
    max_ticks: u64,
    frame_timeout_ns: u64,
    frame_window_ns: u64,
    start_timeout_s: f64,
    rt_request: RtRequest,
    domain: Domain,
}

/// The fault supervision of a daemon run, from `[loop]` and the plant.
pub fn supervision(
    cfg: &ControllerConfig,
    plant: &PlantDescription,
    mode: Mode,
) -> self::core::Supervision {
    let l = &cfg.loop_;
    let mut following_error = [f64::INFINITY; shared_msgs::MAX_AXES];
    let mut max_velocity = [f64::INFINITY; shared_msgs::MAX_AXES];
    for (i, o) in plant.outputs.iter().enumerate().take(shared_msgs::MAX_AXES) {
        following_error[i] = l.following_error(i, o.resolution);
        max_velocity[i] = o.max_velocity.unwrap_or(f64::INFINITY);
    }
    let realtime = mode == Mode::Realtime;
    let per_ms = l.rate_hz * 1e-3;
    self::core::Supervision {
        supervised: true,
        lockstep: Some(!realtime),
        max_invalid_frames: l.max_invalid_frames,
        following_error,
        max_velocity,
        // Lockstep has no deadlines to miss.
        max_missed_consecutive: if realtime {
            l.max_missed_consecutive()
        } else {
            u64::MAX
        },
        max_missed_share: l.max_missed_share,
        window_ticks: (l.rate_hz.round() as u64).max(1),
        auto_rearm_ticks: (l.auto_rearm_ms * per_ms).ceil() as u64,
        frame_timeout_ns: (l.frame_timeout_ms * 1e6) as u64,
    }
}

/// Build, run until stopped, return the report.
pub fn run(opts: Options, stop: &AtomicBool) -> Result<report::Report, DaemonError> {
    let cfg = &opts.config;
    cfg.validate()?;
    // The recording's path is checked before anything moves, not found
    // unwritable after a run that drove the stage blind.
    if let Some(rec) = &opts.record {
        std::fs::File::create(&rec.path).map_err(|e| DaemonError::Record {
            path: rec.path.display().to_string(),
            reason: e.to_string(),
        })?;
    }
    let period_ns = cfg.loop_.period_ns();
    let (_, _, p) = opts.plant.dims();
    let mut core = build_core(cfg, &opts.plant, opts.mode, opts.mode == Mode::Lockstep)?;
    core.set_epoch(shared_msgs::rt::new_epoch());
    // The flight recording and the trace buffer: the recording's header now
    // (a bad path fails before anything moves), the ring's producer into
    // the core, the consumer to the writer thread.
    let flight = if opts.flight.is_some() || opts.trace.is_some() {
        let meta = flight_meta(&opts, core.epoch());
        let w = match &opts.flight {
            Some(path) => Some(flight::file::create(path, &meta)?),
            None => None,
        };
        let trace = opts.trace.clone().map(|t| {
            let capacity =
                flight::trace::capacity(t.seconds, opts.plant.sim.frame_rate_hz, p, period_ns);
            flight::trace::Trace::new(t, meta, period_ns, capacity)
        });
        let (producer, consumer) = flight::ring::ring(flight::RING_RECORDS);
        core.record_to(flight::tap::Tap::new(producer));
        Some((w, trace, consumer))
    } else {
        None
    };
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
        frame_window_ns: (cfg.loop_.frame_window_ms * 1e6) as u64,
        start_timeout_s: cfg.loop_.start_timeout_s,
        rt_request,
        domain: opts.domain.clone(),
    };
    let results = std::thread::scope(|s| {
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
        let writer = flight.map(|(w, trace, c)| {
            let domain = &opts.domain;
            let done = &done;
            std::thread::Builder::new()
                .name("controller-flight".into())
                .spawn_scoped(s, move || {
                    let dumps = trace.as_ref().and_then(|_| dump_requests(domain));
                    let next = || dumps.as_ref().and_then(next_dump);
                    flight::writer::drain(c, w, trace, next, done)
                })
                .expect("spawn the flight writer thread")
        });
        let outcome = rt.join().map_err(|_| DaemonError::Panic("loop"));
        let drained = tel.join().map_err(|_| DaemonError::Panic("telemetry"));
        let flown = writer.map(|w| w.join().map_err(|_| DaemonError::Panic("flight writer")));
        (outcome, drained, flown)
    });
    let (outcome, drained, flown) = results;
    let outcome = outcome??;
    let drained: DrainSummary = drained??;
    let mut report = report::Report::new(&opts, period_ns, outcome, drained);
    if let Some(f) = flown {
        let (recording, trace) = f?;
        if let Some(r) = recording {
            report.add_flight(&r);
        }
        if let Some(t) = trace {
            report.add_trace(&t);
        }
    }
    Ok(report)
}

/// The flight writer thread's subscriber to `tools dump` requests (its
/// own node: ports are per thread); `None`, and said once, if the bus
/// refuses (the trace is still written on faults).
fn dump_requests(domain: &Domain) -> Option<(shared_msgs::ipc::Bus, DumpSubscriber)> {
    let r = shared_msgs::ipc::Bus::new(domain, "controller-flight")
        .and_then(|b| b.dump_subscriber().map(|s| (b, s)));
    match r {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("controller: `tools dump` will not reach this controller: {e}");
            None
        }
    }
}

type DumpSubscriber =
    iceoryx2::port::subscriber::Subscriber<shared_msgs::ipc::Ipc, shared_msgs::DumpRequest, ()>;

/// The next valid dump request's path (an invalid one is said and skipped).
fn next_dump((_, sub): &(shared_msgs::ipc::Bus, DumpSubscriber)) -> Option<std::path::PathBuf> {
    while let Ok(Some(s)) = sub.receive() {
        match s.path() {
            Ok(p) => return Some(p.into()),
            Err(e) => eprintln!(
                "controller: a dump request was refused ({e:?}): it needs this protocol \
                 version and a UTF-8 path of 1..={} bytes",
                shared_msgs::MAX_DUMP_PATH
            ),
        }
    }
    None
}

/// The estimator, governor and feedback of `cfg` in a supervised core;
/// `lockstep_build`: without real-time solver deadlines.
fn build_core(
    cfg: &ControllerConfig,
    plant: &PlantDescription,
    mode: Mode,
    lockstep_build: bool,
) -> Result<ControlCore, DaemonError> {
    let period_ns = cfg.loop_.period_ns();
    let ctx = BuildContext {
        config: cfg,
        plant,
        period_s: period_ns as f64 * 1e-9,
        lockstep: lockstep_build,
    };
    let estimator = factory::build_estimator(&ctx)?;
    let governor = factory::build_governor(&ctx)?;
    let pid = factory::build_feedback(&ctx)?;
    let (_, _, p) = plant.dims();
    let resolution: Vec<f64> = plant.outputs.iter().map(|o| o.resolution).collect();
    let limits: Vec<f64> = plant.inputs.iter().map(|i| i.limit).collect();
    let mut core = ControlCore::new(p, period_ns, &resolution, &limits, estimator, governor, pid);
    core.supervise(supervision(cfg, plant, mode));
    Ok(core)
}

/// The header metadata of a flight recording ([`flight`] module docs).
fn flight_meta(opts: &Options, epoch: u64) -> serde_json::Value {
    let file = |path: &std::path::Path| {
        let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        match std::fs::read(path) {
            Ok(b) => serde_json::json!({
                "path": abs.display().to_string(),
                "fnv1a64": format!("{:016x}", flight::file::fnv1a64(&b)),
                "text": String::from_utf8_lossy(&b),
            }),
            Err(e) => {
                serde_json::json!({"path": abs.display().to_string(), "error": e.to_string()})
            }
        }
    };
    let (_, _, p) = opts.plant.dims();
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0);
    serde_json::json!({
        "format": "motion flight recording: the controller loop's inputs (see the README, Record and replay)",
        "format_version": flight::file::FORMAT_VERSION,
        "build_id": flight::file::build_id(),
        "protocol_version": shared_msgs::PROTOCOL_VERSION,
        "mode": opts.mode.as_str(),
        "domain": opts.domain.as_str(),
        "period_ns": opts.config.loop_.period_ns(),
        "n_axes": p,
        "epoch": epoch,
        "estimator": opts.config.estimator.kind.name(),
        "governor": opts.config.governor.kind.name(),
        "start_unix_s": unix,
        "ring_records": flight::RING_RECORDS,
        "controller": file(&opts.sources.config_path),
        "plant": file(&opts.sources.plant_path),
    })
}

fn run_loop(inp: LoopInput<'_>, stop: &AtomicBool) -> Result<LoopOutcome, DaemonError> {
    // Real-time set-up before the ports exist: mlockall and pre-faulting
    // take tens of ms, during which the plant's frames would pile up in the
    // subscriber and overflow it. Lockstep has no deadlines; SCHED_FIFO
    // would only starve the telemetry thread while the loop waits for
    // queue space.
    match inp.mode {
        Mode::Realtime => {
            let rt = setup::apply(&inp.rt_request)?;
            eprintln!("controller: real-time set-up: {rt}");
            let ports = Ports::new(&inp.domain)?;
            let mut clock = Realtime::new(
                ports,
                inp.period_ns,
                inp.max_ticks,
                (inp.frame_timeout_ns, inp.frame_window_ns),
                inp.start_timeout_s,
                inp.domain.clone(),
            );
            run_clocked(&mut clock, inp, Some(rt), stop)
        }
        Mode::Lockstep => {
            let ports = Ports::new(&inp.domain)?;
            let mut clock = Lockstep::new(
                ports,
                inp.max_ticks,
                inp.start_timeout_s,
                inp.domain.clone(),
            );
            run_clocked(&mut clock, inp, None, stop)
        }
    }
}

/// What a replay of a flight recording gave ([`replay()`]).
#[derive(Debug)]
pub struct ReplayRun {
    /// Ticks replayed.
    pub ticks: u64,
    /// Commands the loop latched (the safe stop included).
    pub commands: u64,
    /// Their digest ([`flight::record::digest_command`]).
    pub digest: u64,
    /// First command that differs from the recorded one: (tick, index).
    pub first_difference: Option<(u64, u64)>,
    /// Commands beyond the recorded ones.
    pub extra_commands: u64,
    /// Per-tick outputs (commands, estimates, references).
    pub outputs: Vec<replay::TickOutput>,
    /// Record losses in the recording: (tick, records).
    pub gaps: Vec<(u64, u64)>,
    /// Damaged frames: (record index, why).
    pub damaged: Vec<(usize, String)>,
    /// Recorded ticks whose QP solve hit its real-time deadline.
    pub recorded_deadline_ticks: u64,
    /// The first fault that latched in the replay.
    pub fault: Option<self::core::Fault>,
    /// Allocations of the loop after start (replay: the per-tick output
    /// vector grows; not a real-time figure).
    pub loop_allocations: u64,
    /// Why the loop ended.
    pub exit: &'static str,
}

/// Run the loop (`run_clocked`, the same code as on the machine) on the
/// inputs in `file` with a controller built from `config` and `plant` in the
/// recorded clock mode, with the recorded command epoch; solver deadlines
/// off (module docs of [`flight`]).
pub fn replay(
    file: &flight::file::FlightFile,
    config: &ControllerConfig,
    plant: &PlantDescription,
) -> Result<ReplayRun, DaemonError> {
    config.validate()?;
    let mode: Mode = file.meta["mode"]
        .as_str()
        .unwrap_or("realtime")
        .parse()
        .unwrap_or(Mode::Realtime);
    let mut core = build_core(config, plant, mode, true)?;
    core.set_epoch(file.meta["epoch"].as_u64().unwrap_or(1));
    let mut queue: Box<TelemetryQueue> = Box::default();
    let (producer, _consumer) = queue.split();
    let period_ns = config.loop_.period_ns();
    let domain = file.meta["domain"]
        .as_str()
        .and_then(|d| Domain::new(d).ok())
        .unwrap_or_else(|| Domain::new(Domain::DEFAULT).expect("the default domain is valid"));
    let inp = LoopInput {
        core,
        queue: producer,
        mode,
        period_ns,
        max_ticks: u64::MAX,
        frame_timeout_ns: 0,
        frame_window_ns: 0,
        start_timeout_s: 0.0,
        rt_request: config.rt.request(1),
        domain,
    };
    // A cut recording (no END record: a run killed hard) ends inside a
    // tick whose command was never written, and a trace ends where it was
    // written, mid-run: replay up to the last recorded command, not into
    // what was not recorded, and the replay's own safe stop after it is no
    // difference.
    let partial = file.end().is_none() || !file.meta["trace"].is_null();
    let records = if partial {
        let n = file
            .records
            .iter()
            .rposition(|r| r.kind == flight::record::kind::COMMAND)
            .map_or(0, |i| i + 1);
        &file.records[..n]
    } else {
        &file.records[..]
    };
    let mut clock = replay::Replay::new(records, mode == Mode::Lockstep, partial);
    let stop = AtomicBool::new(false);
    let o = run_clocked(&mut clock, inp, None, &stop)?;
    Ok(ReplayRun {
        ticks: o.ticks,
        commands: clock.commands,
        digest: clock.digest,
        first_difference: clock.first_difference,
        extra_commands: clock.extra_commands,
        outputs: std::mem::take(&mut clock.outputs),
        gaps: std::mem::take(&mut clock.gaps),
        damaged: std::mem::take(&mut clock.damaged),
        recorded_deadline_ticks: clock.recorded_deadline_ticks,
        fault: o.counters.first_fault,
        loop_allocations: o.loop_allocations,
        exit: o.exit,
    })
}

/// Timing histograms of a run.
struct Timing {
    wake_latency: Box<LatencyHistogram>,
    compute: Box<LatencyHistogram>,
    e2e: Box<LatencyHistogram>,
}

/// The loop, once for every clock: start, then tick until stopped, then a
/// safe-stop command.
fn run_clocked<C: Clock>(
    clock: &mut C,
    mut inp: LoopInput<'_>,
    rt: Option<RtReport>,
    stop: &AtomicBool,
) -> Result<LoopOutcome, DaemonError> {
    let mut timing = Timing {
        wake_latency: LatencyHistogram::boxed(),
        compute: LatencyHistogram::boxed(),
        e2e: LatencyHistogram::boxed(),
    };
    let mut cmd = ActuatorCommand::default();
    let mut tel = Telemetry::default();
    if !clock.start(&mut inp.core, stop)? {
        return Ok(outcome(
            &inp,
            clock,
            timing,
            rt,
            0,
            (0, 0),
            0,
            "stopped before the plant answered",
        ));
    }
    let allocs0 = thread_allocations();
    let bytes0 = thread_allocated_bytes();
    let mut ticks = 0u64;
    let mut telemetry_dropped = 0u64;
    let mut exit = "tick limit reached";
    let mut last = Tick {
        t_ns: inp.core.frame_t_ns(),
        ..Tick::default()
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            exit = "stopped by signal";
            break;
        }
        let Some(t) = clock.wait(&mut inp.core) else {
            break;
        };
        if let Some(tap) = inp.core.flight_mut() {
            tap.tick(t.tick, t.t_ns, t.t_est_ns, t.woke_ns, t.latency_ns, t.stale);
        }
        if let Some(l) = t.latency_ns {
            timing.wake_latency.record(l);
        }
        inp.core
            .step(t.tick, t.t_ns, t.t_est_ns, t.stale, &mut cmd, &mut tel);
        clock.latch(&cmd);
        let qp_status = inp.core.setpoint().qp.status;
        if let Some(tap) = inp.core.flight_mut() {
            tap.command(&cmd, qp_status);
        }
        let published = now_ns();
        let newest = inp.core.newest_input_ns();
        inp.core.after_publish(clock.input_time(&t, published));
        let c = published - t.woke_ns;
        timing.compute.record(c);
        let e = if clock.measures_e2e() && newest != 0 {
            let e = published.saturating_sub(newest);
            timing.e2e.record(e);
            e
        } else {
            0
        };
        let counters = clock.counters();
        tel.wake_latency_ns = t.latency_ns.unwrap_or(0) as i64;
        tel.compute_ns = c;
        tel.e2e_latency_ns = e;
        tel.overruns = counters.overruns;
        tel.missed_ticks = counters.missed_ticks;
        tel.loop_allocations = thread_allocations() - allocs0;
        if !clock.enqueue(&mut inp.queue, tel) {
            telemetry_dropped += 1;
        }
        ticks += 1;
        last = t;
        clock.end_tick(&mut inp.core, stop, &cmd)?;
    }
    let allocations = (
        thread_allocations() - allocs0,
        thread_allocated_bytes() - bytes0,
    );
    // Stamped at the end of the last period (lockstep: where the plant is).
    let next = if ticks == 0 { 0 } else { last.tick + 1 };
    let stop_cmd = inp
        .core
        .safe_stop_command(next, cmd.next_t_ns.max(last.t_ns));
    clock.latch(&stop_cmd);
    if let Some(tap) = inp.core.flight_mut() {
        tap.command(&stop_cmd, 0);
    }
    Ok(outcome(
        &inp,
        clock,
        timing,
        rt,
        ticks,
        allocations,
        telemetry_dropped,
        exit,
    ))
}

fn outcome<C: Clock>(
    inp: &LoopInput<'_>,
    clock: &C,
    timing: Timing,
    rt: Option<RtReport>,
    ticks: u64,
    (loop_allocations, loop_allocated_bytes): (u64, u64),
    telemetry_dropped: u64,
    exit: &'static str,
) -> LoopOutcome {
    let c = clock.counters();
    LoopOutcome {
        ticks,
        overruns: c.overruns,
        missed_ticks: c.missed_ticks,
        wake_latency: timing.wake_latency,
        compute: timing.compute,
        e2e: timing.e2e,
        loop_allocations,
        loop_allocated_bytes,
        counters: inp.core.counters,
        telemetry_dropped,
        rt,
        notify_errors: c.notify_errors,
        sleep_errors: c.sleep_errors,
        exit,
        parts: inp.core.part_names(),
        estimator_stats: inp.core.estimator_stats(),
        fault_at_exit: inp.core.fault(),
    }
}
