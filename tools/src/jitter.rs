//! `tools jitter [--duration S] [--load]`: the OS floor against the real
//! controller loop, in one run.
//!
//! 1. **Floor**: a bare absolute-deadline sleep loop (`clock_nanosleep`
//!    `TIMER_ABSTIME`, the controller's period) with the controller's real-time
//!    settings (memory lock, `SCHED_FIFO` priority, CPU) for `S` seconds: the
//!    wake-up latency this machine gives at best.
//! 2. **Controller**: a real-time `tools launch` of the same length (both
//!    processes, real work): the controller's own wake-latency histogram.
//!
//! With `--load` a CPU and memory hog runs on every other CPU during both
//! phases. Both distributions, a text histogram and the ratios
//! controller/floor of p50, p99, p99.9 and max are printed (on a VM with
//! millisecond host pre-emptions the ratio, not the absolute figure, is what
//! carries from run to run).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use controller::config::ControllerConfig;
use controller::rt::clock::now_ns;
use controller::rt::setup::{self, RtRequest};
use controller::rt::stats::{LatencyHistogram, Summary};
use controller::rt::ticker::Ticker;
use shared_msgs::plant::PlantDescription;

use crate::launch::{self, LaunchArgs, LaunchError, Mode};
use crate::procs;

/// `tools jitter` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct JitterArgs {
    /// Length of each phase, s.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub duration: f64,
    /// Run a CPU and memory hog on every other CPU during both phases.
    #[arg(long)]
    pub load: bool,
    /// Plant description (default: config/maps.toml).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Controller configuration (default: config/controller-<plant name>.toml).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Bus domain of the controller phase.
    #[arg(long, default_value = "jitter")]
    pub domain: String,
    /// Also write the figures as JSON to this file.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
}

/// Bucket edges of the text histogram, us.
const EDGES_US: [u64; 12] = [
    0, 10, 20, 50, 100, 200, 500, 1_000, 2_000, 5_000, 10_000, 20_000,
];

fn bucket(us: u64) -> usize {
    EDGES_US.iter().rposition(|e| us >= *e).unwrap_or(0)
}

fn buckets_of(bins: &[(u64, u64)], overflow: u64) -> [u64; EDGES_US.len()] {
    let mut b = [0u64; EDGES_US.len()];
    for &(us, n) in bins {
        b[bucket(us)] += n;
    }
    b[EDGES_US.len() - 1] += overflow;
    b
}

fn label(i: usize) -> String {
    let f = |us: u64| {
        if us >= 1000 {
            format!("{} ms", us / 1000)
        } else {
            format!("{us} us")
        }
    };
    if i + 1 < EDGES_US.len() {
        format!("{:>6} - {:<6}", f(EDGES_US[i]), f(EDGES_US[i + 1]))
    } else {
        format!(">= {:<12}", f(EDGES_US[i]))
    }
}

/// Text histogram of two distributions side by side (log-width bars).
pub fn text_histogram(a: &[u64; EDGES_US.len()], b: &[u64; EDGES_US.len()]) -> String {
    let bar = |n: u64| {
        let w = if n == 0 {
            0
        } else {
            1 + (n as f64).log10().floor() as usize * 4
        };
        "#".repeat(w.min(30))
    };
    let mut s = format!(
        "{:<17} {:>9} {:<31} {:>9}\n",
        "wake latency", "floor", "", "controller"
    );
    for i in 0..EDGES_US.len() {
        if a[i] == 0 && b[i] == 0 {
            continue;
        }
        s += &format!(
            "{:<17} {:>9} {:<31} {:>9} {}\n",
            label(i),
            a[i],
            bar(a[i]),
            b[i],
            bar(b[i])
        );
    }
    s
}

struct Hog {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<u64>>,
}

impl Hog {
    fn start(cpus: &[usize]) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = cpus
            .iter()
            .map(|&cpu| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let _ = setup::pin_to_cpu(cpu);
                    // 16 MiB streamed with a cache-line stride: pressure on
                    // the shared caches and memory bus, not only the core.
                    let mut buf = vec![0u8; 16 << 20];
                    let mut acc = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        for i in (0..buf.len()).step_by(64) {
                            buf[i] = buf[i].wrapping_add(1);
                            acc = acc.wrapping_add(buf[i] as u64);
                        }
                    }
                    std::hint::black_box(acc)
                })
            })
            .collect();
        Self { stop, threads }
    }

    fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

/// The floor: a bare absolute-deadline loop with the controller's settings.
fn floor(req: RtRequest, period_ns: u64, duration_s: f64) -> (Box<LatencyHistogram>, String) {
    std::thread::spawn(move || {
        let rt = match setup::apply(&req) {
            Ok(r) => r.to_string(),
            Err(e) => e.to_string(),
        };
        let mut h = LatencyHistogram::boxed();
        let start = (now_ns() / period_ns + 2) * period_ns;
        let end = start + (duration_s * 1e9) as u64;
        let mut t = Ticker::new(period_ns, start);
        loop {
            let w = t.wait();
            if w.deadline_ns >= end {
                break;
            }
            h.record(w.latency_ns);
        }
        (h, rt)
    })
    .join()
    .expect("the floor thread does not panic")
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { f64::NAN }
}

/// Run the subcommand.
pub fn run(args: &JitterArgs) -> Result<(), LaunchError> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        return Err(LaunchError::Flag {
            flag: "duration",
            value: args.duration.to_string(),
            allowed: "seconds, greater than 0 and at most 3600".into(),
        });
    }
    let plant_path = match &args.plant {
        Some(p) => p.clone(),
        None => procs::config_file("plant description", "maps.toml")?,
    };
    let plant =
        PlantDescription::from_file(&plant_path).map_err(|e| LaunchError::File(e.to_string()))?;
    let ctrl_path = match &args.controller {
        Some(p) => p.clone(),
        None => launch::default_controller_for(&plant.name)?,
    };
    let cfg =
        ControllerConfig::from_file(&ctrl_path).map_err(|e| LaunchError::File(e.to_string()))?;
    let online = setup::online_cpus();
    let rt_cpu = cfg.rt.cpu.resolve(online);
    let req = RtRequest {
        fatal: false,
        ..cfg.rt.request(online)
    };
    let period_ns = cfg.loop_.period_ns();
    let hog = args.load.then(|| {
        let others: Vec<usize> = (0..online).filter(|c| Some(*c) != rt_cpu).collect();
        eprintln!("jitter: hog on CPU(s) {others:?}");
        Hog::start(&others)
    });
    eprintln!("jitter: floor, {} s ...", args.duration);
    let (floor_h, floor_rt) = floor(req, period_ns, args.duration);
    eprintln!(
        "jitter: controller (tools launch --mode realtime), {} s ...",
        args.duration
    );
    let la = LaunchArgs {
        mode: Mode::Realtime,
        duration: args.duration,
        plant: Some(plant_path),
        controller: Some(ctrl_path),
        domain: args.domain.clone(),
        quiet: true,
        ..Default::default()
    };
    let launched = launch::launch(&la);
    if let Some(h) = hog {
        h.stop();
    }
    let report = match launched {
        Ok(r) => r,
        Err((_, e)) => return Err(e),
    };
    let c = &report["controller"];
    let cs = |k: &str| c["wake_latency_ns"][k].as_f64().unwrap_or(f64::NAN);
    let fs: Summary = floor_h.summary();
    let (fb, fo) = floor_h.nonzero_bins();
    let cbins: Vec<(u64, u64)> = c["histograms"]["wake_latency_us"]["bins"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|p| Some((p[0].as_u64()?, p[1].as_u64()?)))
                .collect()
        })
        .unwrap_or_default();
    let co = c["histograms"]["wake_latency_us"]["overflow"]
        .as_u64()
        .unwrap_or(0);
    let row = |name: &str, f: f64, k: &str| {
        let cv = cs(k);
        format!(
            "{name:<6} {:>10.1} {:>12.1} {:>8.2}\n",
            f * 1e-3,
            cv * 1e-3,
            ratio(cv, f)
        )
    };
    let mut out = format!(
        "jitter: {} s per phase, period {} us, load: {}\nfloor real-time set-up: {floor_rt}\n\n",
        args.duration,
        period_ns / 1000,
        if args.load {
            "CPU+memory hog on the other CPU(s)"
        } else {
            "none"
        }
    );
    out += &format!(
        "{:<6} {:>10} {:>12} {:>8}\n",
        "us", "floor", "controller", "ratio"
    );
    out += &row("min", fs.min as f64, "min");
    out += &row("p50", fs.p50 as f64, "p50");
    out += &row("p99", fs.p99 as f64, "p99");
    out += &row("p99.9", fs.p999 as f64, "p999");
    out += &row("max", fs.max as f64, "max");
    out += &format!(
        "samples {:>8} {:>12}   controller overruns {} (missed ticks {}), loop allocations {}\n\n",
        fs.count,
        c["wake_latency_ns"]["count"],
        c["overruns"],
        c["missed_ticks"],
        c["loop_allocations"]
    );
    out += &text_histogram(&buckets_of(&fb, fo), &buckets_of(&cbins, co));
    print!("{out}");
    let json = serde_json::json!({
        "duration_s": args.duration,
        "load": args.load,
        "period_ns": period_ns,
        "floor_ns": fs.to_json(),
        "controller_ns": c["wake_latency_ns"],
        "ratio": {
            "p50": ratio(cs("p50"), fs.p50 as f64),
            "p99": ratio(cs("p99"), fs.p99 as f64),
            "p999": ratio(cs("p999"), fs.p999 as f64),
            "max": ratio(cs("max"), fs.max as f64),
        },
        "controller_overruns": c["overruns"],
        "controller_missed_ticks": c["missed_ticks"],
        "loop_allocations": c["loop_allocations"],
    });
    if let Some(path) = &args.report {
        launch::write_report(path, &json)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_cover_every_latency_and_the_overflow() {
        let b = buckets_of(&[(0, 5), (9, 1), (10, 2), (750, 1), (30_000, 1)], 4);
        assert_eq!(b[0], 6);
        assert_eq!(b[1], 2);
        assert_eq!(b[bucket(750)], 1);
        assert_eq!(b[EDGES_US.len() - 1], 5);
        let text = text_histogram(&b, &b);
        assert!(text.contains("500 us - 1 ms"), "{text}");
        assert!(text.lines().count() == 5, "{text}");
    }
}
