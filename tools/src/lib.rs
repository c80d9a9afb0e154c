//! The `tools` library: everything the `tools` command runs, importable by
//! tests and benches. Each subcommand lives in its own module.
#![deny(missing_docs)]

pub mod experiment;
pub mod plot;
