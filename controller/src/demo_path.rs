//! The demo reference governors: a smooth closed path through the start
//! position, and holding the start position.
//!
//! The path's phase `theta` starts at rest: its speed ramps from 0 to
//! `omega = 2 pi / period` with the quintic smoothstep
//! `h(s) = 10 s^3 - 15 s^4 + 6 s^5` over `ramp-s`, so the reference starts
//! with zero velocity and zero acceleration (finite jerk). Shapes, relative
//! to the start position `p0`:
//!
//! * circle: `p0 + (A0 sin theta, A1 (1 - cos theta))` (further axes hold);
//! * Lissajous: `p0_i + A_i sin(n_i theta)`.
//!
//! The amplitude is checked against the plant's input limits with the
//! model's frequency response: the steady-state input the path needs,
//! `|G(j w)^-1 Y|` summed over the path's harmonics, must stay below
//! `max-input-fraction` of every limit (an empty amplitude list picks the
//! largest amplitude that does). The feedback law then has the rest of each
//! limit for errors and disturbances.

use nalgebra::{Complex, DMatrix, DVector};
use serde::Deserialize;
use shared_msgs::MAX_AXES;
use shared_msgs::plant::PlantDescription;

use crate::estimator::Estimate;
use crate::governor::{Governor, Setpoint};
use crate::validate::{Checked, Invalid, check, in_range, non_negative};

/// Shape of the demo path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathShape {
    /// Axis 0 `sin`, axis 1 `1 - cos`: a circle through the start point.
    Circle,
    /// Axis `i` `sin(n_i theta)` with the ratios of `lissajous`.
    Lissajous,
}

/// `[governor.demo-path]`: a smooth closed path through the start position.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct DemoPathConfig {
    /// Shape.
    pub shape: PathShape,
    /// Amplitude per output, length unit; empty: the largest within
    /// `max-input-fraction` of the input limits.
    pub amplitude: Vec<f64>,
    /// Period of the base frequency, s.
    pub period_s: f64,
    /// Smooth start: the phase speed ramps from 0 with a quintic over this
    /// time, s.
    pub ramp_s: f64,
    /// Frequency ratio per axis for [`PathShape::Lissajous`].
    pub lissajous: Vec<u32>,
    /// Share of each input limit the path's steady-state input may use.
    pub max_input_fraction: f64,
}

impl Default for DemoPathConfig {
    fn default() -> Self {
        Self {
            shape: PathShape::Circle,
            amplitude: Vec::new(),
            period_s: 2.0,
            ramp_s: 0.5,
            lissajous: vec![1, 2, 3, 4],
            max_input_fraction: 0.5,
        }
    }
}

impl DemoPathConfig {
    /// Every check that needs no plant (keys relative to
    /// `[governor.demo-path]`).
    pub fn validate(&self) -> Checked {
        for (i, a) in self.amplitude.iter().enumerate() {
            non_negative(&format!("amplitude[{i}]"), *a)?;
        }
        check(
            self.period_s.is_finite() && self.period_s >= 0.01,
            "period-s",
            self.period_s,
            "a finite number >= 0.01",
        )?;
        non_negative("ramp-s", self.ramp_s)?;
        for (i, n) in self.lissajous.iter().enumerate() {
            in_range(&format!("lissajous[{i}]"), *n, 1..=20)?;
        }
        check(
            self.max_input_fraction.is_finite()
                && self.max_input_fraction > 0.0
                && self.max_input_fraction <= 1.0,
            "max-input-fraction",
            self.max_input_fraction,
            "greater than 0 and at most 1",
        )
    }
}

type C64 = Complex<f64>;

/// Phase of the smoothly started path at `t` seconds: speed `omega` after
/// the ramp, zero speed and acceleration at `t = 0`.
pub fn smooth_phase(t: f64, omega: f64, ramp_s: f64) -> f64 {
    if t <= 0.0 {
        return 0.0;
    }
    if ramp_s <= 0.0 {
        return omega * t;
    }
    if t >= ramp_s {
        // The integral of h over [0, 1] is 1/2.
        return omega * (t - 0.5 * ramp_s);
    }
    let s = t / ramp_s;
    // Integral of h: H(s) = 5/2 s^4 - 3 s^5 + s^6.
    omega * ramp_s * s.powi(4) * (2.5 - 3.0 * s + s * s)
}

/// One harmonic of the path: frequency multiple and the per-axis phasor of
/// `y(t) = Re(Y e^{j n omega t})` for unit amplitudes.
struct Harmonic {
    multiple: f64,
    phasor: [C64; MAX_AXES],
}

fn harmonics(shape: PathShape, ratios: &[f64; MAX_AXES], n: usize) -> Vec<Harmonic> {
    let zero = [C64::new(0.0, 0.0); MAX_AXES];
    match shape {
        PathShape::Circle => {
            // sin -> -j, -cos -> -1 at omega; +1 at DC on axis 1.
            let mut at_w = zero;
            at_w[0] = C64::new(0.0, -1.0);
            let mut dc = zero;
            if n > 1 {
                at_w[1] = C64::new(-1.0, 0.0);
                dc[1] = C64::new(1.0, 0.0);
            }
            vec![
                Harmonic {
                    multiple: 1.0,
                    phasor: at_w,
                },
                Harmonic {
                    multiple: 0.0,
                    phasor: dc,
                },
            ]
        }
        PathShape::Lissajous => {
            let mut out: Vec<Harmonic> = Vec::new();
            for i in 0..n {
                let m = ratios[i];
                match out.iter_mut().find(|h| h.multiple == m) {
                    Some(h) => h.phasor[i] = C64::new(0.0, -1.0),
                    None => {
                        let mut p = zero;
                        p[i] = C64::new(0.0, -1.0);
                        out.push(Harmonic {
                            multiple: m,
                            phasor: p,
                        });
                    }
                }
            }
            out
        }
    }
}

/// `G(j w) = C (j w I - A)^-1 B + D`; at `w = 0` a tiny frequency stands in
/// for DC so free masses (singular `A`, infinite DC gain) need no DC input.
fn frequency_response(plant: &PlantDescription, w: f64) -> Option<DMatrix<C64>> {
    let m = &plant.model;
    let w = w.max(1e-6);
    let n = m.n();
    let mut s_minus_a = DMatrix::<C64>::from_fn(n, n, |i, j| C64::new(-m.a[(i, j)], 0.0));
    for i in 0..n {
        s_minus_a[(i, i)] += C64::new(0.0, w);
    }
    let b = m.b.map(|v| C64::new(v, 0.0));
    let x = s_minus_a.lu().solve(&b)?;
    Some(m.c.map(|v| C64::new(v, 0.0)) * x + m.d.map(|v| C64::new(v, 0.0)))
}

/// Steady-state input amplitude per plant input that the path with the
/// given per-axis amplitudes needs (a bound: harmonics add in magnitude).
fn required_input(
    plant: &PlantDescription,
    shape: PathShape,
    ratios: &[f64; MAX_AXES],
    amplitude: &[f64; MAX_AXES],
    omega: f64,
) -> Option<[f64; MAX_AXES]> {
    let (_, m, p) = plant.dims();
    let mut u = [0.0; MAX_AXES];
    for h in harmonics(shape, ratios, p) {
        let y = DVector::<C64>::from_fn(p, |i, _| h.phasor[i] * amplitude[i]);
        if y.iter().all(|v| v.norm() == 0.0) {
            continue;
        }
        let g = frequency_response(plant, h.multiple * omega)?;
        let uk = g.lu().solve(&y)?;
        for j in 0..m {
            u[j] += uk[j].norm();
        }
    }
    Some(u)
}

/// The demo path governor (`kind = "demo-path"`).
#[derive(Clone, Debug)]
pub struct DemoPath {
    shape: PathShape,
    amplitude: [f64; MAX_AXES],
    ratios: [f64; MAX_AXES],
    n: usize,
    omega: f64,
    ramp_s: f64,
    origin: [f64; MAX_AXES],
    t0_ns: u64,
}

impl DemoPath {
    /// Build from the config, checking (or choosing) the amplitude against
    /// the plant's input limits. The PID maps output `i` to input `i`, so
    /// the plant must have as many inputs as outputs.
    pub fn new(cfg: &DemoPathConfig, plant: &PlantDescription) -> Result<Self, Invalid> {
        cfg.validate()?;
        let (_, m, p) = plant.dims();
        if m != p {
            return Err(Invalid::new(
                "",
                "\"demo-path\"",
                format!("a plant with as many inputs as outputs (this one has {m} and {p})"),
            ));
        }
        let mut ratios = [1.0; MAX_AXES];
        for i in 0..p {
            ratios[i] = *cfg.lissajous.get(i).unwrap_or(&(i as u32 + 1)) as f64;
        }
        let omega = 2.0 * core::f64::consts::PI / cfg.period_s;
        let fraction = cfg.max_input_fraction;
        let unit = {
            let mut a = [0.0; MAX_AXES];
            a[..p].fill(1.0);
            a
        };
        let per_unit =
            required_input(plant, cfg.shape, &ratios, &unit, omega).ok_or_else(|| {
                Invalid::new(
                    "period-s",
                    cfg.period_s,
                    "a period at which the plant model is invertible (G(jw) is singular here)",
                )
            })?;
        let amplitude = if cfg.amplitude.is_empty() {
            // Largest common amplitude within the limits.
            let mut a = f64::INFINITY;
            for j in 0..m {
                if per_unit[j] > 0.0 {
                    a = a.min(fraction * plant.inputs[j].limit / per_unit[j]);
                }
            }
            if !a.is_finite() {
                return Err(Invalid::new(
                    "amplitude",
                    "[]",
                    "explicit amplitudes (the model needs no input to move: cannot size the path)",
                ));
            }
            let mut out = [0.0; MAX_AXES];
            out[..p].fill(a);
            out
        } else {
            if cfg.amplitude.len() != p {
                return Err(Invalid::new(
                    "amplitude",
                    format!("{} entries", cfg.amplitude.len()),
                    format!("one per plant output ({p}) or [] for automatic"),
                ));
            }
            let mut a = [0.0; MAX_AXES];
            a[..p].copy_from_slice(&cfg.amplitude);
            let need = required_input(plant, cfg.shape, &ratios, &a, omega).ok_or_else(|| {
                Invalid::new(
                    "period-s",
                    cfg.period_s,
                    "a period at which the plant model is invertible",
                )
            })?;
            for j in 0..m {
                let limit = fraction * plant.inputs[j].limit;
                if need[j] > limit {
                    return Err(Invalid::new(
                        "amplitude",
                        format!("{:?}", cfg.amplitude),
                        format!(
                            "a path whose steady-state input stays within {fraction} x the limit \
                             of input {:?} ({limit:.4} {}); it needs {:.4}: scale the amplitude \
                             by at most {:.3} or lengthen period-s",
                            plant.inputs[j].name,
                            plant.input_unit,
                            need[j],
                            limit / need[j]
                        ),
                    ));
                }
            }
            a
        };
        Ok(Self {
            shape: cfg.shape,
            amplitude,
            ratios,
            n: p,
            omega,
            ramp_s: cfg.ramp_s,
            origin: [0.0; MAX_AXES],
            t0_ns: 0,
        })
    }

    /// Amplitude per axis actually used.
    pub fn amplitude(&self) -> &[f64] {
        &self.amplitude[..self.n]
    }

    /// Reference at `t` seconds after the start, relative to the start.
    pub fn offset_at(&self, t: f64, out: &mut [f64]) {
        let theta = smooth_phase(t, self.omega, self.ramp_s);
        for i in 0..self.n {
            out[i] = match self.shape {
                PathShape::Circle => match i {
                    0 => self.amplitude[0] * theta.sin(),
                    1 => self.amplitude[1] * (1.0 - theta.cos()),
                    _ => 0.0,
                },
                PathShape::Lissajous => self.amplitude[i] * (self.ratios[i] * theta).sin(),
            };
        }
    }
}

impl Governor for DemoPath {
    fn name(&self) -> &'static str {
        "demo-path"
    }

    fn reset(&mut self, t_ns: u64, estimate: &Estimate) {
        self.origin = estimate.position;
        self.t0_ns = t_ns;
    }

    fn step(&mut self, _tick: u64, t_ns: u64, _estimate: &Estimate, out: &mut Setpoint) {
        let t = t_ns.saturating_sub(self.t0_ns) as f64 * 1e-9;
        let mut offset = [0.0; MAX_AXES];
        self.offset_at(t, &mut offset);
        for i in 0..self.n {
            out.position[i] = self.origin[i] + offset[i];
            out.feedforward[i] = 0.0;
        }
        out.path_param = smooth_phase(t, self.omega, self.ramp_s) / (2.0 * core::f64::consts::PI);
        out.contour_error = 0.0;
        out.qp = Default::default();
        out.fallback = false;
        out.done = false;
    }
}

/// Holds the start position (`kind = "hold"`): for bring-up and bridges.
#[derive(Clone, Debug, Default)]
pub struct Hold {
    origin: [f64; MAX_AXES],
}

impl Governor for Hold {
    fn name(&self) -> &'static str {
        "hold"
    }

    fn reset(&mut self, _t_ns: u64, estimate: &Estimate) {
        self.origin = estimate.position;
    }

    fn step(&mut self, _tick: u64, _t_ns: u64, _estimate: &Estimate, out: &mut Setpoint) {
        *out = Setpoint {
            position: self.origin,
            done: true,
            ..Setpoint::default()
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two damped masses, 1 m/s^2 per V... with a little coupling.
    fn plant() -> PlantDescription {
        PlantDescription::from_toml_str(
            r#"
            name = "two-mass"
            [model]
            a = [[0, 1, 0, 0], [0, -20, 0, 0], [0, 0, 0, 1], [0, 0, 0, -20]]
            b = [[0, 0], [0.5, 0.05], [0, 0], [0.05, 0.5]]
            c = [[1, 0, 0, 0], [0, 0, 1, 0]]
            [[input]]
            name = "x"
            limit = 0.2
            [[input]]
            name = "y"
            limit = 0.2
            [[output]]
            name = "x"
            resolution = 1e-9
            [[output]]
            name = "y"
            resolution = 1e-9
            "#,
        )
        .unwrap()
    }

    #[test]
    fn phase_starts_at_rest_and_reaches_full_speed_continuously() {
        let (w, r) = (3.0, 0.5);
        let d = |t: f64| (smooth_phase(t + 1e-6, w, r) - smooth_phase(t - 1e-6, w, r)) / 2e-6;
        assert_eq!(smooth_phase(0.0, w, r), 0.0);
        assert!(d(1e-5).abs() < 1e-6);
        assert!((d(r) - w).abs() < 1e-5);
        assert!((d(2.0) - w).abs() < 1e-9);
        // Continuous at the end of the ramp.
        assert!((smooth_phase(r - 1e-9, w, r) - smooth_phase(r + 1e-9, w, r)).abs() < 1e-8);
    }

    #[test]
    fn automatic_amplitude_uses_the_allowed_share_of_the_limit() {
        let p = plant();
        let cfg = DemoPathConfig::default();
        let g = DemoPath::new(&cfg, &p).unwrap();
        let a = g.amplitude()[0];
        assert!(a > 0.0);
        // Exactly at the limit share: 10 % more is refused, 10 % less accepted.
        let mut over = cfg.clone();
        over.amplitude = vec![1.1 * a, 1.1 * a];
        let e = DemoPath::new(&over, &p).unwrap_err();
        assert_eq!(e.key, "amplitude", "{e}");
        let mut under = cfg.clone();
        under.amplitude = vec![0.9 * a, 0.9 * a];
        assert!(DemoPath::new(&under, &p).is_ok());
    }

    #[test]
    fn circle_passes_through_the_start_and_closes() {
        let p = plant();
        let cfg = DemoPathConfig {
            amplitude: vec![1e-6, 1e-6],
            ..Default::default()
        };
        let mut g = DemoPath::new(&cfg, &p).unwrap();
        let start = Estimate {
            position: [0.1, -0.2, 0.0, 0.0],
            ..Default::default()
        };
        g.reset(1_000, &start);
        let mut sp = Setpoint::default();
        g.step(0, 1_000, &start, &mut sp);
        assert_eq!(&sp.position[..2], &[0.1, -0.2]);
        // Every point is on the circle of radius 1 um around (0.1, -0.2 + 1 um).
        for k in 1..3000 {
            g.step(k, 1_000 + k * 1_000_000, &start, &mut sp);
            let dx = sp.position[0] - 0.1;
            let dy = sp.position[1] - (-0.2 + 1e-6);
            assert!(((dx * dx + dy * dy).sqrt() - 1e-6).abs() < 1e-15);
        }
    }
}
