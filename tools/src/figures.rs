//! `tools plot RUN.csv --out DIR`: the standard figures of any recording,
//! as PNG and SVG:
//!
//! * `errors`: reference minus estimate per axis and the contour error,
//!   against the contour bound (contour-MPC runs);
//! * `commands`: every input against its limit;
//! * `xy` (runs with two or more axes): reference and estimated path of
//!   axes 0 and 1, equal aspect;
//! * `timing`: histograms of wake latency, tick compute and QP solve time.
//!
//! Limits and units come from the recording's sidecar (`RUN.csv.meta.json`),
//! or from `--plant` / `--controller` when given; without either a figure
//! says that no limits are known.

use std::path::{Path, PathBuf};

use shared_msgs::Telemetry;

use crate::launch::LaunchError;
use crate::plot::{self, Figure, PlotError};
use crate::recording::{Recording, RecordingError};
use crate::signals::{self, Group, Limits, Signal};

/// `tools plot` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct PlotArgs {
    /// The recording (`tools launch --record FILE.csv`).
    #[arg(value_name = "RUN.csv")]
    pub recording: PathBuf,
    /// Output directory (default: `<RUN>-plots` next to the recording).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Plant description for the input limits and units (default: the
    /// recording's sidecar).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Controller configuration for the contour bound (default: the
    /// recording's sidecar).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
}

/// `tools plot` failed.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    /// The recording is unreadable.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A limits file is wrong.
    #[error(transparent)]
    Limits(#[from] LaunchError),
    /// A figure could not be written.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Nothing to draw.
    #[error("{0}: the recording has a header but no samples")]
    Empty(String),
}

/// Most points drawn per line; longer runs keep each bucket's min and max.
const MAX_POINTS: usize = 8000;

fn decimate(t: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
    plot::decimate(t, y, MAX_POINTS)
}

/// Bin edges and counts of `values` (us): 1 us bins up to 200 us, wider
/// 1-2-5 bins beyond, about 100 of them.
fn histogram(values: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let max = values.iter().copied().fold(0.0f64, f64::max);
    let width = if max <= 200.0 {
        1.0
    } else {
        let raw = max / 100.0;
        let p = 10f64.powf(raw.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * p)
            .find(|w| *w >= raw)
            .unwrap_or(10.0 * p)
    };
    let n = (max / width).floor() as usize + 1;
    let mut counts = vec![0.0; n];
    for v in values {
        counts[((v.max(0.0) / width) as usize).min(n - 1)] += 1.0;
    }
    let edges = (0..n).map(|i| i as f64 * width).collect();
    (edges, counts)
}

/// Time axis of a recording, s from its first sample.
fn times(samples: &[Telemetry]) -> Vec<f64> {
    let t0 = samples.first().map_or(0, |s| s.header.t_ns);
    samples
        .iter()
        .map(|s| (s.header.t_ns.saturating_sub(t0)) as f64 * 1e-9)
        .collect()
}

fn shown(samples: &[Telemetry], s: &Signal) -> Vec<f64> {
    samples.iter().map(|t| s.show(t)).collect()
}

/// One time-series panel per signal of `group`, with its limit if known.
fn time_panels<'a>(
    samples: &[Telemetry],
    t: &[f64],
    sig: impl Iterator<Item = &'a Signal>,
    limits: &Limits,
) -> Vec<Figure> {
    sig.map(|s| {
        let (tt, yy) = decimate(t, &shown(samples, s));
        let limit = limits.of(s);
        let title = match (limit, s.group) {
            (None, Group::Command) => format!("{} (no limits known)", s.name),
            _ => s.name.clone(),
        };
        let f = Figure::new(title)
            .x_label("time [s]")
            .y_label(format!("{} [{}]", s.name, s.shown_unit))
            .line(&s.name, &tt, &yy);
        match limit {
            Some(l) => f.limits_pm("limit", l * s.scale),
            None => f,
        }
    })
    .collect()
}

/// Draw every standard figure of `rec` into `dir`; returns the files.
pub fn draw(rec: &Recording, limits: &Limits, dir: &Path) -> Result<Vec<PathBuf>, FiguresError> {
    let samples = &rec.samples;
    if samples.is_empty() {
        return Err(FiguresError::Empty(rec.path.display().to_string()));
    }
    let sig = signals::signals(
        rec.n_axes,
        rec.n_inputs,
        &limits.length_unit,
        &limits.input_unit,
    );
    let t = times(samples);
    let mut out = Vec::new();

    // The contour error only when the run has one.
    let contour = limits.contour.is_some() || samples.iter().any(|s| s.contour_error != 0.0);
    let errors = sig
        .iter()
        .filter(|s| s.group == Group::Error && (contour || s.name != "contour_error"));
    out.extend(plot::save_grid(
        &time_panels(samples, &t, errors, limits),
        1,
        dir,
        "errors",
    )?);
    let commands = sig.iter().filter(|s| s.group == Group::Command);
    out.extend(plot::save_grid(
        &time_panels(samples, &t, commands, limits),
        1,
        dir,
        "commands",
    )?);

    let position = |i: usize| sig.iter().find(|s| s.name == format!("position_{i}"));
    if let (Some(p0), Some(p1)) = (position(0), position(1)) {
        let path = |f: fn(&Telemetry) -> [f64; shared_msgs::MAX_AXES]| {
            let x: Vec<f64> = samples.iter().map(|s| f(s)[0] * p0.scale).collect();
            let y: Vec<f64> = samples.iter().map(|s| f(s)[1] * p1.scale).collect();
            decimate(&x, &y)
        };
        let ((rx, ry), (px, py)) = (path(|s| s.reference), path(|s| s.position));
        let f = Figure::new("x-y path")
            .x_label(format!("position_0 [{}]", p0.shown_unit))
            .y_label(format!("position_1 [{}]", p1.shown_unit))
            .equal_aspect()
            .line("reference", &rx, &ry)
            .line("estimate", &px, &py);
        out.extend(f.save(dir, "xy")?);
    }

    let timing: Vec<Figure> = [
        ("wake latency", "wake_latency_ns", false),
        ("tick compute", "compute_ns", false),
        ("QP solve (ticks with a QP)", "qp_solve_ns", true),
    ]
    .into_iter()
    .filter_map(|(title, name, qp_only)| {
        let s = sig.iter().find(|s| s.name == name)?;
        let v: Vec<f64> = samples
            .iter()
            .filter(|t| !qp_only || t.qp_status != 0)
            .map(|t| s.show(t))
            .collect();
        if v.is_empty() {
            return None;
        }
        let (edges, counts) = histogram(&v);
        Some(
            Figure::new(format!("{title}, {} ticks", v.len()))
                .x_label(format!("{name} [{}]", s.shown_unit))
                .y_label("ticks")
                .log_y()
                .bars("ticks per bin", &edges, &counts),
        )
    })
    .collect();
    out.extend(plot::save_grid(&timing, 1, dir, "timing")?);
    Ok(out)
}

/// The subcommand: read, draw, print the files written.
pub fn run(args: &PlotArgs) -> Result<(), FiguresError> {
    let rec = Recording::read(&args.recording)?;
    let limits = if args.plant.is_some() || args.controller.is_some() {
        Limits::from_files(args.plant.as_deref(), args.controller.as_deref())?
    } else {
        rec.limits()
    };
    let dir = args.out.clone().unwrap_or_else(|| {
        let mut d = args.recording.with_extension("").into_os_string();
        d.push("-plots");
        PathBuf::from(d)
    });
    let files = draw(&rec, &limits, &dir)?;
    eprintln!(
        "plot: {} samples of {} ({} axes), limits from {}",
        rec.samples.len(),
        rec.path.display(),
        rec.n_axes,
        limits.source
    );
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_histograms_count_everything() {
        let t: Vec<f64> = (0..100_000).map(|i| i as f64).collect();
        let mut y = vec![0.0; t.len()];
        y[54_321] = 7.0;
        y[9] = -3.0;
        let (dt, dy) = decimate(&t, &y);
        assert!(dt.len() <= MAX_POINTS + 2 && dt.len() == dy.len());
        assert!(dy.contains(&7.0) && dy.contains(&-3.0));
        assert!(dt.windows(2).all(|w| w[0] <= w[1]));
        let (e, c) = histogram(&[0.2, 0.7, 3.5, 150.0]);
        assert_eq!(
            (e[1] - e[0], c[0], c[3], c.iter().sum::<f64>()),
            (1.0, 2.0, 1.0, 4.0)
        );
        let (e, c) = histogram(&[1.0, 5000.0]);
        assert_eq!((e[1] - e[0], c.iter().sum::<f64>()), (50.0, 2.0));
    }
}
