//! What a chapter 2 run is built from: the identified model the estimators
//! and the PID use, the stage the sim-plant emulates (section 2.6's PILM
//! as built), and the controller configuration whose `[feedback]` is the
//! table 2.2 PID and whose `[estimator.subcount]` every model-based
//! estimator shares.

use std::path::{Path, PathBuf};

use controller::config::ControllerConfig;
use controller::estimator::{EstimatorConfig, EstimatorKind};
use controller::factory::{BuildContext, build_feedback};
use controller::feedback::{Decoupling, Pid};
use shared_msgs::plant::PlantDescription;

use super::{SubcountArgs, SubcountError, TICK_NS};
use crate::experiment::common::preset_path;

/// Everything a run needs besides its estimators: the model the estimators
/// and the controller use, the stage the sim-plant emulates, and the
/// controller configuration (its PID and estimator settings).
#[derive(Clone, Debug)]
pub struct Setup {
    /// The identified model (estimators, PID checks).
    pub model: PlantDescription,
    /// The emulated stage.
    pub stage: PlantDescription,
    /// The controller configuration.
    pub controller: ControllerConfig,
    /// Where it came from, for errors.
    pub controller_path: String,
}

impl Setup {
    /// The table 2.2 PID exactly as the daemon builds it from `[feedback]`.
    pub fn pid(&self) -> Result<Pid, SubcountError> {
        let ctx = BuildContext {
            config: &self.controller,
            plant: &self.model,
            period_s: TICK_NS as f64 * 1e-9,
            lockstep: true,
        };
        build_feedback(&ctx).map_err(|source| SubcountError::Controller {
            path: self.controller_path.clone(),
            source,
        })
    }

    /// The estimator config of `kind` with the controller's
    /// `[estimator.subcount]` settings (all but `order` and `triggers`,
    /// which define the kinds), so every model-based estimator shares the
    /// same noise model and Taylor order.
    pub fn estimator(&self, kind: EstimatorKind) -> EstimatorConfig {
        EstimatorConfig {
            kind,
            order: None,
            triggers: None,
            ..self.controller.estimator.subcount.clone()
        }
    }

    /// The translational element of a two-motor, two-encoder plant
    /// (section 2.7's "simplified SISO simulation by using the translational
    /// element of the MIMO plant"): both motors driven alike, `B_T = B 1`,
    /// and the mean of the encoders measured, `C_T = (C_1 + C_2)/2`, for
    /// model and stage, closed by the translational PID (control axis 0).
    /// The yaw states stay in the model (the asymmetry couples them). A
    /// one-axis plant is its own translational element; other shapes have
    /// none.
    pub fn translational_element(&self) -> Option<Self> {
        let (_, m, p) = self.model.dims();
        if m == 1 && p == 1 {
            return Some(self.clone());
        }
        if m != 2
            || p != 2
            || self.controller.feedback.decoupling != Decoupling::TranslationRotation
        {
            return None;
        }
        let mut controller = self.controller.clone();
        controller.feedback.decoupling = Decoupling::None;
        controller.feedback.axis.truncate(1);
        Some(Self {
            model: translational(&self.model),
            stage: translational(&self.stage),
            controller,
            controller_path: format!("{} (axis 0)", self.controller_path),
        })
    }

    /// Both descriptions with every encoder at `resolution` m.
    pub fn with_resolution(&self, resolution: f64) -> Self {
        let mut s = self.clone();
        for d in [&mut s.model, &mut s.stage] {
            for o in &mut d.outputs {
                o.resolution = resolution;
            }
        }
        s
    }
}

/// `d` reduced to its translational element (see
/// [`Setup::translational_element`]); `d` has two inputs and two outputs.
fn translational(d: &PlantDescription) -> PlantDescription {
    let mut t = d.clone();
    let b = &d.model.b;
    let n = d.model.n();
    t.model.b = nalgebra::DMatrix::from_fn(n, 1, |i, _| b[(i, 0)] + b[(i, 1)]);
    t.model.c =
        nalgebra::DMatrix::from_fn(1, n, |_, j| 0.5 * (d.model.c[(0, j)] + d.model.c[(1, j)]));
    t.model.d = nalgebra::DMatrix::zeros(1, 1);
    t.inputs.truncate(1);
    t.inputs[0].name = "translation".into();
    t.inputs[0].limit = d.inputs[0].limit.min(d.inputs[1].limit);
    t.outputs.truncate(1);
    t.outputs[0].name = "mean encoder".into();
    t.name = format!("{} (translational element)", d.name);
    t
}

fn config_file(name: &str) -> PathBuf {
    preset_path(&Path::new("config").join(name))
}

/// The model, the stage and the controller configuration the arguments
/// select, checked against each other.
pub fn load_setup(args: &SubcountArgs) -> Result<Setup, SubcountError> {
    let model_path = args.inputs.plant_or("config/pilm-coarse.toml");
    let model = PlantDescription::from_file(&model_path)?;
    let mut stage = if args.ideal {
        model.clone()
    } else {
        match (&args.stage, &args.inputs.plant) {
            (Some(s), _) => PlantDescription::from_file(s)?,
            (None, None) => PlantDescription::from_file(&config_file("pilm-coarse-stage.toml"))?,
            (None, Some(_)) => model.clone(),
        }
    };
    if args.ideal {
        stage.sim.input_disturbance = 0.0;
    }
    if let Some(seed) = args.seed {
        stage.sim.seed = seed;
    }
    check_fit(&model, &stage)?;
    // A `--plant STAGE.toml` with `STAGE.controller.toml` beside it (what
    // `tools identify` writes) gets that one.
    let beside = match (&args.inputs.controller, &args.inputs.plant) {
        (None, Some(p)) => crate::launch::controller_beside(p),
        _ => None,
    };
    let controller_path = beside.unwrap_or_else(|| {
        args.inputs
            .controller_or("config/controller-pilm-subcount.toml")
    });
    let controller = ControllerConfig::from_file(&controller_path)?;
    let setup = Setup {
        model,
        stage,
        controller,
        controller_path: controller_path.display().to_string(),
    };
    // Fail here, not after the first sweep, if the PID does not fit.
    setup.pid()?;
    Ok(setup)
}

/// The PID needs one input per encoder, and the stage the model's shape
/// and encoders.
fn check_fit(model: &PlantDescription, stage: &PlantDescription) -> Result<(), SubcountError> {
    let (_, m, p) = model.dims();
    if m != p {
        return Err(SubcountError::Shape {
            name: model.name.clone(),
            what: format!("{m} inputs and {p} outputs; the PID needs one input per encoder"),
        });
    }
    let stage_err = |what: String| SubcountError::Stage {
        stage: stage.name.clone(),
        model: model.name.clone(),
        what,
    };
    if stage.dims() != model.dims() {
        return Err(stage_err(format!(
            "(states, inputs, outputs) = {:?}, the model has {:?}",
            stage.dims(),
            model.dims()
        )));
    }
    for (i, (a, b)) in stage.outputs.iter().zip(&model.outputs).enumerate() {
        if a.resolution != b.resolution {
            return Err(stage_err(format!(
                "output[{i}].resolution = {} m, the model's encoder has {} m",
                a.resolution, b.resolution
            )));
        }
    }
    Ok(())
}
