//! The loop runtime: clock, absolute deadlines, real-time set-up, timing
//! statistics.
//!
//! * [`clock`] (from `shared_msgs::rt`): `CLOCK_MONOTONIC` ns and
//!   `clock_nanosleep(TIMER_ABSTIME)`;
//! * [`ticker`]: the periodic tick and the overrun policy (count, skip the
//!   missed deadlines, keep the phase);
//! * [`setup`] (from `shared_msgs::rt`): `mlockall`, `SCHED_FIFO`, CPU affinity, stack pre-fault,
//!   each reported with its errno;
//! * [`stats`]: fixed-size 1 us histograms with min/median/p99/p99.9/max.
//!
//! # The daemon's design (see `controller::daemon`)
//!
//! Start-up (main thread and the real-time thread before its loop) does all
//! allocation: configuration, model, estimator and governor objects
//! (`Box<dyn ..>` from `controller::factory`), histograms, the telemetry
//! queue, and the iceoryx2 node and ports of the real-time thread. Then the
//! real-time thread applies [`setup`] to itself, pre-faults its stack,
//! records its allocation count and enters the loop. Per tick it calls only
//! allocation-free functions: [`clock`], the subscriber's `receive()`, the
//! command blackboard's `update_with_copy()`, the notifier's `notify()` and
//! the listener's `timed_wait()` (lockstep), the estimator, governor and
//! feedback `step`s on preallocated state, and the lock-free `heapless` SPSC
//! queue that hands telemetry to a normal-priority thread which publishes it
//! (publishing allocates in iceoryx2 0.10, so it must not happen on the
//! real-time thread). The allocation count of the real-time thread since the
//! loop started goes into every telemetry sample and the final report; the
//! integration tests require it to be zero.

pub mod stats;

// Shared with the plant and bridges: the bus clock and thread set-up.
pub use shared_msgs::rt::{clock, setup};
pub mod ticker;
