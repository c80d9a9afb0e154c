//! The replay clock: [`Clock`] over a recording, so the loop
//! (`run_clocked`) runs its own code on recorded inputs. Every input the
//! core takes from outside comes from the records, in their order: frames
//! (with the clock readings their checks took), horizons, re-arm requests,
//! ticks (time, estimate time, staleness, wake-up), the input times. The
//! commands the loop latches are compared with the recorded ones and
//! digested the same way; the telemetry samples are kept for the what-if
//! comparison.

use std::sync::atomic::AtomicBool;

use shared_msgs::{ActuatorCommand, MAX_AXES, Telemetry};

use super::flight::record::{self, Record, clock_aux, kind, tick_aux};
use crate::daemon::DaemonError;
use crate::daemon::clock::{Clock, ClockCounters, Tick};
use crate::daemon::core::ControlCore;

/// One tick's outputs, as the replay saw them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickOutput {
    /// Tick.
    pub tick: u64,
    /// Tick time, ns.
    pub t_ns: u64,
    /// Command per input.
    pub command: [f64; MAX_AXES],
    /// Estimated position per output.
    pub position: [f64; MAX_AXES],
    /// Estimated velocity per output.
    pub velocity: [f64; MAX_AXES],
    /// Reference per output.
    pub reference: [f64; MAX_AXES],
    /// Fault code (0: none).
    pub fault: u32,
}

/// The replay clock.
#[derive(Debug)]
pub struct Replay<'r> {
    records: &'r [Record],
    /// A lockstep recording: the start sends command 0 first.
    lockstep: bool,
    /// The records end before the run did (a cut file, a trace): a command
    /// latched after the last recorded one (the replay's own safe stop) is
    /// not compared, digested or counted.
    partial: bool,
    pos: usize,
    /// Position of the next recorded command to compare with.
    cmd_pos: usize,
    /// Position of the next recorded input time.
    input_pos: usize,
    /// Commands latched so far.
    pub commands: u64,
    /// Digest of the latched commands.
    pub digest: u64,
    /// First command that differs from the recorded one: (tick, index).
    pub first_difference: Option<(u64, u64)>,
    /// Latched commands beyond the recorded ones.
    pub extra_commands: u64,
    /// Per-tick outputs.
    pub outputs: Vec<TickOutput>,
    /// Ticks at which the recording lost records (GAP), and how many.
    pub gaps: Vec<(u64, u64)>,
    /// Records that would not decode (damaged frames), with the reason.
    pub damaged: Vec<(usize, String)>,
    /// Ticks whose recorded QP status was the solver's deadline (real
    /// time): the replay solves without deadlines.
    pub recorded_deadline_ticks: u64,
}

/// QP status code of a solve stopped by its deadline.
const QP_DEADLINE: u32 = 3;

impl<'r> Replay<'r> {
    /// Replay `records` (a recording's, in file order; `partial`: they end
    /// before the run did).
    pub fn new(records: &'r [Record], lockstep: bool, partial: bool) -> Self {
        Self {
            records,
            lockstep,
            partial,
            pos: 0,
            cmd_pos: 0,
            input_pos: 0,
            commands: 0,
            digest: record::DIGEST_START,
            first_difference: None,
            extra_commands: 0,
            outputs: Vec::with_capacity(records.len() / 8),
            gaps: Vec::new(),
            damaged: Vec::new(),
            recorded_deadline_ticks: 0,
        }
    }

    /// Feed the record at `pos` to `core`; the TICK it stopped at, if any.
    fn feed(&mut self, core: &mut ControlCore) -> Option<Tick> {
        let r = self.records[self.pos];
        self.pos += 1;
        match r.kind {
            kind::FRAME => match record::decode_frame(&self.records[self.pos - 1..]) {
                Ok((f, _recv, used)) => {
                    self.pos += used - 1;
                    // The clock readings the frame's checks took.
                    if let Some(c) = self.records.get(self.pos)
                        && c.kind == kind::CLOCK
                        && c.aux & clock_aux::SET_WINDOW == 0
                    {
                        core.script_now(c.t_ns);
                        self.pos += 1;
                    }
                    let _ = core.ingest(&f);
                }
                Err(e) => self.damaged.push((self.pos - 1, e.to_string())),
            },
            kind::CLOCK if r.aux & clock_aux::SET_WINDOW != 0 => {
                core.script_now(r.t_ns);
                core.set_clock_horizon(r.v[0]);
            }
            kind::HORIZON => core.set_horizon(r.t_ns),
            kind::ARM => core.request_rearm(),
            kind::GAP => self.gaps.push((r.tick, r.v[0])),
            kind::TICK => {
                return Some(Tick {
                    tick: r.tick,
                    t_ns: r.t_ns,
                    t_est_ns: r.v[0],
                    woke_ns: r.v[1],
                    latency_ns: (r.aux & tick_aux::HAS_LATENCY != 0).then_some(r.v[2]),
                    stale: r.aux & tick_aux::STALE != 0,
                });
            }
            // Outputs (compared in `latch`, `input_time`), orphan axis or
            // edge records, a clock reading without its frame, the end.
            _ => {}
        }
        None
    }

    fn next_of(&self, from: usize, k: u32) -> Option<usize> {
        (from..self.records.len()).find(|&i| self.records[i].kind == k)
    }
}

impl Clock for Replay<'_> {
    fn start(&mut self, core: &mut ControlCore, _stop: &AtomicBool) -> Result<bool, DaemonError> {
        if self.lockstep {
            // The lockstep clock's command 0 (`STARTING`, sent to the plant
            // before the first tick, so never recorded as a tick's command)
            // takes the first command sequence number.
            let _ = core.starting_command();
        }
        while !core.have_frame() && core.fault().is_none() {
            if self.pos >= self.records.len() || self.records[self.pos].kind == kind::TICK {
                return Ok(core.have_frame());
            }
            self.feed(core);
        }
        Ok(true)
    }

    fn wait(&mut self, core: &mut ControlCore) -> Option<Tick> {
        while self.pos < self.records.len() {
            if let Some(t) = self.feed(core) {
                return Some(t);
            }
        }
        None
    }

    fn latch(&mut self, cmd: &ActuatorCommand) {
        let recorded = self.next_of(self.cmd_pos, kind::COMMAND);
        if self.partial && recorded.is_none() {
            return;
        }
        let mine = record::encode_command(cmd, 0);
        self.digest = record::digest_command(self.digest, &mine);
        self.commands += 1;
        let index = self.commands - 1;
        match recorded {
            Some(i) => {
                let rec = self.records[i];
                self.cmd_pos = i + 1;
                if rec.v[9] as u32 == QP_DEADLINE {
                    self.recorded_deadline_ticks += 1;
                }
                let same = rec.v[..8] == mine.v[..8]
                    && (rec.tick, rec.t_ns, rec.aux) == (mine.tick, mine.t_ns, mine.aux);
                if !same && self.first_difference.is_none() {
                    self.first_difference = Some((cmd.tick, index));
                }
            }
            None => {
                self.extra_commands += 1;
                if self.first_difference.is_none() {
                    self.first_difference = Some((cmd.tick, index));
                }
            }
        }
    }

    fn input_time(&self, tick: &Tick, _published_ns: u64) -> u64 {
        match self.next_of(self.input_pos, kind::INPUT_TIME) {
            Some(i) => self.records[i].t_ns,
            None => tick.t_ns,
        }
    }

    fn measures_e2e(&self) -> bool {
        false
    }

    fn enqueue(
        &mut self,
        _queue: &mut heapless::spsc::Producer<'_, Telemetry>,
        tel: Telemetry,
    ) -> bool {
        self.outputs.push(TickOutput {
            tick: tel.tick,
            t_ns: tel.header.t_ns,
            command: tel.command,
            position: tel.position,
            velocity: tel.velocity,
            reference: tel.reference,
            fault: tel.fault,
        });
        true
    }

    fn end_tick(
        &mut self,
        _core: &mut ControlCore,
        _stop: &AtomicBool,
        _cmd: &ActuatorCommand,
    ) -> Result<(), DaemonError> {
        // The input time of this tick is used: the next one is further on.
        if let Some(i) = self.next_of(self.input_pos, kind::INPUT_TIME) {
            self.input_pos = i + 1;
        }
        Ok(())
    }

    fn counters(&self) -> ClockCounters {
        ClockCounters::default()
    }
}
