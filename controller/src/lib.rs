//! The motion controller: its real-time loop and the algorithms it runs.
//!
//! Layers, each using only the ones above it (checked by
//! `cargo test -p controller --test layers`):
//!
//! | layer | modules | what |
//! |---|---|---|
//! | leaves | [`validate`], [`rt`], [`alloc_count`] | setting checks, loop runtime, allocation counting |
//! | solver, signals | [`qp`], [`path`], [`feedback`] | QP solvers (section 4.7), spline contours (eq. 4.8), PID |
//! | estimation | [`estimator`] | sub-count estimators (chapter 2) |
//! | governors | [`governor`], [`mpc`], [`demo_path`] | what the loop does next: FF-MPC (chapter 3, [`mpc::fts`]), contour MPC (chapter 4, [`mpc::contour`]) |
//! | reference | `reference` (feature `reference`) | Clarabel as an independent, offline QP solver |
//! | configuration | [`config`], [`factory`] | the TOML file, and turning it into parts |
//! | daemon | [`daemon`] | start, tick, stop; telemetry; the report |
//!
//! Algorithms take their own settings structs and the plant description,
//! never the configuration or the factory. Everything allocates in `new()`
//! and never in `step()`; the loop modules prove it with a counting
//! allocator.
#![deny(missing_docs)]

pub mod alloc_count;
pub mod config;
pub mod daemon;
pub mod demo_path;
pub mod estimator;
pub mod factory;
pub mod feedback;
pub mod governor;
pub mod identify;
pub mod mpc;
pub mod path;
pub mod qp;
#[cfg(any(test, feature = "reference"))]
pub mod reference;
pub mod rt;
pub mod validate;
