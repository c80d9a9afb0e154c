//! What a chapter 4 run is built from: the MAPS model (section 4.8), the
//! controller configuration with its contour MPC settings, the contour,
//! and the plants the runs use (nominal, and with model error and noise).

use std::path::PathBuf;

use controller::config::{ConfigError, ControllerConfig, GovernorKind};
use controller::factory::{self, BuildContext};
use controller::mpc::contour::{ContourMpcConfig, ContourPlanner, Tightening};
use controller::path::Spline;
use shared_msgs::plant::PlantDescription;

use super::error::{ExperimentError, input_err};
use super::sim::LoopParts;
use super::{Args, CONTROLLER, PLANT};

/// Everything a run is built from.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The controller's plant model (the preset).
    pub model: PlantDescription,
    /// The controller configuration (governor forced to `contour-mpc`).
    pub config: ControllerConfig,
    /// Where it came from (for errors).
    pub config_path: PathBuf,
    /// The contour.
    pub spline: Spline,
    /// Control period, ns.
    pub period_ns: u64,
}

impl Setup {
    /// Read the plant, the controller configuration and the contour.
    pub fn load(args: &Args) -> Result<Self, ExperimentError> {
        let plant = args.inputs.plant_or(PLANT);
        let model = PlantDescription::from_file(&plant).map_err(|e| input_err(&plant, e))?;
        let config_path = args.inputs.controller_or(CONTROLLER);
        let mut config =
            ControllerConfig::from_file(&config_path).map_err(|e| input_err(&config_path, e))?;
        config.governor.kind = GovernorKind::ContourMpc;
        if let Some(c) = &args.contour {
            config.governor.contour_mpc.contour_file = c.clone();
        }
        let spline = config.governor.contour_mpc.spline()?;
        Ok(Self {
            period_ns: config.loop_.period_ns(),
            model,
            config,
            config_path,
            spline,
        })
    }

    /// Control period, s.
    pub fn dt(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// The contour MPC settings.
    pub fn mpc(&self) -> &ContourMpcConfig {
        &self.config.governor.contour_mpc
    }

    /// The smallest drive limit of the model's inputs.
    pub fn drive_bound(&self) -> f64 {
        drive_bound(&self.model)
    }

    /// The controller configuration error of `source`, naming the file.
    pub fn controller_err(&self, source: ConfigError) -> ExperimentError {
        ExperimentError::Controller {
            path: self.config_path.display().to_string(),
            source,
        }
    }

    /// What the factory builds from `config` for this model and period.
    pub fn context<'a>(&'a self, config: &'a ControllerConfig) -> BuildContext<'a> {
        BuildContext {
            config,
            plant: &self.model,
            period_s: self.dt(),
            lockstep: true,
        }
    }

    /// Estimator, governor (built by `governor`) and PID of the daemon's
    /// factory for `config`.
    pub fn parts(
        &self,
        config: &ControllerConfig,
        governor: impl FnOnce(
            &BuildContext<'_>,
        )
            -> Result<Box<dyn controller::governor::Governor>, ExperimentError>,
    ) -> Result<LoopParts, ExperimentError> {
        let ctx = self.context(config);
        let err = |e| self.controller_err(e);
        Ok(LoopParts {
            estimator: factory::build_estimator(&ctx).map_err(err)?,
            governor: governor(&ctx)?,
            pid: factory::build_feedback(&ctx).map_err(err)?,
        })
    }

    /// The planner of `mpc` around the PID that `ctx` builds (the loop the
    /// MPC shapes the reference of, eqs. 4.4-4.6).
    pub fn planner(
        &self,
        ctx: &BuildContext<'_>,
        mpc: &ContourMpcConfig,
    ) -> Result<ContourPlanner, ExperimentError> {
        let (ac, bc, cc, dc) = factory::build_feedback(ctx)
            .map_err(|e| self.controller_err(e))?
            .state_space();
        Ok(mpc.planner(ctx.plant, (&ac, &bc, &cc, &dc), ctx.period_s)?)
    }

    /// The inter-sample tightening factors (eqs. 4.12-4.14) the planner of
    /// `mpc` uses on the controller's model.
    pub fn tightening(&self, mpc: &ContourMpcConfig) -> Result<Tightening, ExperimentError> {
        let planner = self.planner(&self.context(&self.config), mpc)?;
        Ok(planner.qp().tightening_factors())
    }
}

/// The smallest drive limit of `plant`'s inputs.
pub fn drive_bound(plant: &PlantDescription) -> f64 {
    plant
        .inputs
        .iter()
        .map(|i| i.limit)
        .fold(f64::INFINITY, f64::min)
}

/// The plant the controller does not know exactly: drive gain times
/// `gain`, every resonance (the stiffness block of a `[0 I; -K -C]` model)
/// at `freq` times its frequency, and `noise` of position noise.
///
/// # Panics
/// If the model is not of the second-order form.
pub fn mismatched(
    model: &PlantDescription,
    gain: f64,
    freq: f64,
    noise: f64,
    seed: u64,
) -> PlantDescription {
    let mut d = model.clone();
    let n = d.model.n();
    assert!(n.is_multiple_of(2), "mismatch needs a [0 I; -K -C] model");
    let h = n / 2;
    for i in 0..h {
        for j in 0..h {
            d.model.a[(h + i, j)] *= freq * freq;
        }
    }
    d.model.b *= gain;
    d.sim.position_noise = noise;
    d.sim.seed = seed;
    d
}

/// The nominal plant: the model itself, without noise or jitter.
pub fn nominal_plant(model: &PlantDescription, seed: u64) -> PlantDescription {
    let mut d = model.clone();
    d.sim.position_noise = 0.0;
    d.sim.timestamp_jitter_ns = 0.0;
    d.sim.seed = seed;
    d
}
