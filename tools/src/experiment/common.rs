//! What every experiment shares: the output flags, the JSON writer, the
//! progress bar and the order statistics of the reports.

use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

/// Where an experiment writes its results and how much of it runs; the
/// same flags on every experiment (`#[command(flatten)]`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct OutputArgs {
    /// Write the JSON summary (stable keys) to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write the figures (PNG and SVG) into this directory.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Quick form (what CI runs): a smaller version of every part; the
    /// experiment's help says what it leaves out.
    // `--short` is the older spelling (subcount, ffmpc), kept for scripts.
    #[arg(long, alias = "short")]
    pub quick: bool,
}

/// The controller configuration and plant description a run reads; the
/// same flags on every experiment (`#[command(flatten)]`). Each experiment
/// has its own presets for what is not given (its description names them).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    /// Controller configuration (TOML). Default: the experiment's preset
    /// (see the description above).
    // `--config` is the older spelling (contour, ffmpc), kept for scripts.
    #[arg(long, value_name = "FILE", alias = "config")]
    pub controller: Option<PathBuf>,
    /// Plant description (TOML). Default: the experiment's preset (see
    /// the description above).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
}

impl ConfigArgs {
    /// `--controller`, else the preset `preset` (see [`preset_path`]).
    pub fn controller_or(&self, preset: impl AsRef<Path>) -> PathBuf {
        self.controller
            .clone()
            .unwrap_or_else(|| preset_path(preset.as_ref()))
    }

    /// `--plant`, else the preset `preset` (see [`preset_path`]).
    pub fn plant_or(&self, preset: impl AsRef<Path>) -> PathBuf {
        self.plant
            .clone()
            .unwrap_or_else(|| preset_path(preset.as_ref()))
    }
}

/// A preset file (`config/...`, relative to the workspace): from the
/// current directory if it has one there (a user's edited copy), else from
/// the workspace this binary was built from, so the experiments run from
/// any directory.
pub fn preset_path(preset: &Path) -> PathBuf {
    if preset.is_absolute() || preset.is_file() {
        return preset.to_path_buf();
    }
    crate::procs::workspace_root().join(preset)
}

/// A result file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {reason}")]
pub struct WriteError {
    /// The file.
    pub path: String,
    /// What the OS (or the serialiser) said.
    pub reason: String,
}

/// Write `value` as pretty JSON to `path`, creating its directory.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), WriteError> {
    let err = |reason: String| WriteError {
        path: path.display().to_string(),
        reason,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| err(e.to_string()))?;
    std::fs::write(path, text).map_err(|e| err(e.to_string()))
}

/// A progress bar of `len` steps drawn with the indicatif `template`.
///
/// # Panics
/// If `template` is not a valid indicatif template (they are constants).
pub fn progress_bar(len: u64, template: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(template)
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

/// Quantiles of a series.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Quantiles {
    /// Median.
    pub p50: f64,
    /// 99 %.
    pub p99: f64,
    /// 99.9 %.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

impl Quantiles {
    /// Every quantile times `factor` (e.g. `1e-3`: ns to us).
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            p50: self.p50 * factor,
            p99: self.p99 * factor,
            p999: self.p999 * factor,
            max: self.max * factor,
        }
    }
}

/// The element of `sorted` (ascending) at the fraction `q` of its index
/// range, rounded to the nearest index; `None` if it is empty.
pub fn quantile<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    let last = sorted.len().checked_sub(1)?;
    let i = (last as f64 * q).round() as usize;
    Some(sorted[i.min(last)])
}

/// [`Quantiles`] of `v` (NaN where `v` is empty).
pub fn quantiles(mut v: Vec<f64>) -> Quantiles {
    v.sort_by(f64::total_cmp);
    let q = |q: f64| quantile(&v, q).unwrap_or(f64::NAN);
    Quantiles {
        p50: q(0.5),
        p99: q(0.99),
        p999: q(0.999),
        max: q(1.0),
    }
}

/// Root mean square of `xs` (0 when empty).
pub fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in xs {
        s += x * x;
        n += 1;
    }
    if n == 0 { 0.0 } else { (s / n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_round_to_the_nearest_index_and_empty_is_nan() {
        let v: Vec<f64> = (0..=10).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), Some(5.0));
        assert_eq!(quantile(&v, 0.94), Some(9.0));
        assert_eq!(quantile(&v, 0.96), Some(10.0));
        assert_eq!(quantile::<u64>(&[], 0.5), None);
        // Even length: the upper of the two middle elements.
        assert_eq!(quantile(&[1, 2, 3, 4], 0.5), Some(3));
        let q = quantiles(vec![3.0, 1.0, 2.0]);
        assert_eq!((q.p50, q.max), (2.0, 3.0));
        assert!(quantiles(Vec::new()).p50.is_nan());
    }

    #[derive(clap::Parser, Debug)]
    struct Cli {
        #[command(flatten)]
        inputs: ConfigArgs,
        #[command(flatten)]
        output: OutputArgs,
    }

    #[test]
    fn the_old_spellings_set_the_new_flags_and_presets_fill_the_rest() {
        use clap::Parser;
        let old = Cli::try_parse_from(["x", "--short", "--config", "c.toml"]).unwrap();
        let new = Cli::try_parse_from(["x", "--quick", "--controller", "c.toml"]).unwrap();
        for c in [old, new] {
            assert!(c.output.quick);
            assert_eq!(
                c.inputs.controller_or("preset.toml"),
                PathBuf::from("c.toml")
            );
            // A preset missing here comes from the workspace.
            assert_eq!(
                c.inputs.plant_or("config/maps.toml"),
                crate::procs::workspace_root().join("config/maps.toml")
            );
            assert!(c.inputs.plant_or("config/maps.toml").is_file());
        }
        let none = Cli::try_parse_from(["x"]).unwrap();
        assert!(!none.output.quick && none.output.json.is_none());
        assert!(Cli::try_parse_from(["x", "--shorter"]).is_err());
    }

    #[test]
    fn rms_of_nothing_is_zero() {
        assert_eq!(rms(std::iter::empty()), 0.0);
        assert_eq!(rms([3.0, -3.0].into_iter()), 3.0);
    }
}
