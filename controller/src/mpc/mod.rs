//! Model predictive control: lifted prediction matrices shared by the
//! chapter 3 feedforward MPC and the chapter 4 time-optimal contour MPC, and
//! the chapter 3 fast tool servo (loops, FF-MPC, piston profile).
//!
//! * [`prediction`]: lifted open- and closed-loop prediction (eqs. 3.1, 4.4);
//! * [`contour`]: the time-optimal contour-tracking QP (sections 4.3-4.6);
//! * [`contour_plan`]: its tick-to-tick logic (nodal points, `tau_max`, plan
//!   and fallback);
//! * [`contour_governor`]: the contour MPC as the daemon's reference governor;
//! * [`observer`]: the loop-state observer of eq. 4.5.

pub mod contour;
pub mod contour_governor;
pub mod contour_plan;
pub mod ffmpc;
pub mod fts;
pub mod fts_sim;
pub mod loops;
pub mod observer;
pub mod prediction;
pub mod profile;
