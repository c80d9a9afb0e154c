//! The trace buffer: the last seconds of the loop's inputs, always kept in
//! memory, written out as a recording of its own when a fault latches and
//! when asked (`tools dump`), as a servo drive's trace freezes around a
//! fault.
//!
//! It lives in the flight writer thread, not the loop: the loop pushes its
//! records onto the ring as for a recording ([`super::ring`]), and the
//! writer keeps the newest `seconds` of them (by tick) in a buffer
//! allocated and written through at start, sized for the most records the
//! window can hold ([`capacity`], at most [`TRACE_MAX_RECORDS`]): no thread
//! of the controller touches fresh memory while the loop runs (on a virtual
//! machine a burst of first touches stalls the processors for milliseconds,
//! the real-time ones included). A fault schedules a write once the tail after it
//! (a quarter of the window, at most [`FAULT_TAIL_S`]) is in, or at the end
//! of the run if that comes first; one trace per latched fault. A trace is
//! a file of the recording format (module docs of [`super`]) whose JSON
//! also has `trace`: `reason` (`fault:<name>` or `dump`), `from_tick`,
//! `to_tick`, `fault_tick`, `window_s` and `starts_at_run_start`. A trace
//! that holds the run from its start replays bit-exactly like a recording;
//! one that starts mid-run starts at a frame and replays from a fresh
//! controller (the state the run had then is not an input), so its
//! commands differ until the estimator and governor have caught up.
//!
//! Files are written as `PATH.partial` and renamed to `PATH` when complete
//! (`tools dump` waits for `PATH`). Fault traces go to the trace directory
//! as `trace-<domain>-<unix ms>-t<tick>-<fault>.flight`; the directory
//! keeps the newest [`KEEP_TRACES`] of them.

use std::path::{Path, PathBuf};

use super::file::{self, FlightSummary};
use super::record::{Record, kind};

/// Most records a trace keeps (128 MiB), whatever its window: the pilm
/// preset's 5 nm encoder makes about 25 MB/s of records.
pub const TRACE_MAX_RECORDS: usize = 1 << 20;

/// Most records one tick adds besides its frames (tick, command, input
/// time, clock, horizon, arm, fault, gap).
pub const TICK_RECORDS_MAX: f64 = 8.0;

/// Most records a window of `seconds` can hold (capped at
/// [`TRACE_MAX_RECORDS`]): every frame at `frame_rate_hz` with a full
/// edge list on each of `n_axes` axes, and [`TICK_RECORDS_MAX`] per tick of
/// `period_ns`.
pub fn capacity(seconds: f64, frame_rate_hz: f64, n_axes: usize, period_ns: u64) -> usize {
    let per_frame =
        1 + n_axes * (1 + shared_msgs::MAX_EDGES.div_ceil(super::record::EDGES_PER_RECORD));
    let per_s = frame_rate_hz * per_frame as f64 + TICK_RECORDS_MAX * 1e9 / period_ns.max(1) as f64;
    let want = (seconds * per_s).ceil();
    if want.is_finite() && want < TRACE_MAX_RECORDS as f64 {
        (want as usize).max(16)
    } else {
        TRACE_MAX_RECORDS
    }
}

/// A fixed-capacity ring of records, allocated and written through once.
#[derive(Debug)]
struct Window {
    slots: Box<[Record]>,
    /// Index of the oldest record.
    head: usize,
    len: usize,
}

impl Window {
    fn new(capacity: usize) -> Self {
        // Written element by element (not `vec![]` of zeros, which the
        // allocator may hand out as untouched zero pages).
        let slots: Box<[Record]> = (0..capacity.max(1))
            .map(|_| Record::new(0, 0, 0, 0))
            .collect();
        Self {
            slots,
            head: 0,
            len: 0,
        }
    }

    fn front(&self) -> Option<&Record> {
        (self.len > 0).then(|| &self.slots[self.head])
    }

    fn back(&self) -> Option<&Record> {
        self.get(self.len.wrapping_sub(1))
    }

    fn get(&self, i: usize) -> Option<&Record> {
        (i < self.len).then(|| &self.slots[(self.head + i) % self.slots.len()])
    }

    /// Append `r`; the oldest record goes when the ring is full (`true`).
    fn push_back(&mut self, r: Record) -> bool {
        let cap = self.slots.len();
        let full = self.len == cap;
        self.slots[(self.head + self.len) % cap] = r;
        if full {
            self.head = (self.head + 1) % cap;
        } else {
            self.len += 1;
        }
        full
    }

    fn pop_front(&mut self) {
        if self.len > 0 {
            self.head = (self.head + 1) % self.slots.len();
            self.len -= 1;
        }
    }

    /// The records from the `from`-th oldest on, oldest first.
    fn iter_from(&self, from: usize) -> impl Iterator<Item = &Record> {
        (from..self.len).map(|i| &self.slots[(self.head + i) % self.slots.len()])
    }
}

/// Longest tail kept after a fault before its trace is written, s.
pub const FAULT_TAIL_S: f64 = 0.5;

/// Fault traces a trace directory keeps (the oldest go first).
pub const KEEP_TRACES: usize = 16;

/// What `--trace-seconds` allows (the controller's and `tools launch`'s).
pub const SECONDS_ALLOWED: &str = "seconds from 0 (off) to 600";

/// `seconds` is a window `--trace-seconds` allows ([`SECONDS_ALLOWED`]).
pub fn seconds_ok(seconds: f64) -> bool {
    seconds.is_finite() && (0.0..=600.0).contains(&seconds)
}

/// What the trace keeps and where fault traces go.
#[derive(Clone, Debug)]
pub struct TraceSettings {
    /// Window, s (more than 0).
    pub seconds: f64,
    /// Directory of the fault traces.
    pub dir: PathBuf,
}

impl TraceSettings {
    /// The default directory of fault traces: `motion-traces-<uid>` in the
    /// system's temporary directory.
    pub fn default_dir() -> PathBuf {
        std::env::temp_dir().join(format!("motion-traces-{}", shared_msgs::ipc::uid()))
    }
}

/// One trace written (or not).
#[derive(Clone, Debug)]
pub struct Written {
    /// Why: `fault:<name>` or `dump`.
    pub reason: String,
    /// First and last tick in it.
    pub ticks: (u64, u64),
    /// What the file writer wrote (path, records, bytes, error).
    pub file: FlightSummary,
}

/// What the trace did over the run.
#[derive(Clone, Debug, Default)]
pub struct TraceSummary {
    /// Window, s.
    pub seconds: f64,
    /// Directory of the fault traces.
    pub dir: String,
    /// The traces written, in order.
    pub written: Vec<Written>,
}

impl TraceSummary {
    /// As JSON for the controller's report (key `trace`).
    pub fn json(&self) -> serde_json::Value {
        let written: Vec<serde_json::Value> = self
            .written
            .iter()
            .map(|w| {
                serde_json::json!({
                    "reason": w.reason,
                    "path": w.file.path,
                    "from_tick": w.ticks.0,
                    "to_tick": w.ticks.1,
                    "records": w.file.records,
                    "bytes": w.file.bytes,
                    "error": w.file.error,
                })
            })
            .collect();
        serde_json::json!({"seconds": self.seconds, "dir": self.dir, "written": written})
    }
}

#[derive(Debug)]
struct Pending {
    reason: String,
    fault_tick: u64,
    write_at: u64,
}

/// The trace buffer (module docs).
#[derive(Debug)]
pub struct Trace {
    settings: TraceSettings,
    meta: serde_json::Value,
    domain: String,
    keep_ticks: u64,
    tail_ticks: u64,
    buf: Window,
    newest_tick: u64,
    /// Records have been dropped from the front: the window starts mid-run.
    trimmed: bool,
    pending: Option<Pending>,
    summary: TraceSummary,
}

impl Trace {
    /// A trace of `settings.seconds` at `period_ns` per tick, holding at
    /// most `capacity` records ([`capacity`]); `meta` is the recording
    /// header's JSON (the trace adds its own key). The buffer is allocated
    /// and written through here.
    pub fn new(
        settings: TraceSettings,
        meta: serde_json::Value,
        period_ns: u64,
        capacity: usize,
    ) -> Self {
        let ticks = |s: f64| (s * 1e9 / period_ns.max(1) as f64).ceil() as u64;
        let domain = meta["domain"].as_str().unwrap_or("motion").to_string();
        Self {
            keep_ticks: ticks(settings.seconds).max(1),
            tail_ticks: ticks((settings.seconds / 4.0).min(FAULT_TAIL_S)),
            summary: TraceSummary {
                seconds: settings.seconds,
                dir: settings.dir.display().to_string(),
                written: Vec::new(),
            },
            settings,
            meta,
            domain,
            buf: Window::new(capacity),
            newest_tick: 0,
            trimmed: false,
            pending: None,
        }
    }

    /// Take the next record of the ring (`lost`: the ring's loss count so
    /// far); writes a fault's trace once its tail is in.
    pub fn push(&mut self, r: &Record, lost: u64) {
        if r.kind == kind::TICK {
            self.newest_tick = r.tick;
        }
        if self.buf.push_back(*r) {
            self.trimmed = true;
        }
        while self
            .buf
            .front()
            .is_some_and(|f| f.tick + self.keep_ticks < self.newest_tick)
        {
            self.buf.pop_front();
            self.trimmed = true;
        }
        if r.kind == kind::FAULT && self.pending.is_none() {
            self.pending = Some(Pending {
                reason: format!("fault:{}", shared_msgs::fault_codes::name(r.aux)),
                fault_tick: r.tick,
                write_at: r.tick + self.tail_ticks,
            });
        }
        if self
            .pending
            .as_ref()
            .is_some_and(|p| self.newest_tick >= p.write_at)
        {
            self.write_pending(lost);
        }
    }

    fn write_pending(&mut self, lost: u64) {
        let Some(p) = self.pending.take() else {
            return;
        };
        let unix_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or(0);
        let name = format!(
            "trace-{}-{unix_ms}-t{}-{}.flight",
            self.domain,
            p.fault_tick,
            p.reason.trim_start_matches("fault:")
        );
        if let Err(e) = std::fs::create_dir_all(&self.settings.dir) {
            eprintln!(
                "controller: cannot create the trace directory {}: {e}",
                self.settings.dir.display()
            );
        }
        let path = self.settings.dir.join(name);
        self.write(&path, p.reason, Some(p.fault_tick), lost);
        prune(&self.settings.dir, KEEP_TRACES);
    }

    /// Write the window now to `path` (`tools dump`).
    pub fn dump(&mut self, path: &Path, lost: u64) {
        self.write(path, "dump".into(), None, lost);
    }

    /// The end of the run: a fault whose tail had not come in is written
    /// with what there is.
    pub fn finish(mut self, lost: u64) -> TraceSummary {
        self.write_pending(lost);
        self.summary
    }

    fn write(&mut self, path: &Path, reason: String, fault_tick: Option<u64>, lost: u64) {
        // A window that starts mid-run starts at a frame (a replay needs
        // whole frames); one that holds the run's start keeps all of it.
        let skip = if self.trimmed {
            self.buf
                .iter_from(0)
                .position(|r| r.kind == kind::FRAME)
                .unwrap_or(self.buf.len)
        } else {
            0
        };
        let recs = self.buf.iter_from(skip);
        let tick_of = |r: Option<&Record>| r.map_or(0, |r| r.tick);
        let ticks = (tick_of(self.buf.get(skip)), tick_of(self.buf.back()));
        let mut meta = self.meta.clone();
        meta["trace"] = serde_json::json!({
            "reason": reason,
            "from_tick": ticks.0,
            "to_tick": ticks.1,
            "fault_tick": fault_tick,
            "window_s": self.settings.seconds,
            "starts_at_run_start": !self.trimmed,
        });
        let partial = PathBuf::from(format!("{}.partial", path.display()));
        let summary = match file::create(&partial, &meta) {
            Ok(mut w) => {
                for r in recs {
                    w.write(r);
                }
                let mut s = w.close(lost);
                s.path = path.display().to_string();
                if s.error.is_none()
                    && let Err(e) = std::fs::rename(&partial, path)
                {
                    s.error = Some(format!("rename {}: {e}", partial.display()));
                }
                s
            }
            Err(e) => FlightSummary {
                path: path.display().to_string(),
                error: Some(e.to_string()),
                ..FlightSummary::default()
            },
        };
        match &summary.error {
            None => eprintln!(
                "controller: trace ({reason}, ticks {}..={}) written to {}",
                ticks.0, ticks.1, summary.path
            ),
            Some(e) => eprintln!("controller: writing the trace ({reason}) failed: {e}"),
        }
        self.summary.written.push(Written {
            reason,
            ticks,
            file: summary,
        });
    }
}

/// Keep the newest `keep` fault traces (`trace-*.flight`) in `dir`.
fn prune(dir: &Path, keep: usize) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut traces: Vec<(std::time::SystemTime, PathBuf)> = rd
        .filter_map(|e| e.ok())
        .filter(|e| {
            let n = e.file_name();
            let n = n.to_string_lossy();
            n.starts_with("trace-") && n.ends_with(".flight")
        })
        .filter_map(|e| Some((e.metadata().ok()?.modified().ok()?, e.path())))
        .collect();
    if traces.len() <= keep {
        return;
    }
    traces.sort();
    for (_, p) in &traces[..traces.len() - keep] {
        let _ = std::fs::remove_file(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("trace-unit-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn run(t: &mut Trace, ticks: std::ops::Range<u64>, fault_at: Option<u64>) {
        for k in ticks {
            t.push(&Record::new(kind::FRAME, 1, k, k * 1000), 0);
            t.push(&Record::new(kind::AXIS, 0, k, k * 1000), 0);
            t.push(&Record::new(kind::TICK, 0, k, k * 1000), 0);
            t.push(&Record::new(kind::COMMAND, 0, k, k * 1000), 0);
            if fault_at == Some(k) {
                t.push(&Record::new(kind::FAULT, 1, k, k * 1000), 0);
            }
        }
    }

    #[test]
    fn a_fault_writes_the_window_around_it_once_its_tail_is_in() {
        let d = dir("fault");
        // 1 ms ticks, a 0.1 s window: 100 ticks kept, a 25-tick tail.
        let s = TraceSettings {
            seconds: 0.1,
            dir: d.clone(),
        };
        let mut t = Trace::new(s, serde_json::json!({"domain": "unit"}), 1_000_000, 1 << 12);
        run(&mut t, 0..500, Some(300));
        let sum = t.finish(0);
        assert_eq!(sum.written.len(), 1, "{:?}", sum.written);
        let w = &sum.written[0];
        assert_eq!(
            w.reason,
            format!("fault:{}", shared_msgs::fault_codes::name(1))
        );
        assert_eq!(
            w.ticks,
            (225, 325),
            "window ends with the tail after the fault"
        );
        let f = file::read(Path::new(&w.file.path)).unwrap();
        assert_eq!(f.records.first().unwrap().kind, kind::FRAME);
        assert!(
            f.records
                .iter()
                .any(|r| r.kind == kind::FAULT && r.tick == 300)
        );
        assert!(f.end().is_some());
        assert_eq!(f.meta["trace"]["fault_tick"], 300);
        assert_eq!(f.meta["trace"]["starts_at_run_start"], false);
        assert!(!Path::new(&format!("{}.partial", w.file.path)).exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_full_buffer_drops_its_oldest_and_the_window_still_starts_at_a_frame() {
        let d = dir("full");
        let s = TraceSettings {
            seconds: 10.0,
            dir: d.clone(),
        };
        // Room for 4.5 ticks of 4 records (+ the fault): the newest 18 kept.
        let mut t = Trace::new(s, serde_json::json!({"domain": "unit"}), 1_000_000, 18);
        run(&mut t, 0..100, None);
        let out = d.join("full.flight");
        t.dump(&out, 0);
        let f = file::read(&out).unwrap();
        let kinds: Vec<u32> = f.records.iter().map(|r| r.kind).collect();
        assert_eq!(kinds.first(), Some(&kind::FRAME), "{kinds:?}");
        assert_eq!(f.records.first().unwrap().tick, 96);
        assert_eq!(f.records.len(), 16 + 1, "4 whole ticks and the END record");
        assert_eq!(f.meta["trace"]["starts_at_run_start"], false);
        // The bound: a 10 kHz frame with 64 edges on 2 axes is 1 + 2 x 12
        // records, and a 1 kHz tick at most 8.
        assert_eq!(capacity(1.0, 10_000.0, 2, 1_000_000), 250_000 + 8_000);
        assert_eq!(capacity(600.0, 100_000.0, 4, 100_000), TRACE_MAX_RECORDS);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_short_run_keeps_its_start_a_dump_writes_now_and_old_traces_are_pruned() {
        let d = dir("dump");
        let s = TraceSettings {
            seconds: 1.0,
            dir: d.clone(),
        };
        let mut t = Trace::new(s, serde_json::json!({"domain": "unit"}), 1_000_000, 1 << 12);
        run(&mut t, 0..50, Some(40));
        let out = d.join("asked.flight");
        t.dump(&out, 0);
        let sum = t.finish(0);
        // The dump, then the fault's trace at the end (its tail never came).
        let reasons: Vec<&str> = sum.written.iter().map(|w| w.reason.as_str()).collect();
        assert_eq!(reasons[0], "dump");
        assert!(reasons[1].starts_with("fault:"), "{reasons:?}");
        let f = file::read(&out).unwrap();
        assert_eq!(f.meta["trace"]["starts_at_run_start"], true);
        assert_eq!(
            f.records.iter().filter(|r| r.kind == kind::TICK).count(),
            50
        );
        for k in 0..(KEEP_TRACES + 3) {
            std::fs::write(d.join(format!("trace-x-{k}.flight")), b"x").unwrap();
        }
        std::fs::write(d.join("keep-me.txt"), b"x").unwrap();
        prune(&d, KEEP_TRACES);
        let left: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .filter_map(|e| e.ok())
            .collect();
        let traces = left
            .iter()
            .filter(|e| e.file_name().to_string_lossy().starts_with("trace-"))
            .count();
        assert_eq!(traces, KEEP_TRACES);
        assert!(d.join("keep-me.txt").exists() && out.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
