//! The bus clock and real-time thread set-up, shared by the controller, the
//! sim-plant and any hardware bridge (feature `std`, Linux).
//!
//! Timestamps on the bus are `CLOCK_MONOTONIC` ns in real-time mode (see
//! [`crate::msgs`]): every process reads the same [`clock`]. [`setup`] asks
//! the OS for what a periodic loop needs (memory lock, `SCHED_FIFO`, CPU
//! affinity, pre-faulted stack) and reports each step with its errno;
//! [`signals`] turns SIGINT/SIGTERM into a stop flag.

pub mod clock;
pub mod setup;
pub mod signals;

pub use clock::new_epoch;

use core::fmt;
use core::str::FromStr;
use std::format;
use std::string::String;

/// Clock mode of a run; the controller and the plant (or bridge) of one
/// domain must use the same.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockMode {
    /// Both processes on `CLOCK_MONOTONIC`; the controller sleeps to
    /// absolute deadlines.
    Realtime,
    /// Simulated time: the plant advances one control period per command.
    Lockstep,
}

impl ClockMode {
    /// `"realtime"` or `"lockstep"`, as on the command lines.
    pub const fn as_str(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Lockstep => "lockstep",
        }
    }
}

impl fmt::Display for ClockMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ClockMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(ClockMode::Realtime),
            "lockstep" => Ok(ClockMode::Lockstep),
            _ => Err(format!(
                "unknown clock mode {s:?}; allowed: realtime, lockstep"
            )),
        }
    }
}
