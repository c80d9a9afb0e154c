//! The flight writer thread: drains the loop's ring into the recording
//! and the trace buffer.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::file::{FileWriter, FlightSummary};
use super::record::kind;
use super::ring::Consumer;
use super::trace::{Trace, TraceSummary};

/// How often the writer flushes to the file while records come.
const FLUSH_EVERY: Duration = Duration::from_millis(200);
/// Writer idle sleep when the ring is empty.
const IDLE: Duration = Duration::from_millis(1);

/// The writer thread: drain `ring` into the recording `w` (if any) and the
/// trace buffer (if any) until `done` is set and the ring is empty. The
/// recording is flushed periodically and at once after a fault record,
/// then closed with its END record; the trace writes itself out after a
/// fault ([`Trace::push`]), at each path `requests` returns (`tools dump`),
/// and, for a fault whose tail had not come in yet, at the end.
pub fn drain(
    mut ring: Consumer,
    mut w: Option<FileWriter>,
    mut trace: Option<Trace>,
    mut requests: impl FnMut() -> Option<PathBuf>,
    done: &AtomicBool,
) -> (Option<FlightSummary>, Option<TraceSummary>) {
    let mut flushed = Instant::now();
    loop {
        // Read `done` before the last pop: whatever the loop pushed before
        // it set `done` is in the ring by then.
        let finished = done.load(Ordering::Acquire);
        let mut any = false;
        while let Some(r) = ring.pop() {
            any = true;
            if let Some(w) = &mut w {
                w.write(&r);
                if r.kind == kind::FAULT {
                    w.flush();
                    flushed = Instant::now();
                }
            }
            if let Some(t) = &mut trace {
                t.push(&r, ring.lost());
            }
        }
        if let Some(t) = &mut trace {
            while let Some(path) = requests() {
                t.dump(&path, ring.lost());
            }
        }
        if finished {
            break;
        }
        if any && flushed.elapsed() >= FLUSH_EVERY {
            if let Some(w) = &mut w {
                w.flush();
            }
            flushed = Instant::now();
        }
        if !any {
            std::thread::sleep(IDLE);
        }
    }
    let lost = ring.lost();
    (w.map(|w| w.close(lost)), trace.map(|t| t.finish(lost)))
}
