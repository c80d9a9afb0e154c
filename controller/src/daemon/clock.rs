//! How the loop gets its ticks and talks to the plant: the clock strategy.
//! The loop (`run_clocked` in [`super`]) is written once over [`Clock`]; what
//! differs between the modes lives here, behind explicit start / wait /
//! end-of-tick steps:
//!
//! * [`Realtime`]: ticks on absolute deadlines of `CLOCK_MONOTONIC`
//!   ([`crate::rt::ticker`]: overruns counted, missed ticks skipped, phase
//!   kept); each tick takes whatever frames arrived since the previous one;
//!   frames older than `loop.frame-timeout-ms` make the input stale;
//!   telemetry that finds the queue full is dropped (counted);
//! * [`Lockstep`]: the plant's frames drive the loop. The loop latches a
//!   command whose `next_t_ns` is one period on, notifies
//!   `controller/wake`, and waits on `plant/heartbeat` for the frame that
//!   ends the period; the tick time is the frame's time. Deterministic: a
//!   run depends only on the configuration and the plant seed. Telemetry is
//!   lossless (the loop waits for queue space; lockstep has no deadline).
//!
//! Every call in the tick is allocation-free (see [`crate::rt`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shared_msgs::ipc::{Bus, CommandWriter, Ipc};
use shared_msgs::{ActuatorCommand, Domain, EncoderFrame, ServiceKind, Telemetry};

use super::DaemonError;
use super::core::ControlCore;
use crate::rt::clock::now_ns;
use crate::rt::ticker::Ticker;

/// Largest number of frames drained per tick (bounded loop): the subscriber
/// buffer and some.
const MAX_DRAIN: usize = shared_msgs::ipc::ENCODER_BUFFER + 16;

/// Listener wait slice (the stop flag is checked between slices).
const WAIT_SLICE: Duration = Duration::from_millis(10);

/// Lockstep start: re-notify the plant this often until it answers.
const KICK_INTERVAL_NS: u64 = 50_000_000;

/// Lockstep: how often the loop retries a full telemetry queue (50 us), and
/// how many times (1 s in all) before the sample is counted as dropped.
const QUEUE_RETRY: Duration = Duration::from_micros(50);
const QUEUE_RETRIES: u32 = 20_000;

/// The loop's iceoryx2 ports. Built on the loop thread (they are not
/// `Send`).
pub struct Ports {
    frames: iceoryx2::port::subscriber::Subscriber<Ipc, EncoderFrame, ()>,
    command: CommandWriter,
    wake: iceoryx2::port::notifier::Notifier<Ipc>,
    heartbeat: iceoryx2::port::listener::Listener<Ipc>,
    arm: iceoryx2::port::listener::Listener<Ipc>,
    _bus: Bus,
    /// Notify calls that failed.
    pub notify_errors: u64,
}

impl std::fmt::Debug for Ports {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ports")
            .field("notify_errors", &self.notify_errors)
            .finish_non_exhaustive()
    }
}

impl Ports {
    /// Open the controller's ports in `domain`.
    pub fn new(domain: &Domain) -> Result<Self, DaemonError> {
        let bus = Bus::new(domain, "controller")?;
        Ok(Self {
            frames: bus.encoder_subscriber()?,
            command: bus.command_writer()?,
            wake: bus.notifier(ServiceKind::CommandReady)?,
            heartbeat: bus.listener(ServiceKind::Heartbeat)?,
            arm: bus.listener(ServiceKind::Arm)?,
            _bus: bus,
            notify_errors: 0,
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

    fn latch(&mut self, cmd: &ActuatorCommand, notify: bool) {
        self.command.write(cmd);
        if notify && self.wake.notify().is_err() {
            self.notify_errors += 1;
        }
    }

    /// Pass a re-arm request (`tools arm`) on to `core`.
    #[inline]
    fn poll_arm(&self, core: &mut ControlCore) {
        let mut asked = false;
        let _ = self.arm.try_wait(|_| asked = true);
        if asked {
            core.request_rearm();
        }
    }

    /// Wait for a heartbeat for up to one slice.
    fn wait_slice(&self) {
        let _ = self.heartbeat.timed_wait(|_| {}, WAIT_SLICE);
    }

    /// Exercise the hot-path calls once before anything is measured.
    fn warm_up(&self) {
        let _ = self.wake.notify();
        let _ = self.heartbeat.try_wait(|_| {});
        let _ = self.arm.try_wait(|_| {});
    }
}

/// One tick as the clock delivers it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tick {
    /// Tick index (real time: deadlines skipped count too).
    pub tick: u64,
    /// Tick time: the deadline (real time) or the frame's time (lockstep).
    pub t_ns: u64,
    /// When the estimate is taken (>= every edge of the tick's frames).
    pub t_est_ns: u64,
    /// Wall clock at the wake-up.
    pub woke_ns: u64,
    /// Wake-up minus deadline (real time; `None` in lockstep, which has no
    /// deadlines).
    pub latency_ns: Option<u64>,
    /// No valid frame for longer than the frame timeout.
    pub stale: bool,
}

/// Timing counters of a clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClockCounters {
    /// Wake-ups a period or more late.
    pub overruns: u64,
    /// Deadlines skipped.
    pub missed_ticks: u64,
    /// Failed absolute sleeps.
    pub sleep_errors: u64,
    /// Failed notify calls.
    pub notify_errors: u64,
}

/// How the loop gets its ticks (module docs).
pub trait Clock {
    /// Block until the plant's first valid frame is in `core`; `false` if
    /// stopped first.
    fn start(&mut self, core: &mut ControlCore, stop: &AtomicBool) -> Result<bool, DaemonError>;
    /// Wait for the next tick (its frames drained into `core`); `None` when
    /// the tick limit is reached.
    fn wait(&mut self, core: &mut ControlCore) -> Option<Tick>;
    /// Latch the tick's command.
    fn latch(&mut self, cmd: &ActuatorCommand);
    /// The time the latched command holds from, given when it went out.
    fn input_time(&self, tick: &Tick, published_ns: u64) -> u64;
    /// End-to-end latency from the newest edge is measurable (the plant's
    /// stamps are on our clock).
    fn measures_e2e(&self) -> bool;
    /// Queue a telemetry sample; `false` if it was dropped.
    fn enqueue(
        &mut self,
        queue: &mut heapless::spsc::Producer<'_, Telemetry>,
        tel: Telemetry,
    ) -> bool;
    /// After the tick: wait for what ends it (lockstep: the frame of the
    /// next period).
    fn end_tick(
        &mut self,
        core: &mut ControlCore,
        stop: &AtomicBool,
        cmd: &ActuatorCommand,
    ) -> Result<(), DaemonError>;
    /// The clock's counters so far.
    fn counters(&self) -> ClockCounters;
}

/// Real time: absolute deadlines on `CLOCK_MONOTONIC` (module docs).
#[derive(Debug)]
pub struct Realtime {
    ports: Ports,
    ticker: Ticker,
    period_ns: u64,
    max_ticks: u64,
    frame_timeout_ns: u64,
    frame_window_ns: u64,
    start_timeout_ns: u64,
    start_timeout_s: f64,
    domain: Domain,
    last_frame_seen_ns: u64,
    next_tick: u64,
}

impl Realtime {
    /// Ticks every `period_ns` until `max_ticks`; input older than
    /// `frame_timeout_ns` is stale; frames may be `frame_window_ns` ahead of
    /// our clock; the first frame must come within `start_timeout_s`.
    pub fn new(
        ports: Ports,
        period_ns: u64,
        max_ticks: u64,
        (frame_timeout_ns, frame_window_ns): (u64, u64),
        start_timeout_s: f64,
        domain: Domain,
    ) -> Self {
        Self {
            ports,
            ticker: Ticker::new(period_ns, 0),
            period_ns,
            max_ticks,
            frame_timeout_ns,
            frame_window_ns,
            start_timeout_ns: (start_timeout_s * 1e9) as u64,
            start_timeout_s,
            domain,
            last_frame_seen_ns: 0,
            next_tick: 0,
        }
    }
}

/// Wait for the first valid frame (or a fault the frames latched: the
/// other clock mode, say), calling `kick` between waits.
fn wait_first_frame(
    ports: &mut Ports,
    core: &mut ControlCore,
    stop: &AtomicBool,
    timeout_ns: u64,
    mut kick: impl FnMut(&mut Ports, u64),
) -> Result<bool, ()> {
    let t_start = now_ns();
    while !core.have_frame() && core.fault().is_none() {
        if stop.load(Ordering::Relaxed) {
            return Ok(false);
        }
        let now = now_ns();
        if now - t_start > timeout_ns {
            return Err(());
        }
        kick(ports, now);
        ports.wait_slice();
        ports.drain(core);
    }
    ports.warm_up();
    Ok(true)
}

impl Clock for Realtime {
    fn start(&mut self, core: &mut ControlCore, stop: &AtomicBool) -> Result<bool, DaemonError> {
        core.set_clock_horizon(self.frame_window_ns);
        let started = wait_first_frame(
            &mut self.ports,
            core,
            stop,
            self.start_timeout_ns,
            |_, _| {},
        )
        .map_err(|()| DaemonError::NoPlant {
            domain: self.domain.to_string(),
            mode: "realtime",
            seconds: self.start_timeout_s,
        })?;
        let p = self.period_ns;
        self.ticker = Ticker::new(p, (now_ns() / p + 2) * p);
        self.last_frame_seen_ns = now_ns();
        Ok(started)
    }

    fn wait(&mut self, core: &mut ControlCore) -> Option<Tick> {
        if self.next_tick >= self.max_ticks {
            return None;
        }
        let w = self.ticker.wait();
        if w.tick >= self.max_ticks {
            return None;
        }
        self.next_tick = w.tick + 1;
        self.ports.drain(core);
        self.ports.poll_arm(core);
        // Stale: no healthy frame (valid among the frames seen, accepted or
        // not: a restarted plant's frames keep the input fresh for a re-arm).
        if core.ok_frames() > 0 {
            self.last_frame_seen_ns = w.woke_ns;
        }
        Some(Tick {
            tick: w.tick,
            t_ns: w.deadline_ns,
            // Every edge so far is older than the wake-up.
            t_est_ns: w.woke_ns.max(w.deadline_ns),
            woke_ns: w.woke_ns,
            latency_ns: Some(w.latency_ns),
            stale: w.woke_ns - self.last_frame_seen_ns > self.frame_timeout_ns,
        })
    }

    fn latch(&mut self, cmd: &ActuatorCommand) {
        self.ports.latch(cmd, false);
    }

    fn input_time(&self, _tick: &Tick, published_ns: u64) -> u64 {
        published_ns
    }

    fn measures_e2e(&self) -> bool {
        true
    }

    fn enqueue(
        &mut self,
        queue: &mut heapless::spsc::Producer<'_, Telemetry>,
        tel: Telemetry,
    ) -> bool {
        queue.enqueue(tel).is_ok()
    }

    fn end_tick(
        &mut self,
        _core: &mut ControlCore,
        _stop: &AtomicBool,
        _cmd: &ActuatorCommand,
    ) -> Result<(), DaemonError> {
        Ok(())
    }

    fn counters(&self) -> ClockCounters {
        ClockCounters {
            overruns: self.ticker.overruns,
            missed_ticks: self.ticker.missed_ticks,
            sleep_errors: self.ticker.sleep_errors,
            notify_errors: self.ports.notify_errors,
        }
    }
}

/// Lockstep: simulated time, one period per command (module docs).
#[derive(Debug)]
pub struct Lockstep {
    ports: Ports,
    max_ticks: u64,
    next_tick: u64,
    /// Time the latched command asked the plant to advance to: the time of
    /// the next tick, and the latest time a frame may carry.
    expected_t_ns: u64,
    start_timeout_ns: u64,
    start_timeout_s: f64,
    domain: Domain,
}

impl Lockstep {
    /// Runs `max_ticks` periods; the plant must answer every command within
    /// `start_timeout_s`.
    pub fn new(ports: Ports, max_ticks: u64, start_timeout_s: f64, domain: Domain) -> Self {
        Self {
            ports,
            max_ticks,
            next_tick: 0,
            expected_t_ns: 0,
            start_timeout_ns: (start_timeout_s * 1e9) as u64,
            start_timeout_s,
            domain,
        }
    }
}

impl Clock for Lockstep {
    fn start(&mut self, core: &mut ControlCore, stop: &AtomicBool) -> Result<bool, DaemonError> {
        // Command 0 (STARTING, zero output, next_t_ns = 0), re-sent until
        // the plant connects and answers with its frame at time 0.
        let cmd = core.starting_command();
        core.set_horizon(0);
        let mut last_kick = 0u64;
        wait_first_frame(
            &mut self.ports,
            core,
            stop,
            self.start_timeout_ns,
            |ports, now| {
                if now - last_kick > KICK_INTERVAL_NS {
                    ports.latch(&cmd, true);
                    last_kick = now;
                }
            },
        )
        .map_err(|()| DaemonError::NoPlant {
            domain: self.domain.to_string(),
            mode: "lockstep",
            seconds: self.start_timeout_s,
        })
    }

    fn wait(&mut self, core: &mut ControlCore) -> Option<Tick> {
        if self.next_tick >= self.max_ticks {
            return None;
        }
        let tick = self.next_tick;
        self.next_tick += 1;
        // The frame that ended the last period is in `core` already (or was
        // refused: the tick keeps its time, the input is what it was).
        let t = self.expected_t_ns;
        self.ports.poll_arm(core);
        Some(Tick {
            tick,
            t_ns: t,
            t_est_ns: t,
            woke_ns: now_ns(),
            latency_ns: None,
            stale: false,
        })
    }

    fn latch(&mut self, cmd: &ActuatorCommand) {
        self.expected_t_ns = cmd.next_t_ns;
        self.ports.latch(cmd, true);
    }

    fn input_time(&self, tick: &Tick, _published_ns: u64) -> u64 {
        tick.t_ns
    }

    fn measures_e2e(&self) -> bool {
        false
    }

    fn enqueue(
        &mut self,
        queue: &mut heapless::spsc::Producer<'_, Telemetry>,
        tel: Telemetry,
    ) -> bool {
        if queue.enqueue(tel).is_ok() {
            return true;
        }
        // No deadline in lockstep: wait for the telemetry thread (bounded)
        // rather than lose a sample.
        for _ in 0..QUEUE_RETRIES {
            std::thread::sleep(QUEUE_RETRY);
            if queue.enqueue(tel).is_ok() {
                return true;
            }
        }
        false
    }

    fn end_tick(
        &mut self,
        core: &mut ControlCore,
        stop: &AtomicBool,
        cmd: &ActuatorCommand,
    ) -> Result<(), DaemonError> {
        // Wait for the frame that ends this period (also after the last
        // tick, so the last command is applied before the safe stop).
        let sent_at = now_ns();
        core.set_horizon(self.expected_t_ns);
        loop {
            self.ports.drain(core);
            if core.arrived_frames() > 0 || stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if now_ns() - sent_at > self.start_timeout_ns {
                let c = core.counters;
                return Err(DaemonError::PlantStopped {
                    seq: cmd.header.seq,
                    seconds: self.start_timeout_s,
                    received: c.frames_received,
                    invalid: c.frames_invalid,
                });
            }
            self.ports.wait_slice();
        }
    }

    fn counters(&self) -> ClockCounters {
        ClockCounters {
            notify_errors: self.ports.notify_errors,
            ..ClockCounters::default()
        }
    }
}
