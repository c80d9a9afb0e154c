//! The scope's terminal screen (ratatui): a status line, one chart per shown
//! panel over the time window, a key line; and the keys.

use ratatui::Frame;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph};

use crate::plot;
use crate::signals::{self, Group, Signal};

use super::view::View;

const COLORS: [Color; 6] = [
    Color::Cyan,
    Color::Yellow,
    Color::Green,
    Color::Magenta,
    Color::Blue,
    Color::White,
];

/// What a key asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Leave.
    Quit,
    /// Anything else was handled in the view (or ignored).
    Continue,
}

/// Apply a key to the view.
pub fn key(view: &mut View, k: KeyEvent) -> Action {
    match k.code {
        KeyCode::Char('q') | KeyCode::Esc => return Action::Quit,
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => return Action::Quit,
        KeyCode::Char(' ') | KeyCode::Char('p') => view.toggle_pause(),
        KeyCode::Char('+') | KeyCode::Char('=') | KeyCode::Char('i') => view.zoom(true),
        KeyCode::Char('-') | KeyCode::Char('o') => view.zoom(false),
        KeyCode::Char('a') => view.next_axis(),
        KeyCode::Char(c @ '1'..='5') => view.toggle_panel(c as usize - '1' as usize),
        _ => {}
    }
    Action::Continue
}

/// A number for an axis label: 4 significant digits, no float noise.
fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        };
        if s == "-0" { "0".into() } else { s }
    } else {
        format!("{v:.3e}")
    }
}

fn status_line(view: &View, domain: &str, attached: bool, note: &str) -> Line<'static> {
    let mut spans = vec![Span::styled(
        format!(" scope {domain} "),
        Style::default().add_modifier(Modifier::REVERSED),
    )];
    let link = if !attached {
        Span::styled(" waiting for a run ", Style::default().fg(Color::Yellow))
    } else if view.paused {
        Span::styled(
            format!(" PAUSED ({} new) ", view.while_paused),
            Style::default().fg(Color::Black).bg(Color::Yellow),
        )
    } else {
        Span::styled(" live ", Style::default().fg(Color::Green))
    };
    spans.push(link);
    if let Some(t) = view.last() {
        let state = signals::state_text(t.status);
        let color = if t.status
            & (shared_msgs::status_bits::SAFE_STOP | shared_msgs::status_bits::NO_FRAMES)
            != 0
        {
            Color::Red
        } else {
            Color::Green
        };
        spans.push(Span::styled(
            format!(" {state} "),
            Style::default().fg(color),
        ));
        spans.push(Span::raw(format!(
            "| tick {} t {:.3} s | overruns {} missed {} | frames lost {} invalid {} | telemetry lost {} | allocations {} ",
            t.tick,
            t.header.t_ns as f64 * 1e-9,
            t.overruns,
            t.missed_ticks,
            t.frames_lost,
            t.frames_invalid,
            view.lost(),
            t.loop_allocations,
        )));
    }
    spans.push(Span::raw(format!("| window {} s ", num(view.window_s))));
    if view.limits.input.is_none() {
        spans.push(Span::styled(
            "| no input limits known ",
            Style::default().fg(Color::Yellow),
        ));
    }
    if !note.is_empty() {
        spans.push(Span::styled(
            format!("| {note}"),
            Style::default().fg(Color::Yellow),
        ));
    }
    Line::from(spans)
}

/// One plotted series: its name, its points `(t, y)` and its colour.
type Series = (String, Vec<(f64, f64)>, Color);

/// The signals panel `g` draws.
fn panel_signals(view: &View, g: Group) -> Vec<&Signal> {
    view.signals()
        .iter()
        .filter(|s| s.group == g)
        .filter(|s| g != Group::Estimate || s.axis() == Some(view.axis))
        .collect()
}

fn chart<'a>(view: &View, g: Group, data: &'a [Series]) -> Chart<'a> {
    let end = view.last().map_or(0.0, |t| t.header.t_ns as f64 * 1e-9);
    let x = [end - view.window_s, end];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, pts, _) in data {
        for p in pts {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo <= f64::EPSILON * hi.abs().max(1.0) {
        (lo, hi) = (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    let y = [lo - pad, hi + pad];
    let sets = data
        .iter()
        .map(|(name, pts, color)| {
            let d = Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(*color))
                .data(pts);
            // Limit lines stay out of the legend.
            if name.is_empty() {
                d
            } else {
                d.name(name.as_str())
            }
        })
        .collect();
    let unit = panel_signals(view, g)
        .first()
        .map_or(String::new(), |s| s.shown_unit.clone());
    let mut title = format!(
        " {} {} [{}] ",
        Group::ALL.iter().position(|x| *x == g).unwrap_or(0) + 1,
        g.title(),
        unit
    );
    if g == Group::Estimate {
        title += &format!("axis {} ('a': next) ", view.axis);
    }
    Chart::new(sets)
        .block(Block::bordered().title(title))
        .x_axis(
            Axis::default()
                .bounds(x)
                .labels([format!("{:.2} s", x[0]), format!("{:.2} s", x[1])])
                .style(Style::default().fg(Color::Gray)),
        )
        .y_axis(
            Axis::default()
                .bounds(y)
                .labels([num(y[0]), num(0.5 * (y[0] + y[1])), num(y[1])])
                .style(Style::default().fg(Color::Gray)),
        )
}

/// The series of panel `g` over the window, `width` cells wide (two Braille
/// dots per cell): each signal, then its limits as flat red lines.
fn panel_data(view: &View, g: Group, width: u16) -> Vec<Series> {
    let mut out = Vec::new();
    let (t0, t1) = match (view.window().next(), view.last()) {
        (Some(a), Some(b)) => (a.header.t_ns as f64 * 1e-9, b.header.t_ns as f64 * 1e-9),
        _ => return out,
    };
    for (k, s) in panel_signals(view, g).into_iter().enumerate() {
        let t: Vec<f64> = view.window().map(|x| x.header.t_ns as f64 * 1e-9).collect();
        let y: Vec<f64> = view.window().map(|x| s.show(x)).collect();
        let (t, y) = plot::decimate(&t, &y, 4 * width as usize);
        out.push((
            s.name.clone(),
            t.into_iter().zip(y).collect(),
            COLORS[k % COLORS.len()],
        ));
        if let Some(l) = view.limits.of(s) {
            let l = l * s.scale;
            for v in [l, -l] {
                out.push((String::new(), vec![(t0, v), (t1, v)], Color::Red));
            }
        }
    }
    out
}

/// Draw the screen.
pub fn draw(f: &mut Frame<'_>, view: &View, domain: &str, attached: bool, note: &str) {
    let shown: Vec<Group> = Group::ALL
        .iter()
        .zip(view.shown)
        .filter(|(_, s)| *s)
        .map(|(g, _)| *g)
        .collect();
    let mut rows = vec![Constraint::Length(1)];
    rows.extend(shown.iter().map(|_| Constraint::Fill(1)));
    rows.push(Constraint::Length(1));
    let areas = Layout::vertical(rows).split(f.area());
    f.render_widget(
        Paragraph::new(status_line(view, domain, attached, note)),
        areas[0],
    );
    for (g, area) in shown.iter().zip(areas[1..].iter()) {
        let data = panel_data(view, *g, area.width);
        f.render_widget(chart(view, *g, &data), *area);
    }
    let help = Line::from(Span::styled(
        " q quit | space pause | + - zoom | 1-5 panels (errors, commands, estimate, QP, timing) | a axis ",
        Style::default().fg(Color::DarkGray),
    ));
    let last: Rect = areas[areas.len() - 1];
    f.render_widget(Paragraph::new(help), last);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_numbers_are_short_and_clean() {
        assert_eq!(num(-1.11e-16 * 0.0), "0");
        assert_eq!(num(12.345678), "12.35");
        assert_eq!(num(0.5), "0.5");
        assert_eq!(num(-0.00049999), "-5.000e-4");
        assert_eq!(num(25_000.0), "25000");
    }
}
