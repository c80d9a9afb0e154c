//! The motion controller: its real-time loop and the algorithms it runs.
//!
//! Everything here allocates in `new()` and never in `step()`; the loop
//! modules prove it with a counting allocator.
#![deny(missing_docs)]

pub mod alloc_count;
pub mod estimator;
pub mod governor;
pub mod mpc;
pub mod qp;
