//! One error for a setting out of range, and the range checks every
//! settings type uses.
//!
//! Each settings struct (`[loop]`, `[governor.contour-mpc]`, a PID's gains,
//! the QP solver's settings, ...) has a `validate()` that returns
//! [`Invalid`] with the key relative to its own section; whoever embeds the
//! section puts the section in front with [`Invalid::under`], so the user
//! sees the full dotted key of the file (`governor.contour-mpc.f-max`).
//! This module is a leaf: it imports nothing of the crate.

use std::fmt::Display;
use std::ops::RangeInclusive;

/// A setting holds a value outside what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{key}` = {value}: {allowed}")]
pub struct Invalid {
    /// Dotted key, e.g. `loop.rate-hz` or `feedback.axis[1].kp`.
    pub key: String,
    /// The value as given.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

/// The result of a check.
pub type Checked = Result<(), Invalid>;

impl Invalid {
    /// `key = value` is refused; `allowed` says what would be accepted.
    pub fn new(key: impl Into<String>, value: impl Display, allowed: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// The same error for a key inside `section`: `under("governor.fts")`
    /// turns `ffmpc.horizon` into `governor.fts.ffmpc.horizon`.
    pub fn under(mut self, section: &str) -> Self {
        self.key = if self.key.is_empty() {
            section.to_string()
        } else if self.key.starts_with('[') {
            format!("{section}{}", self.key)
        } else {
            format!("{section}.{}", self.key)
        };
        self
    }
}

/// `Ok` if `ok`, else `key = value` refused with `allowed`.
pub fn check(ok: bool, key: &str, value: impl Display, allowed: &str) -> Checked {
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(key, value, allowed))
    }
}

/// A finite number greater than zero.
pub fn positive(key: &str, v: f64) -> Checked {
    check(v.is_finite() && v > 0.0, key, v, "a finite number > 0")
}

/// A finite number of at least zero.
pub fn non_negative(key: &str, v: f64) -> Checked {
    check(v.is_finite() && v >= 0.0, key, v, "a finite number >= 0")
}

/// A value inside `range` (both ends allowed), e.g. `1 to 1000`.
pub fn in_range<T: PartialOrd + Display>(key: &str, v: T, range: RangeInclusive<T>) -> Checked {
    let ok = range.contains(&v);
    let allowed = format!("{} to {}", range.start(), range.end());
    check(ok, key, v, &allowed)
}

/// A finite number in `[lo, hi)`, e.g. a margin as a fraction of a bound.
pub fn fraction(key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Checked {
    check(
        v.is_finite() && v >= lo && v < hi,
        key,
        v,
        &format!("{what}, {lo} <= value < {hi}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_key_value_and_range_and_nest_under_sections() {
        let e = in_range("max-iterations", 0u32, 1..=1000).unwrap_err();
        assert_eq!(e.to_string(), "`max-iterations` = 0: 1 to 1000");
        let e = e.under("solver").under("governor.contour-mpc");
        assert_eq!(e.key, "governor.contour-mpc.solver.max-iterations");
        let e = positive("kd", -2.0).unwrap_err().under("feedback.axis[1]");
        assert_eq!(
            e.to_string(),
            "`feedback.axis[1].kd` = -2: a finite number > 0"
        );
        assert_eq!(
            Invalid::new("[0]", 1, "x").under("amplitude").key,
            "amplitude[0]"
        );
        assert!(positive("x", f64::NAN).is_err() && non_negative("x", 0.0).is_ok());
        assert!(fraction("m", 0.5, 0.0, 0.5, "a margin").is_err());
        assert!(fraction("m", 0.49, 0.0, 0.5, "a margin").is_ok());
    }
}
