//! Feedback laws: from (reference, estimate) to the plant input.
//!
//! [`pid::Pid`] is the discrete PID of every shipped configuration (chapter
//! 2's table 2.2 uses one; chapter 4's contour MPC shapes the reference of a
//! PID-closed loop and needs the law as a state space, see
//! [`pid::Pid::state_space`]).

pub mod pid;

pub use pid::{Decoupling, Pid, PidGains};
