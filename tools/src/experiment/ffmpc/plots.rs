//! The figures of section 3.3 as PNG and SVG: the piston profile (figure
//! 3.4), the feedforward signals (figure 3.7), the tool-tip error (figure
//! 3.8) and every constrained quantity against its limit (figures
//! 3.9-3.13).

use std::path::Path;

use controller::mpc::fts::{FtsConfig, Quantity};

use super::Error;
use super::metrics::Check;
use super::run::Case;
use crate::plot::Figure;

/// Write every figure into `dir`.
pub fn plots(dir: &Path, cfg: &FtsConfig, single: &Case, dual: &Case) -> Result<(), Error> {
    let t: Vec<f64> = (0..dual.fb.r.len()).map(|k| k as f64 * cfg.dt).collect();
    signals(dir, &t, single, dual)?;
    let motor = cfg.stages[0].name.as_str();
    let piezo = cfg.stages.last().map_or("", |s| s.name.as_str());
    // Fig. 3.11 in amperes: i = Kp Cp du/dt.
    let st = cfg.stages.last().expect("a stage");
    let kc = st.amplifier_gain.unwrap_or(1.0) * st.capacitance.unwrap_or(1.0);
    let figures = [
        (
            "Linear motor drive (fig. 3.9)",
            "fig3_9_drive_motor",
            "[V]",
            1.0,
            motor,
            Quantity::Drive,
        ),
        (
            "Piezo drive (fig. 3.9)",
            "fig3_9_drive_piezo",
            "[V]",
            1.0,
            piezo,
            Quantity::Drive,
        ),
        (
            "Piezo displacement (fig. 3.10)",
            "fig3_10_stroke",
            "[um]",
            1e6,
            piezo,
            Quantity::Stroke,
        ),
        (
            "Piezo mean position (fig. 3.10)",
            "fig3_10_mean",
            "[um]",
            1e6,
            piezo,
            Quantity::Mean,
        ),
        (
            "Piezo current (fig. 3.11)",
            "fig3_11_current",
            "[A]",
            kc,
            piezo,
            Quantity::DriveRate,
        ),
        (
            "Linear motor acceleration (fig. 3.12)",
            "fig3_12_acceleration",
            "[m/s^2]",
            1.0,
            motor,
            Quantity::Acceleration,
        ),
        (
            "Linear motor velocity (fig. 3.13)",
            "fig3_13_velocity",
            "[m/s]",
            1.0,
            motor,
            Quantity::Velocity,
        ),
    ];
    for (title, stem, unit, scale, stage, q) in figures {
        let f = Figure::new(title).x_label("time [s]").y_label(unit);
        if let Some(f) = limit_figure(f, &t, scale, (stage, q), single, dual) {
            f.save(dir, stem)?;
        }
    }
    Ok(())
}

/// Figures 3.4, 3.7 and 3.8: the profile, the feedforward, the error.
fn signals(dir: &Path, t: &[f64], single: &Case, dual: &Case) -> Result<(), Error> {
    let um = |v: &[f64]| v.iter().map(|x| x * 1e6).collect::<Vec<_>>();
    let mm = |v: &[f64]| v.iter().map(|x| x * 1e3).collect::<Vec<_>>();
    Figure::new("Piston profile (fig. 3.4)")
        .x_label("time [s]")
        .y_label("radius [mm]")
        .line("r", t, &mm(&dual.fb.r))
        .save(dir, "fig3_4_profile")?;
    let mut f = Figure::new("Feedforward signals (fig. 3.7)")
        .x_label("time [s]")
        .y_label("[V]");
    for (s, name) in ["u3 (linear motor)", "u4 (piezo)"]
        .iter()
        .enumerate()
        .take(dual.ff.ff.len())
    {
        f = f.line(*name, t, &dual.ff.ff[s]);
    }
    f.save(dir, "fig3_7_feedforward")?;
    Figure::new("Tool-tip error (fig. 3.8)")
        .x_label("time [s]")
        .y_label("error [um]")
        .line("single, feedback only", t, &um(&single.fb.error))
        .line("single, FF-MPC", t, &um(&single.ff.error))
        .line("dual, feedback only", t, &um(&dual.fb.error))
        .line("dual, FF-MPC", t, &um(&dual.ff.error))
        .save(dir, "fig3_8_error")?;
    Ok(())
}

/// `f` with quantity `q` of `stage` in both runs of `dual` (and of
/// `single`, where the stage runs there too) and its limit, scaled by
/// `scale`; `None` if the dual stage has no such limit.
fn limit_figure<'a>(
    f: Figure,
    t: &[f64],
    scale: f64,
    (stage, q): (&str, Quantity),
    single: &'a Case,
    dual: &'a Case,
) -> Option<Figure> {
    let find = |c: &'a [Check]| c.iter().find(|x| x.stage == stage && x.quantity == q);
    let sc = |v: &[f64]| v.iter().map(|x| x * scale).collect::<Vec<_>>();
    let (a, b) = (find(&dual.fb_checks)?, find(&dual.ff_checks)?);
    let mut f = f;
    // The motor's quantities exist in the single-stage case too (figs.
    // 3.9, 3.12, 3.13 compare both arrangements).
    if let (Some(sa), Some(sb)) = (find(&single.fb_checks), find(&single.ff_checks)) {
        f = f.line("single, feedback only", t, &sc(&sa.series)).line(
            "single, FF-MPC",
            t,
            &sc(&sb.series),
        );
    }
    Some(
        f.line("dual, feedback only", t, &sc(&a.series))
            .line("dual, FF-MPC", t, &sc(&b.series))
            .limits_pm("limit", a.limit * scale),
    )
}
