//! Model predictive control: lifted prediction matrices shared by the
//! chapter 3 feedforward MPC and the chapter 4 time-optimal contour MPC.
//!
//! * [`prediction`]: lifted open- and closed-loop prediction (eqs. 3.1, 4.4);
//! * [`contour`]: the time-optimal contour-tracking QP (sections 4.3-4.6);
//! * [`contour_plan`]: its tick-to-tick logic (nodal points, `tau_max`, plan
//!   and fallback);
//! * [`observer`]: the loop-state observer of eq. 4.5.

pub mod contour;
pub mod contour_plan;
pub mod observer;
pub mod prediction;
