//! Building an estimator by name for a plant description: the daemon's
//! feedback source is chosen here from its config.
//!
//! Every model-based estimator is fixed-size (`nalgebra` `SMatrix` with const
//! generics). The sizes are chosen at start-up from the plant's dimensions
//! among the instantiations listed in [`SUPPORTED`]; any other plant gets an
//! error naming its dimensions and the supported ones. Add a line to the
//! `dispatch!` list to support another size.

use serde::Deserialize;
use shared_msgs::plant::PlantDescription;

use super::continuity::{Continuity, ContinuitySettings, MAX_ORDER};
use super::curve_fit::CurveFit;
use super::kalman::{Kalman, KalmanSettings};
use super::{Estimator, EstimatorError, Quantized};

/// The estimators, by their stable names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// Count times resolution, backward-difference velocity.
    Quantized,
    /// Fixed-rate Kalman filter on the quantized measurement.
    Kalman,
    /// Line through the last two edges.
    CurveFitR1,
    /// Least-squares quadratic through the last four edges.
    CurveFitR3,
    /// Event-based correction (eq. 2.4) with the coarse observer.
    EventBased,
    /// Continuity of position (order 1).
    ContinuityPos,
    /// Continuity of position and velocity (order 2).
    ContinuityPosVel,
    /// Order 2 over three triggers with non-zero `R`.
    ContinuityPosVelR3,
    /// Order 3 (position, velocity, acceleration): table 2.3's divergent case.
    ContinuityPosVelAcc,
}

impl EstimatorKind {
    /// Every kind, in report order.
    pub const ALL: [Self; 9] = [
        Self::Quantized,
        Self::Kalman,
        Self::CurveFitR1,
        Self::CurveFitR3,
        Self::EventBased,
        Self::ContinuityPos,
        Self::ContinuityPosVel,
        Self::ContinuityPosVelR3,
        Self::ContinuityPosVelAcc,
    ];

    /// The stable name used in configs and reports.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Quantized => "quantized",
            Self::Kalman => "kalman",
            Self::CurveFitR1 => "curve_fit_r1",
            Self::CurveFitR3 => "curve_fit_r3",
            Self::EventBased => "event_based",
            Self::ContinuityPos => "continuity_pos",
            Self::ContinuityPosVel => "continuity_pos_vel",
            Self::ContinuityPosVelR3 => "continuity_pos_vel_r3",
            Self::ContinuityPosVelAcc => "continuity_pos_vel_acc",
        }
    }

    /// The kind of a name.
    pub fn from_name(name: &str) -> Result<Self, EstimatorError> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| EstimatorError::UnknownKind(name.to_string()))
    }

    /// The continuity settings of a continuity-family kind.
    pub const fn continuity_settings(self) -> Option<ContinuitySettings> {
        match self {
            Self::EventBased => Some(ContinuitySettings::event_based()),
            Self::ContinuityPos => Some(ContinuitySettings::pos()),
            Self::ContinuityPosVel => Some(ContinuitySettings::pos_vel()),
            Self::ContinuityPosVelR3 => Some(ContinuitySettings::pos_vel_r3()),
            Self::ContinuityPosVelAcc => Some(ContinuitySettings::with_order(3)),
            _ => None,
        }
    }
}

/// The `[estimator]` section of the controller config. Every field but
/// `kind` is optional; absent fields keep the kind's preset.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct EstimatorConfig {
    /// Which estimator is the feedback source.
    pub kind: EstimatorKind,
    /// Augment the model with input-disturbance states.
    pub disturbance: bool,
    /// Disturbance states per input with `disturbance`: 1 (an integrating
    /// disturbance, the default) or 2 (its rate too).
    pub disturbance_order: Option<usize>,
    /// Continuity order (0 to 3).
    pub order: Option<usize>,
    /// Triggers `r` of eq. 2.6 (1 to 4).
    pub triggers: Option<usize>,
    /// Taylor order `l` of eq. 2.5.
    pub taylor_order: Option<usize>,
    /// sqrt R of the edge rows, counts.
    pub edge_sigma: Option<f64>,
    /// Edge position noise, length unit.
    pub edge_noise: Option<f64>,
    /// sqrt R of the continuity rows: counts, counts/s, counts/s^2.
    pub continuity_sigma: Option<[f64; MAX_ORDER]>,
    /// What R of the continuity rows is.
    pub continuity_r: Option<super::continuity::ContinuityR>,
    /// Coarse observer of section 2.3 on or off.
    pub coarse_observer: Option<bool>,
    /// Its gain: `"position"` or `"covariance"`.
    pub coarse_gain: Option<super::coarse::CoarseGain>,
    /// Random-walk intensity of the disturbance states.
    pub disturbance_sigma: Option<f64>,
    /// White input noise intensity.
    pub input_noise_sigma: Option<f64>,
    /// Relative uncertainty of the model's input gain.
    pub gain_uncertainty: Option<f64>,

    /// Divergence threshold, counts outside the measured band.
    pub divergence_counts: Option<f64>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::ContinuityPosVel,
            disturbance: true,
            disturbance_order: None,
            order: None,
            triggers: None,
            taylor_order: None,
            edge_sigma: None,
            edge_noise: None,
            continuity_sigma: None,
            continuity_r: None,
            coarse_observer: None,
            coarse_gain: None,
            disturbance_sigma: None,
            input_noise_sigma: None,
            gain_uncertainty: None,
            divergence_counts: None,
        }
    }
}

impl EstimatorConfig {
    /// The default config of one kind.
    pub fn of(kind: EstimatorKind) -> Self {
        Self {
            kind,
            ..Self::default()
        }
    }

    /// The continuity settings this config selects (preset plus overrides),
    /// validated; `None` for the other kinds.
    pub fn continuity_settings(&self) -> Result<Option<ContinuitySettings>, EstimatorError> {
        let Some(mut s) = self.kind.continuity_settings() else {
            return Ok(None);
        };
        s.order = self.order.unwrap_or(s.order);
        s.triggers = self.triggers.unwrap_or(s.triggers);
        s.taylor_order = self.taylor_order.unwrap_or(s.taylor_order);
        s.edge_sigma = self.edge_sigma.unwrap_or(s.edge_sigma);
        s.edge_noise = self.edge_noise.unwrap_or(s.edge_noise);
        s.continuity_sigma = self.continuity_sigma.unwrap_or(s.continuity_sigma);
        s.coarse_observer = self.coarse_observer.unwrap_or(s.coarse_observer);
        s.continuity_r = self.continuity_r.unwrap_or(s.continuity_r);
        s.coarse_gain = self.coarse_gain.unwrap_or(s.coarse_gain);
        s.disturbance_sigma = self.disturbance_sigma.unwrap_or(s.disturbance_sigma);
        s.input_noise_sigma = self.input_noise_sigma.unwrap_or(s.input_noise_sigma);
        s.gain_uncertainty = self.gain_uncertainty.unwrap_or(s.gain_uncertainty);
        s.divergence_counts = self.divergence_counts.unwrap_or(s.divergence_counts);
        s.disturbance_order = self.disturbance_order.unwrap_or(s.disturbance_order);

        s.validate()?;
        Ok(Some(s))
    }

    /// The Kalman settings this config selects.
    pub fn kalman_settings(&self) -> Result<KalmanSettings, EstimatorError> {
        let mut k = KalmanSettings::default();
        k.disturbance_sigma = self.disturbance_sigma.unwrap_or(k.disturbance_sigma);
        k.input_noise_sigma = self.input_noise_sigma.unwrap_or(k.input_noise_sigma);
        k.gain_uncertainty = self.gain_uncertainty.unwrap_or(k.gain_uncertainty);
        k.disturbance_order = self.disturbance_order.unwrap_or(k.disturbance_order);

        k.validate()?;
        Ok(k)
    }

    /// Check the whole section without a plant. The continuity keys are
    /// checked whichever kind is selected: a bad value is refused when the
    /// file is read, not later when someone switches the kind.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        if self.kind.continuity_settings().is_some() {
            self.continuity_settings()?;
        } else {
            let as_continuity = Self {
                kind: EstimatorKind::ContinuityPosVel,
                ..self.clone()
            };
            as_continuity.continuity_settings()?;
        }
        self.kalman_settings()?;
        Ok(())
    }
}

/// Sizes (estimator states = plant states + disturbance states, inputs,
/// outputs) that have an instantiation.
pub const SUPPORTED: &str = "(estimator states, inputs, outputs) = (1..=6, 1, 1), (2, 4, 6, 8, 10 or 12, 2, 2), (3, 6 or 9, 3, 3)";

/// Build the estimator `config` selects for `desc`, sized for its dimensions.
pub fn build(
    config: &EstimatorConfig,
    desc: &PlantDescription,
) -> Result<Box<dyn Estimator>, EstimatorError> {
    let resolution: Vec<f64> = desc.outputs.iter().map(|o| o.resolution).collect();
    match config.kind {
        EstimatorKind::Quantized => return Ok(Box::new(Quantized::new(&resolution))),
        EstimatorKind::CurveFitR1 => return Ok(Box::new(CurveFit::r1(&resolution)?)),
        EstimatorKind::CurveFitR3 => return Ok(Box::new(CurveFit::r3(&resolution)?)),
        _ => {}
    }
    let (n, m, p) = desc.dims();
    let order = if config.disturbance {
        config.disturbance_order.unwrap_or(1)
    } else {
        0
    };
    let ne = n + order * m;
    let cont = config.continuity_settings()?;
    let kal = config.kalman_settings()?;
    let name = config.kind.name();
    let dist = config.disturbance;
    macro_rules! dispatch {
        ($(($N:literal, $M:literal, $P:literal)),* $(,)?) => {
            match (ne, m, p) {
                $(($N, $M, $P) => Ok(match cont {
                    Some(s) => Box::new(Continuity::<$N, $M, $P>::new(name, desc, dist, s)?),
                    None => Box::new(Kalman::<$N, $M, $P>::new(desc, dist, kal)?),
                }),)*
                _ => Err(EstimatorError::Unsupported {
                    states: ne,
                    inputs: m,
                    outputs: p,
                    supported: SUPPORTED,
                }),
            }
        };
    }
    // Estimator states N = plant states + disturbance order x inputs.
    dispatch!(
        (1, 1, 1),
        (2, 1, 1),
        (3, 1, 1),
        (4, 1, 1),
        (5, 1, 1),
        (6, 1, 1),
        (2, 2, 2),
        (4, 2, 2),
        (6, 2, 2),
        (8, 2, 2),
        (10, 2, 2),
        (12, 2, 2),
        (3, 3, 3),
        (6, 3, 3),
        (9, 3, 3),
    )
}
