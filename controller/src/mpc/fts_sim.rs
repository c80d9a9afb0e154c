//! In-process lockstep runs of the fast tool servo for tests and the
//! `tools experiment ffmpc` study: the plant propagated exactly (ZOH, as the
//! sim-plant does), quantised encoders, the feedback cascade, optionally the
//! FF-MPC; and the check of every constrained quantity against its limit
//! (figures 3.8-3.13).

use nalgebra::DVector;

use super::ffmpc::{FfMpc, QpBackend, Solve};
use super::fts::{FtsConfig, Quantity};

/// What one run recorded, per sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Sampling period, s.
    pub dt: f64,
    /// Reference.
    pub r: Vec<f64>,
    /// True position per active stage.
    pub y: Vec<Vec<f64>>,
    /// Commanded drive per active stage, before the clamp.
    pub u: Vec<Vec<f64>>,
    /// FF-MPC feedforward per active stage (zeros without it).
    pub ff: Vec<Vec<f64>>,
    /// Tool-tip error `sum y - r`.
    pub error: Vec<f64>,
    /// Per solve of the primary solver.
    pub solves: Vec<Solve>,
    /// Per solve of the reference solver, if one ran.
    pub reference_solves: Vec<Solve>,
    /// Largest `|z_primary - z_reference|` over the run.
    pub max_disagreement: f64,
    /// Largest slack of any plan (0: every plan met every tightened limit).
    pub max_slack: f64,
}

impl Trajectory {
    /// 2-norm of the tool-tip error (figure 3.8).
    pub fn error_2norm(&self) -> f64 {
        self.error.iter().map(|e| e * e).sum::<f64>().sqrt()
    }
    /// Largest absolute tool-tip error.
    pub fn error_max(&self) -> f64 {
        self.error.iter().fold(0.0, |m, e| m.max(e.abs()))
    }
}

/// The FF-MPC and its solvers for a run.
pub struct FeedforwardRun<'a> {
    /// The controller.
    pub mpc: &'a mut FfMpc,
    /// The solver whose plan is applied.
    pub primary: &'a mut dyn QpBackend,
    /// A second solver run on the same QPs for comparison.
    pub reference: Option<&'a mut dyn QpBackend>,
}

impl std::fmt::Debug for FeedforwardRun<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FeedforwardRun")
    }
}

/// Run the active stages of `cfg` on `profile` (one sample per period),
/// feedback only or with the FF-MPC.
pub fn run(
    cfg: &FtsConfig,
    active: &[usize],
    profile: &[f64],
    mut ff: Option<FeedforwardRun<'_>>,
) -> Trajectory {
    let plant = cfg.discrete_plant();
    let ns = active.len();
    let mut cascade = cfg.cascade(active);
    let mut x = DVector::zeros(plant.ad.nrows());
    let mut y_true = DVector::zeros(plant.c.nrows());
    let mut y_meas = vec![0.0; plant.c.nrows()];
    let mut u = vec![0.0; plant.bd.ncols()];
    let mut u_applied = DVector::zeros(plant.bd.ncols());
    let mut ffv = vec![0.0; ns];
    let mut tr = Trajectory {
        dt: cfg.dt,
        y: vec![Vec::with_capacity(profile.len()); ns],
        u: vec![Vec::with_capacity(profile.len()); ns],
        ff: vec![Vec::with_capacity(profile.len()); ns],
        ..Default::default()
    };
    let (mut z, mut z_ref) = match &ff {
        Some(f) => (
            DVector::zeros(f.mpc.qp.q.len()),
            DVector::zeros(f.mpc.qp.q.len()),
        ),
        None => (DVector::zeros(0), DVector::zeros(0)),
    };
    if let Some(f) = &mut ff {
        f.mpc.reset();
    }
    for k in 0..profile.len() {
        y_true.gemv(1.0, &plant.c, &x, 0.0);
        for (i, o) in cfg.plant.outputs.iter().enumerate() {
            y_meas[i] = (y_true[i] / o.resolution).round() * o.resolution;
        }
        if let Some(f) = &mut ff {
            let end = (k + f.mpc.horizon() + 1).min(profile.len());
            f.mpc.prepare(&profile[k..end]);
            let s = f.primary.solve(&f.mpc.qp, &mut z);
            tr.solves.push(s);
            if let Some(reference) = &mut f.reference {
                tr.reference_solves
                    .push(reference.solve(&f.mpc.qp, &mut z_ref));
                let d = (&z - &z_ref).amax();
                tr.max_disagreement = tr.max_disagreement.max(d);
            }
            tr.max_slack = tr.max_slack.max(f.mpc.max_slack(&z));
            f.mpc.advance(&z, &mut ffv);
        }
        cascade.step(profile[k], &y_meas, &ffv, &mut u);
        for (i, inp) in cfg.plant.inputs.iter().enumerate() {
            u_applied[i] = u[i].clamp(-inp.limit, inp.limit);
        }
        let mut tip = 0.0;
        for (s, st) in cascade.stages.iter().enumerate() {
            tr.y[s].push(y_true[st.output]);
            tr.u[s].push(u[st.input]);
            tr.ff[s].push(ffv[s]);
            tip += y_true[st.output];
        }
        tr.r.push(profile[k]);
        tr.error.push(tip - profile[k]);
        x = &plant.ad * &x + &plant.bd * &u_applied;
    }
    tr
}

/// One constrained quantity of a run against its limit.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// Stage name.
    pub stage: String,
    /// Quantity.
    pub quantity: Quantity,
    /// Limit.
    pub limit: f64,
    /// Samples with `|value| > limit`.
    pub count: usize,
    /// Largest `|value| - limit` (0 when never exceeded).
    pub worst_excess: f64,
    /// Largest `|value|`.
    pub peak: f64,
    /// The quantity per sample.
    pub series: Vec<f64>,
}

/// Every limited quantity of the active stages (`active[i]` produced
/// `tr.y[i]`), computed from the true positions and the commanded drives.
pub fn check_limits(cfg: &FtsConfig, active: &[usize], tr: &Trajectory) -> Vec<Check> {
    let dt = cfg.dt;
    let m = cfg.ffmpc.mean_window;
    let mut out = Vec::new();
    for (i, &s) in active.iter().enumerate() {
        let y = &tr.y[i];
        let u = &tr.u[i];
        let at = |v: &Vec<f64>, k: isize| if k < 0 { 0.0 } else { v[k as usize] };
        for limit in cfg.limits(s) {
            let series: Vec<f64> = (0..y.len() as isize)
                .map(|k| match limit.quantity {
                    Quantity::Stroke => at(y, k),
                    Quantity::Velocity => (at(y, k) - at(y, k - 1)) / dt,
                    Quantity::Acceleration => {
                        (at(y, k) - 2.0 * at(y, k - 1) + at(y, k - 2)) / (dt * dt)
                    }
                    Quantity::Mean => (0..m as isize).map(|j| at(y, k - j)).sum::<f64>() / m as f64,
                    Quantity::Drive => at(u, k),
                    Quantity::DriveRate => (at(u, k) - at(u, k - 1)) / dt,
                })
                .collect();
            let tol = limit.value * 1e-9;
            let count = series
                .iter()
                .filter(|v| v.abs() > limit.value + tol)
                .count();
            let peak = series.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            out.push(Check {
                stage: cfg.stages[s].name.clone(),
                quantity: limit.quantity,
                limit: limit.value,
                count,
                worst_excess: (peak - limit.value).max(0.0),
                peak,
                series,
            });
        }
    }
    out
}
