//! Zero heap allocations per tick for every estimator (update and
//! apply_input), on the pilm preset's size (6 estimator states, 2 inputs, 2
//! encoders) and on a single axis, with edges every tick.

mod common;

use common::{AnalyticEncoder, TICK_NS, double_integrator};
use controller::alloc_count::count_allocations;
use controller::estimator::CoarseGain;
use controller::estimator::{EdgeBatch, Estimate, EstimatorConfig, EstimatorKind, build};
use shared_msgs::plant::PlantDescription;

#[global_allocator]
static ALLOC: controller::alloc_count::CountingAllocator =
    controller::alloc_count::CountingAllocator;

fn pilm() -> PlantDescription {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/pilm-coarse.toml");
    PlantDescription::from_file(&path).unwrap()
}

fn check(desc: &PlantDescription, enc: &mut AnalyticEncoder) {
    let p = desc.outputs.len();
    // Every kind with its defaults, then the other coarse-observer gains and
    // two disturbance states per input.
    let mut configs: Vec<EstimatorConfig> = EstimatorKind::ALL
        .iter()
        .map(|k| EstimatorConfig::of(*k))
        .collect();
    for gain in [CoarseGain::Position, CoarseGain::Covariance] {
        configs.push(EstimatorConfig {
            coarse_gain: Some(gain),
            ..EstimatorConfig::of(EstimatorKind::ContinuityPosVelR3)
        });
    }
    configs.push(EstimatorConfig {
        disturbance_order: Some(2),
        ..EstimatorConfig::of(EstimatorKind::ContinuityPosVel)
    });
    for cfg in configs {
        let kind = cfg.kind;
        let mut est = build(&cfg, desc).unwrap();
        let mut batch = EdgeBatch::default();
        let mut out = Estimate::default();
        est.reset(0, enc.counts());
        let u = vec![0.01; desc.inputs.len()];
        let mut total = 0;
        let mut edges = 0;
        for k in 1..=300u64 {
            let t_ns = k * TICK_NS;
            enc.advance(t_ns, &mut batch);
            edges += (0..p).map(|i| batch.edges[i].len()).sum::<usize>();
            let (n, ()) = count_allocations(|| {
                est.update(t_ns, &batch, &mut out);
                est.apply_input(t_ns, &u);
            });
            // Warm-up ticks count too: nothing is allocated lazily.
            total += n;
        }
        assert!(
            edges > 300,
            "{}: the run must exercise edges ({edges})",
            kind.name()
        );
        assert_eq!(
            total,
            0,
            "{}: {total} allocations in 300 ticks",
            kind.name()
        );
    }
}

#[test]
fn no_estimator_allocates_per_tick_on_the_pilm_size() {
    let desc = pilm();
    let res = desc.outputs[0].resolution;
    let mut enc = AnalyticEncoder::new(
        vec![
            Box::new(move |t: f64| 3.0 * res * (t * 40.0).sin() * 1e3 * t),
            Box::new(move |t: f64| 2.0 * res * (t * 31.0).sin() * 1e3 * t),
        ],
        vec![res, res],
    );
    check(&desc, &mut enc);
}

#[test]
fn no_estimator_allocates_per_tick_on_one_axis() {
    let desc = double_integrator(1e-6);
    let mut enc = AnalyticEncoder::new(vec![Box::new(|t: f64| 3e-3 * t + 0.2 * t * t)], vec![1e-6]);
    check(&desc, &mut enc);
}
