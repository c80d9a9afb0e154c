//! The figures of section 2.7 as PNG and SVG: metrics over speed (figures
//! 2.11-2.12), the time domain at a middle speed (figures 2.8-2.9), the
//! closed loop (figures 2.13-2.14) and the quantization sweep (figures
//! 2.15-2.16).

use std::path::Path;

use controller::estimator::EstimatorKind;

use super::metrics::{Metric, tracking_rms};
use super::report::SubcountReport;
use super::sim::{SpeedTraces, Trace};
use super::{PLOT_TICKS, RAMP_S, SWEEP, SubcountError};
use crate::plot::{Figure, save_grid};

/// The traces the figures need besides the report.
#[derive(Debug)]
pub struct Traces<'a> {
    /// The speed sweep's run per speed.
    pub sweep: &'a SpeedTraces,
    /// The PID on the quantized count.
    pub closed_quantized: &'a Trace,
    /// The PID on `continuity_pos_vel`.
    pub closed_estimated: &'a Trace,
}

/// Write every figure into `dir`.
pub fn plots(dir: &Path, rep: &SubcountReport, traces: &Traces<'_>) -> Result<(), SubcountError> {
    let p = rep.resolution_m.len();
    metrics_over_speed(dir, rep)?;
    if let Some((speed, tr)) = traces.sweep.get(traces.sweep.len() / 2) {
        time_domain(dir, *speed, tr)?;
    }
    closed_loop(dir, traces, p)?;
    quantization(dir, rep)
}

/// Figures 2.11 and 2.12: each metric over speed, per estimator.
fn metrics_over_speed(dir: &Path, rep: &SubcountReport) -> Result<(), SubcountError> {
    let speeds = &rep.speeds_um_per_ms;
    let metrics: [(&str, &str, Metric, bool); 4] = [
        (
            "Position RMS error (eq. 2.10)",
            "RMS error [um]",
            |m| &m.pos_rms,
            true,
        ),
        (
            "Position correlation (eq. 2.11)",
            "correlation [-]",
            |m| &m.pos_corr,
            false,
        ),
        (
            "Velocity RMS error (eq. 2.12)",
            "RMS error [um/ms]",
            |m| &m.vel_rms,
            true,
        ),
        (
            "Velocity correlation (eq. 2.13)",
            "correlation [-]",
            |m| &m.vel_corr,
            false,
        ),
    ];
    let mut panels = Vec::new();
    for (title, unit, get, log) in metrics {
        let mut f = Figure::new(title)
            .x_label("ramp speed [um/ms]")
            .y_label(unit)
            .log_x();
        if log {
            f = f.log_y();
        }
        for (name, m) in &rep.estimators {
            f = f.line(name.as_str(), speeds, get(m));
        }
        panels.push(f);
    }
    save_grid(&panels[..2], 2, dir, "fig2_11_position_vs_speed")?;
    save_grid(&panels[2..], 2, dir, "fig2_12_velocity_vs_speed")?;
    Ok(())
}

/// Figures 2.8-2.9: the triangle at `speed`, encoder 1, the whole plot
/// window and a zoom on the first reversal, for the estimators the
/// dissertation shows.
fn time_domain(dir: &Path, speed: f64, tr: &Trace) -> Result<(), SubcountError> {
    let t_ms: Vec<f64> = tr.t.iter().take(PLOT_TICKS).map(|t| t * 1e3).collect();
    let truth: Vec<f64> = tr.y.iter().take(PLOT_TICKS).map(|y| y[0] * 1e6).collect();
    let mut whole = Figure::new(format!(
        "Triangle tracking at {speed} um/ms, encoder 1 (fig. 2.9)"
    ))
    .x_label("time [ms]")
    .y_label("position [um]")
    .line("truth", &t_ms, &truth);
    let (t0, t1) = (RAMP_S * 1e3 - 15.0, RAMP_S * 1e3 + 15.0);
    let idx: Vec<usize> = (0..t_ms.len())
        .filter(|&k| t_ms[k] >= t0 && t_ms[k] <= t1)
        .collect();
    let pick = |v: &[f64]| -> Vec<f64> { idx.iter().map(|&k| v[k]).collect() };
    let zt = pick(&t_ms);
    let mut zoom = Figure::new("Reversal, encoder 1 (fig. 2.8)")
        .x_label("time [ms]")
        .y_label("position [um]")
        .line("truth", &zt, &pick(&truth));
    let mut err = Figure::new("Position error, encoder 1")
        .x_label("time [ms]")
        .y_label("estimate - truth [um]");
    for (j, kind) in SWEEP.iter().enumerate() {
        if !matches!(
            kind,
            EstimatorKind::Quantized
                | EstimatorKind::Kalman
                | EstimatorKind::CurveFitR3
                | EstimatorKind::EventBased
                | EstimatorKind::ContinuityPosVel
        ) {
            continue;
        }
        let est = position_um(tr, j);
        let e: Vec<f64> = est.iter().zip(&truth).map(|(a, b)| a - b).collect();
        if *kind == EstimatorKind::Quantized {
            whole = whole.step(kind.name(), &t_ms, &est);
            zoom = zoom.step(kind.name(), &zt, &pick(&est));
        } else {
            whole = whole.line(kind.name(), &t_ms, &est);
            zoom = zoom.line(kind.name(), &zt, &pick(&est));
        }
        err = err.line(kind.name(), &zt, &pick(&e));
    }
    save_grid(&[whole, zoom, err], 1, dir, "fig2_8_9_time_domain")?;
    Ok(())
}

/// Estimator `j`'s position of encoder 1 over the plot window, um.
fn position_um(tr: &Trace, j: usize) -> Vec<f64> {
    tr.est[j]
        .iter()
        .take(PLOT_TICKS)
        .map(|e| e.position[0] * 1e6)
        .collect()
}

/// Figures 2.13-2.14: reference, true position and feedback, and the
/// tracking error, for each feedback.
fn closed_loop(dir: &Path, traces: &Traces<'_>, p: usize) -> Result<(), SubcountError> {
    let mut cl = Vec::new();
    for (name, tr, j) in [
        ("quantized", traces.closed_quantized, 0usize),
        ("continuity_pos_vel", traces.closed_estimated, 1usize),
    ] {
        let t_ms: Vec<f64> = tr.t.iter().take(PLOT_TICKS).map(|t| t * 1e3).collect();
        let y: Vec<f64> = tr.y.iter().take(PLOT_TICKS).map(|y| y[0] * 1e6).collect();
        let r: Vec<f64> = tr.r.iter().take(PLOT_TICKS).map(|r| r * 1e6).collect();
        let fb = position_um(tr, j);
        let f = Figure::new(format!("PID on {name} feedback, encoder 1"))
            .x_label("time [ms]")
            .y_label("position [um]")
            .line("reference", &t_ms, &r)
            .line("true position", &t_ms, &y);
        cl.push(if j == 0 {
            f.step("feedback", &t_ms, &fb)
        } else {
            f.line("feedback", &t_ms, &fb)
        });
        let e: Vec<f64> = y.iter().zip(&r).map(|(y, r)| r - y).collect();
        cl.push(
            Figure::new(format!(
                "Tracking error, {name} feedback (RMS {:.3} um over {p} encoders)",
                tracking_rms(tr, p)
            ))
            .x_label("time [ms]")
            .y_label("reference - true position [um]")
            .line("error", &t_ms, &e),
        );
    }
    save_grid(&cl, 2, dir, "fig2_13_14_closed_loop")?;
    Ok(())
}

/// Figures 2.15-2.16: tracking and velocity error over the resolution.
fn quantization(dir: &Path, rep: &SubcountReport) -> Result<(), SubcountError> {
    let q = &rep.quantization_sweep;
    let lr = &q.resolution_um;
    let f1 = Figure::new("Tracking error vs encoder resolution (fig. 2.15)")
        .x_label("encoder resolution [um]")
        .y_label("tracking RMS [um]")
        .log_x()
        .log_y()
        .line("quantized feedback", lr, &q.quantized_rms)
        .line("continuity_pos_vel feedback", lr, &q.estimated_rms);
    let f2 = Figure::new("Velocity error vs encoder resolution (fig. 2.16)")
        .x_label("encoder resolution [um]")
        .y_label("velocity RMS error [um/ms]")
        .log_x()
        .log_y()
        .line("quantized (backward difference)", lr, &q.quantized_vel_rms)
        .line("continuity_pos_vel", lr, &q.estimated_vel_rms);
    save_grid(&[f1, f2], 2, dir, "fig2_15_16_quantization")?;
    Ok(())
}
