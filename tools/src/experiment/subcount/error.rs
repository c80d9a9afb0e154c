//! Why the chapter 2 experiment (or the estimator bench) could not run.

use controller::config::{ConfigError, ConfigFileError};
use controller::estimator::EstimatorError;
use shared_msgs::plant::PlantFileError;
use sim_plant::PlantSimError;

use crate::experiment::common::WriteError;
use crate::plot::PlotError;

/// Why the experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum SubcountError {
    /// The plant file.
    #[error(transparent)]
    PlantFile(#[from] PlantFileError),
    /// The controller configuration file.
    #[error(transparent)]
    ControllerFile(#[from] ConfigFileError),
    /// The controller configuration does not fit the plant.
    #[error("controller config {path}: {source}")]
    Controller {
        /// The file.
        path: String,
        /// What is wrong.
        source: ConfigError,
    },
    /// The sim-plant refused the description.
    #[error("sim-plant: {0}")]
    Plant(#[from] PlantSimError),
    /// An estimator could not be built for this plant.
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorError),
    /// The stage does not match the model's dimensions or encoders.
    #[error("stage {stage} does not fit model {model}: {what}")]
    Stage {
        /// Stage name.
        stage: String,
        /// Model name.
        model: String,
        /// What differs.
        what: String,
    },
    /// The plant's shape does not suit the experiment.
    #[error("plant {name}: {what}")]
    Shape {
        /// Plant name.
        name: String,
        /// What is wrong.
        what: String,
    },
    /// The closed loop left the stroke: the feedback does not hold this
    /// plant at the experiment's speeds.
    #[error(
        "plant {name}: closed loop on `{feedback}` left the stroke (tracking error {error_m:.3e} m at {t_s:.3} s): the experiment tracks triangles of 0.5 to 64 um/ms (PILM's speeds) with the [feedback] of the controller configuration (--controller; default STAGE.controller.toml beside --plant STAGE.toml, else the table 2.2 PID of config/controller-pilm-subcount.toml), and this stage cannot follow them with it"
    )]
    Unstable {
        /// Plant name.
        name: String,
        /// The feedback source.
        feedback: String,
        /// Error when stopped, m.
        error_m: f64,
        /// Time, s.
        t_s: f64,
    },
    /// A generated stage of `--family` could not be built.
    #[error("--family: {0}")]
    Family(String),
    /// A plot could not be written.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The JSON could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
}
