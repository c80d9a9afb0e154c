//! Real-time set-up of the calling thread: memory lock, `SCHED_FIFO`, CPU
//! affinity, stack pre-fault.
//!
//! Each step is attempted when requested and its outcome (success, or the
//! errno and its text) is reported; none of them is required unless the
//! `fatal` setting says so, because containers and VMs often refuse them and
//! the loop still runs (with worse jitter, which the statistics then show).

use std::fmt;
use std::format;

/// What to ask the OS for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtRequest {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page fault on the hot path.
    pub lock_memory: bool,
    /// `SCHED_FIFO` at this priority (1..=99); `None`: keep the normal
    /// scheduler.
    pub fifo_priority: Option<i32>,
    /// Pin the thread to this CPU; `None`: leave the affinity alone.
    pub cpu: Option<usize>,
    /// Touch this many bytes of stack now so the loop never faults a stack
    /// page in.
    pub prefault_stack_bytes: usize,
    /// Any refused step is an error instead of a report line.
    pub fatal: bool,
}

/// Outcome of one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Not requested.
    Skipped,
    /// Done.
    Ok,
    /// The OS refused, with this errno.
    Failed(i32),
}

impl Outcome {
    fn from_rc(rc: libc::c_int) -> Self {
        if rc == 0 {
            Outcome::Ok
        } else {
            Outcome::Failed(std::io::Error::last_os_error().raw_os_error().unwrap_or(-1))
        }
    }

    /// True unless the step was requested and refused.
    pub fn acceptable(self) -> bool {
        !matches!(self, Outcome::Failed(_))
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Skipped => f.write_str("not requested"),
            Outcome::Ok => f.write_str("ok"),
            Outcome::Failed(e) => write!(
                f,
                "refused: errno {e} ({})",
                std::io::Error::from_raw_os_error(*e)
            ),
        }
    }
}

/// What [`apply`] achieved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtReport {
    /// `mlockall`.
    pub lock_memory: Outcome,
    /// `SCHED_FIFO`.
    pub sched_fifo: Outcome,
    /// CPU affinity.
    pub affinity: Outcome,
    /// `prctl(PR_SET_TIMERSLACK, 1)`: wake-ups of a normal-priority thread
    /// are otherwise deferred by up to 50 us (SCHED_FIFO threads have none).
    pub timer_slack: Outcome,
    /// The priority asked for.
    pub priority: Option<i32>,
    /// The CPU asked for.
    pub cpu: Option<usize>,
    /// Stack bytes touched.
    pub prefaulted_stack_bytes: usize,
}

impl RtReport {
    /// True if nothing requested was refused.
    pub fn all_granted(&self) -> bool {
        self.lock_memory.acceptable() && self.sched_fifo.acceptable() && self.affinity.acceptable()
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "mlockall: {}; SCHED_FIFO{}: {}; affinity{}: {}; timer slack 1 ns: {}; stack \
             pre-faulted: {} KiB",
            self.lock_memory,
            self.priority.map(|p| format!(" {p}")).unwrap_or_default(),
            self.sched_fifo,
            self.cpu.map(|c| format!(" cpu {c}")).unwrap_or_default(),
            self.affinity,
            self.timer_slack,
            self.prefaulted_stack_bytes / 1024
        )
    }
}

/// A requested step was refused and the request is fatal.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "real-time set-up refused and `rt.fatal = true`: {report} (run as root or grant \
     CAP_SYS_NICE/CAP_IPC_LOCK, or set rt.fatal = false)"
)]
pub struct RtError {
    /// What happened.
    pub report: RtReport,
}

/// Number of CPUs this process may run on.
pub fn online_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Pin the calling thread to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Outcome {
    // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET write inside it, and
    // sched_setaffinity(0, ..) reads it for the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        if cpu >= libc::CPU_SETSIZE as usize {
            return Outcome::Failed(libc::EINVAL);
        }
        libc::CPU_SET(cpu, &mut set);
        Outcome::from_rc(libc::sched_setaffinity(
            0,
            std::mem::size_of::<libc::cpu_set_t>(),
            &set,
        ))
    }
}

/// Put the calling thread under `SCHED_FIFO` at `priority`.
pub fn set_fifo(priority: i32) -> Outcome {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is valid for the call; pthread_self() is the calling
    // thread.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    // pthread_setschedparam returns the error number instead of setting errno.
    if rc == 0 {
        Outcome::Ok
    } else {
        Outcome::Failed(rc)
    }
}

/// Touch `bytes` of the calling thread's stack below this frame.
#[inline(never)]
pub fn prefault_stack(bytes: usize) -> usize {
    const CHUNK: usize = 4096;
    fn touch(remaining: usize) -> usize {
        let mut page = [0u8; CHUNK];
        // Volatile write so the page is really written, not optimised away.
        // SAFETY: `page` is a live local array; the pointer is in bounds.
        unsafe { std::ptr::write_volatile(page.as_mut_ptr(), 1) };
        let below = if remaining > CHUNK {
            touch(remaining - CHUNK)
        } else {
            0
        };
        std::hint::black_box(&page);
        CHUNK + below
    }
    if bytes == 0 { 0 } else { touch(bytes) }
}

/// Apply `req` to the calling thread (memory lock is process-wide).
pub fn apply(req: &RtRequest) -> Result<RtReport, RtError> {
    let lock_memory = if req.lock_memory {
        // SAFETY: no pointers involved.
        Outcome::from_rc(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) })
    } else {
        Outcome::Skipped
    };
    let affinity = req.cpu.map_or(Outcome::Skipped, pin_to_cpu);
    let sched_fifo = req.fifo_priority.map_or(Outcome::Skipped, set_fifo);
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument.
    let timer_slack =
        Outcome::from_rc(unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) });
    let prefaulted_stack_bytes = prefault_stack(req.prefault_stack_bytes);
    let report = RtReport {
        lock_memory,
        sched_fifo,
        affinity,
        timer_slack,
        priority: req.fifo_priority,
        cpu: req.cpu,
        prefaulted_stack_bytes,
    };
    if req.fatal && !report.all_granted() {
        return Err(RtError { report });
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipped_steps_are_reported_as_such_and_refusals_can_be_fatal() {
        let r = apply(&RtRequest {
            lock_memory: false,
            fifo_priority: None,
            cpu: None,
            prefault_stack_bytes: 64 * 1024,
            fatal: true,
        })
        .unwrap();
        assert_eq!(r.sched_fifo, Outcome::Skipped);
        assert!(r.prefaulted_stack_bytes >= 64 * 1024);
        // An impossible CPU is refused with EINVAL, and fatal makes it an error
        // that names the refusal.
        let e = apply(&RtRequest {
            lock_memory: false,
            fifo_priority: None,
            cpu: Some(1000),
            prefault_stack_bytes: 0,
            fatal: true,
        })
        .unwrap_err();
        assert_eq!(e.report.affinity, Outcome::Failed(libc::EINVAL));
        assert!(std::format!("{e}").contains("errno 22"), "{e}");
    }

    #[test]
    fn an_impossible_priority_is_refused_with_its_errno() {
        let o = std::thread::spawn(|| set_fifo(1000)).join().unwrap();
        assert_eq!(o, Outcome::Failed(libc::EINVAL));
    }
}
