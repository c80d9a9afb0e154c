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
