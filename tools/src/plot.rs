//! Line plots written as PNG and SVG, like the dissertation's figures.
//!
//! One small builder shared by every experiment so all figures look alike:
//! titled axes with units, a legend beside the data (never over it), limits
//! drawn as dashed red lines across the whole x range, optional log-scale x
//! and y axes, an equal-aspect option for x-y paths, several panels in one
//! file.
//!
//! Ticks are chosen here, not by plotters: linear axes step by 1, 2 or 5
//! times a power of ten and a tick within a rounding error of zero reads
//! `0` (never `-1.11e-16`); log axes are labelled at 1-2-5 within each
//! decade, or at decades when they span more than three.
//!
//! ```no_run
//! use tools::plot::Figure;
//! let t = [0.0, 1.0, 2.0];
//! Figure::new("Contour error")
//!     .x_label("time [s]")
//!     .y_label("error [nm]")
//!     .line("measured", &t, &[1.0, 4.0, 2.0])
//!     .limit("bound", 10.0)
//!     .save(std::path::Path::new("out"), "contour_error")
//!     .unwrap();
//! ```
//!
//! Text is rendered with the DejaVu Sans font compiled into the binary, so
//! plots look the same on a machine without any fonts installed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;

/// A plot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The output directory could not be created.
    #[error("cannot create plot directory {path}: {reason}")]
    Dir {
        /// The directory.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// Drawing or encoding failed.
    #[error("cannot draw {path}: {reason}")]
    Draw {
        /// The file being written.
        path: String,
        /// What plotters said.
        reason: String,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Line,
    Points,
    Step,
    /// Bars from the axis bottom; each point is (left edge, height), the
    /// right edge is the next point's left edge (the last bar repeats the
    /// previous width).
    Bars,
}

#[derive(Clone, Debug)]
struct Series {
    name: String,
    points: Vec<(f64, f64)>,
    kind: Kind,
}

#[derive(Clone, Debug)]
struct Limit {
    name: String,
    value: f64,
    /// Drawn in the colour of this series (a limit that belongs to one of
    /// several curves), else in the limit red.
    series: Option<usize>,
}

/// One panel: axes, series, limit lines.
#[derive(Clone, Debug)]
pub struct Figure {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    limits: Vec<Limit>,
    log_x: bool,
    log_y: bool,
    equal_aspect: bool,
    /// A y span the axis always covers (a 0/1 flag that is never 1 still
    /// shows both levels).
    y_span: Option<(f64, f64)>,
    /// An x span shaded behind the data (a valid band).
    x_band: Option<(f64, f64)>,
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];
const LIMIT_COLOR: RGBColor = RGBColor(214, 39, 40);
const PANEL_SIZE: (u32, u32) = (900, 560);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled font is valid; failure would only mean text is missing.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

impl Figure {
    /// An empty panel with a title.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            limits: Vec::new(),
            log_x: false,
            log_y: false,
            equal_aspect: false,
            y_span: None,
            x_band: None,
        }
    }

    /// Shade the x span `lo..hi` behind the data (e.g. the band a model is
    /// valid in).
    pub fn band(mut self, lo: f64, hi: f64) -> Self {
        self.x_band = Some((lo, hi));
        self
    }

    /// The y axis covers at least `lo..hi` whatever the data.
    pub fn y_span(mut self, lo: f64, hi: f64) -> Self {
        self.y_span = Some((lo, hi));
        self
    }

    /// Equal scales on both axes (one unit is as long on x as on y), as an
    /// x-y path must be drawn; the shorter range is widened about its centre.
    /// Ignored with a log axis.
    pub fn equal_aspect(mut self) -> Self {
        self.equal_aspect = true;
        self
    }

    /// Label of the x axis, with its unit.
    pub fn x_label(mut self, label: impl Into<String>) -> Self {
        self.x_label = label.into();
        self
    }

    /// Label of the y axis, with its unit.
    pub fn y_label(mut self, label: impl Into<String>) -> Self {
        self.y_label = label.into();
        self
    }

    /// Logarithmic y axis (non-positive values are left out).
    pub fn log_y(mut self) -> Self {
        self.log_y = true;
        self
    }

    /// Logarithmic x axis (points at non-positive x are left out; limit
    /// lines span the data).
    pub fn log_x(mut self) -> Self {
        self.log_x = true;
        self
    }

    fn add(mut self, name: impl Into<String>, xs: &[f64], ys: &[f64], kind: Kind) -> Self {
        let points = xs
            .iter()
            .zip(ys)
            .map(|(&x, &y)| (x, y))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        self.series.push(Series {
            name: name.into(),
            points,
            kind,
        });
        self
    }

    /// A line through `(xs[i], ys[i])`; non-finite points are skipped.
    pub fn line(self, name: impl Into<String>, xs: &[f64], ys: &[f64]) -> Self {
        self.add(name, xs, ys, Kind::Line)
    }

    /// Markers at `(xs[i], ys[i])`.
    pub fn points(self, name: impl Into<String>, xs: &[f64], ys: &[f64]) -> Self {
        self.add(name, xs, ys, Kind::Points)
    }

    /// A staircase (zero-order hold), as a quantised signal looks.
    pub fn step(self, name: impl Into<String>, xs: &[f64], ys: &[f64]) -> Self {
        self.add(name, xs, ys, Kind::Step)
    }

    /// A histogram: a bar from `edges[i]` to `edges[i + 1]` of height
    /// `counts[i]` (on a log y axis, from the bottom of the axis).
    pub fn bars(self, name: impl Into<String>, edges: &[f64], counts: &[f64]) -> Self {
        self.add(name, edges, counts, Kind::Bars)
    }

    /// A horizontal limit line at `value` (drawn dashed, in red, across the
    /// whole x range).
    pub fn limit(mut self, name: impl Into<String>, value: f64) -> Self {
        if value.is_finite() {
            self.limits.push(Limit {
                name: name.into(),
                value,
                series: None,
            });
        }
        self
    }

    /// A limit line of the series added last, dashed in that series'
    /// colour: where a panel holds several curves, each with its own limit
    /// (figure 4.12's feeds and their `f_max`), the colour tells which is
    /// whose.
    pub fn limit_of_last(mut self, name: impl Into<String>, value: f64) -> Self {
        let series = self.series.len().checked_sub(1);
        self = self.limit(name, value);
        if let Some(l) = self.limits.last_mut().filter(|_| value.is_finite()) {
            l.series = series;
        }
        self
    }

    /// Red, or the colour of the limit's curve darkened by a third (so it
    /// stands out of that curve's own noise).
    fn limit_color(&self, l: &Limit) -> RGBColor {
        l.series.map_or(LIMIT_COLOR, |i| {
            let RGBColor(r, g, b) = PALETTE[i % PALETTE.len()];
            let dark = |c: u8| (f64::from(c) * 0.65) as u8;
            RGBColor(dark(r), dark(g), dark(b))
        })
    }

    /// A symmetric pair of limit lines at `+value` and `-value`.
    pub fn limits_pm(self, name: impl Into<String>, value: f64) -> Self {
        let name = name.into();
        self.limit(name.clone(), value).limit(String::new(), -value)
    }

    /// Write `<dir>/<stem>.png` and `<dir>/<stem>.svg`; returns both paths.
    pub fn save(&self, dir: &Path, stem: &str) -> Result<Vec<PathBuf>, PlotError> {
        save_grid(std::slice::from_ref(self), 1, dir, stem)
    }

    fn y_map(&self, y: f64) -> Option<f64> {
        log_map(self.log_y, y)
    }

    fn x_map(&self, x: f64) -> Option<f64> {
        log_map(self.log_x, x)
    }

    /// A point in drawing coordinates (log10 on a log axis), or `None` if it
    /// cannot be drawn there.
    fn map(&self, (x, y): (f64, f64)) -> Option<(f64, f64)> {
        Some((self.x_map(x)?, self.y_map(y)?))
    }

    fn ranges(&self) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
        let mut x = (f64::INFINITY, f64::NEG_INFINITY);
        let mut y = (f64::INFINITY, f64::NEG_INFINITY);
        for s in &self.series {
            for &(px, py) in &s.points {
                let Some(px) = self.x_map(px) else { continue };
                x = (x.0.min(px), x.1.max(px));
                if let Some(py) = self.y_map(py) {
                    y = (y.0.min(py), y.1.max(py));
                }
            }
        }
        for s in self.series.iter().filter(|s| s.kind == Kind::Bars) {
            // Bars stand on zero and end at their right edge.
            if let Some(right) = bar_rects(&s.points).last().and_then(|b| self.x_map(b.1)) {
                x.1 = x.1.max(right);
            }
            if !self.log_y && !s.points.is_empty() {
                y = (y.0.min(0.0), y.1.max(0.0));
            }
        }
        for l in &self.limits {
            if let Some(v) = self.y_map(l.value) {
                y = (y.0.min(v), y.1.max(v));
            }
        }
        if let Some((lo, hi)) = self.y_span {
            for v in [lo, hi].into_iter().filter_map(|v| self.y_map(v)) {
                y = (y.0.min(v), y.1.max(v));
            }
        }
        (padded(x, 0.0), padded(y, 0.05))
    }

    /// Legend entries: (name, colour, is a limit).
    fn legend_entries(&self) -> Vec<(&str, RGBColor, bool)> {
        let series = self
            .series
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.name.is_empty())
            .map(|(i, s)| (s.name.as_str(), PALETTE[i % PALETTE.len()], false));
        let limits = self
            .limits
            .iter()
            .filter(|l| !l.name.is_empty())
            .map(|l| (l.name.as_str(), self.limit_color(l), true));
        series.chain(limits).collect()
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
        let area = area.titled(&self.title, ("sans-serif", 22)).map_err(e)?;
        let legend = self.legend_entries();
        let label_font = TextStyle::from(("sans-serif", 15).into_font());
        // The legend gets its own strip right of the axes: it never covers
        // data.
        let legend_w = legend
            .iter()
            .map(|(name, _, _)| {
                area.estimate_text_size(name, &label_font)
                    .map_or(0, |s| s.0)
            })
            .max()
            .map_or(0, |w| w + 44);
        let plot_w = area.dim_in_pixel().0.saturating_sub(legend_w) as i32;
        let (plot_area, legend_area) = area.split_horizontally(plot_w);
        let (mut xr, mut yr) = self.ranges();
        if self.equal_aspect && !self.log_x && !self.log_y {
            let (w, h) = plot_area.dim_in_pixel();
            let px = (
                w.saturating_sub(2 * MARGIN + Y_LABEL_AREA) as f64,
                h.saturating_sub(2 * MARGIN + X_LABEL_AREA) as f64,
            );
            (xr, yr) = equal_aspect(xr, yr, px);
        }
        let (xt, yt) = (
            Ticks::new(xr.clone(), self.log_x),
            Ticks::new(yr.clone(), self.log_y),
        );
        let mut chart = ChartBuilder::on(&plot_area)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(
                TickedAxis {
                    range: xr.clone(),
                    ticks: xt.clone(),
                },
                TickedAxis {
                    range: yr.clone(),
                    ticks: yt.clone(),
                },
            )
            .map_err(|x| x.to_string())?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(label_font.clone())
            .axis_desc_style(("sans-serif", 17))
            .x_label_formatter(&|v| xt.label(*v))
            .y_label_formatter(&|v| yt.label(*v))
            .bold_line_style(RGBColor(215, 215, 215))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(|x| x.to_string())?;
        if let Some((lo, hi)) = self.x_band
            && let (Some(a), Some(b)) = (self.x_map(lo), self.x_map(hi))
        {
            let (a, b) = (a.max(xr.start), b.min(xr.end));
            chart
                .draw_series([Rectangle::new(
                    [(a, yr.start), (b, yr.end)],
                    RGBColor(255, 236, 179).mix(0.45).filled(),
                )])
                .map_err(|x| x.to_string())?;
        }
        for (i, s) in self.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f64, f64)> = s.points.iter().filter_map(|&p| self.map(p)).collect();
            // Wide strokes are joined with miters: on a dense, jagged line
            // (noise) they overshoot each peak far beyond the data.
            let width = if pts.len() > DENSE { 1 } else { 2 };
            let r = match s.kind {
                Kind::Line => chart.draw_series(LineSeries::new(pts, color.stroke_width(width))),
                Kind::Points => {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled())))
                }
                Kind::Step => {
                    let mut stair = Vec::with_capacity(pts.len() * 2);
                    for w in pts.windows(2) {
                        stair.push(w[0]);
                        stair.push((w[1].0, w[0].1));
                    }
                    stair.extend(pts.last());
                    chart.draw_series(LineSeries::new(stair, color.stroke_width(width)))
                }
                Kind::Bars => {
                    // Widths from every bin, empty ones included (a log axis
                    // cannot show those, but they still take their width).
                    let base = yr.start;
                    let bars = bar_rects(&s.points).filter_map(|(x0, x1, y)| {
                        let (x0, y) = self.map((x0, y))?;
                        let x1 = self.x_map(x1)?;
                        Some(Rectangle::new(
                            [(x0, base), (x1, y)],
                            color.mix(0.75).filled(),
                        ))
                    });
                    chart.draw_series(bars.collect::<Vec<_>>())
                }
            };
            r.map_err(|x| x.to_string())?;
        }
        for l in &self.limits {
            let Some(v) = self.y_map(l.value) else {
                continue;
            };
            // A white halo under the dash keeps a limit visible where it
            // runs through data of its own colour (figure 4.12).
            for style in [WHITE.stroke_width(5), self.limit_color(l).stroke_width(2)] {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(xr.start, v), (xr.end, v)],
                        10,
                        6,
                        style,
                    ))
                    .map_err(|x| x.to_string())?;
            }
        }
        // Legend: one row per named series and limit, top-aligned with the
        // plotting area.
        for (k, (name, color, dashed)) in legend.iter().enumerate() {
            let y = (MARGIN + 10 + 22 * k as u32) as i32;
            let line: Vec<[(i32, i32); 2]> = if *dashed {
                vec![[(4, y), (13, y)], [(19, y), (28, y)]]
            } else {
                vec![[(4, y), (28, y)]]
            };
            for seg in line {
                legend_area
                    .draw(&PathElement::new(seg.to_vec(), color.stroke_width(2)))
                    .map_err(e)?;
            }
            legend_area
                .draw(&Text::new(
                    name.to_string(),
                    (36, y - 8),
                    label_font.clone(),
                ))
                .map_err(e)?;
        }
        Ok(())
    }
}

/// Lines of more points than this are drawn one pixel wide.
const DENSE: usize = 300;

/// Pixels around the chart, below it for the x labels, left of it for the
/// y labels.
const MARGIN: u32 = 12;
const X_LABEL_AREA: u32 = 48;
const Y_LABEL_AREA: u32 = 86;

/// Bars of a [`Kind::Bars`] series: (left, right, height).
fn bar_rects(pts: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
    pts.iter().enumerate().map(move |(i, &(x, y))| {
        let right = match (pts.get(i + 1), i.checked_sub(1).and_then(|j| pts.get(j))) {
            (Some(n), _) => n.0,
            (None, Some(p)) => x + (x - p.0),
            (None, None) => x + 1.0,
        };
        (x, right, y)
    })
}

/// Widen the shorter of two ranges about its centre so one unit spans as
/// many pixels on x as on y in a plotting area of `px` (width, height).
fn equal_aspect(
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    px: (f64, f64),
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    if px.0 <= 0.0 || px.1 <= 0.0 {
        return (x, y);
    }
    let (sx, sy) = ((x.end - x.start) / px.0, (y.end - y.start) / px.1);
    let widen = |r: std::ops::Range<f64>, len: f64| {
        let c = 0.5 * (r.start + r.end);
        (c - 0.5 * len)..(c + 0.5 * len)
    };
    if sx > sy {
        (x, widen(y, sx * px.1))
    } else {
        (widen(x, sy * px.0), y)
    }
}

/// Tick positions of one axis (in drawing coordinates: log10 on a log
/// axis) and how to label them.
#[derive(Clone, Debug, PartialEq)]
struct Ticks {
    major: Vec<f64>,
    minor: Vec<f64>,
    log: bool,
    /// Linear: the step between ticks.
    step: f64,
}

/// A linear f64 axis whose ticks are [`Ticks`] (plotters' own `f64` axis
/// chooses its ticks itself, and its key-point wrapper loses the label
/// formatter).
#[derive(Clone, Debug)]
struct TickedAxis {
    range: std::ops::Range<f64>,
    ticks: Ticks,
}

impl Ranged for TickedAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let (lo, hi) = (self.range.start, self.range.end);
        let f = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
        limit.0 + (f * (limit.1 - limit.0) as f64).round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.ticks.minor.clone()
        } else {
            self.ticks.major.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.range.clone()
    }
}

/// The 1-2-5 step nearest above `raw`.
fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

impl Ticks {
    fn new(r: std::ops::Range<f64>, log: bool) -> Self {
        if log { Self::log(r) } else { Self::linear(r) }
    }

    /// About six ticks at multiples of a 1-2-5 step; ticks within a
    /// millionth of a step of zero are zero.
    fn linear(r: std::ops::Range<f64>) -> Self {
        let span = r.end - r.start;
        if !(span.is_finite() && span > 0.0) {
            return Self {
                major: vec![r.start],
                minor: Vec::new(),
                log: false,
                step: 1.0,
            };
        }
        let step = nice_step(span / 6.0);
        let first = (r.start / step).ceil() as i64;
        let last = (r.end / step).floor() as i64;
        let major = (first..=last)
            .map(|k| {
                let v = k as f64 * step;
                if v.abs() < step * 1e-6 { 0.0 } else { v }
            })
            .collect();
        Self {
            major,
            minor: Vec::new(),
            log: false,
            step,
        }
    }

    /// 1, 2 and 5 per decade (decades only above three decades, every n-th
    /// decade above twelve); 1..9 as light lines.
    fn log(r: std::ops::Range<f64>) -> Self {
        let (lo, hi) = (r.start, r.end);
        let (d0, d1) = (lo.floor() as i32, hi.ceil() as i32);
        let span = hi - lo;
        let mantissas: &[f64] = if span > 3.0 { &[1.0] } else { &[1.0, 2.0, 5.0] };
        let every = if span > 12.0 {
            (span / 6.0).ceil() as i32
        } else {
            1
        };
        let inside = |v: f64| v >= lo - 1e-9 && v <= hi + 1e-9;
        let mut major = Vec::new();
        let mut minor = Vec::new();
        for d in d0..=d1 {
            for m in 1..10 {
                let v = (m as f64).log10() + d as f64;
                if !inside(v) {
                    continue;
                }
                if mantissas.contains(&(m as f64)) && d.rem_euclid(every) == 0 {
                    major.push(v);
                } else if span <= 3.0 {
                    minor.push(v);
                }
            }
        }
        if major.len() < 2 {
            // Less than a decade between two 1-2-5 values: label 1..9.
            major = minor.drain(..).chain(major).collect();
            major.sort_by(f64::total_cmp);
        }
        Self {
            major,
            minor,
            log: true,
            step: 0.0,
        }
    }

    fn label(&self, v: f64) -> String {
        if self.log {
            // v = log10(m 10^d) with m in 1..9.
            let d = (v + 1e-9).floor();
            let m = 10f64.powf(v - d).round();
            let d = d as i32;
            if (-3..=4).contains(&d) {
                let decimals = (-d).max(0) as usize;
                format!("{:.*}", decimals, m * 10f64.powi(d))
            } else {
                format!("{m}e{d}")
            }
        } else {
            linear_label(v, self.step)
        }
    }
}

/// `v`, a multiple of `step`, with as many decimals as the step needs;
/// scientific notation for very large or small steps.
fn linear_label(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let e = step.log10().floor();
    if !(-4.0..6.0).contains(&e) {
        // Digits of the step's mantissa beyond the exponent of v.
        let ev = v.abs().log10().floor();
        let decimals = (ev - e).max(0.0) as usize;
        return format!("{v:.decimals$e}");
    }
    let decimals = (-e).max(0.0) as usize;
    format!("{v:.decimals$}")
}

fn log_map(log: bool, v: f64) -> Option<f64> {
    if log {
        (v > 0.0).then(|| v.log10())
    } else {
        Some(v)
    }
}

fn padded((lo, hi): (f64, f64), frac: f64) -> std::ops::Range<f64> {
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    if hi - lo <= f64::EPSILON * lo.abs().max(hi.abs()).max(1e-300) {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        return (lo - d)..(hi + d);
    }
    let pad = (hi - lo) * frac;
    (lo - pad)..(hi + pad)
}

/// `(xs, ys)` reduced to at most about `max_points` points, keeping the
/// smallest and largest `y` of each run of consecutive points so peaks stay
/// visible (a line of a million points draws no better than one of a few
/// thousand).
pub fn decimate(xs: &[f64], ys: &[f64], max_points: usize) -> (Vec<f64>, Vec<f64>) {
    let n = xs.len().min(ys.len());
    let bucket = n.div_ceil((max_points / 2).max(1)).max(1);
    if bucket == 1 {
        return (xs[..n].to_vec(), ys[..n].to_vec());
    }
    let (mut ox, mut oy) = (Vec::new(), Vec::new());
    for (xc, yc) in xs[..n].chunks(bucket).zip(ys[..n].chunks(bucket)) {
        let (mut lo, mut hi) = (0, 0);
        for (i, v) in yc.iter().enumerate() {
            if *v < yc[lo] {
                lo = i;
            }
            if *v > yc[hi] {
                hi = i;
            }
        }
        for i in [lo.min(hi), lo.max(hi)] {
            ox.push(xc[i]);
            oy.push(yc[i]);
        }
    }
    (ox, oy)
}

/// Write several panels, `cols` per row, into `<dir>/<stem>.png` and
/// `<dir>/<stem>.svg`.
pub fn save_grid(
    figs: &[Figure],
    cols: usize,
    dir: &Path,
    stem: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Dir {
        path: dir.display().to_string(),
        reason: e.to_string(),
    })?;
    let cols = cols.clamp(1, figs.len().max(1));
    let rows = figs.len().div_ceil(cols).max(1);
    let size = (PANEL_SIZE.0 * cols as u32, PANEL_SIZE.1 * rows as u32);
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    fn err(p: &Path) -> impl Fn(String) -> PlotError + '_ {
        move |reason| PlotError::Draw {
            path: p.display().to_string(),
            reason,
        }
    }
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw_grid(&root, figs, rows, cols).map_err(err(&png))?;
        root.present().map_err(|e| err(&png)(e.to_string()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw_grid(&root, figs, rows, cols).map_err(err(&svg))?;
        root.present().map_err(|e| err(&svg)(e.to_string()))?;
    }
    Ok(vec![png, svg])
}

fn draw_grid<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figs: &[Figure],
    rows: usize,
    cols: usize,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    for (fig, area) in figs.iter().zip(root.split_evenly((rows, cols))) {
        fig.draw(&area)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg_with_labels_and_limits() {
        let dir = std::env::temp_dir().join(format!("plot-test-{}", std::process::id()));
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let y: Vec<f64> = t.iter().map(|t| (t * 6.0).sin()).collect();
        let fig = Figure::new("sine")
            .x_label("time [s]")
            .y_label("position [um]")
            .line("sin", &t, &y)
            .step("held", &t, &y)
            .points("nan skipped", &[0.0, 0.5], &[f64::NAN, 0.2])
            .limits_pm("limit", 0.8);
        let log = Figure::new("log").log_y().line(
            "exp",
            &t,
            &t.iter().map(|t| t.exp()).collect::<Vec<_>>(),
        );
        let paths = save_grid(&[fig, log], 2, &dir, "grid").unwrap();
        let png = std::fs::read(&paths[0]).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(svg.contains("position [um]") && svg.contains("time [s]") && svg.contains("limit"));
        // An empty figure still renders (axes only).
        Figure::new("empty").save(&dir, "empty").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn linear_ticks_step_1_2_5_and_zero_reads_0() {
        // A range whose ticks would accumulate to -1.11e-16 at zero.
        let t = Ticks::linear(-0.3..0.7);
        let labels: Vec<String> = t.major.iter().map(|v| t.label(*v)).collect();
        assert_eq!(labels, ["-0.2", "0", "0.2", "0.4", "0.6"]);
        let t = Ticks::linear((-1.11e-16 - 3e-9)..2.9e-9);
        assert!(t.major.contains(&0.0), "{:?}", t.major);
        for v in &t.major {
            let l = t.label(*v);
            assert!(!l.contains("e-16") && !l.contains("e-17"), "{l}");
        }
        let t = Ticks::linear(0.0..25_000.0);
        assert_eq!(t.label(t.major[1]), "5000");
        let t = Ticks::linear(0.0..3.5e6);
        assert_eq!(t.label(t.major[1]), "1e6");
        let t = Ticks::linear(0.0..3e-5);
        assert_eq!(
            (t.label(t.major[1]), t.label(t.major[2])),
            ("5e-6".into(), "1.0e-5".into())
        );
    }

    #[test]
    fn log_ticks_are_1_2_5_or_decades() {
        let labels = |t: &Ticks| t.major.iter().map(|v| t.label(*v)).collect::<Vec<_>>();
        let t = Ticks::log(0.0..2.0);
        assert_eq!(labels(&t), ["1", "2", "5", "10", "20", "50", "100"]);
        assert!(!t.minor.is_empty());
        let t = Ticks::log(-9.0..-3.0);
        assert_eq!(
            labels(&t),
            ["1e-9", "1e-8", "1e-7", "1e-6", "1e-5", "1e-4", "0.001"]
        );
        // Inside one decade: 1..9.
        let t = Ticks::log(0.2..0.65);
        assert_eq!(labels(&t), ["2", "3", "4"]);
        for t in [Ticks::log(-0.3..1.806), Ticks::log(-20.0..5.0)] {
            assert!(
                labels(&t)
                    .iter()
                    .all(|l| !l.contains('.') || l.starts_with("0."))
            );
        }
    }

    #[test]
    fn equal_aspect_gives_both_axes_one_scale() {
        let (x, y) = equal_aspect(0.0..1.0, 0.0..4.0, (800.0, 400.0));
        assert_eq!(y, 0.0..4.0);
        assert!(((x.end - x.start) / 800.0 - 4.0 / 400.0).abs() < 1e-12);
        assert!((x.start + x.end - 1.0).abs() < 1e-12, "centred");
        let (x, y) = equal_aspect(0.0..10.0, -1.0..1.0, (500.0, 500.0));
        assert_eq!((x.clone(), y.end - y.start), (0.0..10.0, 10.0));
    }

    #[test]
    fn ranges_cover_data_and_limits() {
        let f = Figure::new("r")
            .line("a", &[0.0, 2.0], &[1.0, 3.0])
            .limit("l", 10.0);
        let (x, y) = f.ranges();
        assert!(x.start <= 0.0 && x.end >= 2.0);
        assert!(y.start <= 1.0 && y.end >= 10.0);
        let (_, y) = Figure::new("flat")
            .line("c", &[0.0, 1.0], &[5.0, 5.0])
            .ranges();
        assert!(y.start < 5.0 && y.end > 5.0);
        // A flag that never rose still shows both of its levels.
        let (_, y) = Figure::new("never active")
            .step("f", &[0.0, 1.0], &[0.0, 0.0])
            .y_span(0.0, 1.0)
            .ranges();
        assert!(y.start < 0.0 && y.end > 1.0 && y.end < 1.2, "{y:?}");
    }

    #[test]
    fn a_limit_of_one_curve_takes_its_colour_in_the_legend() {
        let f = Figure::new("feeds")
            .line("a", &[0.0, 1.0], &[1.0, 1.0])
            .limit_of_last("limit a", 2.0)
            .line("b", &[0.0, 1.0], &[3.0, 3.0])
            .limit_of_last("limit b", 4.0)
            .limit("bound", 5.0);
        let legend = f.legend_entries();
        let colour = |n: &str| legend.iter().find(|e| e.0 == n).unwrap().1;
        // The curve's colour, darkened by a third.
        let dark = |c: RGBColor| {
            let d = |v: u8| (f64::from(v) * 0.65) as u8;
            RGBColor(d(c.0), d(c.1), d(c.2))
        };
        assert_eq!(colour("limit a"), dark(colour("a")));
        assert_eq!(colour("limit b"), dark(colour("b")));
        assert_ne!(colour("limit a"), colour("limit b"));
        assert_eq!(colour("bound"), LIMIT_COLOR);
    }

    #[test]
    fn log_x_maps_decades_evenly_and_drops_non_positive_x() {
        let f = Figure::new("speeds")
            .log_x()
            .line("a", &[0.0, 0.5, 64.0], &[3.0, 1.0, 2.0]);
        let (x, y) = f.ranges();
        // log10(0.5) .. log10(64); the point at x = 0 is left out, its y too.
        assert!((x.start - 0.5f64.log10()).abs() < 1e-12 && (x.end - 64f64.log10()).abs() < 1e-12);
        assert!(y.start < 1.0 && y.end > 2.0 && y.end < 3.0, "{y:?}");
        assert_eq!(f.map((10.0, 7.0)), Some((1.0, 7.0)));
        assert_eq!(f.map((-1.0, 7.0)), None);
        // Both axes logarithmic.
        let f = Figure::new("both").log_x().log_y();
        assert_eq!(f.map((100.0, 1000.0)), Some((2.0, 3.0)));
        assert_eq!(f.map((100.0, 0.0)), None);
        let dir = std::env::temp_dir().join(format!("plot-logx-{}", std::process::id()));
        let paths = Figure::new("log x")
            .x_label("speed [um/ms]")
            .log_x()
            .line("a", &[0.5, 1.0, 2.0, 64.0], &[1.0, 2.0, 3.0, 4.0])
            .save(&dir, "logx")
            .unwrap();
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        // Tick labels are the values (1, 10, ...), not their logarithms
        // (which would read 0.2, ..., 1.8).
        let labels: Vec<&str> = svg.lines().map(str::trim).collect();
        assert!(svg.contains("speed [um/ms]"));
        assert!(
            labels.contains(&"10") && labels.contains(&"1"),
            "tick labels"
        );
        assert!(!labels.contains(&"1.8") && !labels.iter().any(|l| l.starts_with("1.58")));
        // Bars, an equal-aspect path and a legend beside the data render.
        let paths = Figure::new("hist")
            .log_y()
            .bars("n", &[0.0, 1.0, 2.0], &[5.0, 0.0, 300.0])
            .limit("bound", 100.0)
            .save(&dir, "bars")
            .unwrap();
        assert!(
            std::fs::read_to_string(&paths[1])
                .unwrap()
                .contains("bound")
        );
        Figure::new("xy")
            .equal_aspect()
            .line("path", &[0.0, 1.0, 0.0], &[0.0, 0.5, 1.0])
            .save(&dir, "xy")
            .unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
