//! Why the chapter 4 experiment could not run.

use std::path::Path;

use crate::experiment::common::WriteError;

/// An experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A file could not be read or parsed.
    #[error("{path}: {reason}")]
    Input {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The configuration is not usable.
    #[error(transparent)]
    Config(#[from] controller::mpc::contour::ContourMpcError),
    /// The controller configuration is not usable.
    #[error("{path}: {source}")]
    Controller {
        /// The file.
        path: String,
        /// What is wrong.
        source: controller::config::ConfigError,
    },
    /// The contour file is not usable.
    #[error(transparent)]
    Contour(#[from] controller::path::ContourError),
    /// A plot could not be written.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// The recording's figures could not be drawn.
    #[error(transparent)]
    Figures(#[from] crate::figures::FiguresError),
    /// The JSON could not be written.
    #[error(transparent)]
    Output(#[from] WriteError),
}

/// `path` could not be read or parsed, for `reason`.
pub fn input_err(path: &Path, reason: impl ToString) -> ExperimentError {
    ExperimentError::Input {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}
