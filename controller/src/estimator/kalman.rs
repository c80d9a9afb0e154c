//! Discrete-time Kalman filter on the quantized measurement (section 2.3,
//! eq. 2.3): the fixed-rate baseline.
//!
//! At every tick the model (with the applied input) predicts, then the
//! quantized position, the centre of the measured count's band, corrects it
//! with the measurement treated as white noise of variance `q^2 / 12`
//! (uniform quantization error). Edge timestamps are not used: that is the
//! point of the comparison. The prediction uses eq. 2.5 at a high order,
//! which over one tick is the exact zero-order-hold discretisation.

use nalgebra::{SMatrix, SVector};
use shared_msgs::plant::PlantDescription;

use super::model::{FilterState, Model, band_centre};
use super::{EdgeBatch, Estimate, Estimator, EstimatorError, status};
use crate::validate::Invalid;

/// Settings of the fixed-rate Kalman filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanSettings {
    /// Random-walk intensity of the disturbance states (input unit per
    /// sqrt(s)).
    pub disturbance_sigma: f64,
    /// White input noise intensity (input unit times sqrt(s)).
    pub input_noise_sigma: f64,
    /// Relative uncertainty of the model's input gain.
    pub gain_uncertainty: f64,
    /// Disturbance states per input when the model has them (1 or 2).
    pub disturbance_order: usize,

    /// Measurement standard deviation in counts; `sqrt(1/12)` is pure
    /// quantization.
    pub measurement_sigma: f64,
}

impl Default for KalmanSettings {
    fn default() -> Self {
        Self {
            // As the continuity estimators' (pilm, volts; see
            // `ContinuitySettings`).
            disturbance_sigma: 0.05,
            input_noise_sigma: 1e-4,
            gain_uncertainty: 0.05,
            disturbance_order: 1,
            measurement_sigma: (1.0f64 / 12.0).sqrt(),
        }
    }
}

impl KalmanSettings {
    /// Check every field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        for (key, v) in [
            ("disturbance-sigma", self.disturbance_sigma),
            ("input-noise-sigma", self.input_noise_sigma),
            ("gain-uncertainty", self.gain_uncertainty),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EstimatorError::Setting(Invalid::new(
                    key,
                    v.to_string(),
                    "a finite number >= 0",
                )));
            }
        }
        if !(self.measurement_sigma.is_finite() && self.measurement_sigma > 0.0) {
            return Err(EstimatorError::Setting(Invalid::new(
                "measurement-sigma",
                self.measurement_sigma.to_string(),
                "a finite number > 0 (counts)",
            )));
        }
        Ok(())
    }
}

/// Order of the series that stands in for the exact discretisation.
const EXACT_ORDER: usize = 10;

/// Fixed-rate Kalman filter; sizes as [`super::continuity::Continuity`].
#[derive(Clone, Debug)]
pub struct Kalman<const N: usize, const M: usize, const P: usize> {
    f: FilterState<N, M, P>,
    r: SVector<f64, P>,
    counts: [i64; P],
}

impl<const N: usize, const M: usize, const P: usize> Kalman<N, M, P> {
    /// Build for a plant description (see [`super::model`] for
    /// `disturbance`).
    pub fn new(
        desc: &PlantDescription,
        disturbance: bool,
        settings: KalmanSettings,
    ) -> Result<Self, EstimatorError> {
        settings.validate()?;
        if !(1..=2).contains(&settings.disturbance_order) {
            return Err(EstimatorError::Setting(Invalid::new(
                "disturbance-order",
                settings.disturbance_order.to_string(),
                "1 or 2 disturbance states per input",
            )));
        }
        let order = if disturbance {
            settings.disturbance_order
        } else {
            0
        };
        let model = Model::<N, M, P>::with_disturbance_order(desc, order)?;
        let r = model
            .resolution
            .map(|q| (settings.measurement_sigma * q).powi(2));
        let mut f = FilterState::new(
            model,
            settings.disturbance_sigma,
            settings.input_noise_sigma,
            EXACT_ORDER,
            1e-3,
        );
        f.set_gain_uncertainty(settings.gain_uncertainty);
        Ok(Self {
            f,
            r,
            counts: [0; P],
        })
    }
}

impl<const N: usize, const M: usize, const P: usize> Estimator for Kalman<N, M, P> {
    fn name(&self) -> &'static str {
        "kalman"
    }

    fn reset(&mut self, t_ns: u64, counts: &[i64]) {
        for i in 0..P {
            self.counts[i] = counts.get(i).copied().unwrap_or(0);
        }
        self.f.inputs.clear();
        self.f.restart(t_ns, &self.counts);
    }

    fn update(&mut self, t_ns: u64, batch: &EdgeBatch, out: &mut Estimate) {
        let mut st = 0;
        for i in 0..P {
            self.counts[i] = batch.counts[i];
        }
        if !self.f.advance(t_ns, |_, _, _, _| {}) {
            st |= status::GAP;
            self.f.restart(t_ns, &self.counts);
        }
        // Eq. 2.3, one encoder at a time (R is diagonal).
        for i in 0..P {
            let ci: SMatrix<f64, 1, N> = self.f.model.c.row(i).into_owned();
            let y = band_centre(self.counts[i], self.f.model.resolution[i]);
            let resid = SVector::<f64, 1>::new(y - (ci * self.f.x)[0]);
            if !self
                .f
                .correct(&ci, &resid, &SVector::<f64, 1>::new(self.r[i]))
            {
                st |= status::SINGULAR;
            }
        }
        if self.f.diverged(&self.counts, 1e6) {
            st |= status::DIVERGED;
            self.f.restart(t_ns, &self.counts);
        }
        self.f.write(out);
        out.status = st;
    }

    fn apply_input(&mut self, t_ns: u64, u: &[f64]) {
        self.f.push_input(t_ns, u);
    }
}
