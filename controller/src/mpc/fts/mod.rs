//! Chapter 3: feedforward MPC with realistic constraints for the dual-stage
//! fast tool servo.
//!
//! * [`settings`]: `[governor.fts]` (cascade, limits, profile, FF-MPC and
//!   its solver) and the checks that need no plant;
//! * [`system`]: those settings against the plant ([`FtsConfig`]), the
//!   limits of eq. 3.4 and the closed-loop whole system of eq. 3.2;
//! * [`loops`]: the master-slave loops of figure 3.1 (the PID laws as
//!   state space, the repetitive compensator);
//! * [`ffmpc`]: the FF-MPC's QP (eqs. 3.1-3.7) and its nominal model;
//!   [`unconstrained`]: its closed-form optimum (eq. 3.6) for section 3.2's
//!   convergence study;
//! * [`governor`]: both as the daemon's reference governor (kinds
//!   `fts-feedback` and `ffmpc`);
//! * [`profile`]: the piston profile of figure 3.4, or one from a file.

pub mod ffmpc;
pub mod governor;
pub mod loops;
pub mod profile;
pub mod settings;
pub mod system;
pub mod unconstrained;

pub use ffmpc::{FfMpc, QpData};
pub use governor::FtsGovernor;
pub use settings::{FfMpcConfig, FtsSettings, ProfileSource, RepetitiveConfig, StageConfig};
pub use system::{FtsConfig, Limit, LoopStage, Quantity, WholeSystem, siso_zeros};
pub use unconstrained::UnconstrainedBackend;
