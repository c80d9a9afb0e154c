//! `tools jitter [--duration S] [--load] [--until-stopped] [--histogram FILE]`:
//! the OS floor against the real controller loop, in one run.
//!
//! 1. **Floor**: a bare absolute-deadline sleep loop (`clock_nanosleep`
//!    `TIMER_ABSTIME`, the controller's period) with the controller's real-time
//!    settings (memory lock, `SCHED_FIFO` priority, CPU) for `S` seconds: the
//!    wake-up latency this machine gives at best.
//! 2. **Controller**: a real-time `tools launch` of the same length (both
//!    processes, real work): the controller's own wake-latency histogram.
//!
//! With `--load` a CPU and memory hog runs on every other CPU during both
//! phases. Both distributions (min, mean, percentiles, max), a text
//! histogram and the ratios controller/floor are printed (on a VM with
//! millisecond host pre-emptions the ratio, not the absolute figure, is what
//! carries from run to run).
//!
//! With `--until-stopped` the two phases alternate, `S` seconds each, until
//! Ctrl-C (SIGINT) or SIGTERM, and the figures cover every round, as
//! cyclictest and LinuxCNC's latency-test run until stopped. A signal also
//! ends a fixed-length run early; either way the table is still printed.
//! `--histogram FILE` writes the 1 us histogram in cyclictest's layout (one
//! line per microsecond: `latency_us floor controller`, then `#` totals); the
//! JSON report has it too (`histogram`).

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
    /// Controller configuration (default: `config/controller-<plant name>.toml`).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Bus domain of the controller phase.
    #[arg(long, default_value = "jitter")]
    pub domain: String,
    /// Also write the figures as JSON to this file.
    #[arg(long = "json", value_name = "FILE.json", alias = "report")]
    pub report: Option<PathBuf>,
    /// Alternate the two phases (--duration each) until Ctrl-C.
    #[arg(long)]
    pub until_stopped: bool,
    /// Write the 1 us histogram, one line per microsecond bin, to this file.
    #[arg(long, value_name = "FILE")]
    pub histogram: Option<PathBuf>,
}

/// One measured series over every round: the merged 1 us histogram and the
/// exact count, min, max and sum.
struct Series {
    hist: Box<LatencyHistogram>,
    count: u64,
    min: u64,
    max: u64,
    sum: f64,
}

impl Series {
    fn new() -> Self {
        Self {
            hist: LatencyHistogram::boxed(),
            count: 0,
            min: u64::MAX,
            max: 0,
            sum: 0.0,
        }
    }

    fn add_exact(&mut self, count: u64, min: u64, max: u64, mean: f64) {
        if count > 0 {
            self.count += count;
            self.min = self.min.min(min);
            self.max = self.max.max(max);
            self.sum += mean * count as f64;
        }
    }

    /// A floor phase.
    fn add(&mut self, h: &LatencyHistogram) {
        self.hist.merge(h);
        let s = h.summary();
        self.add_exact(s.count, s.min, s.max, s.mean);
    }

    /// A controller phase, from its report (`wake_latency_ns` and the
    /// `histograms.wake_latency_us` bins).
    fn add_report(&mut self, c: &serde_json::Value) {
        let h = &c["histograms"]["wake_latency_us"];
        for p in h["bins"].as_array().into_iter().flatten() {
            if let (Some(us), Some(n)) = (p[0].as_u64(), p[1].as_u64()) {
                for _ in 0..n {
                    self.hist.record(us * 1000);
                }
            }
        }
        for _ in 0..h["overflow"].as_u64().unwrap_or(0) {
            self.hist.record(u64::MAX / 2);
        }
        let w = &c["wake_latency_ns"];
        let u = |k: &str| w[k].as_u64().unwrap_or(0);
        self.add_exact(
            u("count"),
            u("min"),
            u("max"),
            w["mean"].as_f64().unwrap_or(0.0),
        );
    }

    /// Percentiles from the bins, min / max / mean exact.
    fn summary(&self) -> Summary {
        let mut s = self.hist.summary();
        if self.count > 0 {
            (s.count, s.min, s.max) = (self.count, self.min, self.max);
            s.mean = self.sum / self.count as f64;
        }
        s
    }
}

/// The histogram in cyclictest's layout: `latency_us floor controller` per
/// 1 us bin up to the largest non-empty one, then `#` totals (us).
pub fn histogram_text(
    floor: (&[(u64, u64)], u64, &Summary),
    ctrl: (&[(u64, u64)], u64, &Summary),
) -> String {
    let top = floor.0.iter().chain(ctrl.0).map(|b| b.0).max().unwrap_or(0);
    let count = |bins: &[(u64, u64)], us: u64| {
        bins.binary_search_by_key(&us, |b| b.0)
            .map_or(0, |i| bins[i].1)
    };
    let mut s = String::from(
        "# tools jitter: wake latency histogram, 1 us bins\n# latency_us floor controller\n",
    );
    for us in 0..=top {
        s += &format!(
            "{us:06} {:06} {:06}\n",
            count(floor.0, us),
            count(ctrl.0, us)
        );
    }
    let (fs, cs) = (floor.2, ctrl.2);
    let us = |ns: u64| (ns / 1000).to_string();
    let mean = |s: &Summary| format!("{:.1}", s.mean * 1e-3);
    for (name, f, c) in [
        ("Total", fs.count.to_string(), cs.count.to_string()),
        ("Min Latencies", us(fs.min), us(cs.min)),
        ("Avg Latencies", mean(fs), mean(cs)),
        ("Max Latencies", us(fs.max), us(cs.max)),
        (
            "Histogram Overflows",
            floor.1.to_string(),
            ctrl.1.to_string(),
        ),
    ] {
        s += &format!("# {name}: {f} {c}\n");
    }
    s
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

/// The floor: a bare absolute-deadline loop with the controller's settings,
/// for `duration_s` or until `stop`.
fn floor(
    req: RtRequest,
    period_ns: u64,
    duration_s: f64,
    stop: &'static AtomicBool,
) -> (Box<LatencyHistogram>, String) {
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
            if w.deadline_ns >= end || stop.load(Ordering::Relaxed) {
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
            allowed: "seconds, greater than 0 and at most 3600 (with --until-stopped: per round)"
                .into(),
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
    let stop = shared_msgs::rt::signals::install_stop_handlers();
    let hog = args.load.then(|| {
        let others: Vec<usize> = (0..online).filter(|c| Some(*c) != rt_cpu).collect();
        eprintln!("jitter: hog on CPU(s) {others:?}");
        Hog::start(&others)
    });
    let la = LaunchArgs {
        mode: Mode::Realtime,
        duration: args.duration,
        plant: Some(plant_path),
        controller: Some(ctrl_path),
        domain: args.domain.clone(),
        quiet: true,
        ..Default::default()
    };
    let (mut fl, mut ct) = (Series::new(), Series::new());
    let mut floor_rt = String::new();
    let (mut rounds, mut overruns, mut missed, mut allocations) = (0u64, 0u64, 0u64, 0u64);
    let mut failure = None;
    if args.until_stopped {
        eprintln!(
            "jitter: rounds of {} s floor + {} s controller until Ctrl-C",
            args.duration, args.duration
        );
    }
    while !stop.load(Ordering::Relaxed) {
        eprintln!("jitter: floor, {} s ...", args.duration);
        let (h, rt) = floor(req, period_ns, args.duration, stop);
        fl.add(&h);
        floor_rt = rt;
        if stop.load(Ordering::Relaxed) {
            break;
        }
        eprintln!(
            "jitter: controller (tools launch --mode realtime), {} s ...",
            args.duration
        );
        let report = match launch::launch(&la) {
            Ok(r) => r,
            Err((_, e)) => {
                failure = Some(e);
                break;
            }
        };
        let c = &report["controller"];
        ct.add_report(c);
        overruns += c["overruns"].as_u64().unwrap_or(0);
        missed += c["missed_ticks"].as_u64().unwrap_or(0);
        allocations = allocations.max(c["loop_allocations"].as_u64().unwrap_or(0));
        rounds += 1;
        if !args.until_stopped {
            break;
        }
    }
    if let Some(h) = hog {
        h.stop();
    }
    let interrupted = stop.load(Ordering::Relaxed);
    if let Some(e) = failure
        && (rounds == 0 || !interrupted)
    {
        return Err(e);
    }
    let (fs, cs) = (fl.summary(), ct.summary());
    let (fb, fo) = fl.hist.nonzero_bins();
    let (cb, co) = ct.hist.nonzero_bins();
    let row = |name: &str, f: f64, c: f64| {
        format!(
            "{name:<6} {:>10.1} {:>12.1} {:>8.2}\n",
            f * 1e-3,
            c * 1e-3,
            ratio(c, f)
        )
    };
    let mut out = format!(
        "jitter: {} s per phase, {rounds} round(s){}, period {} us, load: {}\nfloor real-time set-up: {floor_rt}\n\n",
        args.duration,
        if interrupted {
            " (stopped by a signal)"
        } else {
            ""
        },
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
    out += &row("min", fs.min as f64, cs.min as f64);
    out += &row("mean", fs.mean, cs.mean);
    out += &row("p50", fs.p50 as f64, cs.p50 as f64);
    out += &row("p99", fs.p99 as f64, cs.p99 as f64);
    out += &row("p99.9", fs.p999 as f64, cs.p999 as f64);
    out += &row("max", fs.max as f64, cs.max as f64);
    out += &format!(
        "samples {:>8} {:>12}   controller overruns {overruns} (missed ticks {missed}), loop allocations {allocations}\n\n",
        fs.count, cs.count,
    );
    out += &text_histogram(&buckets_of(&fb, fo), &buckets_of(&cb, co));
    print!("{out}");
    if let Some(path) = &args.histogram {
        std::fs::write(path, histogram_text((&fb, fo, &fs), (&cb, co, &cs))).map_err(|e| {
            LaunchError::Report {
                path: path.display().to_string(),
                reason: e.to_string(),
            }
        })?;
    }
    let r = |a: f64, b: f64| ratio(a, b);
    let json = serde_json::json!({
        "duration_s": args.duration,
        "until_stopped": args.until_stopped,
        "rounds": rounds,
        "interrupted": interrupted,
        "load": args.load,
        "period_ns": period_ns,
        "floor_ns": fs.to_json(),
        "controller_ns": cs.to_json(),
        "ratio": {
            "mean": r(cs.mean, fs.mean),
            "p50": r(cs.p50 as f64, fs.p50 as f64),
            "p99": r(cs.p99 as f64, fs.p99 as f64),
            "p999": r(cs.p999 as f64, fs.p999 as f64),
            "max": r(cs.max as f64, fs.max as f64),
        },
        "controller_overruns": overruns,
        "controller_missed_ticks": missed,
        "loop_allocations": allocations,
        "histogram": {
            "bin_us": 1,
            "floor": fb,
            "controller": cb,
            "overflow": {"floor": fo, "controller": co},
        },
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

    #[test]
    fn series_merge_rounds_and_the_histogram_file_has_one_line_per_us() {
        let mut s = Series::new();
        let mut h = LatencyHistogram::boxed();
        for ns in [1_500, 2_200, 2_900] {
            h.record(ns);
        }
        s.add(&h);
        let report = serde_json::json!({
            "wake_latency_ns": {"count": 2, "min": 4_100, "max": 30_000_000, "mean": 15_002_050.0},
            "histograms": {"wake_latency_us": {"bins": [[4, 1]], "overflow": 1}},
        });
        s.add_report(&report);
        let sum = s.summary();
        assert_eq!(
            (sum.count, sum.min, sum.max, sum.overflow),
            (5, 1_500, 30_000_000, 1)
        );
        assert!((sum.mean - (6_600.0 + 30_004_100.0) / 5.0).abs() < 1e-6);
        let (b, o) = s.hist.nonzero_bins();
        assert_eq!(b, vec![(1, 1), (2, 2), (4, 1)]);
        let text = histogram_text((&b, o, &sum), (&[(3, 7)], 0, &Summary::default()));
        let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(
            lines,
            [
                "000000 000000 000000",
                "000001 000001 000000",
                "000002 000002 000000",
                "000003 000000 000007",
                "000004 000001 000000"
            ]
        );
        assert!(text.contains("# Histogram Overflows: 1 0"), "{text}");
        assert!(text.contains("# Max Latencies: 30000 0"), "{text}");
    }
}
