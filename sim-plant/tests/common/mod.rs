//! Helpers shared by the sim-plant integration tests.
#![allow(dead_code)]

pub mod bus;

use nalgebra::DMatrix;
use shared_msgs::plant::{InputSpec, OutputSpec, PlantDescription, SimSettings, StateSpace};
use shared_msgs::{Edge, EncoderFrame, Header, Source};
use sim_plant::Plant;

/// A description from row-major matrices.
pub fn desc(
    a: &[&[f64]],
    b: &[&[f64]],
    c: &[&[f64]],
    res: &[f64],
    limit: f64,
    sim: SimSettings,
) -> PlantDescription {
    let mat = |rows: &[&[f64]]| DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j]);
    let (a, b, c) = (mat(a), mat(b), mat(c));
    let (p, m) = (c.nrows(), b.ncols());
    let d = PlantDescription {
        name: "test".into(),
        length_unit: "m".into(),
        input_unit: "V".into(),
        model: StateSpace {
            a,
            b,
            c,
            d: DMatrix::zeros(p, m),
        },
        inputs: (0..m)
            .map(|j| InputSpec {
                name: format!("u{j}"),
                limit,
            })
            .collect(),
        outputs: res
            .iter()
            .enumerate()
            .map(|(i, &r)| OutputSpec {
                name: format!("y{i}"),
                resolution: r,
                max_velocity: None,
            })
            .collect(),
        sim,
    };
    d.validate().unwrap();
    d
}

/// Double integrator `y'' = g u` with one encoder of `res`, starting at
/// `y0` with velocity `v0`.
pub fn double_integrator(res: f64, g: f64, y0: f64, v0: f64, sim: SimSettings) -> PlantDescription {
    let sim = SimSettings {
        initial_state: vec![y0, v0],
        ..sim
    };
    desc(
        &[&[0.0, 1.0], &[0.0, 0.0]],
        &[&[0.0], &[g]],
        &[&[1.0, 0.0]],
        &[res],
        10.0,
        sim,
    )
}

/// Advance through `times` (absolute, increasing), one frame each; every
/// frame must validate and continue the previous one's count. Returns the
/// frames.
pub fn run_frames(plant: &mut Plant, times: &[u64]) -> Vec<EncoderFrame> {
    let (_, _, p) = plant.dims();
    let mut prev_counts = plant.counts();
    let mut frames = Vec::new();
    for (seq, &t) in times.iter().enumerate() {
        let mut f = EncoderFrame {
            header: Header::new(Source::SimPlant, 1, seq as u64, t),
            ..Default::default()
        };
        let t_start = plant.time_ns();
        plant.advance_to(t, &mut f);
        assert_eq!(f.validate(p), Ok(()), "frame at {t}");
        for i in 0..p {
            let a = &f.axes[i];
            assert_eq!(a.count, plant.counts()[i]);
            if let Some(first) = a.edges().first() {
                assert!(first.t_ns >= t_start, "edge before the step start");
                if a.overflow == 0 {
                    assert_eq!(
                        (first.count - prev_counts[i]).abs(),
                        1,
                        "count chain broken"
                    );
                }
            } else {
                assert_eq!(a.count, prev_counts[i], "count moved without an edge");
            }
        }
        prev_counts = plant.counts();
        frames.push(f);
    }
    frames
}

/// All edges of axis `i`, in order (frames without overflow).
pub fn edges(frames: &[EncoderFrame], i: usize) -> Vec<Edge> {
    frames
        .iter()
        .flat_map(|f| f.axes[i].edges().to_vec())
        .collect()
}

/// Irregular frame times: steps from `lo` to `hi` ns, deterministic.
pub fn irregular_times(t_end: u64, lo: u64, hi: u64) -> Vec<u64> {
    let mut t = 0;
    let mut times = Vec::new();
    let mut s = 12345u64;
    while t < t_end {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        t = (t + lo + (s >> 33) % (hi - lo + 1)).min(t_end);
        times.push(t);
    }
    times
}
