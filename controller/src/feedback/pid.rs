//! Discrete PID per axis, and its exact state-space form.
//!
//! Per axis, with period `T`, error `e_k = r_k - y_k`:
//!
//! ```text
//! i_k = i_{k-1} + T e_k                              integral, backward Euler
//! d_k = a d_{k-1} + b (e_k - e_{k-1})                filtered derivative, backward Euler
//!       a = tf / (tf + T),  b = kd / (tf + T)        (tf = 0: plain backward difference)
//! u_k = kp e_k + ki i_k + d_k
//! ```
//!
//! The integral is clamped so that `|ki i_k| <= integrator-limit` (anti
//! windup). While the clamp is inactive the law is linear and
//! [`Pid::state_space`] returns matrices that reproduce it exactly, as the
//! chapter 4 MPC needs the feedback law `C` as a discrete state space to
//! predict the closed loop (eq. 4.4): with `x_k = [i_{k-1}, d_{k-1},
//! e_{k-1}]` per axis,
//!
//! ```text
//! x_{k+1} = Ac x_k + Bc e_k,   Ac = [[1, 0, 0], [0, a, -b], [0, 0, 0]],  Bc = [T, b, 1]'
//! u_k     = Cc x_k + Dc e_k,   Cc = [ki, a, -b],                        Dc = kp + ki T + b
//! ```
//!
//! block-diagonal over the axes (axis `i` reads output `i` and drives input
//! `i`).
//!
//! **Decoupling** ([`Decoupling`], `[feedback] decoupling`): on a stage
//! driven by two parallel motors with an encoder at each (PILM, dissertation
//! section 2.6, table 2.2) the PID acts on translational and rotational
//! control axes instead: `e_T = (e_1 + e_2)/2`, `e_R = (e_1 - e_2)/2`, and
//! the axis commands are added and subtracted, `u_1 = v_T + v_R`,
//! `u_2 = v_T - v_R`. The law is then `u = T_u PID(T_e e)` with constant
//! `T_e`, `T_u`, and [`Pid::state_space`] includes them (`Bc T_e`,
//! `T_u Cc`, `T_u Dc T_e`).

use nalgebra::DMatrix;
use serde::Deserialize;
use shared_msgs::MAX_AXES;

use crate::validate::{Checked, check, non_negative};

/// How the PID's control axes map to the plant's outputs and inputs
/// (`[feedback] decoupling`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decoupling {
    /// Control axis `i` reads output `i` and drives input `i`.
    #[default]
    None,
    /// Two outputs and two inputs: axis 0 is translation (the mean of the
    /// two errors), axis 1 rotation (their half difference); the commands
    /// are `u_1 = v_T + v_R`, `u_2 = v_T - v_R` (see the module docs).
    TranslationRotation,
}

impl Decoupling {
    /// Outputs and inputs the mode needs (`None`: any).
    pub fn required_axes(self) -> Option<usize> {
        match self {
            Self::None => None,
            Self::TranslationRotation => Some(2),
        }
    }

    /// `(T_e, T_u)` for `n` axes: control-axis errors `T_e e`, plant inputs
    /// `T_u v`.
    pub fn matrices(self, n: usize) -> (DMatrix<f64>, DMatrix<f64>) {
        match self {
            Self::None => (DMatrix::identity(n, n), DMatrix::identity(n, n)),
            Self::TranslationRotation => (
                DMatrix::from_row_slice(2, 2, &[0.5, 0.5, 0.5, -0.5]),
                DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, -1.0]),
            ),
        }
    }
}

/// Gains of one axis, as in `[[feedback.axis]]` of the controller config.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct PidGains {
    /// Proportional gain, input unit per length unit.
    pub kp: f64,
    /// Integral gain, input unit per (length unit x s).
    pub ki: f64,
    /// Derivative gain, input unit x s per length unit.
    pub kd: f64,
    /// Time constant of the derivative's first-order filter, s (0: none).
    pub derivative_filter_s: f64,
    /// Largest `|ki * integral|`, input unit (`inf`: no clamp).
    pub integrator_limit: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        Self {
            kp: 0.0,
            ki: 0.0,
            kd: 0.0,
            derivative_filter_s: 0.0,
            integrator_limit: f64::INFINITY,
        }
    }
}

impl PidGains {
    /// Check the gains (keys relative to the `[[feedback.axis]]` table).
    pub fn validate(&self) -> Checked {
        non_negative("kp", self.kp)?;
        non_negative("ki", self.ki)?;
        non_negative("kd", self.kd)?;
        non_negative("derivative-filter-s", self.derivative_filter_s)?;
        check(
            !(self.integrator_limit.is_nan() || self.integrator_limit < 0.0),
            "integrator-limit",
            self.integrator_limit,
            "a number >= 0 or inf",
        )
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Axis {
    kp: f64,
    ki: f64,
    a: f64,
    b: f64,
    /// Clamp of the integral state itself (`limit / ki`).
    i_max: f64,
    i: f64,
    d: f64,
    e_prev: f64,
}

/// PID on every axis, fixed size, allocation-free `step`.
#[derive(Clone, Debug)]
pub struct Pid {
    axes: [Axis; MAX_AXES],
    n: usize,
    period_s: f64,
    decoupling: Decoupling,
}

impl Pid {
    /// One [`PidGains`] per axis, period `period_s`.
    ///
    /// # Panics
    /// If more than [`MAX_AXES`] axes are given or the period is not
    /// positive (the config loader refuses both first).
    pub fn new(gains: &[PidGains], period_s: f64) -> Self {
        assert!(gains.len() <= MAX_AXES, "at most {MAX_AXES} axes");
        assert!(period_s > 0.0, "the period must be positive");
        let mut axes = [Axis::default(); MAX_AXES];
        for (ax, g) in axes.iter_mut().zip(gains) {
            let den = g.derivative_filter_s + period_s;
            *ax = Axis {
                kp: g.kp,
                ki: g.ki,
                a: g.derivative_filter_s / den,
                b: g.kd / den,
                i_max: if g.ki > 0.0 {
                    g.integrator_limit / g.ki
                } else {
                    f64::INFINITY
                },
                ..Axis::default()
            };
        }
        Self {
            axes,
            n: gains.len(),
            period_s,
            decoupling: Decoupling::None,
        }
    }

    /// The same law on decoupled control axes (the gains given to
    /// [`Pid::new`] are then per control axis: translation, rotation).
    ///
    /// # Panics
    /// If the mode needs another number of axes (the config loader refuses
    /// that first).
    pub fn with_decoupling(mut self, decoupling: Decoupling) -> Self {
        if let Some(n) = decoupling.required_axes() {
            assert_eq!(self.n, n, "{decoupling:?} needs {n} axes");
        }
        self.decoupling = decoupling;
        self
    }

    /// The decoupling in use.
    pub fn decoupling(&self) -> Decoupling {
        self.decoupling
    }

    /// Axes.
    pub fn n_axes(&self) -> usize {
        self.n
    }

    /// Zero state (no integral, no derivative memory).
    pub fn reset(&mut self) {
        for ax in &mut self.axes[..self.n] {
            ax.i = 0.0;
            ax.d = 0.0;
            ax.e_prev = 0.0;
        }
    }

    /// One tick: the inputs `u` from the output errors `e` (per axis, or
    /// through the decoupling).
    #[inline]
    pub fn step(&mut self, e: &[f64], u: &mut [f64]) {
        match self.decoupling {
            Decoupling::None => self.step_axes(e, u),
            Decoupling::TranslationRotation => {
                let ea = [0.5 * (e[0] + e[1]), 0.5 * (e[0] - e[1])];
                let mut v = [0.0; 2];
                self.step_axes(&ea, &mut v);
                u[0] = v[0] + v[1];
                u[1] = v[0] - v[1];
            }
        }
    }

    /// The PID of each control axis.
    #[inline]
    fn step_axes(&mut self, e: &[f64], u: &mut [f64]) {
        let t = self.period_s;
        for ((ax, &e), u) in self.axes[..self.n].iter_mut().zip(e).zip(u.iter_mut()) {
            ax.i = (ax.i + t * e).clamp(-ax.i_max, ax.i_max);
            ax.d = ax.a * ax.d + ax.b * (e - ax.e_prev);
            ax.e_prev = e;
            *u = ax.kp * e + ax.ki * ax.i + ax.d;
        }
    }

    /// `(Ac, Bc, Cc, Dc)` of the law while no integrator clamp is active,
    /// state ordered `[i, d, e_prev]` per control axis (see the module
    /// docs), from the output errors to the plant inputs (the decoupling
    /// included). Dimensions: `3n x 3n`, `3n x n`, `n x 3n`, `n x n`.
    #[allow(non_snake_case)]
    pub fn state_space(&self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let n = self.n;
        let t = self.period_s;
        let mut Ac = DMatrix::zeros(3 * n, 3 * n);
        let mut Bc = DMatrix::zeros(3 * n, n);
        let mut Cc = DMatrix::zeros(n, 3 * n);
        let mut Dc = DMatrix::zeros(n, n);
        for (k, ax) in self.axes[..n].iter().enumerate() {
            let s = 3 * k;
            Ac[(s, s)] = 1.0;
            Ac[(s + 1, s + 1)] = ax.a;
            Ac[(s + 1, s + 2)] = -ax.b;
            Bc[(s, k)] = t;
            Bc[(s + 1, k)] = ax.b;
            Bc[(s + 2, k)] = 1.0;
            Cc[(k, s)] = ax.ki;
            Cc[(k, s + 1)] = ax.a;
            Cc[(k, s + 2)] = -ax.b;
            Dc[(k, k)] = ax.kp + ax.ki * t + ax.b;
        }
        if self.decoupling != Decoupling::None {
            let (te, tu) = self.decoupling.matrices(n);
            return (Ac, Bc * &te, &tu * Cc, &tu * Dc * te);
        }
        (Ac, Bc, Cc, Dc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    fn gains() -> [PidGains; 2] {
        [
            PidGains {
                kp: 3.0,
                ki: 40.0,
                kd: 0.02,
                derivative_filter_s: 5e-4,
                ..Default::default()
            },
            PidGains {
                kp: 1.5,
                ki: 0.0,
                kd: 0.01,
                derivative_filter_s: 0.0,
                ..Default::default()
            },
        ]
    }

    #[test]
    #[allow(non_snake_case)]
    fn state_space_reproduces_the_implementation_exactly() {
        let mut pid = Pid::new(&gains(), 1e-3);
        let (Ac, Bc, Cc, Dc) = pid.state_space();
        assert_eq!(
            (Ac.nrows(), Bc.ncols(), Cc.nrows(), Dc.ncols()),
            (6, 2, 2, 2)
        );
        let mut x = DVector::<f64>::zeros(6);
        let mut u = [0.0; 2];
        for k in 0..500 {
            let t = k as f64 * 1e-3;
            let e = [
                (7.0 * t).sin() + 0.3 * (k % 7) as f64,
                (3.0 * t).cos() - 0.5,
            ];
            pid.step(&e, &mut u);
            let ev = DVector::from_column_slice(&e);
            let u_ss = &Cc * &x + &Dc * &ev;
            x = &Ac * &x + &Bc * &ev;
            for i in 0..2 {
                assert!(
                    (u[i] - u_ss[i]).abs() <= 1e-12 * (1.0 + u[i].abs()),
                    "tick {k} axis {i}: {} vs {}",
                    u[i],
                    u_ss[i]
                );
            }
        }
    }

    #[test]
    #[allow(non_snake_case)]
    fn decoupled_axes_act_on_translation_and_rotation() {
        let g = gains();
        let mut pid = Pid::new(&g, 1e-3).with_decoupling(Decoupling::TranslationRotation);
        let mut t = Pid::new(&g[..1], 1e-3);
        let mut r = Pid::new(&g[1..], 1e-3);
        let (Ac, Bc, Cc, Dc) = pid.state_space();
        let mut x = DVector::<f64>::zeros(6);
        let (mut u, mut vt, mut vr) = ([0.0; 2], [0.0], [0.0]);
        for k in 0..300 {
            let e = [(0.01 * k as f64).sin(), 0.2 * (0.03 * k as f64).cos()];
            pid.step(&e, &mut u);
            // The same law by hand: mean and half difference in, sum and
            // difference out.
            t.step(&[0.5 * (e[0] + e[1])], &mut vt);
            r.step(&[0.5 * (e[0] - e[1])], &mut vr);
            assert!((u[0] - (vt[0] + vr[0])).abs() < 1e-12, "tick {k}");
            assert!((u[1] - (vt[0] - vr[0])).abs() < 1e-12, "tick {k}");
            // And the state space includes the decoupling.
            let ev = DVector::from_column_slice(&e);
            let u_ss = &Cc * &x + &Dc * &ev;
            x = &Ac * &x + &Bc * &ev;
            assert!((u[0] - u_ss[0]).abs() < 1e-12 && (u[1] - u_ss[1]).abs() < 1e-12);
        }
        // A pure translation error drives both motors alike; a pure
        // rotation error drives them in opposition.
        let mut p = Pid::new(
            &[
                PidGains {
                    kp: 2.0,
                    ..Default::default()
                },
                PidGains {
                    kp: 0.5,
                    ..Default::default()
                },
            ],
            1e-3,
        )
        .with_decoupling(Decoupling::TranslationRotation);
        p.step(&[1.0, 1.0], &mut u);
        assert_eq!(u, [2.0, 2.0]);
        p.step(&[1.0, -1.0], &mut u);
        assert_eq!(u, [0.5, -0.5]);
        assert_eq!(Decoupling::TranslationRotation.required_axes(), Some(2));
    }

    #[test]
    fn gains_act_as_named() {
        // Pure P.
        let mut p = Pid::new(
            &[PidGains {
                kp: 2.0,
                ..Default::default()
            }],
            1e-3,
        );
        let mut u = [0.0];
        p.step(&[0.5], &mut u);
        assert_eq!(u[0], 1.0);
        // Pure I: a constant error integrates linearly (backward Euler).
        let mut i = Pid::new(
            &[PidGains {
                ki: 10.0,
                ..Default::default()
            }],
            1e-3,
        );
        for _ in 0..100 {
            i.step(&[1.0], &mut u);
        }
        assert!((u[0] - 10.0 * 0.1).abs() < 1e-12);
        // Pure D without filter: a ramp of slope 2 gives kd * 2 after the first tick.
        let mut d = Pid::new(
            &[PidGains {
                kd: 0.5,
                ..Default::default()
            }],
            1e-3,
        );
        d.step(&[0.0], &mut u);
        d.step(&[2e-3], &mut u);
        assert!((u[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn integrator_clamp_limits_windup() {
        let mut p = Pid::new(
            &[PidGains {
                ki: 100.0,
                integrator_limit: 0.3,
                ..Default::default()
            }],
            1e-3,
        );
        let mut u = [0.0];
        for _ in 0..10_000 {
            p.step(&[1.0], &mut u);
        }
        assert!((u[0] - 0.3).abs() < 1e-12);
        // Reversing the error unwinds at once instead of after a long windup.
        p.step(&[-1.0], &mut u);
        assert!(u[0] < 0.3);
        assert_eq!(
            PidGains {
                kp: -1.0,
                ..Default::default()
            }
            .validate()
            .map_err(|e| e.key),
            Err("kp".to_string())
        );
    }
}
