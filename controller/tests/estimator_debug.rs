mod common;
use common::*;
use controller::estimator::*;
#[test]
fn dbg() {
    let kind = EstimatorKind::from_name(&std::env::var("K").unwrap_or("event_based".into())).unwrap();
    let v: f64 = std::env::var("V").map(|s| s.parse().unwrap()).unwrap_or(0.15);
    let plant = double_integrator(1e-6);
    let cfg = EstimatorConfig { disturbance_sigma: Some(0.5), ..EstimatorConfig::of(kind) };
    let mut est = build(&cfg, &plant).unwrap();
    let vv = v * 1e-3;
    let mut enc = AnalyticEncoder::new(vec![Box::new(move |t| 0.3e-6 + vv * t)], vec![1e-6]);
    let s = run(est.as_mut(), &mut enc, 60, &|_| vec![0.0]);
    for x in &s { println!("{:.3} y {:.3} yh {:.3} v {:.4} vh {:.4} st {}", x.t*1e3, x.y[0]*1e6, x.est.position[0]*1e6, x.v[0]*1e3, x.est.velocity[0]*1e3, x.est.status); }
}
