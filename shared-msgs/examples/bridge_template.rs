//! A template hardware bridge: [`shared_msgs::bridge::run`] with a fake
//! device. Copy this file into a crate of your own (depending on
//! `shared-msgs` with feature `ipc`), replace `FakeStage` by your driver at
//! the places marked `DRIVER`, check it with `tools check-bridge`, and
//! launch the controller against it with `tools launch --bridge`:
//!
//! ```sh
//! cargo build --release -p shared-msgs --features ipc --example bridge_template
//! target/release/examples/bridge_template --plant config/maps.toml --domain bench &
//! cargo run --release -p tools -- check-bridge --domain bench --plant config/maps.toml
//! ```
//!
//! It takes sim-plant's arguments (`--plant FILE --mode realtime --domain
//! D`), so `tools launch --bridge target/release/examples/bridge_template`
//! starts it like sim-plant. The fake stage moves each output at a speed
//! proportional to its input (1 mm/s at the input limit) and latches an
//! edge at every count it crosses, at the exact time of the crossing.

use std::process::ExitCode;

use shared_msgs::bridge::{self, Device, DeviceError};
use shared_msgs::plant::PlantDescription;
use shared_msgs::rt::setup::{self, RtRequest};
use shared_msgs::{AxisFrame, Domain, Edge};

/// DRIVER: your hardware handle (the counter card, the DAC or the drive's
/// fieldbus connection) goes here instead of the simulated state.
struct FakeStage {
    resolution: Vec<f64>,
    /// m/s per input unit, per input.
    gain: Vec<f64>,
    position: Vec<f64>,
    drive: Vec<f64>,
    t_ns: u64,
}

impl FakeStage {
    /// DRIVER: open and configure the hardware here (map the card, set the
    /// counter's latch to the frame clock, enable the amplifier last).
    fn open(desc: &PlantDescription) -> Result<Self, DeviceError> {
        Ok(Self {
            resolution: desc.outputs.iter().map(|o| o.resolution).collect(),
            gain: desc.inputs.iter().map(|i| 1e-3 / i.limit).collect(),
            position: vec![0.0; desc.outputs.len()],
            drive: vec![0.0; desc.inputs.len()],
            t_ns: 0,
        })
    }
}

impl Device for FakeStage {
    fn start(&mut self, t0_ns: u64) {
        // DRIVER: arm the counter's latch on the frame clock; the first read
        // covers the time from `t0_ns`.
        self.t_ns = t0_ns;
    }

    fn read(&mut self, t_ns: u64, axes: &mut [AxisFrame]) -> Result<(), DeviceError> {
        // DRIVER: latch the counters at `t_ns` and read each axis's count
        // and its FIFO of edge times; convert the card's timer to
        // CLOCK_MONOTONIC (`shared_msgs::rt::clock::now_ns`) with an offset
        // measured at start-up.
        let dt = t_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        for (i, ax) in axes.iter_mut().enumerate() {
            let v = self.gain[i % self.gain.len()] * self.drive[i % self.drive.len()];
            let (res, x0) = (self.resolution[i], self.position[i]);
            let x1 = x0 + v * dt;
            let (c0, c1) = ((x0 / res).floor() as i64, (x1 / res).floor() as i64);
            let step = (c1 - c0).signum();
            let mut c = c0;
            while c != c1 {
                // Up from c at (c + 1) res, down from c at c res.
                let level = if step > 0 { c + 1 } else { c } as f64 * res;
                let t = self.t_ns + ((level - x0) / v * 1e9).max(0.0) as u64;
                c += step;
                ax.push_edge(Edge {
                    t_ns: t.min(t_ns),
                    count: c,
                });
            }
            ax.count = c1;
            self.position[i] = x1;
        }
        self.t_ns = t_ns;
        Ok(())
    }

    fn write(&mut self, u: &[f64]) -> Result<(), DeviceError> {
        // DRIVER: write `u` to the DAC (or the drive's set-point register).
        self.drive.copy_from_slice(u);
        Ok(())
    }

    fn safe(&mut self) {
        // DRIVER: zero the DAC and drop the amplifier's enable line.
        self.drive.fill(0.0);
    }
}

fn usage(msg: &str) -> ExitCode {
    eprintln!(
        "bridge_template: {msg}\nusage: bridge_template --plant FILE [--domain D] [--mode realtime] [--no-rt]"
    );
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let (mut plant, mut domain) = (None, Domain::DEFAULT.to_string());
    let mut rt = true;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--no-rt" {
            rt = false;
            continue;
        }
        match (a.as_str(), args.next()) {
            ("--plant", Some(v)) => plant = Some(v),
            ("--domain", Some(v)) => domain = v,
            ("--mode", Some(v)) if v == "realtime" => {}
            ("--mode", Some(v)) => {
                return usage(&format!(
                    "--mode {v}: a hardware bridge runs in real time only (allowed: realtime)"
                ));
            }
            (flag, _) => return usage(&format!("unexpected argument {flag:?}")),
        }
    }
    let Some(plant) = plant else {
        return usage("--plant FILE is required");
    };
    let desc = match PlantDescription::from_file(plant.as_ref()) {
        Ok(d) => d,
        Err(e) => return usage(&e.to_string()),
    };
    let domain = match Domain::new(&domain) {
        Ok(d) => d,
        Err(e) => return usage(&format!("--domain: {e}")),
    };
    shared_msgs::ipc::quiet_logs();
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    // Real-time set-up of the frame loop's thread, as sim-plant does it
    // (DRIVER: pick the CPU and priority of your machine; `fatal: true`
    // refuses to run without them).
    if rt {
        let req = RtRequest {
            lock_memory: true,
            fifo_priority: Some(70),
            cpu: Some(0),
            prefault_stack_bytes: 128 * 1024,
            fatal: false,
        };
        match setup::apply(&req) {
            Ok(r) => eprintln!("bridge_template: real-time set-up: {r}"),
            Err(e) => {
                eprintln!("bridge_template: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let mut stage = match FakeStage::open(&desc) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("bridge_template: cannot open the device: {e}");
            return ExitCode::FAILURE;
        }
    };
    match bridge::run(&desc, &domain, "bridge-template", &mut stage, stop) {
        Ok(stats) => {
            println!("{}", stats.to_json());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bridge_template: {e}");
            ExitCode::FAILURE
        }
    }
}
