//! The `tools` library: everything the `tools` command runs, importable by
//! tests and benches. Each subcommand lives in its own module.
#![deny(missing_docs)]

pub mod arm;
pub mod bench_estimator;
pub mod bench_ipc;
pub mod check_bridge;
pub mod experiment;
pub mod figures;
pub mod jitter;
pub mod launch;
pub mod plot;
pub mod procs;
pub mod qp;
pub mod recording;
pub mod scope;
pub mod signals;
