//! Line plots written as PNG and SVG, like the dissertation's figures.
//!
//! One small builder shared by every experiment so all figures look alike:
//! titled axes with units, a legend, limits drawn as dashed red lines,
//! optional log-scale x and y axes, several panels in one file.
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
        }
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

    /// A horizontal limit line at `value` (drawn dashed, in red).
    pub fn limit(mut self, name: impl Into<String>, value: f64) -> Self {
        if value.is_finite() {
            self.limits.push(Limit {
                name: name.into(),
                value,
            });
        }
        self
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
        for l in &self.limits {
            if let Some(v) = self.y_map(l.value) {
                y = (y.0.min(v), y.1.max(v));
            }
        }
        (padded(x, 0.0), padded(y, 0.05))
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (xr, yr) = self.ranges();
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(86)
            .build_cartesian_2d(xr.clone(), yr)
            .map_err(|e| e.to_string())?;
        let (log_x, log_y) = (self.log_x, self.log_y);
        let unmap = |log: bool, v: f64| {
            if log {
                tick_label(10f64.powf(v))
            } else {
                tick_label(v)
            }
        };
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .x_label_formatter(&|v| unmap(log_x, *v))
            .y_label_formatter(&|v| unmap(log_y, *v))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, s) in self.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f64, f64)> = s.points.iter().filter_map(|&p| self.map(p)).collect();
            let legend = |c: RGBColor| {
                move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
            };
            match s.kind {
                Kind::Line => chart
                    .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                    .map_err(|e| e.to_string())?
                    .label(&s.name)
                    .legend(legend(color)),
                Kind::Points => chart
                    .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled())))
                    .map_err(|e| e.to_string())?
                    .label(&s.name)
                    .legend(legend(color)),
                Kind::Step => {
                    let mut stair = Vec::with_capacity(pts.len() * 2);
                    for w in pts.windows(2) {
                        stair.push(w[0]);
                        stair.push((w[1].0, w[0].1));
                    }
                    stair.extend(pts.last());
                    chart
                        .draw_series(LineSeries::new(stair, color.stroke_width(2)))
                        .map_err(|e| e.to_string())?
                        .label(&s.name)
                        .legend(legend(color))
                }
            };
        }
        for l in &self.limits {
            let Some(v) = self.y_map(l.value) else {
                continue;
            };
            let series = chart
                .draw_series(DashedLineSeries::new(
                    [(xr.start, v), (xr.end, v)],
                    10,
                    6,
                    LIMIT_COLOR.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
            if !l.name.is_empty() {
                series.label(&l.name).legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], LIMIT_COLOR.stroke_width(2))
                });
            }
        }
        if self.series.iter().any(|s| !s.name.is_empty())
            || self.limits.iter().any(|l| !l.name.is_empty())
        {
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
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

fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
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
        assert!(!labels.contains(&"1.8"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
