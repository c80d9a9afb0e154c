//! One lockstep run of section 2.7's set-up: the emulated stage (the
//! sim-plant library), every estimator on the coarse encoder edges and the
//! applied input, and the table 2.2 PID closed on the 5 nm encoder or on
//! one estimator, tracking the triangle of figure 2.10.

use controller::estimator::{EdgeBatch, Estimate, Estimator, EstimatorConfig, build, status};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{EncoderFrame, MAX_AXES, PlantTruth};
use sim_plant::Plant;

use super::{FINE_RESOLUTION, RAMP_S, Setup, SubcountError, TICK_NS};

/// Triangle between 0 and `amplitude`, each ramp [`RAMP_S`] long
/// (figure 2.10).
#[derive(Clone, Copy, Debug)]
pub struct Triangle {
    amplitude: f64,
}

impl Triangle {
    /// The triangle whose ramps run at `speed_um_per_ms`.
    pub fn at_speed(speed_um_per_ms: f64) -> Self {
        // um/ms is mm/s.
        Self {
            amplitude: speed_um_per_ms * 1e-3 * RAMP_S,
        }
    }

    /// The reference at `t` s.
    pub fn at(&self, t: f64) -> f64 {
        let phase = (t / RAMP_S).rem_euclid(2.0);
        let f = if phase < 1.0 { phase } else { 2.0 - phase };
        self.amplitude * f
    }
}

/// What the PID is closed on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Feedback {
    /// The truth quantized to [`FINE_RESOLUTION`].
    Fine,
    /// The estimator at this index.
    Estimator(usize),
}

/// Everything one run recorded, per tick.
#[derive(Debug, Default)]
pub struct Trace {
    /// Tick time, s.
    pub t: Vec<f64>,
    /// Reference, m.
    pub r: Vec<f64>,
    /// True position per output, m.
    pub y: Vec<[f64; MAX_AXES]>,
    /// True velocity per output, m/s.
    pub v: Vec<[f64; MAX_AXES]>,
    /// Per estimator, its estimate per tick.
    pub est: Vec<Vec<Estimate>>,
    /// Per estimator, ticks flagged diverged.
    pub divergences: Vec<u64>,
    /// Per estimator, ticks on which a divergence was contained by the
    /// fallback (not a restart).
    pub fallbacks: Vec<u64>,
    /// Per estimator, ticks with a correction skipped as singular.
    pub singular: Vec<u64>,
    /// Per estimator, wall time of each `update` + `apply_input`, ns.
    pub compute_ns: Vec<Vec<u64>>,
}

impl Trace {
    fn new(estimators: usize, ticks: u64) -> Self {
        Self {
            est: vec![Vec::with_capacity(ticks as usize); estimators],
            divergences: vec![0; estimators],
            fallbacks: vec![0; estimators],
            singular: vec![0; estimators],
            compute_ns: vec![Vec::with_capacity(ticks as usize); estimators],
            ..Default::default()
        }
    }
}

/// The speed sweep's run per speed: `(speed um/ms, trace)`.
pub type SpeedTraces = Vec<(f64, Trace)>;

/// Build one estimator per configuration on `desc`.
pub fn build_all(
    kinds: &[EstimatorConfig],
    desc: &PlantDescription,
) -> Result<Vec<Box<dyn Estimator>>, SubcountError> {
    kinds
        .iter()
        .map(|c| build(c, desc).map_err(SubcountError::from))
        .collect()
}

/// Build the estimators of `cfgs` on the model and run them on the
/// triangle at `speed_um_per_ms` with the PID closed on `feedback`.
pub fn run_estimators(
    setup: &Setup,
    cfgs: &[EstimatorConfig],
    feedback: Feedback,
    speed_um_per_ms: f64,
    ticks: u64,
) -> Result<(Vec<Box<dyn Estimator>>, Trace), SubcountError> {
    let mut ests = build_all(cfgs, &setup.model)?;
    let tri = Triangle::at_speed(speed_um_per_ms);
    let tr = simulate(setup, &mut ests, feedback, tri, ticks)?;
    Ok((ests, tr))
}

/// One lockstep run: the emulated stage, the estimators (on the model), the
/// PID, `ticks` ticks.
pub fn simulate(
    setup: &Setup,
    ests: &mut [Box<dyn Estimator>],
    feedback: Feedback,
    tri: Triangle,
    ticks: u64,
) -> Result<Trace, SubcountError> {
    let desc = &setup.model;
    let p = desc.outputs.len();
    let mut plant = Plant::new(&setup.stage)?;
    let mut frame = EncoderFrame::default();
    let mut truth = PlantTruth::default();
    let mut batch = EdgeBatch {
        n_axes: p,
        ..Default::default()
    };
    let counts = plant.counts();
    batch.counts[..p].copy_from_slice(&counts[..p]);
    for e in ests.iter_mut() {
        e.reset(0, &counts[..p]);
        e.apply_input(0, &vec![0.0; desc.inputs.len()]);
    }
    let frame_ns = (1e9 / setup.stage.sim.frame_rate_hz).round().max(1.0) as u64;
    let mut pid = setup.pid()?;
    let mut u = [0.0; MAX_AXES];
    let mut tr = Trace::new(ests.len(), ticks);
    // One output for every update of the run, as the daemon keeps one.
    let mut out = Estimate::default();
    for k in 1..=ticks {
        let t_ns = k * TICK_NS;
        let t = t_ns as f64 * 1e-9;
        read_frames(&mut plant, &mut frame, &mut batch, t_ns, frame_ns);
        plant.truth(&mut truth);
        update(ests, t_ns, &batch, &mut out, &mut tr);
        let r = tri.at(t);
        let err = errors(setup, ests, feedback, &tr, &truth, r, t)?;
        // The plant clamps to the input limits like the amplifier (and the
        // daemon) does.
        pid.step(&err[..p], &mut u[..p]);
        plant.set_input(&u[..desc.inputs.len()]);
        for e in ests.iter_mut() {
            e.apply_input(t_ns, plant.input());
        }
        record(&mut tr, t, r, &truth, p);
    }
    Ok(tr)
}

/// Advance the plant to `t_ns` one encoder frame (`frame_ns`, the stage's
/// `sim.frame-rate-hz`) at a time and gather every frame's edges into
/// `batch`, as the daemon does: one frame per tick would hold only
/// [`shared_msgs::MAX_EDGES`] edges, which a fine encoder at speed exceeds.
fn read_frames(
    plant: &mut Plant,
    frame: &mut EncoderFrame,
    batch: &mut EdgeBatch,
    t_ns: u64,
    frame_ns: u64,
) {
    batch.clear();
    let mut t = plant.time_ns();
    while t < t_ns {
        t = (t + frame_ns).min(t_ns);
        for a in frame.axes.iter_mut() {
            a.clear_edges();
        }
        plant.advance_to(t, frame);
        for i in 0..batch.n_axes {
            let a = &frame.axes[i];
            for e in a.edges() {
                batch.push(i, *e);
            }
            batch.counts[i] = a.count;
            batch.overflow[i] |= a.overflow != 0;
        }
    }
    batch.frame_t_ns = t_ns;
}

/// Every estimator's update on the tick's edges, timed and recorded.
fn update(
    ests: &mut [Box<dyn Estimator>],
    t_ns: u64,
    batch: &EdgeBatch,
    out: &mut Estimate,
    tr: &mut Trace,
) {
    for (j, e) in ests.iter_mut().enumerate() {
        let t0 = std::time::Instant::now();
        e.update(t_ns, batch, out);
        tr.compute_ns[j].push(t0.elapsed().as_nanos() as u64);
        if out.status & status::DIVERGED != 0 {
            tr.divergences[j] += 1;
        }
        if out.status & status::FALLBACK != 0 {
            tr.fallbacks[j] += 1;
        }
        if out.status & status::SINGULAR != 0 {
            tr.singular[j] += 1;
        }
        tr.est[j].push(*out);
    }
}

/// The PID's error per axis on `feedback`; stops the run when the true
/// position leaves the stroke.
fn errors(
    setup: &Setup,
    ests: &[Box<dyn Estimator>],
    feedback: Feedback,
    tr: &Trace,
    truth: &PlantTruth,
    r: f64,
    t: f64,
) -> Result<[f64; MAX_AXES], SubcountError> {
    let desc = &setup.model;
    let mut err = [0.0; MAX_AXES];
    for (i, out) in desc.outputs.iter().enumerate() {
        let meas = match feedback {
            Feedback::Fine => (truth.y[i] / FINE_RESOLUTION).floor() * FINE_RESOLUTION,
            Feedback::Estimator(j) => tr.est[j].last().expect("updated this tick").position[i],
        };
        err[i] = r - meas;
        let true_err = r - truth.y[i];
        if !true_err.is_finite() || true_err.abs() > 1e-3 + 10.0 * out.resolution {
            return Err(SubcountError::Unstable {
                name: desc.name.clone(),
                feedback: match feedback {
                    Feedback::Fine => "5 nm encoder".into(),
                    Feedback::Estimator(j) => ests[j].name().into(),
                },
                error_m: true_err,
                t_s: t,
            });
        }
    }
    Ok(err)
}

/// The tick's time, reference and truth.
fn record(tr: &mut Trace, t: f64, r: f64, truth: &PlantTruth, p: usize) {
    tr.t.push(t);
    tr.r.push(r);
    let mut y = [0.0; MAX_AXES];
    let mut v = [0.0; MAX_AXES];
    y[..p].copy_from_slice(&truth.y[..p]);
    v[..p].copy_from_slice(&truth.v[..p]);
    tr.y.push(y);
    tr.v.push(v);
}
