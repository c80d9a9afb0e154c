//! What the scope holds and shows: the newest samples, the counts, the time
//! window, pause, which panels and which axis; and the summary of the last N
//! samples (`--snapshot`). No terminal here, so it is tested directly.

use std::collections::VecDeque;

use shared_msgs::{SequenceTracker, Telemetry};

use crate::signals::{self, Group, Limits, Signal, Stat};

/// Samples kept: a minute at 1 kHz.
pub const CAPACITY: usize = 65_536;

/// Shortest and longest time window, s.
pub const WINDOW_RANGE: (f64, f64) = (0.05, 60.0);

/// The scope's state.
#[derive(Debug)]
pub struct View {
    samples: VecDeque<Telemetry>,
    capacity: usize,
    seq: SequenceTracker,
    /// Samples received since start.
    pub received: u64,
    /// Samples that arrived while paused (counted, not shown).
    pub while_paused: u64,
    /// Shown time window, s.
    pub window_s: f64,
    /// The display is frozen.
    pub paused: bool,
    /// Panels shown, by [`Group::ALL`] index.
    pub shown: [bool; Group::ALL.len()],
    /// Axis of the estimate panel.
    pub axis: usize,
    /// Limits and units.
    pub limits: Limits,
    signals: Vec<Signal>,
}

impl View {
    /// Empty, keeping up to `capacity` samples, showing `window_s`.
    pub fn new(limits: Limits, capacity: usize, window_s: f64) -> Self {
        Self {
            samples: VecDeque::with_capacity(capacity.min(CAPACITY)),
            capacity: capacity.max(1),
            seq: SequenceTracker::default(),
            received: 0,
            while_paused: 0,
            window_s: window_s.clamp(WINDOW_RANGE.0, WINDOW_RANGE.1),
            paused: false,
            shown: [true; Group::ALL.len()],
            axis: 0,
            limits,
            signals: Vec::new(),
        }
    }

    /// Take one sample (dropped from the display, not from the counts, while
    /// paused).
    pub fn push(&mut self, t: &Telemetry) {
        self.received += 1;
        // A restarted run starts its sequence again: start counting afresh.
        if self.seq.accept(&t.header).is_err() && t.header.seq == 0 {
            self.seq = SequenceTracker::default();
            let _ = self.seq.accept(&t.header);
            self.samples.clear();
        }
        if self.signals.is_empty() || self.samples.is_empty() {
            let n = t.n_axes as usize;
            let m = self.limits.input.as_ref().map_or(n, Vec::len);
            self.signals =
                signals::signals(n, m, &self.limits.length_unit, &self.limits.input_unit);
        }
        if self.paused {
            self.while_paused += 1;
            return;
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(*t);
    }

    /// Samples lost between the publisher and the scope (sequence gaps).
    pub fn lost(&self) -> u64 {
        self.seq.lost
    }

    /// The newest sample.
    pub fn last(&self) -> Option<&Telemetry> {
        self.samples.back()
    }

    /// Every signal of the run.
    pub fn signals(&self) -> &[Signal] {
        &self.signals
    }

    /// The samples in the window, oldest first.
    pub fn window(&self) -> impl Iterator<Item = &Telemetry> + Clone {
        let end = self.last().map_or(0, |t| t.header.t_ns);
        let span = (self.window_s * 1e9) as u64;
        let start = end.saturating_sub(span);
        let first = self.samples.partition_point(|t| t.header.t_ns < start);
        self.samples.range(first..)
    }

    /// The last `n` samples, oldest first.
    pub fn last_n(&self, n: usize) -> impl Iterator<Item = &Telemetry> + Clone {
        self.samples.range(self.samples.len().saturating_sub(n)..)
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// No sample yet.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Halve (`zoom_in`) or double the window.
    pub fn zoom(&mut self, zoom_in: bool) {
        let w = if zoom_in {
            self.window_s / 2.0
        } else {
            self.window_s * 2.0
        };
        self.window_s = w.clamp(WINDOW_RANGE.0, WINDOW_RANGE.1);
    }

    /// Pause or resume.
    pub fn toggle_pause(&mut self) {
        self.paused = !self.paused;
        self.while_paused = 0;
    }

    /// Show or hide panel `k` (0-based, [`Group::ALL`] order); one stays.
    pub fn toggle_panel(&mut self, k: usize) {
        if k < self.shown.len() {
            self.shown[k] = !self.shown[k];
            if !self.shown.iter().any(|s| *s) {
                self.shown[k] = true;
            }
        }
    }

    /// Next axis for the estimate panel.
    pub fn next_axis(&mut self) {
        let n = self.last().map_or(1, |t| (t.n_axes as usize).max(1));
        self.axis = (self.axis + 1) % n;
    }

    /// Summary of the last `n` samples.
    pub fn snapshot(&self, n: usize, domain: &str) -> Snapshot {
        let s = self.last_n(n);
        let first = s.clone().next().copied().unwrap_or_default();
        let last = self.last().copied().unwrap_or_default();
        Snapshot {
            domain: domain.into(),
            samples: s.clone().count(),
            first_tick: first.tick,
            last_tick: last.tick,
            first_t_ns: first.header.t_ns,
            last_t_ns: last.header.t_ns,
            state: signals::state_text(last.status),
            status: last.status,
            status_counts: signals::status_counts(s.clone())
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            counts: Counts {
                overruns: last.overruns,
                missed_ticks: last.missed_ticks,
                frames_received: last.frames_received,
                frames_lost: last.frames_lost,
                frames_invalid: last.frames_invalid,
                loop_allocations: last.loop_allocations,
                telemetry_received: self.received,
                telemetry_lost: self.lost(),
            },
            signals: signals::stats(s, &self.signals, &self.limits),
            limits: self.limits.source.clone(),
            input_limits_known: self.limits.input.is_some(),
        }
    }
}

/// The loop's counters in the newest sample, and the scope's own.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Counts {
    /// Ticks late by more than a period since start.
    pub overruns: u64,
    /// Deadlines skipped since start.
    pub missed_ticks: u64,
    /// Encoder frames received since start.
    pub frames_received: u64,
    /// Encoder frames lost (sequence gaps) since start.
    pub frames_lost: u64,
    /// Encoder frames refused since start.
    pub frames_invalid: u64,
    /// Allocations of the loop thread since start: 0.
    pub loop_allocations: u64,
    /// Telemetry samples this scope received.
    pub telemetry_received: u64,
    /// Telemetry samples this scope missed (sequence gaps).
    pub telemetry_lost: u64,
}

/// `tools scope --snapshot N`: the last N samples in numbers.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Snapshot {
    /// Domain.
    pub domain: String,
    /// Samples summarised.
    pub samples: usize,
    /// Tick of the oldest of them.
    pub first_tick: u64,
    /// Tick of the newest.
    pub last_tick: u64,
    /// Time of the oldest, ns.
    pub first_t_ns: u64,
    /// Time of the newest, ns.
    pub last_t_ns: u64,
    /// Loop state of the newest sample, status bits decoded.
    pub state: String,
    /// Its status word.
    pub status: u32,
    /// Samples with each status bit set.
    pub status_counts: Vec<(String, u64)>,
    /// Counters.
    pub counts: Counts,
    /// Per signal min / max / mean / last (plant units).
    pub signals: Vec<Stat>,
    /// Where the limits came from.
    pub limits: String,
    /// Whether the input limits are known (a plant file was read).
    pub input_limits_known: bool,
}

impl Snapshot {
    /// The summary as text for people (values in shown units).
    pub fn text(&self, signals: &[Signal]) -> String {
        let c = &self.counts;
        let mut s = format!(
            "scope: domain {}, {} samples (ticks {}..{}, {:.3} s)\nstate: {}\n\
             overruns {}, missed ticks {}, frames received {} lost {} invalid {}, loop \
             allocations {}; telemetry received {} lost {}\n",
            self.domain,
            self.samples,
            self.first_tick,
            self.last_tick,
            self.last_t_ns.saturating_sub(self.first_t_ns) as f64 * 1e-9,
            self.state,
            c.overruns,
            c.missed_ticks,
            c.frames_received,
            c.frames_lost,
            c.frames_invalid,
            c.loop_allocations,
            c.telemetry_received,
            c.telemetry_lost,
        );
        let bits: Vec<String> = self
            .status_counts
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        s += &format!(
            "status bits set: {}\n",
            if bits.is_empty() {
                "none".into()
            } else {
                bits.join(", ")
            }
        );
        if !self.input_limits_known {
            s += "no input limits known (no plant file)\n";
        }
        s += &format!(
            "{:<18} {:>6} {:>12} {:>12} {:>12} {:>12} {:>10}\n",
            "signal", "unit", "min", "max", "mean", "last", "limit"
        );
        for st in &self.signals {
            let Some(sig) = signals.iter().find(|g| g.name == st.name) else {
                continue;
            };
            let k = sig.scale;
            let lim = st.limit.map_or("-".into(), |l| format!("{:.4}", l * k));
            s += &format!(
                "{:<18} {:>6} {:>12.4} {:>12.4} {:>12.4} {:>12.4} {:>10}\n",
                st.name,
                sig.shown_unit,
                st.min * k,
                st.max * k,
                st.mean * k,
                st.last * k,
                lim
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_msgs::{Header, Source, status_bits};

    fn sample(seq: u64, ms: u64) -> Telemetry {
        let mut t = Telemetry {
            header: Header::new(Source::Controller, 1, seq, ms * 1_000_000),
            tick: seq,
            n_axes: 2,
            ..Default::default()
        };
        t.command[0] = seq as f64;
        t
    }

    #[test]
    fn window_pause_zoom_and_snapshot() {
        let lim = Limits {
            length_unit: "m".into(),
            input_unit: "V".into(),
            input: Some(vec![10.0, 10.0]),
            ..Default::default()
        };
        // Below the shortest window: clamped to it.
        let mut v = View::new(lim, 100, 0.01);
        assert_eq!(v.window_s, WINDOW_RANGE.0);
        for k in 0..150 {
            v.push(&sample(k, k));
        }
        assert_eq!((v.len(), v.received), (100, 150));
        // 50 ms window at 1 ms ticks: ticks 99..=149.
        assert_eq!(v.window().count(), 51);
        // 100 ms: more than the 100 samples held.
        v.zoom(false);
        assert_eq!(v.window().count(), 100);
        v.zoom(true);
        assert_eq!(v.window().count(), 51);
        v.toggle_pause();
        v.push(&sample(151, 151));
        assert_eq!(
            (v.last().unwrap().tick, v.while_paused, v.lost()),
            (149, 1, 1)
        );
        v.toggle_pause();
        let mut t = sample(152, 152);
        t.status = status_bits::SATURATED;
        v.push(&t);
        let s = v.snapshot(3, "d");
        assert_eq!((s.samples, s.first_tick, s.last_tick), (3, 148, 152));
        assert_eq!(s.state, "running [SATURATED]");
        assert_eq!(s.counts.telemetry_lost, 1);
        let c0 = s.signals.iter().find(|x| x.name == "command_0").unwrap();
        assert_eq!(
            (c0.min, c0.max, c0.last, c0.limit),
            (148.0, 152.0, 152.0, Some(10.0))
        );
        let text = s.text(v.signals());
        assert!(
            text.contains("SATURATED 1") && text.contains("command_0"),
            "{text}"
        );
        // A new run (sequence back to 0) starts afresh.
        v.push(&sample(0, 0));
        assert_eq!((v.len(), v.lost()), (1, 0));
        v.toggle_panel(0);
        assert!(!v.shown[0]);
    }
}
