//! The four parts of section 2.7, each a set of lockstep runs
//! ([`super::sim::simulate`]) reduced to its report: the speed sweep (figures
//! 2.9-2.12), the continuity order (table 2.3), the closed loop (figures
//! 2.13-2.14) and the quantization sweep (figures 2.15-2.16).

use std::collections::BTreeMap;

use controller::estimator::EstimatorConfig;
use controller::estimator::EstimatorKind;
use controller::estimator::continuity::ContinuityR;
use indicatif::ProgressBar;

use super::metrics::{flat, push_speed, rms_diff, tracking_rms, vel_rms};
use super::report::{ClosedLoop, Metrics, OrderRow, OrderVariant, QuantizationSweep};
use super::sim::{Feedback, SpeedTraces, Trace, run_estimators};
use super::{CLOSED_LOOP_SPEED_UM_PER_MS, ORDER_SPEED_UM_PER_MS, SWEEP, Setup, SubcountError};

/// Every [`SWEEP`] estimator on the PID closed on the 5 nm encoder at each
/// of `speeds`: the metrics per estimator name and each speed's trace.
pub fn speed_sweep(
    setup: &Setup,
    speeds: &[f64],
    ticks: u64,
    pb: &ProgressBar,
) -> Result<(BTreeMap<String, Metrics>, SpeedTraces), SubcountError> {
    let cfgs: Vec<EstimatorConfig> = SWEEP.iter().map(|k| setup.estimator(*k)).collect();
    let mut estimators: BTreeMap<String, Metrics> = SWEEP
        .iter()
        .map(|k| (k.name().to_string(), Metrics::default()))
        .collect();
    let p = setup.model.outputs.len();
    let mut traces = Vec::new();
    for &speed in speeds {
        pb.set_message(format!("speed {speed} um/ms"));
        let (_, tr) = run_estimators(setup, &cfgs, Feedback::Fine, speed, ticks)?;
        for (j, kind) in SWEEP.iter().enumerate() {
            let m = estimators
                .get_mut(kind.name())
                .expect("every kind has an entry");
            push_speed(m, &tr, j, p);
        }
        traces.push((speed, tr));
        pb.inc(1);
    }
    Ok((estimators, traces))
}

/// Table 2.3 (one trigger, `R` as given, no relaxation) on the
/// translational element (as the dissertation) and on the full plant, with
/// 1, 0 and 2 disturbance states per input, `R = 0` rows first.
pub fn continuity_orders(setup: &Setup, ticks: u64) -> Result<Vec<OrderVariant>, SubcountError> {
    let siso = setup.translational_element();
    let mut variants = Vec::new();
    for (plant, s) in [("translational", siso.as_ref()), ("mimo", Some(setup))] {
        let Some(s) = s else { continue };
        for r in [ContinuityR::Fixed, ContinuityR::Covariance] {
            for disturbance_order in [1, 0, 2] {
                variants.push(continuity_order(s, plant, disturbance_order, r, ticks)?);
            }
        }
    }
    Ok(variants)
}

/// Table 2.3 on one setup: orders 1 to 3, one trigger, every noise term
/// zero, at [`ORDER_SPEED_UM_PER_MS`].
fn continuity_order(
    setup: &Setup,
    plant: &str,
    disturbance_order: usize,
    r: ContinuityR,
    ticks: u64,
) -> Result<OrderVariant, SubcountError> {
    let cfgs: Vec<EstimatorConfig> = (1..=3)
        .map(|o| EstimatorConfig {
            order: Some(o),
            disturbance: disturbance_order > 0,
            disturbance_order: Some(disturbance_order.max(1)),
            edge_sigma: Some(0.0),
            edge_noise: Some(0.0),
            continuity_sigma: Some([0.0; 3]),
            continuity_r: Some(r),
            ..setup.estimator(EstimatorKind::ContinuityPosVel)
        })
        .collect();
    let speed = ORDER_SPEED_UM_PER_MS;
    let (_, tr) = run_estimators(setup, &cfgs, Feedback::Fine, speed, ticks)?;
    let p = setup.model.outputs.len();
    let res_um = setup.model.outputs[0].resolution * 1e6;
    let rows = (0..3)
        .map(|j| {
            let [y, yh, _, _] = flat(&tr, j, p);
            OrderRow {
                order: j + 1,
                pos_rms_counts: rms_diff(&y, &yh) / res_um,
                diverged: tr.divergences[j] > 0,
                divergences: tr.divergences[j],
                singular: tr.singular[j],
            }
        })
        .collect();
    let (n, m, _) = setup.model.dims();
    Ok(OrderVariant {
        plant: plant.into(),
        disturbance_order,
        r: match r {
            ContinuityR::Fixed => "zero",
            ContinuityR::Covariance => "covariance",
        },
        states: n + disturbance_order * m,
        rows,
    })
}

/// The PID closed on estimator `fb` of `[quantized, continuity_pos_vel]`
/// at [`CLOSED_LOOP_SPEED_UM_PER_MS`].
fn closed(setup: &Setup, fb: usize, ticks: u64) -> Result<Trace, SubcountError> {
    let cfgs = [
        setup.estimator(EstimatorKind::Quantized),
        setup.estimator(EstimatorKind::ContinuityPosVel),
    ];
    let speed = CLOSED_LOOP_SPEED_UM_PER_MS;
    let (_, tr) = run_estimators(setup, &cfgs, Feedback::Estimator(fb), speed, ticks)?;
    Ok(tr)
}

/// Figures 2.13-2.14: the PID on the quantized count, on
/// `continuity_pos_vel` and on the 5 nm encoder; the first two traces are
/// returned for the plots.
pub fn closed_loop(
    setup: &Setup,
    ticks: u64,
    pb: &ProgressBar,
) -> Result<(ClosedLoop, Trace, Trace), SubcountError> {
    let p = setup.model.outputs.len();
    pb.set_message("closed loop");
    let cl_q = closed(setup, 0, ticks)?;
    pb.inc(1);
    let cl_e = closed(setup, 1, ticks)?;
    pb.inc(1);
    let quantized = [setup.estimator(EstimatorKind::Quantized)];
    let speed = CLOSED_LOOP_SPEED_UM_PER_MS;
    let (_, cl_f) = run_estimators(setup, &quantized, Feedback::Fine, speed, ticks)?;
    let (q_rms, e_rms) = (tracking_rms(&cl_q, p), tracking_rms(&cl_e, p));
    let report = ClosedLoop {
        quantized_rms: q_rms,
        estimated_rms: e_rms,
        ratio: e_rms / q_rms,
        fine_rms: tracking_rms(&cl_f, p),
        unit: "um",
        speed_um_per_ms: CLOSED_LOOP_SPEED_UM_PER_MS,
    };
    Ok((report, cl_q, cl_e))
}

/// Figures 2.15-2.16: the closed loops of [`closed_loop`] with every
/// encoder at each of `resolutions_um`.
pub fn quantization_sweep(
    setup: &Setup,
    resolutions_um: &[f64],
    ticks: u64,
    pb: &ProgressBar,
) -> Result<QuantizationSweep, SubcountError> {
    let p = setup.model.outputs.len();
    let mut qs = QuantizationSweep {
        speed_um_per_ms: CLOSED_LOOP_SPEED_UM_PER_MS,
        ..Default::default()
    };
    for &res_um in resolutions_um {
        pb.set_message(format!("resolution {res_um} um"));
        let d = setup.with_resolution(res_um * 1e-6);
        let tq = closed(&d, 0, ticks)?;
        pb.inc(1);
        let te = closed(&d, 1, ticks)?;
        pb.inc(1);
        qs.resolution_um.push(res_um);
        qs.quantized_rms.push(tracking_rms(&tq, p));
        qs.estimated_rms.push(tracking_rms(&te, p));
        qs.quantized_vel_rms.push(vel_rms(&tq, 0, p));
        qs.estimated_vel_rms.push(vel_rms(&te, 1, p));
    }
    Ok(qs)
}
