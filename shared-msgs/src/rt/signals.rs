//! SIGINT/SIGTERM as a stop flag: the loops poll it once per tick (or wait
//! slice) and stop cleanly (safe-stop command, final report, exit 0).

use core::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // Async-signal-safe: one atomic store.
    STOP.store(true, Ordering::Relaxed);
}

/// Install the handlers (without `SA_RESTART`) and return the flag they set.
pub fn install_stop_handlers() -> &'static AtomicBool {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `on_signal` is an `extern "C"` function that only stores to
        // an atomic; the sigaction struct is zero-initialised and then filled.
        unsafe {
            let mut sa: libc::sigaction = core::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, core::ptr::null_mut());
        }
    }
    &STOP
}

/// The flag, without installing anything (tests set it by hand).
pub fn stop_flag() -> &'static AtomicBool {
    &STOP
}
