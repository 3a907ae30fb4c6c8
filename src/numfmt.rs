//! Numbers as people read them in messages: a value the user gave is echoed back in the
//! shortest form that round-trips, in scientific notation when its magnitude is outside
//! [1e-4, 1e6] (Rust's `{}` of `1e300` is 301 digits).
use std::fmt;

/// `v` in plain decimal when 1e-4 <= |v| < 1e6 (or v is 0), else as `{:e}`; both forms are the
/// shortest that parse back to the same f64.
///
/// ```
/// use mpc_compare::numfmt::compact;
/// assert_eq!(compact(1e300), "1e300");
/// assert_eq!(compact(-3.0), "-3");
/// assert_eq!(compact(0.25), "0.25");
/// assert_eq!(compact(2.5e-7), "2.5e-7");
/// assert_eq!(compact(123456.5), "123456.5");
/// assert_eq!(compact(1e6), "1e6");
/// ```
pub fn compact(v: f64) -> String {
    Compact(v).to_string()
}

/// [`compact`] as a `Display` wrapper, for `format!("{}", Compact(v))` without an allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compact(pub f64);

impl fmt::Display for Compact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        let a = v.abs();
        if !v.is_finite() || a == 0.0 || (1e-4..1e6).contains(&a) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

/// A list of values in [`compact`] form, comma-separated in brackets: `[1e300, -2]`.
pub fn compact_list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| compact(*x)).collect();
    format!("[{}]", items.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every form parses back to the same value (the formatter loses nothing).
    #[test]
    fn round_trips() {
        for v in [
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            1e-4,
            9.999e-5,
            999_999.9,
            1e6,
            0.1 + 0.2,
            -0.0,
            42.0,
        ] {
            let s = compact(v);
            assert_eq!(s.parse::<f64>().unwrap(), v, "{s}");
            assert!(s.len() <= 24, "{s}");
        }
        assert_eq!(compact(f64::INFINITY), "inf");
        assert_eq!(compact(f64::NAN), "NaN");
        assert_eq!(compact_list(&[1e300, -2.0]), "[1e300, -2]");
    }
}
