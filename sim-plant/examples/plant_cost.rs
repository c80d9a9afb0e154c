//! Cost of the plant emulation per simulated second, per preset and motion:
//! `cargo run --release -p sim-plant --example plant_cost`.
//!
//! Prints the median over 5 runs of the wall time per simulated second at
//! 10 kHz frames (100 us steps, irregular by +-20 %), with the edge rate.
//! A ratio below 1 means the emulation keeps up with real time on this core;
//! the VM has host pre-emptions, so compare rows of one run, not runs.

use std::path::PathBuf;
use std::time::Instant;

use shared_msgs::EncoderFrame;
use shared_msgs::plant::PlantDescription;
use sim_plant::Plant;

fn run(desc: &PlantDescription, drive: f64, seconds: f64) -> (f64, u64) {
    let mut plant = Plant::new(desc).unwrap();
    let (_, m, p) = plant.dims();
    let limits: Vec<f64> = desc.inputs.iter().map(|i| i.limit).collect();
    let mut frame = EncoderFrame::default();
    let mut t = 0u64;
    let mut k = 0u64;
    let start = Instant::now();
    while (t as f64) < seconds * 1e9 {
        t += 80_000 + (k * 7919) % 40_000;
        k += 1;
        let u: Vec<f64> = (0..m)
            .map(|j| {
                drive
                    * limits[j]
                    * (2.0 * std::f64::consts::PI * 5.0 * t as f64 * 1e-9 + j as f64).sin()
            })
            .collect();
        plant.set_input(&u);
        for a in &mut frame.axes {
            a.clear_edges();
        }
        plant.advance_to(t, &mut frame);
    }
    let wall = start.elapsed().as_secs_f64();
    let edges: u64 = plant.edge_totals()[..p].iter().sum();
    (wall / seconds, (edges as f64 / seconds) as u64)
}

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config");
    println!(
        "{:<12} {:<28} {:>12} {:>14}",
        "preset", "case", "wall/sim s", "edges/s"
    );
    for name in ["maps", "pilm", "pilm-coarse"] {
        let base = PlantDescription::from_file(&dir.join(format!("{name}.toml"))).unwrap();
        println!(
            "{name}: propagation chunks of {} ns",
            Plant::new(&base).unwrap().max_piece_ns()
        );
        let mut quiet = base.clone();
        quiet.sim.position_noise = 0.0;
        quiet.sim.timestamp_jitter_ns = 0.0;
        for (case, desc, drive) in [
            ("at rest, preset noise", &base, 0.0),
            ("at rest, no noise", &quiet, 0.0),
            ("5 Hz drive 1% limit, noise", &base, 0.01),
            ("5 Hz drive 10% limit, noise", &base, 0.1),
        ] {
            let mut r: Vec<(f64, u64)> = (0..5).map(|_| run(desc, drive, 0.2)).collect();
            r.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (ratio, edges) = r[2];
            println!("{name:<12} {case:<28} {ratio:>12.4} {edges:>14}");
        }
    }
}
