//! The `tools` library: everything the `tools` command runs, importable by
//! tests and benches. Each subcommand lives in its own module.
#![deny(missing_docs)]

/// A flag's value is out of its range: names the flag, the value and what
/// is allowed (the subcommands' own range checks, beyond clap's).
#[derive(Debug, thiserror::Error)]
#[error("--{flag} {value}: allowed: {allowed}")]
pub struct FlagError {
    /// The flag, without the dashes.
    pub flag: &'static str,
    /// The value given.
    pub value: String,
    /// What is allowed.
    pub allowed: &'static str,
}

pub mod arm;
pub mod bench_estimator;
pub mod bench_ipc;
pub mod check_bridge;
pub mod dump;
pub mod experiment;
pub mod figures;
pub mod identify;
pub mod jitter;
pub mod launch;
pub mod plot;
pub mod procs;
pub mod qp;
pub mod recording;
pub mod replay;
pub mod scope;
pub mod signals;
