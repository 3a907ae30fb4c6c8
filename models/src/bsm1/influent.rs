//! BSM1 influent: constant (the default) or a time series in BSM1's file format: one row per
//! sample, whitespace- or comma-separated, columns `t [d], S_I, S_S, X_I, X_S, X_BH, X_BA, X_P,
//! S_O, S_NO, S_NH, S_ND, X_ND, S_ALK, Q0` (15 columns; the dry-weather file's layout). Values are
//! interpolated linearly in time and held constant outside the file's range.
use std::path::Path;

use super::CONSTANT_INFLUENT;
use crate::ModelError;

/// The influent disturbance d(t) (13 concentrations + Q0).
#[derive(Debug, Clone, PartialEq)]
pub enum Influent {
    Constant([f64; 14]),
    Series { t: Vec<f64>, d: Vec<[f64; 14]> },
}

impl Default for Influent {
    fn default() -> Self {
        Influent::Constant(CONSTANT_INFLUENT)
    }
}

impl Influent {
    /// d at time t (days).
    pub fn at(&self, t: f64) -> [f64; 14] {
        match self {
            Influent::Constant(d) => *d,
            Influent::Series { t: ts, d } => {
                if t <= ts[0] {
                    return d[0];
                }
                let last = ts.len() - 1;
                if t >= ts[last] {
                    return d[last];
                }
                let k = ts.partition_point(|&s| s <= t) - 1;
                let w = (t - ts[k]) / (ts[k + 1] - ts[k]);
                let mut out = [0.0; 14];
                for i in 0..14 {
                    out[i] = d[k][i] + w * (d[k + 1][i] - d[k][i]);
                }
                out
            }
        }
    }

    /// Parse a series file (see the module docs). Errors name the file and line.
    pub fn from_file(path: &Path) -> Result<Self, ModelError> {
        let text = read_text(path)?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, origin: &str) -> Result<Self, ModelError> {
        let mut ts = Vec::new();
        let mut ds = Vec::new();
        for (lineno, line) in text.lines().enumerate() {
            let Some(fields) = data_fields(line) else {
                continue;
            };
            let vals: Result<Vec<f64>, _> = fields.into_iter().map(str::parse::<f64>).collect();
            let vals = vals.map_err(|e| {
                ModelError::Input(format!("{origin}:{}: not a number ({e})", lineno + 1))
            })?;
            if vals.len() != 15 {
                return Err(ModelError::Input(format!(
                    "{origin}:{}: {} columns, expected 15 (t, 13 concentrations, Q0)",
                    lineno + 1,
                    vals.len()
                )));
            }
            if let Some(bad) = vals.iter().find(|v| !v.is_finite()) {
                return Err(ModelError::Input(format!(
                    "{origin}:{}: non-finite value {bad}",
                    lineno + 1
                )));
            }
            if let Some(&prev) = ts.last() {
                if vals[0] <= prev {
                    return Err(ModelError::Input(format!(
                        "{origin}:{}: time {} not increasing",
                        lineno + 1,
                        vals[0]
                    )));
                }
            }
            ts.push(vals[0]);
            let mut d = [0.0; 14];
            d.copy_from_slice(&vals[1..]);
            ds.push(d);
        }
        if ts.is_empty() {
            return Err(ModelError::Input(format!("{origin}: no influent samples")));
        }
        Ok(Influent::Series { t: ts, d: ds })
    }
}

/// The text of an influent file; the error names the file.
pub(super) fn read_text(path: &Path) -> Result<String, ModelError> {
    std::fs::read_to_string(path).map_err(|e| {
        ModelError::Input(format!(
            "{}: cannot read influent file: {e}",
            path.display()
        ))
    })
}

/// The fields of a data line of an influent file (split at commas and white space), or `None`
/// for a blank line or a comment (`#` or `%`).
pub(super) fn data_fields(line: &str) -> Option<Vec<&str>> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') || line.starts_with('%') {
        return None;
    }
    Some(
        line.split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect(),
    )
}
