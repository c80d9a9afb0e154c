//! Contours from a CSV file of knots: one `x, y` pair per line, in the
//! plant's length unit.
//!
//! Blank lines and lines starting with `#` are skipped; a first line that is
//! not numeric is taken as a header (e.g. `x,y`). Commas, semicolons, tabs
//! or spaces separate the two numbers. If the last knot repeats the first,
//! the contour is closed (the repeat is dropped); otherwise it is open. The
//! spline is quintic `C^4`.

use std::path::Path;

use super::ContourError;
use super::spline::{Point, Spline, SplineSpec};

/// Parse knots from CSV text; `origin` names the source in errors.
pub fn parse_knots(text: &str, origin: &str) -> Result<(Vec<Point>, bool), ContourError> {
    let mut knots = Vec::new();
    let mut seen_data = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let parsed: Vec<Result<f64, _>> = fields.iter().map(|f| f.parse::<f64>()).collect();
        if !seen_data && parsed.iter().any(|p| p.is_err()) {
            // Header line.
            seen_data = true;
            continue;
        }
        seen_data = true;
        let err = |reason: String| ContourError::Parse {
            path: origin.to_string(),
            line: i + 1,
            reason,
        };
        if fields.len() != 2 {
            return Err(err(format!(
                "`{line}` has {} fields; expected two numbers `x, y`",
                fields.len()
            )));
        }
        let mut xy = [0.0; 2];
        for (k, (p, f)) in parsed.into_iter().zip(&fields).enumerate() {
            xy[k] = p.map_err(|_| err(format!("`{f}` is not a number")))?;
            if !xy[k].is_finite() {
                return Err(err(format!("`{f}` is not a finite number")));
            }
        }
        knots.push(Point::new(xy[0], xy[1]));
    }
    let closed = knots.len() > 2 && {
        let (a, b) = (knots[0], knots[knots.len() - 1]);
        (a - b).norm() <= 1e-12 * a.norm().max(b.norm()).max(f64::MIN_POSITIVE)
    };
    if closed {
        knots.pop();
    }
    Ok((knots, closed))
}

/// A quintic contour through the knots of CSV text.
pub fn from_csv_str(text: &str, origin: &str) -> Result<Spline, ContourError> {
    let (knots, closed) = parse_knots(text, origin)?;
    Spline::through(&knots, SplineSpec::quintic(closed))
}

/// A quintic contour through the knots of a CSV file.
pub fn from_csv_file(path: &Path) -> Result<Spline, ContourError> {
    let text = std::fs::read_to_string(path).map_err(|e| ContourError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    from_csv_str(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_header_comments_and_closes_on_repeat() {
        let text = "x,y\n# a square-ish loop\n0,0\n1e-6, 0\n\n1e-6;1e-6\n0 1e-6\n0,0\n";
        let s = from_csv_str(text, "<test>").unwrap();
        assert!(s.is_closed());
        assert_eq!(s.segments(), 4);
        let open = from_csv_str("0,0\n1,0\n2,1\n", "<test>").unwrap();
        assert!(!open.is_closed());
        assert_eq!(open.segments(), 2);
    }

    #[test]
    fn errors_name_the_line_and_what_is_expected() {
        let e = from_csv_str("x,y\n0,0\n1,zz\n", "k.csv").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("k.csv:3") && m.contains("zz") && m.contains("not a number"),
            "{m}"
        );
        let e = from_csv_str("0,0\n1,2,3\n", "k.csv").unwrap_err();
        assert!(
            e.to_string().contains("k.csv:2") && e.to_string().contains("two numbers"),
            "{e}"
        );
        let e = from_csv_str("0,0\n", "k.csv").unwrap_err();
        assert!(e.to_string().contains("knots"), "{e}");
        let e = from_csv_file(Path::new("/nonexistent/k.csv")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/k.csv"), "{e}");
    }
}
