//! Analytic encoder signals for the estimator tests: a known position
//! function, its exact edge times, and a loop that drives an estimator tick by
//! tick the way the daemon does.
#![allow(dead_code)]

use controller::estimator::{EdgeBatch, Estimate, Estimator};
use nalgebra::DMatrix;
use shared_msgs::Edge;
use shared_msgs::plant::{InputSpec, OutputSpec, PlantDescription, SimSettings, StateSpace};

/// Tick period of the tests, ns.
pub const TICK_NS: u64 = 1_000_000;

/// A double integrator `x'' = u` (input in m/s^2) with one encoder of
/// resolution `res` metres.
pub fn double_integrator(res: f64) -> PlantDescription {
    PlantDescription {
        name: "double-integrator".into(),
        length_unit: "m".into(),
        input_unit: "m/s^2".into(),
        model: StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            b: DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            d: DMatrix::zeros(1, 1),
        },
        inputs: vec![InputSpec {
            name: "u".into(),
            limit: 10.0,
        }],
        outputs: vec![OutputSpec {
            name: "x".into(),
            resolution: res,
            max_velocity: None,
        }],
        sim: SimSettings::default(),
    }
}

/// Two masses coupled by a spring between them (yaw-like coupling), each
/// with its own drive and encoder: states (x1, v1, x2, v2).
pub fn coupled_pair(res: f64) -> PlantDescription {
    let k = 2000.0;
    PlantDescription {
        name: "coupled-pair".into(),
        length_unit: "m".into(),
        input_unit: "m/s^2".into(),
        model: StateSpace {
            a: DMatrix::from_row_slice(
                4,
                4,
                &[
                    0.0, 1.0, 0.0, 0.0, //
                    -k, -5.0, k, 0.0, //
                    0.0, 0.0, 0.0, 1.0, //
                    k, 0.0, -k, -5.0,
                ],
            ),
            b: DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
            c: DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
            d: DMatrix::zeros(2, 2),
        },
        inputs: vec![
            InputSpec {
                name: "u1".into(),
                limit: 10.0,
            },
            InputSpec {
                name: "u2".into(),
                limit: 10.0,
            },
        ],
        outputs: vec![
            OutputSpec {
                name: "x1".into(),
                resolution: res,
                max_velocity: None,
            },
            OutputSpec {
                name: "x2".into(),
                resolution: res,
                max_velocity: None,
            },
        ],
        sim: SimSettings::default(),
    }
}

/// An encoder on known position functions: emits every boundary crossing
/// with its exact time (floor convention: count `c` is `[c, c+1)` res).
pub struct AnalyticEncoder {
    /// Position of each axis at time t (s).
    pub truth: Vec<Box<dyn Fn(f64) -> f64>>,
    /// Resolution per axis.
    pub res: Vec<f64>,
    counts: Vec<i64>,
    t_ns: u64,
}

impl AnalyticEncoder {
    /// Start at t = 0.
    pub fn new(truth: Vec<Box<dyn Fn(f64) -> f64>>, res: Vec<f64>) -> Self {
        let counts = truth
            .iter()
            .zip(&res)
            .map(|(f, r)| (f(0.0) / r).floor() as i64)
            .collect();
        Self {
            truth,
            res,
            counts,
            t_ns: 0,
        }
    }

    /// Counts now.
    pub fn counts(&self) -> &[i64] {
        &self.counts
    }

    /// Fill `batch` with the edges in (now, t_ns] and move to `t_ns`.
    /// Crossings are found on a 1 us grid and refined by bisection to 1 ns.
    pub fn advance(&mut self, t_ns: u64, batch: &mut EdgeBatch) {
        batch.clear();
        batch.n_axes = self.truth.len();
        let step = 1_000u64;
        let mut t = self.t_ns;
        while t < t_ns {
            let t2 = (t + step).min(t_ns);
            for (i, f) in self.truth.iter().enumerate() {
                let r = self.res[i];
                let c2 = (f(t2 as f64 * 1e-9) / r).floor() as i64;
                while c2 != self.counts[i] {
                    let next = if c2 > self.counts[i] {
                        self.counts[i] + 1
                    } else {
                        self.counts[i] - 1
                    };
                    let boundary = next.max(self.counts[i]) as f64 * r;
                    let up = next > self.counts[i];
                    let (mut lo, mut hi) = (t, t2);
                    while hi - lo > 1 {
                        let mid = (lo + hi) / 2;
                        let y = f(mid as f64 * 1e-9);
                        if (y >= boundary) == up {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    self.counts[i] = next;
                    batch.push(
                        i,
                        Edge {
                            t_ns: hi,
                            count: next,
                        },
                    );
                }
            }
            t = t2;
        }
        for i in 0..self.truth.len() {
            batch.counts[i] = self.counts[i];
        }
        batch.frame_t_ns = t_ns;
        self.t_ns = t_ns;
    }
}

/// One tick's record: time, truth, estimate.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Tick time, s.
    pub t: f64,
    /// True position per axis.
    pub y: [f64; 4],
    /// True velocity per axis (central difference of the truth).
    pub v: [f64; 4],
    /// The estimate.
    pub est: Estimate,
}

/// Run `est` for `ticks` ticks on `enc`, applying `u(t)` after each update.
pub fn run(
    est: &mut dyn Estimator,
    enc: &mut AnalyticEncoder,
    ticks: u64,
    u: &dyn Fn(f64) -> Vec<f64>,
) -> Vec<Sample> {
    let mut batch = EdgeBatch::default();
    est.reset(0, enc.counts());
    est.apply_input(0, &u(0.0));
    let mut out = Vec::new();
    let mut e = Estimate::default();
    for k in 1..=ticks {
        let t_ns = k * TICK_NS;
        enc.advance(t_ns, &mut batch);
        est.update(t_ns, &batch, &mut e);
        let t = t_ns as f64 * 1e-9;
        est.apply_input(t_ns, &u(t));
        let mut y = [0.0; 4];
        let mut v = [0.0; 4];
        for (i, f) in enc.truth.iter().enumerate() {
            y[i] = f(t);
            v[i] = (f(t + 1e-7) - f(t - 1e-7)) / 2e-7;
        }
        out.push(Sample { t, y, v, est: e });
    }
    out
}
