//! `tools replay FILE`: run the controller's own loop code on the inputs of a
//! flight recording (`controller --flight`, `tools launch --flight`) and say
//! whether the commands come out bit-identical; with `--controller
//! OTHER.toml`, a what-if: the same inputs through another configuration,
//! and how its commands, estimates and tracking differ from the recorded
//! configuration's.
//!
//! The replay is open loop: the plant's frames are the recorded ones, so a
//! what-if shows what the other controller would have commanded on the
//! same measurements, not where the stage would then have gone.
//!
//! Report keys (stable, `--json FILE`): `file`, `mode`, `ticks`,
//! `recorded_ticks`, `recorded_s`, `replay_wall_s`, `speed_vs_realtime`,
//! `identical`, `commands_digest`, `recorded_commands_digest`,
//! `first_difference_tick` (null if identical), `commands`,
//! `recorded_commands`, `lost_records`, `gaps`, `damaged_frames`,
//! `complete` (END record present), `trailing_bytes`, `trace` (a trace
//! file's header key: `reason`, `from_tick`, `to_tick`, `fault_tick`,
//! `window_s`, `starts_at_run_start`; null for a recording),
//! `recorded_deadline_ticks`, `fault` and `recorded_fault` (code name and
//! tick, or null), `build_id`, `recorded_build_id`, `controller`
//! (path or "recorded"), `estimator`, `governor`, and with `--controller`
//! `what_if`: `commands_digest`, `first_difference_tick`, `estimator`,
//! `governor`, `fault`, and `difference` with per axis `max` and `rms` of
//! `command`, `position` (estimate), `velocity` and `tracking` (reference
//! minus estimate) against the recorded configuration's replay, plus
//! `tracking_rms_recorded` / `tracking_rms_what_if`.
//!
//! Exit codes: 0 identical (or a what-if ran), 1 the recorded configuration
//! did not reproduce the recorded commands, 2 a bad flag or file (a
//! truncated, corrupt or other-version recording names what is wrong).

use std::path::{Path, PathBuf};
use std::time::Instant;

use controller::config::ControllerConfig;
use controller::daemon::flight::file::{self, FlightFile};
use controller::daemon::flight::record::{Record, kind};
use controller::daemon::replay::TickOutput;
use controller::daemon::{self, ReplayRun};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{MAX_AXES, fault_codes};

/// `tools replay` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct ReplayArgs {
    /// The flight recording.
    #[arg(value_name = "FILE.flight")]
    pub file: PathBuf,
    /// What-if: replay with this controller configuration instead of the
    /// recorded one, and report the difference.
    #[arg(long, value_name = "OTHER.toml")]
    pub controller: Option<PathBuf>,
    /// Write the JSON report here.
    #[arg(long = "json", value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Export the recording's records as CSV (one line per record).
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Plot commands and tracking of the replay (and the what-if) as PNG
    /// and SVG into this directory.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Do not print the summary.
    #[arg(long)]
    pub quiet: bool,
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording is unreadable or damaged.
    #[error(transparent)]
    File(#[from] file::FlightError),
    /// The configuration in the recording (or `--controller`) is refused.
    #[error("{what}: {reason}")]
    Config {
        /// Which file.
        what: String,
        /// Why.
        reason: String,
    },
    /// The loop refused to run.
    #[error(transparent)]
    Daemon(#[from] daemon::DaemonError),
    /// An output could not be written.
    #[error("cannot write {path}: {reason}")]
    Output {
        /// File.
        path: String,
        /// What the OS said.
        reason: String,
    },
}

impl ReplayError {
    /// Exit code: 2 for a bad file or flag, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            ReplayError::File(_) | ReplayError::Config { .. } => 2,
            _ => 1,
        }
    }
}

fn out_err(path: &Path, e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Output {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// The recorded controller configuration and plant, from the header.
fn recorded_parts(f: &FlightFile) -> Result<(ControllerConfig, PlantDescription), ReplayError> {
    let text = |key: &str| {
        f.meta[key]["text"]
            .as_str()
            .map(str::to_string)
            .ok_or_else(|| ReplayError::Config {
                what: format!("the recording's {key} file"),
                reason: format!(
                    "missing from the header ({})",
                    f.meta[key]["error"].as_str().unwrap_or("no text")
                ),
            })
    };
    let ctrl =
        ControllerConfig::from_toml_str(&text("controller")?).map_err(|e| ReplayError::Config {
            what: "the recording's controller configuration".into(),
            reason: e.to_string(),
        })?;
    let plant =
        PlantDescription::from_toml_str(&text("plant")?).map_err(|e| ReplayError::Config {
            what: "the recording's plant file".into(),
            reason: e.to_string(),
        })?;
    Ok((ctrl, plant))
}

fn fault_json(code: u32, tick: u64) -> serde_json::Value {
    serde_json::json!({"code": code, "name": fault_codes::name(code), "tick": tick})
}

/// Per-axis max and RMS of `f(a, b)` over the ticks both runs have.
fn diff_stats(
    a: &[TickOutput],
    b: &[TickOutput],
    n: usize,
    f: impl Fn(&TickOutput, usize) -> f64,
) -> serde_json::Value {
    let mut max = vec![0.0f64; n];
    let mut sum = vec![0.0f64; n];
    let mut m = 0usize;
    let mut j = 0usize;
    for x in a {
        while j < b.len() && b[j].tick < x.tick {
            j += 1;
        }
        let Some(y) = b.get(j).filter(|y| y.tick == x.tick) else {
            continue;
        };
        m += 1;
        for i in 0..n {
            let d = f(x, i) - f(y, i);
            max[i] = max[i].max(d.abs());
            sum[i] += d * d;
        }
    }
    let rms: Vec<f64> = sum.iter().map(|s| (s / m.max(1) as f64).sqrt()).collect();
    serde_json::json!({"max": max, "rms": rms, "ticks": m})
}

fn tracking_rms(a: &[TickOutput], n: usize) -> Vec<f64> {
    let mut s = vec![0.0; n];
    for x in a {
        for i in 0..n {
            let e = x.reference[i] - x.position[i];
            s[i] += e * e;
        }
    }
    s.iter()
        .map(|v| (v / a.len().max(1) as f64).sqrt())
        .collect()
}

/// Export the records as CSV: kind name and the raw fields.
pub fn write_csv(path: &Path, records: &[Record]) -> Result<(), ReplayError> {
    use std::io::Write;
    let f = std::fs::File::create(path).map_err(|e| out_err(path, e))?;
    let mut w = std::io::BufWriter::new(f);
    let mut line = String::from("index,kind,kind_name,aux,tick,t_ns");
    for i in 0..13 {
        line.push_str(&format!(",v{i}"));
    }
    writeln!(w, "{line}").map_err(|e| out_err(path, e))?;
    for (k, r) in records.iter().enumerate() {
        let mut line = format!(
            "{k},{},{},{},{},{}",
            r.kind,
            kind::name(r.kind),
            r.aux,
            r.tick,
            r.t_ns
        );
        for v in r.v {
            line.push_str(&format!(",{v}"));
        }
        writeln!(w, "{line}").map_err(|e| out_err(path, e))?;
    }
    w.flush().map_err(|e| out_err(path, e))
}

fn run_one(
    f: &FlightFile,
    ctrl: &ControllerConfig,
    plant: &PlantDescription,
) -> Result<(ReplayRun, f64), ReplayError> {
    let t0 = Instant::now();
    let r = daemon::replay(f, ctrl, plant)?;
    Ok((r, t0.elapsed().as_secs_f64()))
}

/// Replay and build the report.
pub fn replay(args: &ReplayArgs) -> Result<serde_json::Value, ReplayError> {
    let f = file::read(&args.file)?;
    let (rec_ctrl, plant) = recorded_parts(&f)?;
    let n = plant.dims().2.min(MAX_AXES);
    let (base, wall) = run_one(&f, &rec_ctrl, &plant)?;
    let recorded_digest = f.commands_digest();
    let recorded_commands = f.records.iter().filter(|r| r.kind == kind::COMMAND).count();
    let ticks: Vec<&Record> = f.records.iter().filter(|r| r.kind == kind::TICK).collect();
    let recorded_s = match (ticks.first(), ticks.last()) {
        (Some(a), Some(b)) => {
            (b.t_ns - a.t_ns) as f64 * 1e-9 + rec_ctrl.loop_.period_ns() as f64 * 1e-9
        }
        _ => 0.0,
    };
    let recorded_fault = f
        .records
        .iter()
        .find(|r| r.kind == kind::FAULT)
        .map(|r| fault_json(r.aux, r.tick));
    let identical = base.first_difference.is_none()
        && base.commands as usize == recorded_commands
        && base.digest == recorded_digest;
    let mut report = serde_json::json!({
        "file": args.file.display().to_string(),
        "mode": f.meta["mode"],
        "ticks": base.ticks,
        "recorded_ticks": ticks.len(),
        "recorded_s": recorded_s,
        "replay_wall_s": wall,
        "speed_vs_realtime": if wall > 0.0 { recorded_s / wall } else { 0.0 },
        "identical": identical,
        "commands_digest": format!("{:016x}", base.digest),
        "recorded_commands_digest": format!("{:016x}", recorded_digest),
        "first_difference_tick": base.first_difference.map(|d| d.0),
        "commands": base.commands,
        "recorded_commands": recorded_commands,
        "lost_records": f.lost(),
        "gaps": base.gaps.iter().map(|(t, n)| serde_json::json!({"tick": t, "records": n})).collect::<Vec<_>>(),
        "damaged_frames": base.damaged.iter().map(|(i, e)| format!("record {i}: {e}")).collect::<Vec<_>>(),
        "complete": f.end().is_some(),
        "trailing_bytes": f.trailing_bytes,
        "trace": f.meta["trace"],
        "recorded_deadline_ticks": base.recorded_deadline_ticks,
        "fault": base.fault.map(|x| fault_json(x.code, x.tick)),
        "recorded_fault": recorded_fault,
        "build_id": file::build_id().replace("controller", "tools"),
        "recorded_build_id": f.meta["build_id"],
        "controller": "recorded",
        "estimator": rec_ctrl.estimator.kind.name(),
        "governor": rec_ctrl.governor.kind.name(),
    });
    let mut what_if_outputs = None;
    if let Some(path) = &args.controller {
        let other = ControllerConfig::from_file(path).map_err(|e| ReplayError::Config {
            what: format!("--controller {}", path.display()),
            reason: e.to_string(),
        })?;
        let (w, _) = run_one(&f, &other, &plant)?;
        let (a, b) = (&base.outputs, &w.outputs);
        let first = a
            .iter()
            .zip(b)
            .find(|(x, y)| x.command != y.command || x.tick != y.tick)
            .map(|(x, _)| x.tick);
        report["what_if"] = serde_json::json!({
            "controller": path.display().to_string(),
            "estimator": other.estimator.kind.name(),
            "governor": other.governor.kind.name(),
            "commands_digest": format!("{:016x}", w.digest),
            "first_difference_tick": first,
            "fault": w.fault.map(|x| fault_json(x.code, x.tick)),
            "difference": {
                "command": diff_stats(b, a, n, |o, i| o.command[i]),
                "position": diff_stats(b, a, n, |o, i| o.position[i]),
                "velocity": diff_stats(b, a, n, |o, i| o.velocity[i]),
                "tracking": diff_stats(b, a, n, |o, i| o.reference[i] - o.position[i]),
            },
            "tracking_rms_recorded": tracking_rms(a, n),
            "tracking_rms_what_if": tracking_rms(b, n),
        });
        what_if_outputs = Some(w.outputs);
    }
    if let Some(csv) = &args.csv {
        write_csv(csv, &f.records)?;
    }
    if let Some(dir) = &args.plot {
        plot(dir, &base.outputs, what_if_outputs.as_deref(), n)?;
    }
    Ok(report)
}

fn plot(
    dir: &Path,
    base: &[TickOutput],
    what_if: Option<&[TickOutput]>,
    n: usize,
) -> Result<(), ReplayError> {
    std::fs::create_dir_all(dir).map_err(|e| out_err(dir, e))?;
    let t0 = base.first().map_or(0, |o| o.t_ns);
    let ts = |o: &[TickOutput]| -> Vec<f64> {
        o.iter()
            .map(|x| x.t_ns.saturating_sub(t0) as f64 * 1e-9)
            .collect()
    };
    for (stem, title, f) in [
        (
            "replay-commands",
            "Commands",
            (|o: &TickOutput, i: usize| o.command[i]) as fn(&TickOutput, usize) -> f64,
        ),
        (
            "replay-tracking",
            "Tracking (reference - estimate)",
            |o, i| o.reference[i] - o.position[i],
        ),
    ] {
        let mut fig = crate::plot::Figure::new(title).x_label("time [s]");
        for i in 0..n {
            let ys: Vec<f64> = base.iter().map(|o| f(o, i)).collect();
            fig = fig.line(format!("recorded config, axis {i}"), &ts(base), &ys);
            if let Some(w) = what_if {
                let ys: Vec<f64> = w.iter().map(|o| f(o, i)).collect();
                fig = fig.line(format!("what-if, axis {i}"), &ts(w), &ys);
            }
        }
        fig.save(dir, stem).map_err(|e| out_err(dir, e))?;
    }
    Ok(())
}

/// One line per finding for people.
pub fn summary(r: &serde_json::Value) -> String {
    let mut s = format!(
        "replay: {} ticks of a {} recording ({:.2} s) in {:.2} s ({:.1}x real time)\n",
        r["ticks"],
        r["mode"].as_str().unwrap_or("?"),
        r["recorded_s"].as_f64().unwrap_or(0.0),
        r["replay_wall_s"].as_f64().unwrap_or(0.0),
        r["speed_vs_realtime"].as_f64().unwrap_or(0.0),
    );
    s += &format!(
        "  commands {}: digest {} (recorded {}), first difference at tick {}\n",
        if r["identical"] == true {
            "identical"
        } else {
            "DIFFER"
        },
        r["commands_digest"].as_str().unwrap_or("?"),
        r["recorded_commands_digest"].as_str().unwrap_or("?"),
        r["first_difference_tick"]
    );
    let t = &r["trace"];
    if !t.is_null() {
        s += &format!(
            "  trace ({}) of ticks {}..={}{}\n",
            t["reason"].as_str().unwrap_or("?"),
            t["from_tick"],
            t["to_tick"],
            if t["starts_at_run_start"] == true {
                ", from the run's start"
            } else {
                ", from mid-run: replayed from a fresh controller, so the commands differ \
                 until its state has caught up"
            }
        );
    }
    if r["lost_records"].as_u64().unwrap_or(0) > 0 || r["complete"] == false {
        s += &format!(
            "  recording: {} records lost, complete {}, {} trailing bytes\n",
            r["lost_records"], r["complete"], r["trailing_bytes"]
        );
    }
    if !r["recorded_fault"].is_null() || !r["fault"].is_null() {
        s += &format!(
            "  fault: recorded {}, replayed {}\n",
            r["recorded_fault"], r["fault"]
        );
    }
    if let Some(w) = r.get("what_if") {
        let d = &w["difference"];
        s += &format!(
            "  what-if {} ({} / {}): commands differ from tick {}; |du| max {} rms {}; \
             tracking rms {} (recorded config {})\n",
            w["controller"].as_str().unwrap_or("?"),
            w["estimator"].as_str().unwrap_or("?"),
            w["governor"].as_str().unwrap_or("?"),
            w["first_difference_tick"],
            d["command"]["max"],
            d["command"]["rms"],
            w["tracking_rms_what_if"],
            w["tracking_rms_recorded"],
        );
    }
    s
}

/// The subcommand: `Ok(false)` if the recorded configuration did not
/// reproduce the recorded commands.
pub fn run(args: &ReplayArgs) -> Result<bool, ReplayError> {
    let r = replay(args)?;
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&r).expect("JSON values serialize");
        std::fs::write(path, text + "\n").map_err(|e| out_err(path, e))?;
    }
    if !args.quiet {
        print!("{}", summary(&r));
    }
    Ok(r["identical"] == true)
}
