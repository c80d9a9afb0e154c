//! The dual-stage fast tool servo of chapter 3 (section 3.1) checked
//! against its plant ([`FtsConfig`]): the limits of eq. 3.4, and the
//! closed-loop "whole system" of eq. 3.2 that the FF-MPC predicts. The
//! settings it is built from are in [`super::settings`].
//!
//! Stage `s` of `[[governor.fts.stage]]` is one loop of the master-slave
//! cascade (slowest first) on plant axis `axis` (input = output = axis, as
//! the daemon's PID pairs them), with robust law `[[feedback.axis]]` of that
//! axis and the stage's limits.
//!
//! Whole system, per sample, for the active stages `s = 0..S`:
//!
//! ```text
//! inputs  w = [ff_0 .. ff_S-1, r, d_0 .. d_S-1]   (u3, u4, r of eq. 3.2 and
//!                                                   the repetitive outputs)
//! outputs y = [y_0 .. y_S-1, u_0 .. u_S-1]        (y1, y2, y3, y4 of eq. 3.2:
//!                                                   positions, then drives)
//! ```
//!
//! with `e_s = r - sum_(t<=s) y_t`, `u_s = K_s(e_s + d_s) + ff_s` (the
//! repetitive output `d_s` enters the law's input, plug-in repetitive
//! control), the plant discretised exactly (zero-order hold, as the
//! sim-plant propagates it) and `K_s` the daemon's discrete PID
//! ([`super::loops::StageLaw`]).

use nalgebra::{DMatrix, DVector};
use shared_msgs::plant::{Discrete, PlantDescription};

use super::loops::{Repetitive, StageLaw};
use super::profile::{PistonProfile, read_profile};
use super::settings::{FfMpcConfig, FtsSettings, ProfileSource, StageConfig};
use crate::feedback::PidGains;
use crate::validate::{Invalid, check};

/// A limited quantity of one stage (the rows of eq. 3.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// Second difference of the position / dt^2 (`H_a`).
    Acceleration,
    /// First difference of the position / dt (`H_v`).
    Velocity,
    /// Position.
    Stroke,
    /// Moving mean of the position (`H_m`).
    Mean,
    /// Drive signal before the clamp.
    Drive,
    /// First difference of the drive / dt (`v2 = i2 / (Kp Cp)`).
    DriveRate,
}

impl Quantity {
    /// Stable key for reports.
    pub fn key(self) -> &'static str {
        match self {
            Self::Acceleration => "acceleration",
            Self::Velocity => "velocity",
            Self::Stroke => "stroke",
            Self::Mean => "mean",
            Self::Drive => "drive",
            Self::DriveRate => "drive_rate",
        }
    }
}

/// A limit on one stage's quantity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limit {
    /// Stage index (in the settings).
    pub stage: usize,
    /// What is limited.
    pub quantity: Quantity,
    /// `|quantity| <= value`.
    pub value: f64,
}

/// One active loop: its plant axis and its law.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopStage {
    /// Plant axis (input = output).
    pub axis: usize,
    /// Robust law.
    pub law: StageLaw,
}

/// Validated FTS settings with the plant, the loop period and the robust
/// laws of the controller configuration.
#[derive(Clone, Debug)]
pub struct FtsConfig {
    /// The plant.
    pub plant: PlantDescription,
    /// Sampling period, s.
    pub dt: f64,
    /// Loops, slowest first.
    pub stages: Vec<StageConfig>,
    /// `[[feedback.axis]]`, one per plant axis.
    pub gains: Vec<PidGains>,
    /// The profile source (`governor.fts.profile`).
    pub profile: ProfileSource,
    /// Window of the mean filter, samples.
    pub mean_window: usize,
    /// FF-MPC settings.
    pub ffmpc: FfMpcConfig,
}

impl FtsConfig {
    /// Check `settings` against `plant` for a loop of period `dt` with the
    /// robust laws `gains` (`[[feedback.axis]]`, one per plant axis); errors
    /// name the key relative to `[governor.fts]`, or the section for the
    /// gains (`feedback.axis`).
    pub fn new(
        settings: &FtsSettings,
        gains: &[PidGains],
        plant: &PlantDescription,
        dt: f64,
    ) -> Result<Self, Invalid> {
        settings.validate()?;
        let (_, m, p) = plant.dims();
        check(
            m == p,
            "",
            format!("plant {:?} with {m} inputs and {p} outputs", plant.name),
            "a plant with one input per output (stage axis i drives input i, measures output i)",
        )?;
        check(
            gains.len() == p,
            "",
            format!("{} robust laws", gains.len()),
            &format!("one [[feedback.axis]] per plant output ({p})"),
        )?;
        check(
            !settings.stage.is_empty(),
            "stage",
            "0 tables",
            "one or two [[governor.fts.stage]] tables (single or dual stage)",
        )?;
        for (i, s) in settings.stage.iter().enumerate() {
            check(
                s.axis < p && settings.stage[..i].iter().all(|o| o.axis != s.axis),
                &format!("stage[{i}].axis"),
                s.axis,
                &format!("a plant axis below {p}, one per stage"),
            )?;
        }
        Ok(Self {
            plant: plant.clone(),
            dt,
            stages: settings.stage.clone(),
            gains: gains.to_vec(),
            profile: settings.profile.clone(),
            mean_window: settings.mean_window,
            ffmpc: settings.ffmpc.clone(),
        })
    }

    /// The profile, one sample per period.
    pub fn profile(&self) -> Result<Vec<f64>, Invalid> {
        match &self.profile {
            ProfileSource::Piston => Ok(PistonProfile::piston().sample(self.dt)),
            ProfileSource::Short => Ok(PistonProfile::short().sample(self.dt)),
            ProfileSource::File(file) => read_profile(file, self.dt).map_err(|e| {
                Invalid::new(
                    "profile",
                    format!("{:?}", file.display().to_string()),
                    format!("\"piston\", \"short\" or a readable profile file ({e})"),
                )
            }),
        }
    }

    /// Exact ZOH discretisation of the plant at the loop rate.
    pub fn discrete_plant(&self) -> Discrete {
        self.plant.model.zoh(self.dt)
    }

    /// Every limit of stage `s`, the drive limit from the plant description.
    pub fn limits(&self, s: usize) -> Vec<Limit> {
        let st = &self.stages[s];
        let mut out = Vec::new();
        let mut push = |quantity, v: Option<f64>| {
            if let Some(value) = v {
                out.push(Limit {
                    stage: s,
                    quantity,
                    value,
                });
            }
        };
        push(Quantity::Acceleration, st.acceleration_limit);
        push(Quantity::Velocity, st.velocity_limit);
        push(Quantity::Stroke, st.stroke_limit);
        push(Quantity::Mean, st.mean_limit);
        push(Quantity::Drive, Some(self.plant.inputs[st.axis].limit));
        // eq. 3.4: v2 = i2 / (Kp Cp), a limit on the drive's rate of change.
        push(
            Quantity::DriveRate,
            st.current_limit
                .zip(st.amplifier_gain.zip(st.capacitance))
                .map(|(i, (k, c))| i / (k * c)),
        );
        out
    }

    /// The loops of the selected stages (indices into `stages`, slowest
    /// first).
    pub fn loop_stages(&self, active: &[usize]) -> Vec<LoopStage> {
        active
            .iter()
            .map(|&s| {
                let axis = self.stages[s].axis;
                LoopStage {
                    axis,
                    law: StageLaw::pid(&self.gains[axis], self.dt),
                }
            })
            .collect()
    }

    /// The repetitive compensators of the selected stages, at rest.
    pub fn repetitive(&self, active: &[usize]) -> Vec<Option<Repetitive>> {
        active
            .iter()
            .map(|&s| {
                self.stages[s].repetitive.as_ref().map(|r| {
                    r.build(self.ffmpc.horizon + 1)
                        .expect("checked by FtsSettings::validate")
                })
            })
            .collect()
    }

    /// The closed-loop whole system of eq. 3.2 for the selected stages.
    pub fn whole_system(&self, active: &[usize]) -> WholeSystem {
        WholeSystem::new(&self.discrete_plant(), &self.loop_stages(active))
    }
}

/// The discrete closed loop (plant + cascade) with inputs
/// `[ff_0.., r, d_0..]` and outputs `[y_0.., u_0..]` (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct WholeSystem {
    /// State matrix (plant states first, then each law's).
    pub a: DMatrix<f64>,
    /// Input matrix.
    pub b: DMatrix<f64>,
    /// Output matrix.
    pub c: DMatrix<f64>,
    /// Feedthrough.
    pub d: DMatrix<f64>,
    /// Active stages.
    pub stages: usize,
    /// Plant states (the first rows of the state).
    pub plant_states: usize,
}

impl WholeSystem {
    /// Compose plant and cascade (the repetitive parts enter as inputs `d`).
    pub fn new(plant: &Discrete, stages: &[LoopStage]) -> Self {
        let np = plant.ad.nrows();
        let ns = stages.len();
        let n = np + stages.iter().map(|s| s.law.order()).sum::<usize>();
        let mw = 2 * ns + 1;
        let r_col = ns;
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, mw);
        let mut c = DMatrix::zeros(2 * ns, n);
        let mut d = DMatrix::zeros(2 * ns, mw);
        a.view_mut((0, 0), (np, np)).copy_from(&plant.ad);
        // Error rows over [x; w], accumulated stage by stage.
        let mut ex = DVector::<f64>::zeros(n);
        let mut ew = DVector::<f64>::zeros(mw);
        ew[r_col] = 1.0;
        let mut off = np;
        for (s, st) in stages.iter().enumerate() {
            for j in 0..np {
                ex[j] -= plant.c[(st.axis, j)];
            }
            let (law, k) = (&st.law, st.law.order());
            // The law sees e_s + d_s (plug-in repetitive control):
            // u_s = C_s xc_s + D_s (e_s + d_s) + ff_s
            let mut inw = ew.clone();
            inw[ns + 1 + s] += 1.0;
            let mut ux = &ex * law.d;
            for j in 0..k {
                ux[off + j] += law.c[j];
            }
            let mut uw = &inw * law.d;
            uw[s] += 1.0;
            // plant: x+ += B_(axis) u_s
            let bcol = plant.bd.column(st.axis);
            a.view_mut((0, 0), (np, n)).ger(1.0, &bcol, &ux, 1.0);
            b.view_mut((0, 0), (np, mw)).ger(1.0, &bcol, &uw, 1.0);
            // law: xc+ = A_s xc + B_s (e_s + d_s)
            if k > 0 {
                a.view_mut((off, off), (k, k)).copy_from(&law.a);
                a.view_mut((off, 0), (k, n)).ger(1.0, &law.b, &ex, 1.0);
                b.view_mut((off, 0), (k, mw)).ger(1.0, &law.b, &inw, 1.0);
            }
            for j in 0..np {
                c[(s, j)] = plant.c[(st.axis, j)];
            }
            c.row_mut(ns + s).copy_from(&ux.transpose());
            d.row_mut(ns + s).copy_from(&uw.transpose());
            off += k;
        }
        Self {
            a,
            b,
            c,
            d,
            stages: ns,
            plant_states: np,
        }
    }

    /// States.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
}

/// Transmission zeros of the SISO discrete channel `input -> output` of a
/// strictly proper system with `C B != 0`: the non-zero eigenvalues of
/// `A - B (C B)^-1 C A` (whose spectrum is the zeros plus one at 0, `C` being
/// a left eigenvector for 0). Returns `None` if `C B` vanishes.
pub fn siso_zeros(
    plant: &Discrete,
    input: usize,
    output: usize,
) -> Option<Vec<nalgebra::Complex<f64>>> {
    let b = plant.bd.column(input).into_owned();
    let c = plant.c.row(output).into_owned();
    let cb = (&c * &b)[(0, 0)];
    let ca = &c * &plant.ad;
    if cb.abs() < f64::MIN_POSITIVE {
        return None;
    }
    // Restrict to the controllable and observable part: drop states the
    // channel never touches (block-diagonal plants) by keeping those reached
    // from B and seen by C through A's sparsity pattern.
    let n = plant.ad.nrows();
    let mut keep = vec![false; n];
    for i in 0..n {
        if b[i] != 0.0 {
            keep[i] = true;
        }
    }
    for _ in 0..n {
        for i in 0..n {
            for j in 0..n {
                if keep[j] && plant.ad[(i, j)] != 0.0 {
                    keep[i] = true;
                }
            }
        }
    }
    let idx: Vec<usize> = (0..n).filter(|i| keep[*i]).collect();
    let k = idx.len();
    let m = DMatrix::from_fn(k, k, |i, j| {
        plant.ad[(idx[i], idx[j])] - b[idx[i]] * ca[(0, idx[j])] / cb
    });
    let mut z: Vec<_> = m.complex_eigenvalues().iter().copied().collect();
    // Drop the structural eigenvalue at 0 (the smallest in magnitude).
    z.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
    z.remove(0);
    Some(z)
}
