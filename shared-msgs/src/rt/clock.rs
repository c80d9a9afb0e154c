//! `CLOCK_MONOTONIC` in nanoseconds and the absolute-deadline sleep.
//!
//! Both processes of a real-time run stamp everything on this clock, so an
//! edge time from the plant and a deadline of the controller compare
//! directly. Sleeping to an absolute deadline (`TIMER_ABSTIME`) instead of
//! for a duration keeps the loop's phase: a late wake-up does not push the
//! following deadlines back.

/// Nanoseconds per second.
pub const NS_PER_S: u64 = 1_000_000_000;

/// Now on `CLOCK_MONOTONIC`, ns. A system call (vDSO, no allocation).
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always
    // exists on Linux, so the call cannot fail.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// Sleep until `CLOCK_MONOTONIC` reaches `deadline_ns` (returns at once if
/// it has passed). A signal does not shorten the sleep: the call is resumed
/// with the same absolute deadline. Returns the errno of any other failure.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) -> Result<(), i32> {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be
        // null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        match rc {
            0 => return Ok(()),
            libc::EINTR => continue,
            e => return Err(e),
        }
    }
}

/// A fresh, non-zero source epoch for [`crate::Header::epoch`], drawn once
/// per process start: the wall clock in ns mixed with the process id, so two
/// starts (even two in the same nanosecond, in two processes) differ.
pub fn new_epoch() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: as in `now_ns`; CLOCK_REALTIME always exists on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts);
    }
    let wall = ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64;
    // SplitMix64 finaliser of the two: distinct inputs, well spread bits.
    let mut z = wall ^ ((std::process::id() as u64) << 40) ^ now_ns().rotate_left(17);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    z.max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_until_an_absolute_deadline_and_past_deadlines_return() {
        let t0 = now_ns();
        let deadline = t0 + 2_000_000;
        sleep_until_ns(deadline).unwrap();
        assert!(now_ns() >= deadline);
        // A deadline in the past returns without sleeping (and without error).
        sleep_until_ns(t0).unwrap();
        assert!(now_ns() >= t0);
    }
}
