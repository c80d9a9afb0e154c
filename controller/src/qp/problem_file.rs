//! Reader (and writer) of the QP exchange format of `shared/qp-problems`
//! (see its README):
//!
//! ```text
//! minimize 1/2 x'Px + q'x + r   s.t.  Gx <= h,  Ax = b
//! {"name", "source", "n", "m", "p", "P" (n rows of n), "q", "r",
//!  "G" (m rows of n), "h", "A" (p rows of n), "b", "objective" (or null)}
//! ```
//!
//! `P` is this module's `Q`. Errors name the key and what is wrong: a
//! missing key, a wrong type, wrong dimensions, a non-finite number, an
//! asymmetric `P`. Plain `serde_json` values, so tests and tools share it.

#![allow(non_snake_case)]

use super::DynProblem;
use nalgebra::{DMatrix, DVector};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// One problem file.
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemFile {
    /// `name` (the file stem when absent).
    pub name: String,
    /// `source` (empty when absent).
    pub source: String,
    /// Reference optimal objective including `r`, if known.
    pub objective: Option<f64>,
    /// The QP (`Q` = the file's `P`, symmetrized; `r` = the file's `r`).
    pub problem: DynProblem,
}

/// What is wrong with a problem file.
#[derive(Debug, Error)]
pub enum ProblemFileError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Not JSON.
    #[error("not valid JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The top level is not an object.
    #[error("the top level must be a JSON object")]
    NotObject,
    /// A required key is absent.
    #[error("missing key `{0}`")]
    Missing(&'static str),
    /// A key has the wrong JSON type.
    #[error("key `{key}`: expected {expected}")]
    Type {
        /// Key.
        key: &'static str,
        /// What was expected.
        expected: &'static str,
    },
    /// A matrix or vector has the wrong size.
    #[error("key `{key}`: expected {expected}, found {found}")]
    Dimension {
        /// Key.
        key: &'static str,
        /// Expected shape, in words.
        expected: String,
        /// Found shape, in words.
        found: String,
    },
    /// A number is NaN, infinite, or not a number.
    #[error("key `{key}`: entry {index} is not a finite number")]
    NonFinite {
        /// Key.
        key: &'static str,
        /// Position (`[row][col]` or `[i]`).
        index: String,
    },
    /// `P` is not symmetric.
    #[error("key `P`: not symmetric, P[{i}][{j}] = {a} but P[{j}][{i}] = {b}")]
    Asymmetric {
        /// Row.
        i: usize,
        /// Column.
        j: usize,
        /// `P[i][j]`.
        a: f64,
        /// `P[j][i]`.
        b: f64,
    },
    /// An error in a named file.
    #[error("{path}: {error}")]
    InFile {
        /// File.
        path: String,
        /// The error.
        #[source]
        error: Box<ProblemFileError>,
    },
}

/// The test-problem directory: `$QP_PROBLEMS` if set, else the copy
/// shipped in the workspace (`qp-problems/`, from `shared/qp-problems`).
pub fn shared_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("QP_PROBLEMS") {
        return Some(PathBuf::from(d));
    }
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../qp-problems");
    shipped.is_dir().then_some(shipped)
}

/// Every `*.json` problem in `dir`, sorted by file name.
pub fn read_dir(dir: &Path) -> Result<Vec<ProblemFile>, ProblemFileError> {
    let io = |source| ProblemFileError::Io {
        path: dir.display().to_string(),
        source,
    };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    paths.iter().map(|p| read(p)).collect()
}

/// Read and check `path`.
pub fn read(path: &Path) -> Result<ProblemFile, ProblemFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| ProblemFileError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    parse(&text, &stem).map_err(|e| ProblemFileError::InFile {
        path: path.display().to_string(),
        error: Box::new(e),
    })
}

/// Parse and check the JSON text; `default_name` is used when `name` is absent.
pub fn parse(text: &str, default_name: &str) -> Result<ProblemFile, ProblemFileError> {
    let v: Value = serde_json::from_str(text)?;
    let o = v.as_object().ok_or(ProblemFileError::NotObject)?;
    let n = size(o, "n")?;
    let m = size(o, "m")?;
    let p = size(o, "p")?;
    let Q = matrix(o, "P", n, n)?;
    for i in 0..n {
        for j in 0..i {
            let (a, b) = (Q[(i, j)], Q[(j, i)]);
            if (a - b).abs() > 1e-9 * a.abs().max(b.abs()).max(1.0) {
                return Err(ProblemFileError::Asymmetric { i, j, a, b });
            }
        }
    }
    let Q = (&Q + Q.transpose()) * 0.5;
    let q = vector(o, "q", n)?;
    let G = matrix(o, "G", m, n)?;
    let h = vector(o, "h", m)?;
    let A = matrix(o, "A", p, n)?;
    let b = vector(o, "b", p)?;
    let r = match o.get("r") {
        None | Some(Value::Null) => 0.0,
        Some(v) => number(v, "r", String::new)?,
    };
    let objective = match o.get("objective") {
        None | Some(Value::Null) => None,
        Some(v) => Some(number(v, "objective", String::new)?),
    };
    let text_key = |key: &'static str| -> Result<Option<String>, ProblemFileError> {
        match o.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(_) => Err(ProblemFileError::Type {
                key,
                expected: "a string",
            }),
        }
    };
    Ok(ProblemFile {
        name: text_key("name")?.unwrap_or_else(|| default_name.to_string()),
        source: text_key("source")?.unwrap_or_default(),
        objective,
        problem: DynProblem {
            Q,
            q,
            G,
            h,
            A,
            b,
            r,
        },
    })
}

/// The file as JSON (same keys), e.g. to write a generated problem.
pub fn to_json(f: &ProblemFile) -> Value {
    let pr = &f.problem;
    let rows = |m: &DMatrix<f64>| -> Value {
        Value::Array(
            (0..m.nrows())
                .map(|i| Value::from(m.row(i).iter().copied().collect::<Vec<f64>>()))
                .collect(),
        )
    };
    let vecv = |v: &DVector<f64>| Value::from(v.iter().copied().collect::<Vec<f64>>());
    let (n, m, p) = pr.dims();
    serde_json::json!({
        "name": f.name, "source": f.source, "n": n, "m": m, "p": p,
        "P": rows(&pr.Q), "q": vecv(&pr.q), "r": pr.r,
        "G": rows(&pr.G), "h": vecv(&pr.h), "A": rows(&pr.A), "b": vecv(&pr.b),
        "objective": f.objective,
    })
}

fn size(o: &Map<String, Value>, key: &'static str) -> Result<usize, ProblemFileError> {
    let v = o.get(key).ok_or(ProblemFileError::Missing(key))?;
    v.as_u64()
        .and_then(|k| usize::try_from(k).ok())
        .filter(|&k| k <= 100_000)
        .ok_or(ProblemFileError::Type {
            key,
            expected: "a non-negative integer (at most 100000)",
        })
}

fn number(
    v: &Value,
    key: &'static str,
    index: impl Fn() -> String,
) -> Result<f64, ProblemFileError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(ProblemFileError::NonFinite {
            key,
            index: index(),
        }),
    }
}

fn vector(
    o: &Map<String, Value>,
    key: &'static str,
    len: usize,
) -> Result<DVector<f64>, ProblemFileError> {
    let v = o.get(key).ok_or(ProblemFileError::Missing(key))?;
    let a = v.as_array().ok_or(ProblemFileError::Type {
        key,
        expected: "an array of numbers",
    })?;
    if a.len() != len {
        return Err(ProblemFileError::Dimension {
            key,
            expected: format!("{len} entries"),
            found: format!("{}", a.len()),
        });
    }
    let mut out = DVector::zeros(len);
    for (i, x) in a.iter().enumerate() {
        out[i] = number(x, key, || format!("[{i}]"))?;
    }
    Ok(out)
}

fn matrix(
    o: &Map<String, Value>,
    key: &'static str,
    rows: usize,
    cols: usize,
) -> Result<DMatrix<f64>, ProblemFileError> {
    let v = o.get(key).ok_or(ProblemFileError::Missing(key))?;
    let a = v.as_array().ok_or(ProblemFileError::Type {
        key,
        expected: "an array of rows",
    })?;
    if a.len() != rows {
        return Err(ProblemFileError::Dimension {
            key,
            expected: format!("{rows} rows of {cols}"),
            found: format!("{} rows", a.len()),
        });
    }
    let mut out = DMatrix::zeros(rows, cols);
    for (i, row) in a.iter().enumerate() {
        let r = row.as_array().ok_or(ProblemFileError::Type {
            key,
            expected: "an array of rows (arrays of numbers)",
        })?;
        if r.len() != cols {
            return Err(ProblemFileError::Dimension {
                key,
                expected: format!("{rows} rows of {cols}"),
                found: format!("row {i} with {} entries", r.len()),
            });
        }
        for (j, x) in r.iter().enumerate() {
            out[(i, j)] = number(x, key, || format!("[{i}][{j}]"))?;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"{"name": "T", "n": 2, "m": 1, "p": 0, "P": [[2, 0], [0, 2]], "q": [1, 1], "r": 3,
        "G": [[1, 1]], "h": [1], "A": [], "b": [], "objective": null}"#;

    #[test]
    fn parses_a_good_file_and_round_trips() {
        let f = parse(OK, "x").unwrap();
        assert_eq!(f.name, "T");
        assert_eq!(f.problem.dims(), (2, 1, 0));
        assert_eq!(f.problem.r, 3.0);
        assert_eq!(f.objective, None);
        let again = parse(&to_json(&f).to_string(), "x").unwrap();
        assert_eq!(again, f);
    }

    #[test]
    fn errors_name_the_key_and_the_problem() {
        let e = parse(&OK.replace(r#""q": [1, 1]"#, r#""q": [1]"#), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`q`") && e.contains("2 entries"), "{e}");
        let e = parse(
            &OK.replace(r#"[[2, 0], [0, 2]]"#, r#"[[2, 1], [0, 2]]"#),
            "x",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("symmetric"), "{e}");
        let e = parse(&OK.replace(r#""h": [1]"#, r#""h": [null]"#), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`h`") && e.contains("finite"), "{e}");
        let e = parse(&OK.replace(r#""G": [[1, 1]]"#, r#""G": [[1, 1, 1]]"#), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`G`") && e.contains("row 0"), "{e}");
        let e = parse(&OK.replace(r#""n": 2,"#, ""), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing key `n`"), "{e}");
        assert!(parse("[1]", "x").is_err());
    }
}
