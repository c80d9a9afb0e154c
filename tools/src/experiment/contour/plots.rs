//! The figures of section 4.8 as PNG and SVG: the trajectory (figure
//! 4.7), the zooms with the bound (figure 4.8), contour error and axis
//! velocity (figure 4.9), the active constraints (figure 4.10), the
//! `f_max` runs (figures 4.11-4.12) and the horizon sweep (figure 4.13).

use std::path::Path;

use controller::path::Point;

use super::error::ExperimentError;
use super::metrics::feed;
use super::parts::{FmaxTraces, RunTraces};
use super::report::HorizonPoint;
use super::setup::Setup;
use super::sim::{TickRecord, Trace};
use crate::plot::{Figure, save_grid};

const NM: f64 = 1e9;
const UM: f64 = 1e6;

/// What the figures are drawn from; each part left out by `--only` leaves
/// out its figures.
#[derive(Debug, Default)]
pub struct Traces<'a> {
    /// The runs part.
    pub runs: Option<RunTraces>,
    /// The `f_max` sweep: `(f_max, run)`.
    pub fmax: FmaxTraces,
    /// The horizon sweep.
    pub horizon: &'a [HorizonPoint],
}

/// Write every figure the parts that ran allow into `dir`.
pub fn plots(dir: &Path, setup: &Setup, traces: &Traces<'_>) -> Result<(), ExperimentError> {
    if let Some(r) = &traces.runs {
        trajectory(dir, setup, r)?;
        zooms(dir, setup, &r.mismatch, r.shift)?;
        error_velocity(dir, setup, r)?;
        active(dir, setup, r)?;
    }
    fmax(dir, setup, traces)?;
    if !traces.horizon.is_empty() {
        horizon(dir, setup, traces.horizon)?;
    }
    println!("wrote plots to {}", dir.display());
    Ok(())
}

/// The contour-error and axis-velocity bounds.
fn bounds(setup: &Setup) -> (f64, f64) {
    (setup.mpc().contour_bound, setup.mpc().velocity_bound)
}

fn series(trace: &Trace, f: impl Fn(&TickRecord) -> f64) -> (Vec<f64>, Vec<f64>) {
    (
        trace.ticks.iter().map(|r| r.t).collect(),
        trace.ticks.iter().map(f).collect(),
    )
}

fn xy(t: &Trace, f: fn(&TickRecord) -> [f64; 2]) -> (Vec<f64>, Vec<f64>) {
    (
        t.ticks.iter().map(|r| f(r)[0] * UM).collect(),
        t.ticks.iter().map(|r| f(r)[1] * UM).collect(),
    )
}

/// Figure 4.7: the contour (translated by `shift`), the nominal reference
/// and the mismatch run's position, in um.
fn trajectory(dir: &Path, setup: &Setup, r: &RunTraces) -> Result<(), ExperimentError> {
    let n = 4000;
    let (mut cx, mut cy) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..=n {
        let p = setup
            .spline
            .point(setup.spline.tau_end() * i as f64 / n as f64)
            + r.shift;
        cx.push(p.x * UM);
        cy.push(p.y * UM);
    }
    let (rx, ry) = xy(&r.nominal, |r| r.reference);
    let (px, py) = xy(&r.mismatch, |r| r.pos);
    Figure::new(format!("Fig. 4.7: reference r for {}", contour_name(setup)))
        .x_label("x [um]")
        .y_label("y [um]")
        .equal_aspect()
        .line("contour S", &cx, &cy)
        .line("reference r (nominal)", &rx, &ry)
        .line("position (mismatch + noise)", &px, &py)
        .save(dir, "fig4_7_trajectory")?;
    Ok(())
}

/// Figure 4.8: a straight line and a corner with the +-bound band, in the
/// contour's frame (tangential distance vs contour error).
fn zooms(dir: &Path, setup: &Setup, mis: &Trace, shift: Point) -> Result<(), ExperimentError> {
    let eps = setup.mpc().contour_bound;
    let zoom = |tau_c: f64, title: &str| -> Figure {
        let c = setup.spline.point(tau_c) + shift;
        let (t, nrm, _) = setup.spline.frame(tau_c);
        let proj = |p: Point| {
            let d = p - c;
            (d.dot(&t) * NM, d.dot(&nrm) * NM)
        };
        let mut lines: [(Vec<f64>, Vec<f64>); 3] = Default::default();
        for i in 0..=400 {
            let tau = tau_c - 0.2 + 0.4 * i as f64 / 400.0;
            let p = setup.spline.point(tau) + shift;
            let (_, nn, _) = setup.spline.frame(tau);
            for (line, off) in lines.iter_mut().zip([0.0, eps, -eps]) {
                let (a, b) = proj(Point::new(p.x + nn.x * off, p.y + nn.y * off));
                line.0.push(a);
                line.1.push(b);
            }
        }
        let (mx, my): (Vec<f64>, Vec<f64>) = mis
            .ticks
            .iter()
            .map(|r| proj(Point::new(r.pos[0], r.pos[1])))
            .filter(|(a, b)| a.abs() < 150.0 && b.abs() < 60.0)
            .unzip();
        let [s, up, lo] = &lines;
        Figure::new(title)
            .x_label("along the contour [nm]")
            .y_label("across [nm]")
            .line("contour", &s.0, &s.1)
            .line("+10 nm", &up.0, &up.1)
            .line("-10 nm", &lo.0, &lo.1)
            .points("measured (mismatch + noise)", &mx, &my)
    };
    save_grid(
        &[zoom(0.0, "straight line"), zoom(1.5, "corner")],
        2,
        dir,
        "fig4_8_zoom",
    )?;
    Ok(())
}

/// Figure 4.9: contour error and axis velocity, nominal vs mismatch.
fn error_velocity(dir: &Path, setup: &Setup, r: &RunTraces) -> Result<(), ExperimentError> {
    let (eps, vb) = bounds(setup);
    let (nom, mis) = (&r.nominal, &r.mismatch);
    let (t0, e0) = series(nom, |r| r.contour_error * NM);
    let (t1, e1) = series(mis, |r| r.contour_error * NM);
    let velocity = |axis: usize, title: &str| {
        let (_, v0) = series(nom, |r| r.vel_avg[axis] * UM);
        let (_, v1) = series(mis, |r| r.vel_avg[axis] * UM);
        Figure::new(title)
            .x_label("time [s]")
            .y_label("velocity [um/s]")
            .line("nominal", &t0, &v0)
            .line("mismatch + noise", &t1, &v1)
            .limits_pm("bound", vb * UM)
    };
    save_grid(
        &[
            Figure::new("Fig. 4.9: contour error")
                .x_label("time [s]")
                .y_label("contour error [nm]")
                .line("nominal", &t0, &e0)
                .line("mismatch + noise", &t1, &e1)
                .limits_pm("bound", eps * NM),
            velocity(0, "axis velocity x"),
            velocity(1, "axis velocity y"),
        ],
        1,
        dir,
        "fig4_9_error_velocity",
    )?;
    Ok(())
}

/// Whether a tick has a constraint active.
type Flag<'a> = dyn Fn(&TickRecord) -> f64 + 'a;

/// Figure 4.10: how often a constraint is active (within 2 % of its
/// bound): one row per constraint family and plant, the share of active
/// ticks in a sliding window of 50 ticks, 0 to 1. (The raw 0/1 flag of a
/// constraint that toggles every few ticks drew a solid block.)
fn active(dir: &Path, setup: &Setup, r: &RunTraces) -> Result<(), ExperimentError> {
    let (eps, vb) = bounds(setup);
    let contour = |r: &TickRecord| f64::from(u8::from(r.contour_error.abs() > 0.98 * eps));
    let velocity = |r: &TickRecord| {
        f64::from(u8::from(
            r.vel_avg[0].abs().max(r.vel_avg[1].abs()) > 0.98 * vb,
        ))
    };
    let families: [(&str, &Flag); 2] = [("contour bound", &contour), ("velocity bound", &velocity)];
    let mut rows = Vec::new();
    for (family, flag) in families {
        for (plant, t) in [("nominal", &r.nominal), ("mismatch + noise", &r.mismatch)] {
            let (ts, v) = series(t, flag);
            rows.push(
                Figure::new(format!("Fig. 4.10: {family} active, {plant}"))
                    .x_label("time [s]")
                    .y_label("share of ticks active (50-tick window)")
                    .y_span(0.0, 1.0)
                    .line(family, &ts, &sliding_mean(&v, 50)),
            );
        }
    }
    save_grid(&rows, 1, dir, "fig4_10_active")?;
    Ok(())
}

/// The mean of each trailing window of `n` values (shorter at the start).
fn sliding_mean(v: &[f64], n: usize) -> Vec<f64> {
    let mut sum = 0.0;
    (0..v.len())
        .map(|i| {
            sum += v[i];
            if i >= n {
                sum -= v[i - n];
            }
            sum / (i + 1).min(n) as f64
        })
        .collect()
}

/// The contour's name for titles: the file's stem, else the preset's name.
fn contour_name(setup: &Setup) -> String {
    let mpc = setup.mpc();
    match std::path::Path::new(&mpc.contour_file).file_stem() {
        Some(stem) if !mpc.contour_file.as_os_str().is_empty() => {
            stem.to_string_lossy().into_owned()
        }
        _ => format!("the {}", mpc.contour),
    }
}

/// Figures 4.11-4.12: contour error and largest axis velocity per `f_max`,
/// and the feed of every run (with the nominal run and the baseline when
/// the runs part ran).
fn fmax(dir: &Path, setup: &Setup, traces: &Traces<'_>) -> Result<(), ExperimentError> {
    let (eps, vb) = bounds(setup);
    let mut f11 = Vec::new();
    let mut f12 = Figure::new("Fig. 4.12: feed for two f_max")
        .x_label("time [s]")
        .y_label("feed [um/s]");
    for (f, t) in &traces.fmax {
        let (ts, e) = series(t, |r| r.contour_error * NM);
        let (_, vx) = series(t, |r| r.vel_avg[0].abs().max(r.vel_avg[1].abs()) * UM);
        let (_, fd) = series(t, |r| feed(r) * UM);
        f11.push(
            Figure::new(format!("Fig. 4.11: f_max = {:.3} um/s", f * UM))
                .x_label("time [s]")
                .y_label("contour error [nm]")
                .line("contour error", &ts, &e)
                .limits_pm("bound", eps * NM),
        );
        f11.push(
            Figure::new(format!("largest axis velocity, f_max = {:.3} um/s", f * UM))
                .x_label("time [s]")
                .y_label("velocity [um/s]")
                .line("max(|vx|, |vy|)", &ts, &vx)
                .limit("bound", vb * UM),
        );
        f12 = f12
            .line(format!("f_max = {:.3} um/s", f * UM), &ts, &fd)
            .limit_of_last(format!("limit f_max = {:.3} um/s", f * UM), f * UM);
    }
    if !traces.fmax.is_empty() {
        save_grid(&f11, 2, dir, "fig4_11_fmax")?;
    }
    if let Some(r) = &traces.runs {
        let (tn, fnom) = series(&r.nominal, |r| feed(r) * UM);
        let (tbs, fb) = series(&r.baseline, |r| feed(r) * UM);
        f12 = f12.line("no f_max (velocity bound)", &tn, &fnom).line(
            "constant-feed baseline",
            &tbs,
            &fb,
        );
    }
    if !traces.fmax.is_empty() || traces.runs.is_some() {
        f12.save(dir, "fig4_12_feed")?;
    }
    Ok(())
}

/// Figure 4.13: cycle time and largest contour error of every run over the
/// horizon.
fn horizon(dir: &Path, setup: &Setup, sweep: &[HorizonPoint]) -> Result<(), ExperimentError> {
    let eps = setup.mpc().contour_bound;
    let (mut hs, mut cyc, mut err) = (Vec::new(), Vec::new(), Vec::new());
    for s in sweep {
        for (c, e) in s.cycle_time_s.iter().zip(&s.max_contour_error) {
            hs.push(s.horizon_s);
            cyc.push(*c);
            err.push(e * NM);
        }
    }
    save_grid(
        &[
            Figure::new("Fig. 4.13: cycle time vs horizon")
                .x_label("horizon [s]")
                .y_label("cycle time [s]")
                .points("runs", &hs, &cyc),
            Figure::new("max contour error vs horizon")
                .x_label("horizon [s]")
                .y_label("max contour error [nm]")
                .points("runs", &hs, &err)
                .limit("bound", eps * NM),
        ],
        2,
        dir,
        "fig4_13_horizon",
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::sliding_mean;

    #[test]
    fn the_sliding_share_of_a_flag_is_its_density() {
        // Active every other tick: a share of 0.5 once the window is full.
        let v: Vec<f64> = (0..200).map(|i| f64::from(i % 2 == 0)).collect();
        let m = sliding_mean(&v, 50);
        assert_eq!(m[0], 1.0);
        assert!(m[50..].iter().all(|x| (x - 0.5).abs() < 1e-12), "{m:?}");
        assert!(sliding_mean(&[0.0; 10], 4).iter().all(|x| *x == 0.0));
    }
}
