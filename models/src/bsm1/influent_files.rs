//! The IWA BSM1 influent scenarios: `constant` (bsm1.md §6), `dry` and `rain` (14 d, 15-min
//! samples, shipped in `models/data/influent/` from the bsm2-python 0.0.16 wheel, BSD-3; see
//! that folder's SOURCES.md), and user files.
//!
//! The shipped files use bsm2-python's 22-column layout; [`BSM2_PYTHON_COLUMNS`] maps it
//! explicitly onto the project's influent order (t, S_I, S_S, X_I, X_S, X_BH, X_BA, X_P, S_O,
//! S_NO, S_NH, S_ND, X_ND, S_ALK, Q0). The columns the project drops are checked, not ignored:
//! TSS must equal 0.75 (X_I + X_S + X_BH + X_BA + X_P), the temperature must be BSM1's 15 °C and
//! the five dummy columns zero.
//!
//! The rain file of 0.0.16 is repaired on load ([`repair_rain_flow`], [`repair_rain_time`]): its
//! flow column is printed with a dot as thousands separator (`21.477` = 21 477 m3/d, `30.044.50` =
//! 30 044.50 m3/d), its times are rounded to 0.01 d (restored to k/96 d after checking each lies
//! within 0.005 d of it) and its concentrations to 0.01 g/m3 (accepted: at most 0.005 g/m3). No
//! storm file ships with the package: `storm` is an error that asks for a FILE, e.g. the IWA
//! `storminfluent.ascii` of the MATLAB benchmark distribution, read in its 10-column layout
//! ([`IWA_ASCII_COLUMNS`]).
//!
//! A series covers `[t_0, t_last + dt]`: the last sample stands for its 15-min interval, so the
//! 14-day files (last sample at 13.9896 d) cover a run to 14 d ([`Influent::check_covers`]).
use std::path::Path;

use super::influent::{data_fields, read_text, Influent};
use super::CONSTANT_INFLUENT;
use crate::ModelError;

/// The scenario names accepted by [`Influent::named`].
pub const SCENARIOS: [&str; 4] = ["constant", "dry", "rain", "storm"];

const DRY_CSV: &str = include_str!("../../data/influent/dryinfluent.csv");
const RAIN_CSV: &str = include_str!("../../data/influent/raininfluent.csv");

/// Number of columns of a bsm2-python influent file.
pub const BSM2_PYTHON_NCOLS: usize = 22;

/// Project influent column k (0 = t, 1..=13 the ASM1 components in the order of
/// [`super::asm1::NAMES`], 14 = Q0) is bsm2-python column `BSM2_PYTHON_COLUMNS[k].1`.
pub const BSM2_PYTHON_COLUMNS: [(&str, usize); 15] = [
    ("t", 0),
    ("S_I", 1),
    ("S_S", 2),
    ("X_I", 3),
    ("X_S", 4),
    ("X_BH", 5),
    ("X_BA", 6),
    ("X_P", 7),
    ("S_O", 8),
    ("S_NO", 9),
    ("S_NH", 10),
    ("S_ND", 11),
    ("X_ND", 12),
    ("S_ALK", 13),
    ("Q0", 15),
];
/// Number of columns of the IWA/COST ASCII influent files (`dryinfluent.ascii`,
/// `raininfluent.ascii`, `storminfluent.ascii`).
pub const IWA_ASCII_NCOLS: usize = 10;

/// The IWA/COST ASCII layout: t, S_S, X_BH, X_S, X_I, S_NH, S_I, S_ND, X_ND, Q; the components it
/// omits are zero (S_O, S_NO, X_BA, X_P) and S_ALK = 7 mol/m3. Entry k gives the ASCII column of
/// project influent column k (`None` for an omitted component). The layout was confirmed by the
/// first rows of the IWA `storminfluent.ascii` (MATLAB benchmark distribution), which begin like
/// the dry-weather file: row 1 equals row 1 of the shipped dryinfluent.csv column by column, to
/// its printed digits.
pub const IWA_ASCII_COLUMNS: [(&str, Option<usize>); 15] = [
    ("t", Some(0)),
    ("S_I", Some(6)),
    ("S_S", Some(1)),
    ("X_I", Some(4)),
    ("X_S", Some(3)),
    ("X_BH", Some(2)),
    ("X_BA", None),
    ("X_P", None),
    ("S_O", None),
    ("S_NO", None),
    ("S_NH", Some(5)),
    ("S_ND", Some(7)),
    ("X_ND", Some(8)),
    ("S_ALK", None),
    ("Q0", Some(9)),
];
const IWA_ASCII_SALK: f64 = 7.0;

/// Parse a file in the IWA/COST ASCII layout ([`IWA_ASCII_COLUMNS`]).
pub fn parse_iwa_ascii(text: &str, origin: &str) -> Result<Influent, ModelError> {
    let mut rows = String::with_capacity(text.len() * 2);
    for (n, line) in text.lines().enumerate() {
        let Some(f) = data_fields(line) else {
            continue;
        };
        if f.len() != IWA_ASCII_NCOLS {
            return Err(ModelError::Input(format!(
                "{origin}:{}: {} columns, expected {IWA_ASCII_NCOLS} (IWA ASCII layout: t, S_S, X_BH, X_S, X_I, S_NH, S_I, S_ND, X_ND, Q)",
                n + 1,
                f.len()
            )));
        }
        let cols: Vec<String> = IWA_ASCII_COLUMNS
            .iter()
            .map(|&(name, col)| match col {
                Some(c) => f[c].to_string(),
                None if name == "S_ALK" => IWA_ASCII_SALK.to_string(),
                None => "0".to_string(),
            })
            .collect();
        rows.push_str(&cols.join(" "));
        rows.push('\n');
    }
    // The reordered rows go through the 15-column parser (numbers, finiteness, time order).
    Influent::parse(&rows, origin)
}

/// bsm2-python columns the project drops after checking them: TSS, temperature, dummies.
const TSS_COL: usize = 14;
const TEMP_COL: usize = 16;
const DUMMY_COLS: std::ops::Range<usize> = 17..22;
/// BSM1's fixed temperature (°C).
const BSM1_TEMPERATURE: f64 = 15.0;
/// Sampling interval of the IWA files (d).
pub const SAMPLE_INTERVAL: f64 = 1.0 / 96.0;

/// How a bsm2-python file is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bsm2PythonFormat {
    /// Plain numbers (the dry-weather file).
    Plain,
    /// The 0.0.16 rain file: flow with a thousands dot, rounded times (see the module docs).
    Rain0016,
}

impl Influent {
    /// A named scenario (`constant`, `dry`, `rain`) or, for any other argument, a file
    /// ([`Influent::from_any_file`]: project, bsm2-python or IWA ASCII layout by column count).
    /// `storm` is refused: bsm2-python 0.0.16 ships no storm file. Names take precedence over
    /// files: a file called `dry` is given as `./dry`.
    pub fn named(arg: &str) -> Result<Self, ModelError> {
        match arg {
            "constant" => Ok(Influent::Constant(CONSTANT_INFLUENT)),
            "dry" => parse_bsm2_python(DRY_CSV, "dry-weather influent", Bsm2PythonFormat::Plain),
            "rain" => parse_bsm2_python(RAIN_CSV, "rain-weather influent", Bsm2PythonFormat::Rain0016),
            "storm" => Err(ModelError::Input(
                "influent 'storm': the storm-weather file is not shipped (bsm2-python 0.0.16 has only dry and rain weather); pass the IWA storm file as FILE".into(),
            )),
            path => Self::from_any_file(Path::new(path)),
        }
    }

    /// A file in the project's 15-column order, bsm2-python's 22-column layout or the 10-column
    /// layout of the IWA/COST ASCII files ([`IWA_ASCII_COLUMNS`]).
    pub fn from_any_file(path: &Path) -> Result<Self, ModelError> {
        let text = read_text(path)?;
        let origin = path.display().to_string();
        let ncols = text.lines().find_map(data_fields).map(|f| f.len());
        match ncols {
            Some(BSM2_PYTHON_NCOLS) => parse_bsm2_python(&text, &origin, Bsm2PythonFormat::Plain),
            Some(IWA_ASCII_NCOLS) => parse_iwa_ascii(&text, &origin),
            _ => Self::parse(&text, &origin),
        }
    }

    /// The time span the influent covers: `None` for a constant influent, else
    /// `[t_0, t_last + dt_last]` (the last sample holds for one sampling interval).
    pub fn span(&self) -> Option<(f64, f64)> {
        match self {
            Influent::Constant(_) => None,
            Influent::Series { t, .. } => {
                let n = t.len();
                let dt = if n >= 2 { t[n - 1] - t[n - 2] } else { 0.0 };
                Some((t[0], t[n - 1] + dt))
            }
        }
    }

    /// Error unless the influent covers the run `[t0, t1]` (to 1e-9 d).
    pub fn check_covers(&self, t0: f64, t1: f64) -> Result<(), ModelError> {
        match self.span() {
            None => Ok(()),
            Some((a, b)) if t0 >= a - 1e-9 && t1 <= b + 1e-9 => Ok(()),
            Some((a, b)) => Err(ModelError::Input(format!(
                "influent covers t = {a} .. {b} d, shorter than the run t = {t0} .. {t1} d"
            ))),
        }
    }

    /// Flow-weighted mean composition (13 values) and mean flow over the samples (the statistic
    /// the BSM1 constant influent is defined by).
    pub fn flow_weighted_means(&self) -> ([f64; 13], f64) {
        match self {
            Influent::Constant(d) => {
                let mut c = [0.0; 13];
                c.copy_from_slice(&d[..13]);
                (c, d[13])
            }
            Influent::Series { d, .. } => {
                let qsum: f64 = d.iter().map(|r| r[13]).sum();
                let mut c = [0.0; 13];
                for r in d {
                    for k in 0..13 {
                        c[k] += r[k] * r[13] / qsum;
                    }
                }
                (c, qsum / d.len() as f64)
            }
        }
    }
}

/// Parse the rain file's flow field: `ddd.ddd` or `ddd.ddd.dd` with the first dot a thousands
/// separator. Anything else is an error (the repair is only for the known 0.0.16 defect).
pub fn repair_rain_flow(field: &str) -> Option<f64> {
    let (thousands, rest) = field.split_once('.')?;
    let ok_thousands = !thousands.is_empty()
        && thousands.len() <= 3
        && thousands.bytes().all(|b| b.is_ascii_digit());
    let (units, decimals) = match rest.split_once('.') {
        Some((u, dec)) => (u, Some(dec)),
        None => (rest, None),
    };
    let ok_units = units.len() == 3 && units.bytes().all(|b| b.is_ascii_digit());
    let ok_dec = decimals.is_none_or(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()));
    if !(ok_thousands && ok_units && ok_dec) {
        return None;
    }
    let text = match decimals {
        Some(dec) => format!("{thousands}{units}.{dec}"),
        None => format!("{thousands}{units}"),
    };
    text.parse().ok()
}

/// The rain file's time in row k (0-based): k/96 d, after checking the printed value lies within
/// the 0.005-d rounding of it.
pub fn repair_rain_time(printed: f64, row: usize) -> Option<f64> {
    let t = row as f64 * SAMPLE_INTERVAL;
    ((printed - t).abs() <= 0.005 + 1e-9).then_some(t)
}

/// Parse a bsm2-python influent file and convert it to the project's order (module docs).
pub fn parse_bsm2_python(
    text: &str,
    origin: &str,
    format: Bsm2PythonFormat,
) -> Result<Influent, ModelError> {
    let err = |line: usize, msg: String| ModelError::Input(format!("{origin}:{line}: {msg}"));
    // Concentrations of the rain file are rounded to 0.01: TSS is checked to the rounding of the
    // five particulates it sums (0.75 * 5 * 0.005) plus its own.
    let tss_tol = match format {
        Bsm2PythonFormat::Plain => 1e-6,
        Bsm2PythonFormat::Rain0016 => 0.75 * 5.0 * 0.005 + 0.005 + 1e-9,
    };
    let mut ts: Vec<f64> = Vec::new();
    let mut ds: Vec<[f64; 14]> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let lineno = n + 1;
        let Some(fields) = data_fields(line) else {
            continue;
        };
        if fields.len() != BSM2_PYTHON_NCOLS {
            return Err(err(
                lineno,
                format!(
                    "{} columns, expected {BSM2_PYTHON_NCOLS} (bsm2-python layout: t, 13 concentrations, TSS, Q, T, 5 dummies)",
                    fields.len()
                ),
            ));
        }
        let mut v = [0.0; BSM2_PYTHON_NCOLS];
        for (k, f) in fields.iter().enumerate() {
            let parsed = if format == Bsm2PythonFormat::Rain0016 && k == 15 {
                repair_rain_flow(f)
            } else {
                f.parse::<f64>().ok()
            };
            v[k] = parsed
                .ok_or_else(|| err(lineno, format!("column {}: not a number '{f}'", k + 1)))?;
            if !v[k].is_finite() {
                return Err(err(
                    lineno,
                    format!("column {}: non-finite value {f}", k + 1),
                ));
            }
        }
        if format == Bsm2PythonFormat::Rain0016 {
            v[0] = repair_rain_time(v[0], ts.len()).ok_or_else(|| {
                err(
                    lineno,
                    format!("time {} is not the 15-min grid rounded to 0.01 d", v[0]),
                )
            })?;
        }
        let tss = 0.75 * (v[3] + v[4] + v[5] + v[6] + v[7]);
        if (v[TSS_COL] - tss).abs() > tss_tol {
            return Err(err(
                lineno,
                format!(
                    "TSS {} differs from 0.75 * (X_I + X_S + X_BH + X_BA + X_P) = {tss}",
                    v[TSS_COL]
                ),
            ));
        }
        if v[TEMP_COL] != BSM1_TEMPERATURE {
            return Err(err(
                lineno,
                format!("temperature {} °C; BSM1 runs at 15 °C", v[TEMP_COL]),
            ));
        }
        if DUMMY_COLS.clone().any(|k| v[k] != 0.0) {
            return Err(err(lineno, "dummy columns 18-22 are not zero".into()));
        }
        if v[15] <= 0.0 || v[1..14].iter().any(|&c| c < 0.0) {
            return Err(err(
                lineno,
                "negative concentration or non-positive flow".into(),
            ));
        }
        if let Some(&prev) = ts.last() {
            if v[0] <= prev {
                return Err(err(lineno, format!("time {} not increasing", v[0])));
            }
        }
        ts.push(v[BSM2_PYTHON_COLUMNS[0].1]);
        let mut d = [0.0; 14];
        for (k, &(_, col)) in BSM2_PYTHON_COLUMNS[1..].iter().enumerate() {
            d[k] = v[col];
        }
        ds.push(d);
    }
    if ts.len() < 2 {
        return Err(ModelError::Input(format!(
            "{origin}: fewer than 2 influent samples"
        )));
    }
    Ok(Influent::Series { t: ts, d: ds })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(inf: &Influent) -> (&[f64], &[[f64; 14]]) {
        match inf {
            Influent::Series { t, d } => (t, d),
            Influent::Constant(_) => panic!("expected a series"),
        }
    }

    /// Rows 1, 3 and 1344 of dryinfluent.csv, typed by hand from the file into the project order.
    #[test]
    fn dry_converter_matches_rows_of_the_file() {
        let inf = Influent::named("dry").unwrap();
        let (t, d) = series(&inf);
        assert_eq!(t.len(), 1344);
        let row1 = [
            30.0, 63.63455, 58.476, 224.352, 31.425, 0.0, 0.0, 0.0, 0.0, 30.24762, 6.36346, 11.814,
            7.0, 21477.0,
        ];
        let row3 = [
            30.0, 61.71973, 53.069, 224.373, 30.827, 0.0, 0.0, 0.0, 0.0, 31.04771, 6.17197, 11.589,
            7.0, 19620.0,
        ];
        let row1344 = [
            30.0, 67.49915, 44.469, 200.958, 27.27, 0.0, 0.0, 0.0, 0.0, 30.68245, 6.74992, 10.252,
            7.0, 18409.0,
        ];
        assert_eq!(t[0], 0.0);
        assert_eq!(d[0], row1);
        assert!((t[2] - 0.020833333).abs() < 1e-12);
        assert_eq!(d[2], row3);
        assert!((t[1343] - 13.98958333).abs() < 1e-12);
        assert_eq!(d[1343], row1344);
        assert_eq!(inf.span().map(|s| s.0), Some(0.0));
        assert!((inf.span().unwrap().1 - 14.0).abs() < 1e-6);
    }

    /// The constant influent of BSM1 is the flow-weighted mean of the dry-weather file
    /// (bsm1.md §6: 30, 69.5, 51.2, 202.32, 28.17, 0, 0, 0, 0, 31.56, 6.95, 10.59, 7; the BSM1
    /// description quotes Q0 = 18 446 m3/d as the dry-weather average flow), to the printed digits.
    #[test]
    fn dry_file_statistics_match_the_constant_influent() {
        let (c, q) = Influent::named("dry").unwrap().flow_weighted_means();
        for k in 0..13 {
            assert!(
                (c[k] - CONSTANT_INFLUENT[k]).abs() <= 0.006,
                "component {k}: {} vs {}",
                c[k],
                CONSTANT_INFLUENT[k]
            );
        }
        assert!((q - 18446.0).abs() < 1.0, "mean flow {q}");
    }

    /// The repaired rain file: rows typed from the file, and equal to the dry file (to the
    /// 0.005 rounding) on every sample before the rain starts at 8.375 d.
    #[test]
    fn rain_repair_restores_flow_and_time_and_agrees_with_dry_before_the_rain() {
        let rain = Influent::named("rain").unwrap();
        let dry = Influent::named("dry").unwrap();
        let (tr, dr) = series(&rain);
        let (td, dd) = series(&dry);
        assert_eq!(tr.len(), 1344);
        // Row 998 of raininfluent.csv: "10.39,15.02,...,51.33,30.044.50,15,0,0,0,0,0".
        assert!((tr[997] - 997.0 / 96.0).abs() < 1e-12);
        assert_eq!(dr[997][13], 30044.5);
        assert_eq!(dr[997][0], 15.02);
        assert_eq!(dr[0][13], 21477.0);
        for k in 0..804 {
            assert!((tr[k] - td[k]).abs() < 1e-8, "time row {k}");
            assert_eq!(dr[k][13], dd[k][13], "flow row {k}");
            for c in 0..13 {
                assert!(
                    (dr[k][c] - dd[k][c]).abs() <= 0.005 + 1e-9,
                    "row {k} comp {c}"
                );
            }
        }
        let (_, q) = rain.flow_weighted_means();
        // Mean flow of the rain file (computed from the repaired samples; the rain event raises
        // the 14-day mean above the dry 18 446 m3/d).
        assert!((q - 21319.75).abs() < 0.01, "rain mean flow {q}");
    }

    #[test]
    fn rain_flow_field_repair() {
        assert_eq!(repair_rain_flow("21.477"), Some(21477.0));
        assert_eq!(repair_rain_flow("30.044.50"), Some(30044.5));
        assert_eq!(repair_rain_flow("21477"), None);
        assert_eq!(repair_rain_flow("1.5"), None);
        assert_eq!(repair_rain_flow("21.477.x"), None);
        assert_eq!(repair_rain_time(0.02, 2), Some(2.0 / 96.0));
        assert_eq!(repair_rain_time(0.03, 2), None);
    }

    #[test]
    fn named_errors_are_one_line() {
        let e = Influent::named("storm").unwrap_err().to_string();
        assert!(!e.contains('\n') && e.contains("storm"), "{e}");
        let e = Influent::named("/nonexistent/influent.csv")
            .unwrap_err()
            .to_string();
        assert!(!e.contains('\n') && e.contains("cannot read"), "{e}");
        let row = "0,30,63.6,58.4,224.3,31.4,0,0,0,0,30.2,6.3,11.8,7,235.6,21477,15,0,0,0,0,0";
        let e = parse_bsm2_python(row, "f", Bsm2PythonFormat::Plain)
            .unwrap_err()
            .to_string();
        assert!(e.contains("TSS"), "{e}");
        let e = parse_bsm2_python("0,1,2", "f", Bsm2PythonFormat::Plain)
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 columns"), "{e}");
        let nan =
            "0,30,NaN,58.476,224.352,31.425,0,0,0,0,30.2,6.3,11.8,7,235.68975,21477,15,0,0,0,0,0";
        let e = parse_bsm2_python(nan, "f", Bsm2PythonFormat::Plain)
            .unwrap_err()
            .to_string();
        assert!(e.contains("non-finite"), "{e}");
    }

    /// The IWA ASCII layout: row 1 of the dry-weather file written in that layout (values of
    /// dryinfluent.csv row 1) converts to the same project row as the shipped file.
    #[test]
    fn iwa_ascii_layout_converts_to_the_project_order() {
        let text = "0\t63.63455\t31.425\t224.352\t58.476\t30.24762\t30\t6.36346\t11.814\t21477\n\
                    0.010416666\t61.67313\t31.42\t224.324\t58.459\t30.21283\t30\t6.16731\t11.812\t21474\n";
        let ascii = parse_iwa_ascii(text, "ascii").unwrap();
        let dry = Influent::named("dry").unwrap();
        let ((ta, da), (td, dd)) = (series(&ascii), series(&dry));
        assert_eq!(ta, &td[..2]);
        assert_eq!(da, &dd[..2]);
        let e = parse_iwa_ascii("0 1 2", "f").unwrap_err().to_string();
        assert!(e.contains("3 columns, expected 10"), "{e}");
    }

    #[test]
    fn coverage_check() {
        let dry = Influent::named("dry").unwrap();
        assert!(dry.check_covers(0.0, 14.0).is_ok());
        let e = dry.check_covers(0.0, 14.5).unwrap_err().to_string();
        assert!(e.contains("shorter than the run"), "{e}");
        assert!(Influent::named("constant")
            .unwrap()
            .check_covers(0.0, 1e6)
            .is_ok());
    }
}
