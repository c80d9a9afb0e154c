//! Model predictive control: lifted prediction matrices shared by the
//! chapter 3 feedforward MPC and the chapter 4 time-optimal contour MPC, and
//! the chapter 3 fast tool servo (loops, FF-MPC, piston profile).

pub mod ffmpc;
pub mod fts;
pub mod fts_sim;
pub mod loops;
pub mod prediction;
pub mod profile;
