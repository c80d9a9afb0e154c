//! Model predictive control: lifted prediction matrices shared by the
//! chapter 3 feedforward MPC and the chapter 4 time-optimal contour MPC.
//!
//! * [`prediction`]: lifted open- and closed-loop prediction (eqs. 3.1, 4.4);
//!
//! Chapter 3, the fast tool servo:
//!
//! * [`fts`]: its settings, limits and whole-system model (eq. 3.2);
//! * [`loops`]: the master-slave loops of figure 3.1 (PID laws, repetitive
//!   compensator);
//! * [`ffmpc`]: the FF-MPC's QP (eqs. 3.1-3.7); [`ffmpc_qp`]: its solvers
//!   (on line: [`crate::qp`]; offline reference: Clarabel);
//! * [`fts_governor`]: both as the daemon's reference governor;
//! * [`profile`]: the piston profile of figure 3.4.
//!
//! Chapter 4, contour tracking:
//!
//! * [`contour`]: the time-optimal contour-tracking QP (sections 4.3-4.6);
//! * [`contour_plan`]: its tick-to-tick logic (nodal points, `tau_max`, plan
//!   and fallback);
//! * [`contour_governor`]: the contour MPC as the daemon's reference governor;
//! * [`observer`]: the loop-state observer of eq. 4.5.

pub mod contour;
pub mod contour_governor;
pub mod contour_plan;
pub mod ffmpc;
pub mod ffmpc_qp;
pub mod fts;
pub mod fts_governor;
pub mod loops;
pub mod observer;
pub mod prediction;
pub mod profile;
