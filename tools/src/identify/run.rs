//! The `tools identify` command: run, fit, validate, propose, write (the
//! module docs of [`super`]).

use std::path::{Path, PathBuf};

use controller::config::ControllerConfig;
use controller::identify::{Excitation, IdentifyConfig, Signal};
use nalgebra::{Complex, DMatrix};
use shared_msgs::plant::{PlantDescription, StateSpace};

use super::fit::{self, Discrete};
use super::spectral;
use super::tune::{self, Target};
use super::write;
use crate::launch::{self, LaunchArgs, Mode};
use crate::plot::Figure;

/// Default peak excitation, share of each input limit: small, since the
/// stage is unknown (PILM's soft loop leaves a 0.1 mm window at 10 %).
const DEFAULT_AMPLITUDE: f64 = 0.01;

/// Share of the excitation the fit uses; the rest validates (the chirp's
/// two rounds split there too).
const FIT_SHARE: f64 = controller::identify::CHIRP_FIRST_ROUND;

/// Frequencies of the validation table and the Bode plots.
const FREQS: usize = 40;

/// Rows of the printed per-frequency table per input-output pair.
const TABLE_ROWS: usize = 10;

/// Coherence below which a data point of the frequency response is not
/// trusted (not scored, drawn hollow).
const COHERENCE_MIN: f64 = 0.8;

/// `tools identify` arguments.
#[derive(Clone, Debug, clap::Args)]
#[command(
    after_help = "Exit codes: 0 written; 1 the run or the fit failed (the reason on \
                        stderr, nothing written); 2 usage (a bad flag or file); 3 cannot \
                        start (the domain is in use, a binary is missing); 130 interrupted \
                        (SIGINT or SIGTERM: the run stopped cleanly, nothing written)."
)]
pub struct IdentifyArgs {
    /// Plant file of the stage: its inputs (limits), outputs (encoder
    /// resolutions) and `[sim]`; a `[model]` only if sim-plant emulates it.
    #[arg(long, value_name = "FILE")]
    pub plant: PathBuf,
    /// The plant file to write (and `STAGE.controller.toml` beside it).
    #[arg(long, value_name = "STAGE.toml")]
    pub out: PathBuf,
    /// Bus domain of the run.
    #[arg(long, default_value = shared_msgs::Domain::DEFAULT)]
    pub domain: String,
    /// Clock mode (lockstep: sim-plant only, simulated time).
    #[arg(long, default_value = "realtime")]
    pub mode: Mode,
    /// Excitation signal.
    #[arg(long, default_value = "prbs", value_name = "prbs|chirp|multisine", value_parser = parse_signal)]
    pub excite: Signal,
    /// Peak excitation per input, the input unit: one value, or one per
    /// input separated by commas (default: 1 % of each limit).
    #[arg(long, value_name = "V[,V...]", value_parser = parse_list)]
    pub amplitude: Option<Values>,
    /// Excited band, Hz, `LO:HI` (default: 4 cycles of the duration to a
    /// tenth of the loop rate).
    #[arg(long, value_name = "LO:HI", value_parser = parse_band)]
    pub band: Option<[f64; 2]>,
    /// Excitation time, s.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub duration: f64,
    /// Keep the feedback of `--controller` and add the excitation at the
    /// input (for stages that cannot run open loop).
    #[arg(long)]
    pub closed_loop: bool,
    /// Controller configuration whose loop rate, real-time settings and (with
    /// `--closed-loop`) feedback the run uses (default: the plant's preset
    /// if there is one, else built-in defaults at 1 kHz).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Travel window: half-width around the start position per output,
    /// length unit (one value or one per output, commas); leaving it aborts
    /// to zero drive (default: the loop's following-error guard).
    #[arg(long, value_name = "M[,M...]", value_parser = parse_list)]
    pub window: Option<Values>,
    /// Model order, `N` or `LO:HI` (default: 1 to 12, chosen by validation).
    #[arg(long, value_name = "N|LO:HI", value_parser = parse_orders)]
    pub order: Option<[usize; 2]>,
    /// Crossover of the proposed feedback, Hz (default: the highest with
    /// the margins, up to a tenth of the Nyquist rate).
    #[arg(long, value_name = "HZ", value_parser = parse_positive)]
    pub crossover: Option<f64>,
    /// Seed of the excitation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the report (fit table, frequency response, margins) as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub json: Option<PathBuf>,
    /// Write Bode plots (model vs data, PNG and SVG) into this directory.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Start this bridge instead of sim-plant (as `tools launch --bridge`).
    #[arg(long, value_name = "CMD", conflicts_with = "no_plant")]
    pub bridge: Option<String>,
    /// Start no plant: use the bridge already running in the domain.
    #[arg(long)]
    pub no_plant: bool,
}

fn parse_signal(s: &str) -> Result<Signal, String> {
    match s {
        "prbs" => Ok(Signal::Prbs),
        "chirp" => Ok(Signal::Chirp),
        "multisine" => Ok(Signal::Multisine),
        _ => Err(format!("{s:?}: allowed: prbs, chirp, multisine")),
    }
}

/// Positive numbers given as `A,B,...` (one per channel, the last one for
/// the rest).
#[derive(Clone, Debug, PartialEq)]
pub struct Values(pub Vec<f64>);

fn parse_list(s: &str) -> Result<Values, String> {
    s.split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| format!("{x:?}: allowed: positive numbers separated by commas"))
        })
        .collect::<Result<Vec<f64>, String>>()
        .map(Values)
}

fn parse_positive(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
        .ok_or_else(|| format!("{s:?}: allowed: a positive number"))
}

fn parse_band(s: &str) -> Result<[f64; 2], String> {
    let bad = || format!("{s:?}: allowed: LO:HI in Hz with 0 < LO < HI, e.g. 1:100");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b) = (
        a.trim().parse::<f64>().map_err(|_| bad())?,
        b.trim().parse::<f64>().map_err(|_| bad())?,
    );
    (a.is_finite() && b.is_finite() && a > 0.0 && a < b)
        .then_some([a, b])
        .ok_or_else(bad)
}

fn parse_orders(s: &str) -> Result<[usize; 2], String> {
    let bad = || format!("{s:?}: allowed: N or LO:HI with 1 <= LO <= HI <= 20");
    let (a, b) = s.split_once(':').unwrap_or((s, s));
    let (a, b) = (
        a.trim().parse::<usize>().map_err(|_| bad())?,
        b.trim().parse::<usize>().map_err(|_| bad())?,
    );
    (1 <= a && a <= b && b <= 20)
        .then_some([a, b])
        .ok_or_else(bad)
}

/// Why `tools identify` stopped.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// A flag or input file is wrong.
    #[error("{0}")]
    Usage(String),
    /// The run could not start.
    #[error("{0}")]
    Start(String),
    /// The run went wrong (a fault, a child that failed).
    #[error("the excitation run failed: {0}")]
    Run(String),
    /// The fit, its validation or the proposal failed.
    #[error("{0}")]
    Fit(String),
    /// SIGINT or SIGTERM: the run was stopped cleanly, nothing written.
    #[error("interrupted: the run stopped cleanly (zero drive), nothing was written")]
    Interrupted,
    /// A file could not be written.
    #[error("{path}: {reason}")]
    Write {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
}

impl IdentifyError {
    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) => 2,
            Self::Start(_) => 3,
            Self::Interrupted => 130,
            Self::Run(_) | Self::Fit(_) | Self::Write { .. } => 1,
        }
    }
}

fn write_file(path: &Path, text: &str) -> Result<(), IdentifyError> {
    std::fs::write(path, text).map_err(|e| IdentifyError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// The plant file, with a placeholder `[model]` if it has none (the loop
/// of the run does not use the model: quantized estimate, PID, excitation).
fn load_plant(path: &Path) -> Result<(PlantDescription, bool), IdentifyError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| IdentifyError::Usage(format!("--plant {}: {e}", path.display())))?;
    let bad = |e: String| IdentifyError::Usage(format!("--plant {}: {e}", path.display()));
    let mut table: toml::Table = text.parse().map_err(|e| bad(format!("{e}")))?;
    let has_model = table.contains_key("model");
    if !has_model {
        let count = |k: &str| {
            table
                .get(k)
                .and_then(|v| v.as_array())
                .map_or(0, |a| a.len())
        };
        let (m, p) = (count("input"), count("output"));
        let n = p.max(1);
        let mat = |r: usize, c: usize, diag: f64| {
            toml::Value::Array(
                (0..r)
                    .map(|i| {
                        toml::Value::Array(
                            (0..c)
                                .map(|j| toml::Value::Float(if i == j { diag } else { 0.0 }))
                                .collect(),
                        )
                    })
                    .collect(),
            )
        };
        let mut model = toml::Table::new();
        model.insert("a".into(), mat(n, n, -1.0));
        model.insert("b".into(), mat(n, m, 1.0));
        model.insert("c".into(), mat(p, n, 1.0));
        table.insert("model".into(), toml::Value::Table(model));
    }
    let text = toml::to_string(&table).map_err(|e| bad(e.to_string()))?;
    let d = PlantDescription::from_toml_str(&text).map_err(|e| bad(e.to_string()))?;
    Ok((d, has_model))
}

/// Everything the run measured, ready to fit.
struct Data {
    /// Excitation per tick (N x m).
    r: DMatrix<f64>,
    /// Applied command, offset removed (N x m).
    u: DMatrix<f64>,
    /// Measured position, offset removed (N x p).
    y: DMatrix<f64>,
    /// Ticks missing from the recording (filled: command held, position
    /// interpolated).
    missing: usize,
    /// Largest |excitation|, |command|, |position - start| per channel.
    excitation_peak: Vec<f64>,
    command_peak: Vec<f64>,
    travel_peak: Vec<f64>,
}

fn extract(
    rec: &crate::recording::Recording,
    exc: &Excitation,
    rate_hz: f64,
    m: usize,
    p: usize,
) -> Result<Data, IdentifyError> {
    let n = exc.ticks() as usize;
    let mut have = vec![false; n];
    let mut u = DMatrix::zeros(n, m);
    let mut y = DMatrix::zeros(n, p);
    let (mut u0, mut y0, mut settle) = (vec![0.0; m], vec![0.0; p], 0usize);
    let mut command_peak = vec![0.0f64; m];
    let mut origin = None;
    for s in &rec.samples {
        origin.get_or_insert(s.reference);
        for (i, c) in command_peak.iter_mut().enumerate() {
            *c = c.max(s.command[i].abs());
        }
        let k = (s.path_param * rate_hz).round();
        if k < 0.0 {
            settle += 1;
            u0.iter_mut().zip(&s.command).for_each(|(a, b)| *a += b);
            y0.iter_mut().zip(&s.measured).for_each(|(a, b)| *a += b);
            continue;
        }
        let k = k as usize;
        if k >= n {
            continue;
        }
        have[k] = true;
        for i in 0..m {
            u[(k, i)] = s.command[i];
        }
        for i in 0..p {
            y[(k, i)] = s.measured[i];
        }
    }
    let got = have.iter().filter(|h| **h).count();
    if got < n / 2 || !have[0] {
        return Err(IdentifyError::Run(format!(
            "the recording holds {got} of the {n} excitation ticks (did the run stop early?)"
        )));
    }
    // Fill missed ticks: the plant held the last command; the position is
    // interpolated.
    let mut missing = 0;
    let mut k = 0;
    while k < n {
        if have[k] {
            k += 1;
            continue;
        }
        let start = k;
        while k < n && !have[k] {
            k += 1;
        }
        missing += k - start;
        for j in start..k {
            for i in 0..m {
                u[(j, i)] = u[(start - 1, i)];
            }
            for i in 0..p {
                let a = y[(start - 1, i)];
                let b = if k < n { y[(k, i)] } else { a };
                let w = (j + 1 - start) as f64 / (k + 1 - start) as f64;
                y[(j, i)] = a + w * (b - a);
            }
        }
    }
    let origin = origin.unwrap_or_default();
    let mut travel_peak = vec![0.0f64; p];
    for i in 0..p {
        for k in 0..n {
            travel_peak[i] = travel_peak[i].max((y[(k, i)] - origin[i]).abs());
        }
    }
    // The offsets: the mean of the settling hold (the command that holds the
    // stage there), else the first excitation tick.
    if settle > 0 {
        u0.iter_mut().for_each(|v| *v /= settle as f64);
        y0.iter_mut().for_each(|v| *v /= settle as f64);
    } else {
        (0..m).for_each(|i| u0[i] = u[(0, i)]);
        (0..p).for_each(|i| y0[i] = y[(0, i)]);
    }
    for k in 0..n {
        for i in 0..m {
            u[(k, i)] -= u0[i];
        }
        for i in 0..p {
            y[(k, i)] -= y0[i];
        }
    }
    let mut r = DMatrix::zeros(n, m);
    let mut v = vec![0.0; m];
    let mut excitation_peak = vec![0.0f64; m];
    for k in 0..n {
        exc.value(k as u64, &mut v);
        for i in 0..m {
            r[(k, i)] = v[i];
            excitation_peak[i] = excitation_peak[i].max(v[i].abs());
        }
    }
    Ok(Data {
        r,
        u,
        y,
        missing,
        excitation_peak,
        command_peak,
        travel_peak,
    })
}

/// One row of the validation table.
#[derive(Clone, Debug, serde::Serialize)]
struct Point {
    f_hz: f64,
    data_mag: f64,
    data_phase_deg: f64,
    model_mag: f64,
    model_phase_deg: f64,
    coherence: f64,
}

/// One input-output pair of the validation.
#[derive(Clone, Debug, serde::Serialize)]
struct Pair {
    output: usize,
    input: usize,
    points: Vec<Point>,
    /// Median and largest |model - data| / |data| over the trusted points.
    mag_error_median: f64,
    mag_error_max: f64,
    /// Median and largest phase difference, degrees.
    phase_error_median_deg: f64,
    phase_error_max_deg: f64,
    /// Whether the pair carries signal (its data magnitude is at least 5 %
    /// of the largest pair of its output; coupling terms below are noise).
    significant: bool,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn phase_deg(z: Complex<f64>) -> f64 {
    z.arg().to_degrees()
}

fn wrap_deg(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
}

/// The non-parametric estimate: per frequency the `p x m` response and the
/// coherence per output. PRBS and chirp: the multi-input H1 estimate on the
/// log grid (closed loop from the excitation, `G = S_yr S_ur^-1`). A
/// multisine gives each input its own lines, where the other inputs have no
/// power: column `i` is the single-input H1 estimate at input `i`'s lines
/// (`NaN` elsewhere), so each pair has its own frequencies.
type Estimate = (Vec<f64>, Vec<DMatrix<Complex<f64>>>, Vec<Vec<f64>>);

fn estimate(
    (r, u, y): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
    closed_loop: bool,
    freqs: Vec<f64>,
    rate_hz: f64,
    segment: usize,
) -> Result<Estimate, IdentifyError> {
    let err = |e: spectral::SpectralError| IdentifyError::Fit(format!("frequency response: {e}"));
    let (h, coh) = if closed_loop {
        let yr = spectral::welch(r, y, rate_hz, segment, &freqs).map_err(err)?;
        let ur = spectral::welch(r, u, rate_hz, segment, &freqs).map_err(err)?;
        let h: Vec<DMatrix<Complex<f64>>> =
            yr.h.iter()
                .zip(&ur.h)
                .map(|(a, b)| {
                    b.clone()
                        .try_inverse()
                        .map_or_else(|| a * Complex::new(f64::NAN, 0.0), |bi| a * bi)
                })
                .collect();
        (h, yr.coherence)
    } else {
        let s = spectral::welch(u, y, rate_hz, segment, &freqs).map_err(err)?;
        (s.h, s.coherence)
    };
    Ok((freqs, h, coh))
}

/// One input's non-parametric estimate: frequencies, the response of every
/// output per frequency, the coherence per frequency and output.
type Column = (Vec<f64>, Vec<Vec<Complex<f64>>>, Vec<Vec<f64>>);

fn validate_freq(
    data: &Data,
    exc: &Excitation,
    closed_loop: bool,
    model: &Discrete,
    rate_hz: f64,
    band: [f64; 2],
) -> Result<Vec<Pair>, IdentifyError> {
    let (m, p) = (data.u.ncols(), data.y.ncols());
    let n = data.u.nrows();
    // Segments of at least 4 cycles of the lowest frequency.
    let segment = ((4.0 * rate_hz / band[0]).ceil() as usize).clamp(64, (n / 2).max(64));
    let grid = spectral::log_freqs(band[0], band[1].min(0.45 * rate_hz), FREQS);
    // Per input: its frequencies, the response column and coherence there.
    let mut cols: Vec<Column> = Vec::new();
    if exc.signal() == Signal::Multisine {
        for i in 0..m {
            let lines: Vec<f64> = exc
                .lines_hz(i, rate_hz)
                .into_iter()
                .filter(|f| *f < 0.45 * rate_hz)
                .collect();
            let (ri, ui) = (data.r.columns(i, 1), data.u.columns(i, 1));
            let one = (&ri.into_owned(), &ui.into_owned(), &data.y);
            let (f, h, c) = estimate(one, closed_loop, lines, rate_hz, segment)?;
            let col = h
                .iter()
                .map(|hf| (0..p).map(|o| hf[(o, 0)]).collect())
                .collect();
            cols.push((f, col, c));
        }
    } else {
        let all = (&data.r, &data.u, &data.y);
        let (f, h, c) = estimate(all, closed_loop, grid, rate_hz, segment)?;
        for i in 0..m {
            let col = h
                .iter()
                .map(|hf| (0..p).map(|o| hf[(o, i)]).collect())
                .collect();
            cols.push((f.clone(), col, c.clone()));
        }
    }
    let mut pairs = Vec::new();
    let scale_out: Vec<f64> = (0..p)
        .map(|o| {
            cols.iter()
                .flat_map(|(_, col, _)| col.iter().map(move |hf| hf[o].norm()))
                .filter(|x| x.is_finite())
                .fold(0.0, f64::max)
        })
        .collect();
    for o in 0..p {
        for (i, (freqs, col, coh)) in cols.iter().enumerate() {
            let mut points = Vec::new();
            let (mut me, mut pe) = (Vec::new(), Vec::new());
            let mut peak = 0.0f64;
            for (k, f) in freqs.iter().enumerate() {
                let g = model.freq_response(2.0 * core::f64::consts::PI * f);
                let (gd, gm) = (col[k][o], g[(o, i)]);
                peak = peak.max(gd.norm());
                let c = coh[k][o];
                if c >= COHERENCE_MIN && gd.norm().is_finite() && gd.norm() > 0.0 {
                    me.push((gm.norm() - gd.norm()).abs() / gd.norm());
                    pe.push(wrap_deg(phase_deg(gm) - phase_deg(gd)).abs());
                }
                points.push(Point {
                    f_hz: *f,
                    data_mag: gd.norm(),
                    data_phase_deg: phase_deg(gd),
                    model_mag: gm.norm(),
                    model_phase_deg: phase_deg(gm),
                    coherence: c,
                });
            }
            let max = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
            pairs.push(Pair {
                output: o,
                input: i,
                mag_error_max: max(&me),
                phase_error_max_deg: max(&pe),
                mag_error_median: median(&mut me),
                phase_error_median_deg: median(&mut pe),
                significant: peak >= 0.05 * scale_out[o],
                points,
            });
        }
    }
    Ok(pairs)
}

fn bode(
    dir: &Path,
    plant: &PlantDescription,
    pairs: &[Pair],
    band: [f64; 2],
) -> Result<Vec<PathBuf>, IdentifyError> {
    let mut figs = Vec::new();
    for pr in pairs {
        let name = format!(
            "{} <- {}",
            plant.outputs[pr.output].name, plant.inputs[pr.input].name
        );
        let f: Vec<f64> = pr.points.iter().map(|q| q.f_hz).collect();
        let mm: Vec<f64> = pr.points.iter().map(|q| q.model_mag).collect();
        // Phases unwrapped: the model's along frequency, each data point to
        // the turn nearest the model's at its frequency.
        let mut pm: Vec<f64> = pr.points.iter().map(|q| q.model_phase_deg).collect();
        for k in 1..pm.len() {
            pm[k] -= 360.0 * ((pm[k] - pm[k - 1]) / 360.0).round();
        }
        let trusted: Vec<usize> = (0..pr.points.len())
            .filter(|k| pr.points[*k].coherence >= COHERENCE_MIN)
            .collect();
        let ft: Vec<f64> = trusted.iter().map(|k| f[*k]).collect();
        let mt: Vec<f64> = trusted.iter().map(|k| pr.points[*k].data_mag).collect();
        let pt: Vec<f64> = trusted
            .iter()
            .map(|k| {
                let d = pr.points[*k].data_phase_deg;
                d - 360.0 * ((d - pm[*k]) / 360.0).round()
            })
            .collect();
        let unit = format!("{}/{}", plant.length_unit, plant.input_unit);
        figs.push(
            Figure::new(format!("{name}: magnitude"))
                .log_x()
                .log_y()
                .x_label("frequency [Hz]")
                .y_label(format!("|G| [{unit}]"))
                .band(band[0], band[1])
                .line("model", &f, &mm)
                .points(format!("data (coherence >= {COHERENCE_MIN})"), &ft, &mt),
        );
        figs.push(
            Figure::new(format!("{name}: phase"))
                .log_x()
                .x_label("frequency [Hz]")
                .y_label("phase [deg]")
                .band(band[0], band[1])
                .line("model", &f, &pm)
                .points("data", &ft, &pt),
        );
    }
    crate::plot::save_grid(&figs, 2, dir, "bode").map_err(|e| IdentifyError::Write {
        path: dir.display().to_string(),
        reason: e.to_string(),
    })
}

/// The run's controller configuration as TOML: the base file's text (its
/// loop rate, real-time settings, and with `closed_loop` its feedback) with
/// the identification governor, the `quantized` estimator (model-free), the
/// travel window as the following-error guard, and open loop zero gains;
/// closed loop the integral gains are zeroed (the joint fit needs a
/// controller without a mode on the unit circle; the proportional and
/// derivative parts hold the stage).
fn run_config_toml(
    base_text: &str,
    id: &IdentifyConfig,
    window: &[f64],
    closed_loop: bool,
    p: usize,
) -> Result<String, IdentifyError> {
    let mut t: toml::Table = base_text
        .parse()
        .map_err(|e| IdentifyError::Usage(format!("--controller: {e}")))?;
    let table = |t: &mut toml::Table, k: &str| -> toml::Table {
        t.remove(k)
            .and_then(|v| v.as_table().cloned())
            .unwrap_or_default()
    };
    let mut lp = table(&mut t, "loop");
    lp.insert(
        "following-error".into(),
        toml::Value::Array(window.iter().map(|w| toml::Value::Float(*w)).collect()),
    );
    t.insert("loop".into(), toml::Value::Table(lp));
    let mut est = toml::Table::new();
    est.insert("kind".into(), "quantized".into());
    t.insert("estimator".into(), toml::Value::Table(est));
    let mut g = toml::Table::new();
    g.insert("kind".into(), "identify".into());
    let mut idt = toml::Table::new();
    idt.insert("signal".into(), id.signal.name().into());
    idt.insert(
        "amplitude".into(),
        toml::Value::Array(
            id.amplitude
                .iter()
                .map(|a| toml::Value::Float(*a))
                .collect(),
        ),
    );
    idt.insert(
        "band".into(),
        toml::Value::Array(id.band.iter().map(|a| toml::Value::Float(*a)).collect()),
    );
    idt.insert("duration-s".into(), toml::Value::Float(id.duration_s));
    idt.insert("settle-s".into(), toml::Value::Float(id.settle_s));
    idt.insert("seed".into(), toml::Value::Integer(id.seed as i64));
    g.insert("identify".into(), toml::Value::Table(idt));
    t.insert("governor".into(), toml::Value::Table(g));
    if closed_loop {
        if let Some(axes) = t
            .get_mut("feedback")
            .and_then(|f| f.get_mut("axis"))
            .and_then(|a| a.as_array_mut())
        {
            for a in axes.iter_mut().filter_map(|a| a.as_table_mut()) {
                a.insert("ki".into(), toml::Value::Float(0.0));
            }
        }
    } else {
        let mut fb = toml::Table::new();
        let zero = || {
            let mut a = toml::Table::new();
            a.insert("kp".into(), toml::Value::Float(0.0));
            a.insert("ki".into(), toml::Value::Float(0.0));
            a.insert("kd".into(), toml::Value::Float(0.0));
            toml::Value::Table(a)
        };
        fb.insert(
            "axis".into(),
            toml::Value::Array((0..p).map(|_| zero()).collect()),
        );
        t.insert("feedback".into(), toml::Value::Table(fb));
    }
    toml::to_string(&t).map_err(|e| IdentifyError::Fit(e.to_string()))
}

/// Run `tools identify`; prints the tables, writes the files.
pub fn run(args: &IdentifyArgs) -> Result<serde_json::Value, IdentifyError> {
    shared_msgs::rt::signals::install_stop_handlers();
    let usage = IdentifyError::Usage;
    let (plant, has_model) = load_plant(&args.plant)?;
    if !has_model && !args.no_plant && args.bridge.is_none() {
        return Err(usage(format!(
            "--plant {}: has no [model], so sim-plant cannot emulate it; pass --bridge CMD or \
             --no-plant to identify your stage",
            args.plant.display()
        )));
    }
    let (_, m, p) = plant.dims();
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        return Err(usage(format!(
            "--duration {}: allowed: more than 0 and at most 3600 s",
            args.duration
        )));
    }
    for (flag, path) in [("out", Some(&args.out)), ("json", args.json.as_ref())] {
        if let Some(p) = path {
            launch::check_output(flag, p).map_err(|e| usage(e.to_string()))?;
        }
    }
    if args.out.extension().is_none_or(|e| e != "toml") {
        return Err(usage(format!(
            "--out {}: allowed: a path ending in .toml (the controller configuration goes \
             beside it as STAGE.controller.toml)",
            args.out.display()
        )));
    }
    // The base controller configuration.
    let base_path = match &args.controller {
        Some(c) => Some(c.clone()),
        None => launch::default_controller_for(&plant.name).ok(),
    };
    if args.closed_loop && base_path.is_none() {
        return Err(usage(format!(
            "--closed-loop needs the stabilising feedback of --controller FILE (plant {:?} has \
             no preset configuration)",
            plant.name
        )));
    }
    let base_text = match &base_path {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| usage(format!("--controller {}: {e}", p.display())))?,
        None => String::new(),
    };
    let base = if base_text.is_empty() {
        ControllerConfig::default()
    } else {
        ControllerConfig::from_toml_str(&base_text).map_err(|e| {
            usage(format!(
                "--controller {}: {e}",
                base_path.as_deref().unwrap_or(Path::new("")).display()
            ))
        })?
    };
    let rate_hz = base.loop_.rate_hz;
    let dt = 1.0 / rate_hz;
    let window: Vec<f64> = (0..p)
        .map(|i| match &args.window {
            Some(Values(w)) => *w.get(i).or(w.last()).unwrap_or(&1e-3),
            None => base.loop_.following_error(i, plant.outputs[i].resolution),
        })
        .collect();
    let band = args.band.unwrap_or([
        4.0 / args.duration,
        (rate_hz / 10.0).max(8.0 / args.duration),
    ]);
    let amplitude = match &args.amplitude {
        Some(Values(a)) => (0..m)
            .map(|i| *a.get(i).or(a.last()).unwrap_or(&0.0))
            .collect(),
        None => plant
            .inputs
            .iter()
            .map(|i| DEFAULT_AMPLITUDE * i.limit)
            .collect(),
    };
    let id = IdentifyConfig {
        signal: args.excite,
        amplitude,
        band,
        duration_s: args.duration,
        settle_s: if args.closed_loop { 0.5 } else { 0.2 },
        seed: args.seed,
    };
    if args.closed_loop && args.excite == Signal::Multisine && m > 1 {
        return Err(usage(format!(
            "--excite multisine with --closed-loop: plant {:?} has {m} inputs, and a multisine \
             gives each input its own lines, where the closed loop's response cannot be \
             separated from the feedback; use prbs or chirp",
            plant.name
        )));
    }
    let limits: Vec<f64> = plant.inputs.iter().map(|i| i.limit).collect();
    let exc = Excitation::new(&id, &limits, rate_hz).map_err(|e| {
        usage(format!(
            "the excitation: {e} (flags --amplitude, --band, --duration)"
        ))
    })?;
    let run_text = run_config_toml(&base_text, &id, &window, args.closed_loop, p)?;
    let cfg = ControllerConfig::from_toml_str(&run_text)
        .map_err(|e| usage(format!("the run's controller configuration: {e}")))?;
    // The run's files.
    let work = args.out.with_extension("identify");
    std::fs::create_dir_all(&work).map_err(|e| IdentifyError::Write {
        path: work.display().to_string(),
        reason: e.to_string(),
    })?;
    let plant_run = work.join("plant.toml");
    write_file(
        &plant_run,
        &write::plant_toml(&plant, "the plant file of the identification run"),
    )?;
    let ctrl_run = work.join("controller.toml");
    write_file(&ctrl_run, &run_text)?;
    let csv = work.join("run.csv");
    let _ = std::fs::remove_file(&csv);
    let report_path = work.join("launch.json");
    let _ = std::fs::remove_file(&report_path);
    let la = LaunchArgs {
        mode: args.mode,
        duration: id.settle_s + args.duration + 0.2,
        plant: Some(plant_run.clone()),
        controller: Some(ctrl_run.clone()),
        domain: args.domain.clone(),
        report: Some(report_path),
        record: Some(csv.clone()),
        quiet: true,
        bridge: args.bridge.clone(),
        no_plant: args.no_plant,
        ..LaunchArgs::default()
    };
    let run_desc = format!(
        "{} excitation {:.3}-{:.1} Hz, amplitude {} {}, {} s at {rate_hz} Hz, window {} {}",
        id.signal.name(),
        band[0],
        band[1],
        short(&id.amplitude),
        plant.input_unit,
        args.duration,
        short(&window),
        plant.length_unit
    );
    eprintln!(
        "identify: {} {}, {run_desc}",
        plant.name,
        if args.closed_loop {
            "closed loop"
        } else {
            "open loop"
        },
    );
    let launched = launch::launch(&la);
    let interrupted = match &launched {
        Ok(r) | Err((Some(r), _)) => r["interrupted"] == true,
        Err((None, _)) => false,
    };
    if interrupted {
        return Err(IdentifyError::Interrupted);
    }
    let report = match launched {
        Ok(r) => r,
        Err((r, e)) => {
            let why = r
                .as_ref()
                .and_then(|r| r["failures"].as_array())
                .map(|a| {
                    a.iter()
                        .filter_map(|f| f.as_str())
                        .collect::<Vec<_>>()
                        .join("; ")
                })
                .filter(|s| !s.is_empty())
                .unwrap_or_else(|| e.to_string());
            let hint = match (why.contains("following_error"), args.closed_loop) {
                (true, false) => {
                    " (the stage left the travel window: lower --amplitude, raise the band's \
                     lower edge, widen --window, or hold the stage with --closed-loop)"
                }
                (true, true) => {
                    " (the stage left the travel window: lower --amplitude, raise the band's \
                     lower edge, widen --window, or stiffen the feedback of --controller)"
                }
                _ => "",
            };
            return Err(match e.exit_code() {
                2 => IdentifyError::Usage(why),
                3 => IdentifyError::Start(why),
                _ => {
                    IdentifyError::Run(format!("{why}{hint}; the run's files: {}", work.display()))
                }
            });
        }
    };
    let failures = report["failures"].as_array().map(|a| a.len()).unwrap_or(0);
    if failures > 0 {
        return Err(IdentifyError::Run(format!("{}", report["failures"])));
    }
    let rec = crate::recording::Recording::read(&csv)
        .map_err(|e| IdentifyError::Run(format!("reading the recording: {e}")))?;
    let data = extract(&rec, &exc, rate_hz, m, p)?;
    let orders = args.order.unwrap_or([1, 12]);
    let states = controller_states(&cfg);
    let mut fitted = fit_model(args, &data, dt, p, states, orders, orders[1])?;
    // An order whose model has no continuous equivalent gives way to the
    // next best by validation fit (said, and kept in the report).
    let mut refused = Vec::new();
    let (ac, bc) = loop {
        let model = &fitted.discrete;
        let order = model.a.nrows();
        match fit::d2c(&model.a, &model.b, dt) {
            Ok(c) => break c,
            Err(e) => {
                eprintln!("identify: order {order} has no continuous equivalent: {e}");
                refused.push(order);
                let next = fitted.ranked.iter().copied().find(|o| !refused.contains(o));
                let Some(next) = next else {
                    return Err(IdentifyError::Fit(format!(
                        "no identified order ({:?}) has a continuous equivalent ({e}); try \
                         another --order or a --band further below the Nyquist rate",
                        refused
                    )));
                };
                let scores = fitted.scores.clone();
                let ranked = fitted.ranked.clone();
                fitted = fit_model(args, &data, dt, p, states, [next, next], orders[1])?;
                fitted.scores = scores;
                fitted.ranked = ranked;
            }
        }
    };
    let model = &fitted.discrete;
    let ss = StateSpace {
        a: ac,
        b: bc,
        c: model.c.clone(),
        d: DMatrix::zeros(p, m),
    };
    let pairs = validate_freq(&data, &exc, args.closed_loop, model, rate_hz, band)?;
    let proposal = if m == p {
        let tp = tune::Plant {
            a: ss.a.clone(),
            b: ss.b.clone(),
            c: ss.c.clone(),
        };
        Some(
            tune::propose(
                &tp,
                dt,
                Target {
                    crossover_hz: args.crossover,
                    ..Target::default()
                },
            )
            .map_err(|e| IdentifyError::Fit(format!("the feedback proposal: {e}"))),
        )
    } else {
        None
    };
    let poles_hz: Vec<(f64, f64)> = {
        let ev = ss.a.complex_eigenvalues();
        ev.iter()
            .map(|l| (l.im.abs() / (2.0 * core::f64::consts::PI), l.re))
            .collect()
    };
    let when = {
        let s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        format!("unix time {s}")
    };
    let fit_text: Vec<String> = fitted
        .validation_fit
        .iter()
        .zip(&plant.outputs)
        .map(|(f, o)| format!("{} {f:.1} %", o.name))
        .collect();
    let header = format!(
        "Written by `tools identify` ({when}) from {}.\n\
         Run: {} on domain {:?}, {run_desc} ({} ticks missing).\n\
         Fit: {}, order {} (chosen by validation fit), {} samples fitted, {} validated.\n\
         Validation fit ({}, normalised RMS, on data not used for the fit): {}.\n\
         The model is continuous time, from the discrete fit by the inverse of the\n\
         zero-order hold; its states have no physical meaning.",
        args.plant.display(),
        if args.closed_loop {
            "closed loop (joint input-output, the excitation as instrument)"
        } else {
            "open loop"
        },
        args.domain,
        data.missing,
        if args.closed_loop {
            "closed-loop MOESP"
        } else {
            "PO-MOESP"
        },
        model.a.nrows(),
        fitted.fit_samples,
        fitted.validation_samples,
        if args.closed_loop {
            "k-step-ahead prediction"
        } else {
            "simulation"
        },
        fit_text.join(", ")
    );
    let mut out_plant = plant.clone();
    out_plant.model = ss.clone();
    out_plant.sim.initial_state.clear();
    let out_text = write::plant_toml(&out_plant, &header);
    // The file must read back as what was fitted.
    PlantDescription::from_toml_str(&out_text)
        .map_err(|e| IdentifyError::Fit(format!("the written plant file does not load: {e}")))?;
    let ctrl_out = args.out.with_extension("controller.toml");
    let proposal = match proposal {
        Some(Ok(p)) => Some(p),
        Some(Err(e)) => {
            eprintln!("identify: no feedback proposal: {e}");
            None
        }
        None => None,
    };
    write_file(&args.out, &out_text)?;
    if let Some(pr) = &proposal {
        let text = write::controller_toml(
            &write::ControllerFile {
                header: &format!(
                    "Written by `tools identify` ({when}) for {}: the proposed feedback on the \
                     identified model\n(closed-loop spectral radius {:.4}), the travel window \
                     as the following-error guard, a small demo circle.",
                    args.out.display(),
                    pr.closed_loop_spectral_radius
                ),
                rate_hz,
                following_error: &window,
            },
            pr,
        );
        ControllerConfig::from_toml_str(&text).map_err(|e| {
            IdentifyError::Fit(format!(
                "the written controller configuration does not load: {e}"
            ))
        })?;
        write_file(&ctrl_out, &text)?;
    }
    let plots = match &args.plots {
        Some(d) => bode(d, &plant, &pairs, band)?,
        None => Vec::new(),
    };
    let rep = serde_json::json!({
        "plant": plant.name,
        "out": args.out.display().to_string(),
        "controller_out": proposal.as_ref().map(|_| ctrl_out.display().to_string()),
        "mode": format!("{:?}", args.mode).to_lowercase(),
        "closed_loop": args.closed_loop,
        "signal": id.signal.name(),
        "band_hz": band,
        "amplitude": id.amplitude,
        "duration_s": args.duration,
        "rate_hz": rate_hz,
        "window": window,
        "samples": data.u.nrows(),
        "missing_ticks": data.missing,
        "excitation_peak": data.excitation_peak,
        "command_peak": data.command_peak,
        "travel_peak": data.travel_peak,
        "limits": limits,
        "order": model.a.nrows(),
        "orders": fitted.scores,
        "orders_without_continuous_equivalent": refused,
        "validation_fit_percent": fitted.validation_fit,
        "frequency_response": pairs,
        "model": {
            "a": rows(&ss.a), "b": rows(&ss.b), "c": rows(&ss.c),
            "poles": poles_hz.iter().map(|(f, re)| serde_json::json!({"hz": f, "re": re})).collect::<Vec<_>>(),
        },
        "proposal": proposal.as_ref().map(proposal_json),
        "plots": plots.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "run_dir": work.display().to_string(),
    });
    print_report(&rep, &plant);
    if let Some(j) = &args.json {
        let text = serde_json::to_string_pretty(&rep).unwrap_or_default();
        write_file(j, &text)?;
    }
    Ok(rep)
}

/// `[a, b]` with 4 significant digits.
fn short(v: &[f64]) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x:.4e}")).collect();
    format!("[{}]", s.join(", "))
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| (0..m.ncols()).map(|c| m[(r, c)]).collect())
        .collect()
}

fn proposal_json(p: &tune::Proposal) -> serde_json::Value {
    serde_json::json!({
        "decoupling": match p.decoupling {
            tune::Decoupling::None => "none",
            tune::Decoupling::TranslationRotation => "translation-rotation",
        },
        "closed_loop_spectral_radius": p.closed_loop_spectral_radius,
        "axes": p.axes.iter().map(|a| serde_json::json!({
            "kp": a.gains.kp, "ki": a.gains.ki, "kd": a.gains.kd,
            "derivative_filter_s": a.gains.derivative_filter_s,
            "crossover_hz": a.crossover_hz,
            "phase_margin_deg": a.phase_margin_deg,
            "gain_margin_db": if a.gain_margin_db.is_finite() { serde_json::json!(a.gain_margin_db) } else { serde_json::Value::Null },
        })).collect::<Vec<_>>(),
    })
}

/// States of the run's feedback law (the joint closed-loop fit has them
/// too): per control axis the filtered derivative and the last error.
fn controller_states(c: &ControllerConfig) -> usize {
    c.feedback
        .axis
        .iter()
        .map(|a| usize::from(a.kd != 0.0) * (1 + usize::from(a.derivative_filter_s > 0.0)))
        .sum()
}

/// The fitted discrete model and its scores.
struct Fitted {
    discrete: Discrete,
    scores: serde_json::Value,
    /// The orders tried, best validation fit first.
    ranked: Vec<usize>,
    validation_fit: Vec<f64>,
    fit_samples: usize,
    validation_samples: usize,
}

/// Fit the orders `lo..=hi` (the best by validation), with the horizon of
/// the largest order `top` the run considers (so a refit of one order is the
/// same model).
#[allow(clippy::too_many_arguments)]
fn fit_model(
    args: &IdentifyArgs,
    data: &Data,
    dt: f64,
    p: usize,
    controller_states: usize,
    [lo, hi]: [usize; 2],
    top: usize,
) -> Result<Fitted, IdentifyError> {
    let n = data.u.nrows();
    let split = (n as f64 * FIT_SHARE) as usize;
    let horizon = (2 * top).max(10).div_ceil(p.max(1)).max(top + 1);
    // The fit scales every channel itself (`fit` module docs).
    let (us, ys, rs) = (&data.u, &data.y, &data.r);
    let part = |x: &DMatrix<f64>, a: usize, b: usize| x.rows(a, b - a).into_owned();
    let err = |e: fit::FitError| IdentifyError::Fit(format!("the fit: {e}"));
    let (d, scores) = if args.closed_loop {
        fit::closed_loop_select(
            &part(rs, 0, split),
            &part(us, 0, split),
            &part(ys, 0, split),
            &part(us, split, n),
            &part(ys, split, n),
            top + controller_states,
            lo..=hi,
            horizon,
            dt,
        )
        .map_err(err)?
    } else {
        fit::select_order(
            &part(us, 0, split),
            &part(ys, 0, split),
            &part(us, split, n),
            &part(ys, split, n),
            lo..=hi,
            horizon,
            dt,
            true,
        )
        .map_err(err)?
    };
    let chosen = d.a.nrows();
    let validation_fit = scores
        .iter()
        .find(|s| s.order == chosen)
        .map(|s| s.fit_percent.clone())
        .unwrap_or_default();
    let scores_json = serde_json::json!(
        scores
            .iter()
            .map(|s| serde_json::json!({"order": s.order, "fit_percent": s.fit_percent, "mean_fit": s.mean_fit}))
            .collect::<Vec<_>>()
    );
    let mut ranked: Vec<(usize, f64)> = scores.iter().map(|s| (s.order, s.mean_fit)).collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
    Ok(Fitted {
        discrete: d,
        scores: scores_json,
        ranked: ranked.into_iter().map(|r| r.0).collect(),
        validation_fit,
        fit_samples: split,
        validation_samples: n - split,
    })
}

fn print_report(r: &serde_json::Value, plant: &PlantDescription) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "identify {}: {}, {} samples ({} missing), order {}",
        r["plant"].as_str().unwrap_or(""),
        if r["closed_loop"] == true {
            "closed loop"
        } else {
            "open loop"
        },
        r["samples"],
        r["missing_ticks"],
        r["order"]
    );
    println!("\norder  validation fit per output (%)");
    for s in r["orders"].as_array().into_iter().flatten() {
        let fits: Vec<String> = s["fit_percent"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|x| match f(x) {
                // An unstable candidate's simulation runs away.
                v if v < -1e3 || !v.is_finite() => format!("{:>7}", "diverged"),
                v => format!("{v:7.2}"),
            })
            .collect();
        let mark = if s["order"] == r["order"] {
            "  <- chosen"
        } else {
            ""
        };
        println!("{:5}  {}{mark}", s["order"], fits.join(" "));
    }
    println!(
        "\nfrequency response, model vs Welch estimate (coherence >= {COHERENCE_MIN} scored):"
    );
    println!(
        "{:<16} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9} {:>6}",
        "pair", "f [Hz]", "|data|", "|model|", "err %", "ph data", "ph model", "coh"
    );
    for pr in r["frequency_response"].as_array().into_iter().flatten() {
        let (o, i) = (
            pr["output"].as_u64().unwrap_or(0) as usize,
            pr["input"].as_u64().unwrap_or(0) as usize,
        );
        let name = format!("{}<-{}", plant.outputs[o].name, plant.inputs[i].name);
        let pts = pr["points"].as_array().cloned().unwrap_or_default();
        let step = (pts.len() / TABLE_ROWS).max(1);
        for q in pts.iter().step_by(step) {
            let (dm, mm) = (f(&q["data_mag"]), f(&q["model_mag"]));
            println!(
                "{:<16} {:>10.3} {:>10.3e} {:>9.3e} {:>9.2} {:>9.1} {:>9.1} {:>6.3}",
                name,
                f(&q["f_hz"]),
                dm,
                mm,
                100.0 * (mm - dm).abs() / dm,
                f(&q["data_phase_deg"]),
                f(&q["model_phase_deg"]),
                f(&q["coherence"])
            );
        }
        println!(
            "{:<16} magnitude error median {:.2} %, max {:.2} %; phase median {:.1}, max {:.1} deg{}",
            name,
            100.0 * f(&pr["mag_error_median"]),
            100.0 * f(&pr["mag_error_max"]),
            f(&pr["phase_error_median_deg"]),
            f(&pr["phase_error_max_deg"]),
            if pr["significant"] == true {
                ""
            } else {
                " (a weak coupling term)"
            }
        );
    }
    // A main channel whose data is not coherent over much of the band: the
    // excitation is too weak there (below the encoder's count, or the noise).
    for pr in r["frequency_response"].as_array().into_iter().flatten() {
        if pr["output"] != pr["input"] {
            continue;
        }
        let pts = pr["points"].as_array().cloned().unwrap_or_default();
        let weak: Vec<f64> = pts
            .iter()
            .filter(|q| f(&q["coherence"]) < COHERENCE_MIN)
            .map(|q| f(&q["f_hz"]))
            .collect();
        if weak.len() * 5 > pts.len() {
            println!(
                "warning: output {} has coherence below {COHERENCE_MIN} at {} of {} frequencies \
                 ({:.3} to {:.1} Hz): raise --amplitude or narrow --band",
                pr["output"],
                weak.len(),
                pts.len(),
                weak.iter().copied().fold(f64::INFINITY, f64::min),
                weak.iter().copied().fold(0.0, f64::max)
            );
        }
    }
    match r["proposal"].as_object() {
        Some(p) => {
            println!(
                "\nfeedback proposal (decoupling {}; closed-loop spectral radius {:.4}):",
                p["decoupling"].as_str().unwrap_or(""),
                f(&p["closed_loop_spectral_radius"])
            );
            println!(
                "{:>4} {:>12} {:>12} {:>12} {:>10} {:>10} {:>8} {:>8}",
                "axis", "kp", "ki", "kd", "tf [s]", "fc [Hz]", "PM deg", "GM dB"
            );
            for (k, a) in p["axes"].as_array().into_iter().flatten().enumerate() {
                println!(
                    "{k:>4} {:>12.4e} {:>12.4e} {:>12.4e} {:>10.2e} {:>10.1} {:>8.1} {:>8}",
                    f(&a["kp"]),
                    f(&a["ki"]),
                    f(&a["kd"]),
                    f(&a["derivative_filter_s"]),
                    f(&a["crossover_hz"]),
                    f(&a["phase_margin_deg"]),
                    a["gain_margin_db"]
                        .as_f64()
                        .map_or("inf".into(), |g| format!("{g:.1}"))
                );
            }
        }
        None => println!("\nno feedback proposal"),
    }
    println!("\nwrote {}", r["out"].as_str().unwrap_or(""));
    if let Some(c) = r["controller_out"].as_str() {
        println!("wrote {c}");
    }
    for p in r["plots"].as_array().into_iter().flatten() {
        println!("plot  {}", p.as_str().unwrap_or(""));
    }
}
