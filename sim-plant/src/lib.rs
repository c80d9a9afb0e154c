//! Stage emulation for the controller: continuous-time LTI dynamics with
//! exact zero-order-hold propagation and quadrature encoders whose edges
//! carry the exact crossing time (the model-based estimator of dissertation
//! chapter 2 needs exactly those timestamps, section 2.2).
//!
//! [`Plant`] is one emulated stage with all its axes, built from a
//! [`PlantDescription`] (the shared TOML schema, its `[sim]` table gives
//! noise, jitter, seed and initial state). The `sim-plant` binary wraps it
//! in the iceoryx2 processes; tests and tools can use it in-process:
//!
//! ```
//! use shared_msgs::{EncoderFrame, plant::PlantDescription};
//! use sim_plant::Plant;
//! let desc = PlantDescription::from_toml_str(r#"
//!     name = "mass"
//!     [model]
//!     a = [[0.0, 1.0], [0.0, 0.0]]
//!     b = [[0.0], [1.0]]
//!     c = [[1.0, 0.0]]
//!     [[input]]
//!     name = "u"
//!     limit = 1.0
//!     [[output]]
//!     name = "x"
//!     resolution = 1e-6
//! "#).unwrap();
//! let mut plant = Plant::new(&desc).unwrap();
//! plant.set_input(&[0.5]);                 // held from now on (ZOH)
//! let mut frame = EncoderFrame::default();
//! plant.advance_to(3_000_000, &mut frame); // 3 ms: y = 0.25 t^2 = 2.25 um
//! assert_eq!(frame.axes[0].count, 2);
//! // Edges at y = 1 um and 2 um: t = sqrt(y / 0.25) = 2 ms and 2.828 ms.
//! assert_eq!(frame.axes[0].edges()[0].t_ns, 2_000_000);
//! assert_eq!(frame.axes[0].edges()[1].t_ns, 2_828_427);
//! ```
//!
//! Modules: [`rng`] (seeded xoshiro256++ and normal sampler), [`faults`]
//! (the `--fault` schedule of the binary: contract breaks on purpose), `dynamics`
//! (power-of-two ZOH table, balancing, Taylor series of the outputs),
//! `encoder` (the edge search, root finding and count convention), `noise`
//! (band-limited position noise, and the same process held piecewise
//! constant as the optional input disturbance).
//!
//! Cost: a 100 us frame of the shipped presets takes a few microseconds
//! (`cargo run --release -p sim-plant --example plant_cost` prints the
//! figures); only the edges a frame keeps (the newest
//! [`shared_msgs::MAX_EDGES`] per axis) are root-found, so fast moves cost
//! little more than slow ones.
#![deny(missing_docs)]

mod dynamics;
mod encoder;
pub mod faults;
mod noise;
pub mod rng;

use nalgebra::DVector;
use shared_msgs::plant::{PlantDescription, PlantError};
use shared_msgs::{EncoderFrame, MAX_AXES, PlantTruth};

use dynamics::{Dynamics, DynamicsError, ORDER, output_series};
use encoder::{AxisEncoder, Jitter, Segment, cell, third_derivative_bound};
use noise::Noise;
use rng::Rng;

/// Random stream of the input disturbance (0 is the position noise, 1 to
/// `MAX_AXES` the encoders' timestamp jitter).
const DISTURBANCE_STREAM: u64 = 64;

/// Why a [`Plant`] cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantSimError {
    /// The description itself is invalid.
    #[error("invalid plant description: {0}")]
    Description(#[from] PlantError),
    /// The model's dynamics are too fast to emulate with 1 ns resolution.
    #[error(
        "`model.a`: dynamics too fast to emulate: norm of the balanced A is {norm:.3e} 1/s, \
         at most {max:.1e} 1/s (time constants down to ~2 ns) is supported"
    )]
    TooFast {
        /// Norm of the balanced `A`, 1/s.
        norm: f64,
        /// Largest supported norm, 1/s.
        max: f64,
    },
    /// The matrix exponential overflowed.
    #[error("`model.a`: the zero-order-hold matrices of a {dt_ns} ns step are not finite")]
    NonFinite {
        /// Piece length, ns.
        dt_ns: u64,
    },
}

/// What emulating `desc` in real time costs on this machine: wall seconds
/// per simulated second, at rest (the preset's noise and jitter on, no
/// drive), the least of five short batches of frames (a host pre-emption
/// only makes a batch slower, so the least is the machine's own figure).
/// Above 1 the emulation cannot keep real time even before the stage moves:
/// the binary refuses such a plant in real-time mode (a mode of 1e8 rad/s
/// took about 1 s of wall time per 1 ms tick). A batch stops after 20 ms of
/// wall time, so a model far too fast is found in about 0.1 s.
pub fn realtime_cost(desc: &PlantDescription) -> Result<f64, PlantSimError> {
    let mut plant = Plant::new(desc)?;
    let period = ((1e9 / desc.sim.frame_rate_hz) as u64).max(1);
    let mut frame = EncoderFrame::default();
    let mut t = 0u64;
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let start = std::time::Instant::now();
        let mut frames = 0u32;
        while frames < 20 && start.elapsed() < std::time::Duration::from_millis(20) {
            t += period;
            for a in &mut frame.axes {
                a.clear_edges();
            }
            plant.advance_to(t, &mut frame);
            frames += 1;
        }
        let sim = f64::from(frames) * period as f64 * 1e-9;
        best = best.min(start.elapsed().as_secs_f64() / sim);
    }
    Ok(best)
}

/// One emulated stage, all axes: the true continuous state under a held
/// input, and one quadrature encoder per output.
///
/// Time is an integer number of ns ([`Plant::time_ns`]); `advance_to`
/// propagates exactly (zero-order hold, any step length) and reports every
/// encoder edge with its exact crossing time. The count of output `i` is
/// `floor((y_i + n_i) / res_i)` with `y = C x + D u` and `n_i` the optional
/// band-limited position noise: it is `k` on `[k res, (k+1) res)`.
///
/// Reproducible: the same description (with its `sim.seed`) and the same
/// sequence of calls give bit-identical frames. The noise is a function of
/// time alone (drawn on a grid, see the `noise` module); the jitter stream
/// of an axis is drawn per reported edge.
///
/// With `sim.input-disturbance > 0` every input also carries a disturbance
/// `d_j(t)` added after the amplifier clamp, `x' = A x + B (u + d)` (a force
/// the amplifier does not command: ripple, cogging, friction, cables). It is
/// a Gauss-Markov process of that standard deviation and correlation time
/// `sim.input-disturbance-correlation-s`, held constant on a grid of an
/// eighth of the correlation time (aligned to the time origin like the
/// noise); propagation steps are cut at the grid points, so the
/// zero-order-hold propagation and the edge times stay exact. It is a
/// function of time alone, from its own random stream of `sim.seed`.
#[derive(Debug)]
pub struct Plant {
    dynamics: Dynamics,
    n: usize,
    m: usize,
    p: usize,
    inv_res: [f64; MAX_AXES],
    limit: [f64; MAX_AXES],
    x: DVector<f64>,
    u: DVector<f64>,
    t_ns: u64,
    noise: Option<Noise>,
    /// Input disturbance, held per grid interval (see the type docs).
    disturbance: Option<Noise>,
    /// `u + d`: what the dynamics see.
    u_eff: DVector<f64>,
    enc: [AxisEncoder; MAX_AXES],
    // Work buffers, sized in `new`, so `advance_to` does not allocate.
    xdot: DVector<f64>,
    x_end: DVector<f64>,
    z: DVector<f64>,
    z2: DVector<f64>,
    cz: DVector<f64>,
    coef: [[f64; ORDER + 1]; MAX_AXES],
}

impl Plant {
    /// Build the stage from a description: validates it, tabulates the ZOH
    /// matrices, starts at time 0 in `sim.initial-state` with zero input, and
    /// seeds the noise (`sim.position-noise`, `sim.noise-correlation-s`) and
    /// jitter (`sim.timestamp-jitter-ns`) streams from `sim.seed`.
    pub fn new(desc: &PlantDescription) -> Result<Self, PlantSimError> {
        desc.validate()?;
        let (n, m, p) = desc.dims();
        let dynamics = Dynamics::new(&desc.model).map_err(|e| match e {
            DynamicsError::TooFast(norm) => PlantSimError::TooFast {
                norm,
                max: dynamics::MAX_NU,
            },
            DynamicsError::NonFinite(dt_ns) => PlantSimError::NonFinite { dt_ns },
        })?;
        let mut inv_res = [0.0; MAX_AXES];
        let mut limit = [0.0; MAX_AXES];
        for (i, o) in desc.outputs.iter().enumerate() {
            inv_res[i] = 1.0 / o.resolution;
        }
        for (j, inp) in desc.inputs.iter().enumerate() {
            limit[j] = inp.limit;
        }
        let s = &desc.sim;
        let noise = (s.position_noise > 0.0)
            .then(|| Noise::new(s.seed, p, s.position_noise, s.noise_correlation_s));
        let disturbance = (s.input_disturbance > 0.0).then(|| {
            Noise::with_stream(
                s.seed,
                DISTURBANCE_STREAM,
                m,
                s.input_disturbance,
                s.input_disturbance_correlation_s,
            )
        });
        let enc = core::array::from_fn(|i| {
            let jitter = (s.timestamp_jitter_ns > 0.0).then(|| Jitter {
                rng: Rng::new(s.seed, 1 + i as u64),
                std_ns: s.timestamp_jitter_ns,
            });
            AxisEncoder::new(0, jitter)
        });
        let mut plant = Self {
            dynamics,
            n,
            m,
            p,
            inv_res,
            limit,
            x: desc.initial_state(),
            u: DVector::zeros(m),
            t_ns: 0,
            noise,
            disturbance,
            u_eff: DVector::zeros(m),
            enc,
            xdot: DVector::zeros(n),
            x_end: DVector::zeros(n),
            z: DVector::zeros(n),
            z2: DVector::zeros(n),
            cz: DVector::zeros(p),
            coef: [[0.0; ORDER + 1]; MAX_AXES],
        };
        plant.update_effective_input();
        for i in 0..p {
            plant.enc[i].count = cell(plant.measured_counts(i));
        }
        Ok(plant)
    }

    /// Simulated (lockstep) or `CLOCK_MONOTONIC` (real-time) time of the
    /// state, ns.
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// Re-base the plant's clock to `t_ns` without any motion (real-time
    /// mode: call once with `CLOCK_MONOTONIC` now before the first
    /// [`Plant::advance_to`]). The noise grid is re-aligned to it.
    pub fn set_time_origin(&mut self, t_ns: u64) {
        self.t_ns = t_ns;
        if let Some(noise) = &mut self.noise {
            noise.rebase(t_ns);
        }
        if let Some(d) = &mut self.disturbance {
            d.rebase(t_ns);
        }
        for e in &mut self.enc {
            e.last_t_ns = t_ns;
        }
    }

    /// Set the drive held from now on (zero-order hold), clamped to
    /// `|u_j| <= input[j].limit` like a saturating amplifier. A non-finite
    /// entry drives 0; entries beyond the plant's inputs are ignored and
    /// missing ones are 0. A step of `D u` (if `D != 0`) shows as edges at
    /// the time of the next [`Plant::advance_to`] call.
    pub fn set_input(&mut self, u: &[f64]) {
        self.set_input_with(u, true);
    }

    /// [`Plant::set_input`] with the clamp optional, returning how many
    /// entries lay beyond their `input[j].limit`. `clamp = false` applies
    /// them as they are (fault injection: an amplifier without limits); a
    /// non-finite entry still drives 0.
    pub fn set_input_with(&mut self, u: &[f64], clamp: bool) -> usize {
        let mut beyond = 0;
        for j in 0..self.m {
            let v = u.get(j).copied().unwrap_or(0.0);
            self.u[j] = if v.is_finite() {
                if v.abs() > self.limit[j] {
                    beyond += 1;
                }
                if clamp {
                    v.clamp(-self.limit[j], self.limit[j])
                } else {
                    v
                }
            } else {
                0.0
            };
        }
        self.update_effective_input();
        beyond
    }

    /// `u_eff = u + d` with the disturbance of the current grid interval.
    fn update_effective_input(&mut self) {
        for j in 0..self.m {
            self.u_eff[j] = self.u[j] + self.disturbance.as_ref().map_or(0.0, |d| d.held(j));
        }
    }

    /// The input disturbance acting now, per input (zero when
    /// `sim.input-disturbance` is 0 and beyond the plant's inputs).
    pub fn input_disturbance(&self) -> [f64; MAX_AXES] {
        core::array::from_fn(|j| match &self.disturbance {
            Some(d) if j < self.m => d.held(j),
            _ => 0.0,
        })
    }

    /// The held input, after clamping.
    pub fn input(&self) -> &[f64] {
        self.u.as_slice()
    }

    /// Propagate exactly from [`Plant::time_ns`] to `t_ns` with the held
    /// input and append every encoder edge, with its exact crossing time, to
    /// `frame` ([`shared_msgs::AxisFrame::push_edge`]: oldest first, the
    /// newest [`shared_msgs::MAX_EDGES`] kept, `overflow` set beyond).
    /// Sets `frame.n_axes` and, per axis, `count` and `edge_total` (the
    /// plant's own totals, so a fresh frame is fine); does not touch the
    /// header, the flags or `command_seq`, and does not clear old edges (call
    /// `clear_edges` on each axis when starting a new frame). Reported edge
    /// times lie in `[time_ns(), t_ns]` and never decrease on an axis, with or
    /// without jitter. `t_ns < time_ns()` leaves the state unchanged.
    pub fn advance_to(&mut self, t_ns: u64, frame: &mut EncoderFrame) {
        frame.n_axes = self.p as u32;
        self.advance_axes(t_ns, &mut frame.axes[..self.p]);
    }

    /// [`Plant::advance_to`] into the plant's outputs' axes alone (`axes`
    /// holds at least one entry per output): what a bridge device's read
    /// does.
    pub fn advance_axes(&mut self, t_ns: u64, axes: &mut [shared_msgs::AxisFrame]) {
        let t_begin = self.t_ns;
        for i in 0..self.p {
            self.enc[i].begin(t_begin, t_ns);
            // A changed input moves `D u` at once.
            let f = self.measured_counts(i);
            self.enc[i].jump(f, t_begin);
        }
        let max_chunk = self.max_piece_ns();
        while self.t_ns < t_ns {
            // The disturbance is constant up to its next grid point.
            let grid = self.disturbance.as_ref().map_or(u64::MAX, |d| d.next_t);
            let to_grid = grid.saturating_sub(self.t_ns).max(1);
            self.chunk((t_ns - self.t_ns).min(max_chunk).min(to_grid));
            if self.t_ns >= grid
                && let Some(d) = &mut self.disturbance
            {
                d.advance();
                self.update_effective_input();
                // A `D` feedthrough moves the output with the new value at once.
                for i in 0..self.p {
                    let f = self.measured_counts(i);
                    self.enc[i].jump(f, self.t_ns);
                }
            }
        }
        for i in 0..self.p {
            let a = &mut axes[i];
            if self.enc[i].finish(a) {
                a.overflow = 1;
            }
            a.count = self.enc[i].count;
            a.edge_total = self.enc[i].edge_total;
        }
    }

    /// Propagate one chunk of `len_ns <= max_piece_ns()` and find its edges:
    /// the output's Taylor series over the whole chunk (valid since
    /// `nu len <= 1/2`), the exact end state from the power-of-two pieces.
    fn chunk(&mut self, len_ns: u64) {
        let len_s = len_ns as f64 * 1e-9;
        let dy = &self.dynamics;
        // x' = A x + B (u + d) at the chunk start.
        self.xdot.gemv(1.0, &dy.a, &self.x, 0.0);
        self.xdot.gemv(1.0, &dy.b, &self.u_eff, 1.0);
        output_series(
            dy,
            &self.xdot,
            len_s,
            &self.inv_res[..self.p],
            &mut self.z,
            &mut self.z2,
            &mut self.cz,
            &mut self.coef[..self.p],
        );
        let mut fa = [0.0; MAX_AXES];
        let mut m3 = [0.0; MAX_AXES];
        for i in 0..self.p {
            self.coef[i][0] = self.output_counts(i, &self.x);
            m3[i] = third_derivative_bound(&self.coef[i]);
            fa[i] = self.coef[i][0] + self.noise_counts(i, self.t_ns);
        }
        // Exact end state: x <- Phi x + Gamma u over each power-of-two piece.
        self.x_end.copy_from(&self.x);
        for k in dy.pieces(len_ns) {
            let (phi, gamma) = dy.piece(k);
            self.z.gemv(1.0, phi, &self.x_end, 0.0);
            self.z.gemv(1.0, gamma, &self.u_eff, 1.0);
            core::mem::swap(&mut self.z, &mut self.x_end);
        }
        let mut y_end = [0.0; MAX_AXES];
        for i in 0..self.p {
            y_end[i] = self.output_counts(i, &self.x_end);
        }
        // Sub-intervals between noise grid points: the noise is linear on each.
        let t0 = self.t_ns;
        let t1 = t0 + len_ns;
        let (mut ta, mut sa) = (t0, 0.0);
        loop {
            let grid = self.noise.as_ref().map_or(u64::MAX, |n| n.next_t);
            let tb = t1.min(grid);
            let sb = if tb == t1 {
                1.0
            } else {
                (tb - t0) as f64 / len_ns as f64
            };
            for i in 0..self.p {
                let (na, nb) = (self.noise_counts(i, ta), self.noise_counts(i, tb));
                let n1 = (nb - na) / (sb - sa);
                let seg = Segment {
                    c: self.coef[i],
                    m3: m3[i],
                    n0: na - n1 * sa,
                    n1,
                    t0_ns: t0,
                    len_ns,
                };
                // End values: exact at the chunk end, the series inside it;
                // the grid value of the noise exactly in both cases.
                let fb = if tb == t1 {
                    y_end[i] + nb
                } else {
                    seg.poly(sb) + nb
                };
                self.enc[i].scan(&seg, sa, fa[i], sb, fb);
                fa[i] = fb;
            }
            if tb == grid
                && let Some(n) = &mut self.noise
            {
                n.advance();
            }
            if tb == t1 {
                break;
            }
            (ta, sa) = (tb, sb);
        }
        core::mem::swap(&mut self.x, &mut self.x_end);
        self.t_ns = t1;
    }

    /// `(C_i x + D_i u) / res_i`.
    fn output_counts(&self, i: usize, x: &DVector<f64>) -> f64 {
        self.output(i, x) * self.inv_res[i]
    }

    fn output(&self, i: usize, x: &DVector<f64>) -> f64 {
        let (c, d) = (&self.dynamics.c, &self.dynamics.d);
        let mut y = 0.0;
        for j in 0..self.n {
            y += c[(i, j)] * x[j];
        }
        for j in 0..self.m {
            y += d[(i, j)] * self.u_eff[j];
        }
        y
    }

    fn noise_counts(&self, i: usize, t_ns: u64) -> f64 {
        self.noise
            .as_ref()
            .map_or(0.0, |n| n.at(i, t_ns) * self.inv_res[i])
    }

    /// Measured position of output `i` now, in counts (before the floor).
    fn measured_counts(&self, i: usize) -> f64 {
        self.output_counts(i, &self.x) + self.noise_counts(i, self.t_ns)
    }

    /// True state and outputs at [`Plant::time_ns`]: `x`, `y = C x + D u`
    /// (noise-free, unquantised), `v = C (A x + B u)`, the commanded `u`, and
    /// `n_states`, `n_axes` (`u + d` in `y` and `v` when an input
    /// disturbance is configured; `u` stays the command). The header and `command_seq` are the caller's.
    pub fn truth(&self, out: &mut PlantTruth) {
        out.n_states = self.n as u32;
        out.n_axes = self.p.max(self.m) as u32;
        out.x = [0.0; shared_msgs::MAX_STATES];
        out.y = [0.0; MAX_AXES];
        out.v = [0.0; MAX_AXES];
        out.u = [0.0; MAX_AXES];
        out.x[..self.n].copy_from_slice(self.x.as_slice());
        out.u[..self.m].copy_from_slice(self.u.as_slice());
        let dy = &self.dynamics;
        for i in 0..self.p {
            out.y[i] = self.output(i, &self.x);
            let mut v = 0.0;
            for j in 0..self.n {
                let mut xd = 0.0;
                for l in 0..self.n {
                    xd += dy.a[(j, l)] * self.x[l];
                }
                for l in 0..self.m {
                    xd += dy.b[(j, l)] * self.u_eff[l];
                }
                v += dy.c[(i, j)] * xd;
            }
            out.v[i] = v;
        }
    }

    /// Current count per output (zero beyond the plant's outputs).
    pub fn counts(&self) -> [i64; MAX_AXES] {
        core::array::from_fn(|i| if i < self.p { self.enc[i].count } else { 0 })
    }

    /// Edges per output since the start (zero beyond the plant's outputs).
    pub fn edge_totals(&self) -> [u64; MAX_AXES] {
        core::array::from_fn(|i| {
            if i < self.p {
                self.enc[i].edge_total
            } else {
                0
            }
        })
    }

    /// Position the encoders see now, per output: the true output plus the
    /// position noise, in length units (the count is `floor` of it over the
    /// resolution).
    pub fn measured(&self) -> [f64; MAX_AXES] {
        core::array::from_fn(|i| {
            if i < self.p {
                self.measured_counts(i) / self.inv_res[i]
            } else {
                0.0
            }
        })
    }

    /// The true state.
    pub fn state(&self) -> &[f64] {
        self.x.as_slice()
    }

    /// Replace the true state (tests, fault injection); the counts follow
    /// at the next [`Plant::advance_to`] as a jump at its start time.
    ///
    /// # Panics
    /// If `x` does not have one entry per state.
    pub fn set_state(&mut self, x: &[f64]) {
        assert_eq!(x.len(), self.n, "set_state: one entry per state");
        self.x.copy_from_slice(x);
    }

    /// States, inputs, outputs.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.n, self.m, self.p)
    }

    /// The largest propagation chunk, ns (a power of two; see the
    /// `dynamics` module): longer steps are cut into such chunks.
    pub fn max_piece_ns(&self) -> u64 {
        1 << self.dynamics.log2_piece
    }
}
