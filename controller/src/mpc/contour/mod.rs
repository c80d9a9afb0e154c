//! Chapter 4: time-optimal contour tracking MPC.
//!
//! * [`qp`]: the contour-tracking QP of sections 4.3-4.6 (prediction under
//!   the loop's own feedback, contour-error band, feed, velocity and drive
//!   limits, inter-sample tightening of eqs. 4.12-4.14);
//! * [`downsample`]: the down-sampling operator `S_d` of section 4.6;
//!   [`tighten`]: the inter-sample tightening of eqs. 4.12-4.14;
//! * [`observer`]: the loop-state observer of eq. 4.5;
//! * [`plan`]: the tick-to-tick logic (nodal points of figure 4.3,
//!   `tau_max`, plan and fallback);
//! * [`settings`]: `[governor.contour-mpc]` and its checks;
//! * [`governor`]: the contour MPC as the daemon's reference governor.

pub mod downsample;
pub mod governor;
pub mod observer;
pub mod plan;
pub mod qp;
pub mod settings;
pub mod tighten;

pub use governor::{ContourMpc, build};
pub use plan::{ContourPlanner, ObserverNoise, PlanOutput};
pub use qp::{ContourLimits, ContourQp, ContourQpSpec, ContourWeights};
pub use settings::{ContourMpcConfig, ContourMpcError, ContourSolver};
pub use tighten::Tightening;
