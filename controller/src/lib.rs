//! The motion controller: its real-time loop and the algorithms it runs.
//!
//! Everything here allocates in `new()` and never in `step()`; the loop
//! modules prove it with a counting allocator.
#![deny(missing_docs)]

pub mod alloc_count;
pub mod config;
pub mod contour;
pub mod daemon;
pub mod demo_path;
pub mod estimator;
pub mod factory;
pub mod feedback;
pub mod governor;
pub mod mpc;
pub mod qp;
pub mod rt;
