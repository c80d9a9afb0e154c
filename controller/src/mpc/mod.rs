//! Model predictive control: lifted prediction matrices shared by the
//! chapter 3 feedforward MPC and the chapter 4 time-optimal contour MPC, and
//! the chapter 3 fast tool servo:
//!
//! * [`fts`]: its settings, limits and whole-system model (eq. 3.2);
//! * [`loops`]: the master-slave loops of figure 3.1 (PID laws, repetitive
//!   compensator);
//! * [`ffmpc`]: the FF-MPC's QP (eqs. 3.1-3.7); [`ffmpc_qp`]: its solvers
//!   (on line: [`crate::qp`]; offline reference: Clarabel);
//! * [`fts_governor`]: both as the daemon's reference governor;
//! * [`profile`]: the piston profile of figure 3.4.

pub mod ffmpc;
pub mod ffmpc_qp;
pub mod fts;
pub mod fts_governor;
pub mod loops;
pub mod prediction;
pub mod profile;
