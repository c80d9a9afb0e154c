//! What the controller, the sim-plant and any hardware bridge agree on.
//!
//! * [`msgs`]: the `#[repr(C)]`, `Copy`, [`ZeroCopySend`] payloads that cross
//!   iceoryx2 shared memory, with their structural validation;
//! * [`names`]: service names under a configurable domain prefix;
//! * [`plant`] (feature `alloc`): the plant description (continuous-time
//!   state space, encoder resolution, input limits) both processes read from
//!   one TOML file (feature `std`), and its exact zero-order-hold
//!   discretisation;
//! * [`ipc`] (feature `ipc`): iceoryx2 node, service and port set-up shared by
//!   every process on the bus, per-domain files and their clean-up;
//! * [`rt`] (feature `std`): the bus clock (`CLOCK_MONOTONIC`, absolute
//!   sleeps) and real-time thread set-up.
//!
//! The message and name modules are `no_std` and allocation-free so that a
//! hardware bridge on a small target can speak the protocol.
//!
//! [`ZeroCopySend`]: iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

#[cfg(feature = "ipc")]
pub mod bridge;
#[cfg(feature = "ipc")]
pub mod ipc;
pub mod msgs;
pub mod names;
#[cfg(feature = "alloc")]
pub mod plant;
#[cfg(feature = "std")]
pub mod rt;

pub use msgs::*;
pub use names::{Domain, DomainError, ServiceKind};
