//! The files `tools identify` writes: the plant file (the documented format
//! of `shared_msgs::plant`, every key written, so it reads back equal) and
//! the controller configuration beside it.

use std::fmt::Write as _;

use nalgebra::DMatrix;
use shared_msgs::plant::PlantDescription;

use super::tune::{Decoupling, Proposal};

/// A TOML string literal.
fn quote(s: &str) -> String {
    let mut o = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            '\n' => o.push_str("\\n"),
            c if c.is_control() => {
                let _ = write!(o, "\\u{:04x}", c as u32);
            }
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

/// A float TOML reads back to the same bits (`{:?}` is the shortest
/// round-trip form; TOML needs a digit after the point).
fn num(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains(['.', 'e', 'E']) || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

fn matrix(name: &str, m: &DMatrix<f64>) -> String {
    let mut o = format!("{name} = [\n");
    for r in 0..m.nrows() {
        let row: Vec<String> = (0..m.ncols()).map(|c| num(m[(r, c)])).collect();
        let _ = writeln!(o, "    [{}],", row.join(", "));
    }
    o.push_str("]\n");
    o
}

/// Comment lines: each line of `text` behind `# `.
pub fn comment(text: &str) -> String {
    text.lines()
        .map(|l| {
            if l.is_empty() {
                "#\n".to_string()
            } else {
                format!("# {l}\n")
            }
        })
        .collect()
}

/// The plant file of `d` with `header` (comment lines) on top.
pub fn plant_toml(d: &PlantDescription, header: &str) -> String {
    let mut o = comment(header);
    let _ = writeln!(o, "\nname = {}", quote(&d.name));
    let _ = writeln!(o, "length-unit = {}", quote(&d.length_unit));
    let _ = writeln!(o, "input-unit = {}\n", quote(&d.input_unit));
    o.push_str("[model]\n");
    for (n, m) in [
        ("a", &d.model.a),
        ("b", &d.model.b),
        ("c", &d.model.c),
        ("d", &d.model.d),
    ] {
        o.push_str(&matrix(n, m));
    }
    for i in &d.inputs {
        let _ = write!(
            o,
            "\n[[input]]\nname = {}\nlimit = {}\n",
            quote(&i.name),
            num(i.limit)
        );
    }
    for y in &d.outputs {
        let _ = write!(
            o,
            "\n[[output]]\nname = {}\nresolution = {}\n",
            quote(&y.name),
            num(y.resolution)
        );
        if let Some(v) = y.max_velocity {
            let _ = writeln!(o, "max-velocity = {}", num(v));
        }
    }
    let s = &d.sim;
    let _ = write!(
        o,
        "\n[sim]\nframe-rate-hz = {}\nposition-noise = {}\nnoise-correlation-s = {}\n\
         timestamp-jitter-ns = {}\ninput-disturbance = {}\n\
         input-disturbance-correlation-s = {}\nseed = {}\nwatchdog-ms = {}\n",
        num(s.frame_rate_hz),
        num(s.position_noise),
        num(s.noise_correlation_s),
        num(s.timestamp_jitter_ns),
        num(s.input_disturbance),
        num(s.input_disturbance_correlation_s),
        s.seed,
        num(s.watchdog_ms),
    );
    if !s.initial_state.is_empty() {
        let v: Vec<String> = s.initial_state.iter().map(|x| num(*x)).collect();
        let _ = writeln!(o, "initial-state = [{}]", v.join(", "));
    }
    o
}

/// What the controller configuration beside the plant file holds besides
/// the gains.
#[derive(Clone, Debug)]
pub struct ControllerFile<'a> {
    /// Comment lines on top.
    pub header: &'a str,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// The travel window kept as the following-error guard, per output.
    pub following_error: &'a [f64],
}

/// The controller configuration with the proposed feedback: the `quantized`
/// estimator (model-free), the demo path (a small circle, so `tools launch`
/// shows the loop moving: the largest whose steady-state input is a tenth of
/// each limit on the identified model) and the proposal's PID per control
/// axis.
pub fn controller_toml(f: &ControllerFile<'_>, p: &Proposal) -> String {
    let list = |v: &[f64]| v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ");
    let mut o = comment(f.header);
    let _ = write!(
        o,
        "\n[loop]\nrate-hz = {}\nfollowing-error = [{}]\n\n[estimator]\nkind = \"quantized\"\n\n\
         [governor]\nkind = \"demo-path\"\n\n[governor.demo-path]\nshape = \"circle\"\n\
         amplitude = []\nmax-input-fraction = 0.1\nperiod-s = 2.0\nramp-s = 0.5\n\n\
         [feedback]\ndecoupling = \"{}\"\n",
        num(f.rate_hz),
        list(f.following_error),
        match p.decoupling {
            Decoupling::None => "none",
            Decoupling::TranslationRotation => "translation-rotation",
        },
    );
    for (i, a) in p.axes.iter().enumerate() {
        let g = &a.gains;
        let _ = write!(
            o,
            "\n# axis {i}: crossover {:.1} Hz, phase margin {:.1} deg, gain margin {:.1} dB\n\
             [[feedback.axis]]\nkp = {}\nki = {}\nkd = {}\nderivative-filter-s = {}\n",
            a.crossover_hz,
            a.phase_margin_deg,
            a.gain_margin_db,
            num(g.kp),
            num(g.ki),
            num(g.kd),
            num(g.derivative_filter_s),
        );
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::tune::{AxisDesign, Gains};

    #[test]
    fn every_preset_plant_reads_back_equal_and_the_controller_file_loads() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let mut seen = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with("controller") || p.extension().is_none_or(|x| x != "toml") {
                continue;
            }
            let Ok(d) = PlantDescription::from_file(&p) else {
                continue;
            };
            let text = plant_toml(&d, "written by a test\n\nsecond paragraph");
            let back = PlantDescription::from_toml_str(&text)
                .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
            assert_eq!(back, d, "{name}");
            assert!(text.starts_with("# written by a test\n#\n# second"));
            seen += 1;
        }
        assert!(seen >= 3, "{seen} plant files in {}", dir.display());
        let p = Proposal {
            decoupling: Decoupling::TranslationRotation,
            axes: vec![
                AxisDesign {
                    gains: Gains {
                        kp: 1.5e6,
                        ki: 3e7,
                        kd: 1e4,
                        derivative_filter_s: 1e-4,
                    },
                    crossover_hz: 50.0,
                    phase_margin_deg: 45.0,
                    gain_margin_db: 7.5,
                };
                2
            ],
            closed_loop_spectral_radius: 0.99,
        };
        let text = controller_toml(
            &ControllerFile {
                header: "x",
                rate_hz: 1000.0,
                following_error: &[1e-4, 2e-4],
            },
            &p,
        );
        let c = controller::config::ControllerConfig::from_toml_str(&text)
            .unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(c.feedback.axis.len(), 2);
        assert_eq!(c.feedback.axis[1].kp, 1.5e6);
        assert_eq!(
            c.feedback.decoupling,
            controller::feedback::Decoupling::TranslationRotation
        );
        assert_eq!(c.loop_.following_error(1, 1e-9), 2e-4);
    }
}
