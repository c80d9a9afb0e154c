//! Model predictive control: the reference governors of chapters 3 and 4
//! and what they share.
//!
//! * [`prediction`]: lifted open- and closed-loop prediction (eqs. 3.1, 4.4);
//! * [`backend`]: the QP backend both governors solve on (one type over
//!   [`crate::qp`], generic over sizes, with the receding-horizon shift),
//!   its `[solver]` settings and its report;
//! * [`fts`]: chapter 3, the FF-MPC for the dual-stage fast tool servo;
//! * [`contour`]: chapter 4, the time-optimal contour MPC.

pub mod backend;
pub mod contour;
pub mod fts;
pub mod prediction;
