//! `sweep collect`: one table of every unit of a manifest (settings, solve times, iterations,
//! failures, accumulated objective, economic loss against the original model) and, per plant
//! and controller, a scatter figure of mean solve time against that loss with the Pareto front
//! (units with a loss above [`FIGURE_LOSS_CAP`] are counted in the title, not drawn).
use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use super::{result_path, Manifest, Unit, UnitSettings};
use crate::report::svg::{Draw, Plot, Series};
use crate::report::table::Table;
use crate::reproduce::median;

/// The measured figures of one unit with a result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct UnitResult {
    pub mean_solve_seconds: f64,
    pub median_solve_seconds: f64,
    pub mean_iterations: f64,
    pub failures: usize,
    pub accumulated_objective: f64,
    /// BSM1 units: the IWA assessment of the closed loop (solve's `assessment`).
    pub iwa: Option<Iwa>,
}

/// The IWA indices of a BSM1 closed loop.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Iwa {
    /// Effluent quality index EQ (kg pollution units / d).
    pub eq: f64,
    /// Operational cost index OCI.
    pub oci: f64,
    /// Per effluent limit (name as in solve's JSON), the time above it in % of the window.
    pub violations: Vec<(String, f64)>,
}

impl Iwa {
    fn from_json(a: &serde_json::Value) -> Option<Iwa> {
        Some(Iwa {
            eq: a.get("performance")?.get("eq")?.as_f64()?,
            oci: a.get("performance")?.get("oci")?.as_f64()?,
            violations: a
                .get("violations")?
                .as_array()?
                .iter()
                .filter_map(|v| {
                    let q = v.get("quantity")?;
                    let name = q
                        .as_str()
                        .map(String::from)
                        .unwrap_or_else(|| q.to_string());
                    Some((name, v.get("time_percent")?.as_f64()?))
                })
                .collect(),
        })
    }

    /// The largest time in violation over the limits (0 when none is violated).
    pub fn worst_violation_percent(&self) -> f64 {
        self.violations.iter().map(|v| v.1).fold(0.0, f64::max)
    }
}

/// Read the result of a unit (`None` when it has none or it does not parse).
pub fn unit_result(dir: &Path, unit: &Unit) -> Option<UnitResult> {
    let text = std::fs::read_to_string(result_path(dir, &unit.hash)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let r = v.get("result")?;
    let times: Vec<f64> = r
        .get("steps")?
        .as_array()?
        .iter()
        .filter_map(|s| s.get("outcome")?.get("solve_seconds")?.as_f64())
        .collect();
    Some(UnitResult {
        mean_solve_seconds: r.get("mean_solve_seconds")?.as_f64()?,
        median_solve_seconds: median(times),
        mean_iterations: r.get("mean_iterations")?.as_f64()?,
        failures: r.get("failures")?.as_u64()? as usize,
        accumulated_objective: r.get("accumulated_objective")?.as_f64()?,
        iwa: v.get("assessment").and_then(Iwa::from_json),
    })
}

/// Economic loss of objective `j` against the original model's `j_ref`, in percent of
/// `|j_ref|` (both accumulated stage costs, lower is better, so a positive loss is worse).
pub fn loss_percent(j: f64, j_ref: f64) -> f64 {
    100.0 * (j - j_ref) / j_ref.abs()
}

/// The points of `pts` (time, loss) not dominated by another (lower or equal in both and
/// lower in one), sorted by time: the Pareto front of fast and good.
pub fn pareto_front(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = pts
        .iter()
        .copied()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut front: Vec<(f64, f64)> = Vec::new();
    for q in p {
        if front.last().is_none_or(|l| q.1 < l.1) {
            front.push(q);
        }
    }
    front
}

/// The model family of a model name: `tpwl-3` -> `tpwl`, `nn-sigmoid` -> `nn-sigmoid`.
fn family(model: &str) -> String {
    match model.rsplit_once('-') {
        Some((f, n)) if n.parse::<usize>().is_ok() => f.to_string(),
        _ => model.to_string(),
    }
}

/// The figure series of a unit: its model family, with the solver and the estimator when they
/// are not the defaults.
fn series_label(s: &UnitSettings) -> String {
    let mut label = family(&s.model);
    if let Some(m) = &s.solver {
        label.push_str(&format!(" {m}"));
    }
    if let Some(e) = &s.estimator {
        label.push_str(&format!(" {e}"));
    }
    label
}

fn opt<T: ToString>(v: &Option<T>) -> String {
    v.as_ref()
        .map(|v| v.to_string())
        .unwrap_or_else(|| "-".into())
}

/// Loss (%) above which a unit is left out of the trade-off figure (it stays in the table, and
/// the figure's title counts it): a few diverging loops would otherwise flatten the rest.
pub const FIGURE_LOSS_CAP: f64 = 100.0;

/// (model family, mean solve time, loss) of one unit in a figure.
type Point = (String, f64, f64);

/// What `collect` wrote.
pub struct Collected {
    pub table: Table,
    /// Stems of the figures written (one per plant and controller with results).
    pub figures: Vec<String>,
    /// Notes of the figure writer (a PNG not made).
    pub notes: Vec<String>,
    pub missing: usize,
}

/// Collect the results of the manifest in `dir` into `out` (`sweep.{md,csv,json}` and
/// `tradeoff-<plant>-<controller>.{svg,png}`).
pub fn collect(dir: &Path, manifest: &Manifest, out: &Path) -> Result<Collected> {
    std::fs::create_dir_all(out)?;
    let results: Vec<Option<UnitResult>> =
        manifest.units.iter().map(|u| unit_result(dir, u)).collect();
    let by_hash: BTreeMap<&str, &Option<UnitResult>> = manifest
        .units
        .iter()
        .zip(&results)
        .map(|(u, r)| (u.hash.as_str(), r))
        .collect();
    let bsm1 = manifest.units.iter().any(|u| u.settings.plant == "bsm1");
    let reference = |u: &Unit| -> Option<f64> {
        let mut s = u.settings.clone();
        s.model = "original".into();
        s.data_seed = None;
        s.pod_order = None;
        s.subspace_order = None;
        s.nn_hidden = None;
        s.solver = None;
        by_hash
            .get(s.hash().as_str())
            .and_then(|r| r.as_ref())
            .map(|r| r.accumulated_objective)
    };
    let mut rows = Vec::new();
    let mut points: BTreeMap<(String, String), Vec<Point>> = BTreeMap::new();
    let mut missing = 0;
    for (u, r) in manifest.units.iter().zip(&results) {
        let s = &u.settings;
        let mut row = vec![
            u.hash.clone(),
            s.plant.clone(),
            s.model.clone(),
            s.controller.clone(),
            s.horizon.to_string(),
            s.steps.to_string(),
            s.degree
                .map(|d| d.to_string())
                .unwrap_or_else(|| "study".into()),
            s.max_iter
                .map(|d| d.to_string())
                .unwrap_or_else(|| "-".into()),
            s.warm.clone(),
            if s.ipopt.is_empty() {
                "-".into()
            } else {
                s.ipopt.join(" ")
            },
            s.backend.clone(),
            opt(&s.data_seed),
            opt(&s.pod_order),
            opt(&s.subspace_order),
            s.nn_hidden
                .as_ref()
                .map(|h| {
                    h.iter()
                        .map(|v| v.to_string())
                        .collect::<Vec<_>>()
                        .join(",")
                })
                .unwrap_or_else(|| "-".into()),
            s.solver_name().to_string(),
            s.estimator_name().to_string(),
        ];
        match r {
            None => {
                missing += 1;
                row.push("missing".into());
                row.extend(std::iter::repeat_n(
                    "-".to_string(),
                    if bsm1 { 10 } else { 6 },
                ));
            }
            Some(r) => {
                let loss = reference(u).map(|j| loss_percent(r.accumulated_objective, j));
                row.extend([
                    "done".into(),
                    format!("{:.4}", r.mean_solve_seconds),
                    format!("{:.4}", r.median_solve_seconds),
                    format!("{:.1}", r.mean_iterations),
                    r.failures.to_string(),
                    format!("{:.4}", r.accumulated_objective),
                    loss.map(|l| format!("{l:.3}"))
                        .unwrap_or_else(|| "-".into()),
                ]);
                if bsm1 {
                    match &r.iwa {
                        Some(a) => row.extend([
                            format!("{:.1}", a.eq),
                            format!("{:.1}", a.oci),
                            format!("{:.1}", a.worst_violation_percent()),
                            {
                                let v: Vec<String> = a
                                    .violations
                                    .iter()
                                    .filter(|v| v.1 > 0.0)
                                    .map(|(q, t)| format!("{q} {t:.1}"))
                                    .collect();
                                if v.is_empty() {
                                    "none".into()
                                } else {
                                    v.join("; ")
                                }
                            },
                        ]),
                        None => row.extend(std::iter::repeat_n("-".to_string(), 4)),
                    }
                }
                if let Some(l) = loss {
                    points
                        .entry((s.plant.clone(), s.controller.clone()))
                        .or_default()
                        .push((series_label(s), r.mean_solve_seconds, l));
                }
            }
        }
        rows.push(row);
    }
    let mut columns = vec![
        "unit",
        "plant",
        "model",
        "controller",
        "horizon",
        "steps",
        "degree",
        "max_iter",
        "warm",
        "ipopt",
        "backend",
        "data seed",
        "POD order",
        "subspace order",
        "NN hidden",
        "solver",
        "estimator",
        "status",
        "mean solve (s)",
        "median solve (s)",
        "mean iterations",
        "failures",
        "objective",
        "loss vs original (%)",
    ];
    let mut notes = vec![
        "objective: the accumulated stage cost of the closed loop on the plant (lower is better). \
         loss vs original: (objective - objective of the unit with the original model and otherwise \
         equal settings, solved by IPOPT) / |that objective|, in percent; '-' when that unit is not in the sweep or has no result. \
         data seed, POD order, subspace order, NN hidden: '-' where the model does not use the setting."
            .to_string(),
    ];
    if bsm1 {
        columns.extend([
            "EQ (kg PU/d)",
            "OCI",
            "worst violation (% of time)",
            "violated limits (% of time)",
        ]);
        notes.push(
            "BSM1: the IWA indices of the closed loop over its window (solve's `assessment`): effluent quality EQ, \
             operational cost OCI, and the time each effluent limit is exceeded."
                .into(),
        );
    }
    let table = Table {
        title: format!(
            "Sweep {} ({} units, {} with results)",
            manifest.name.as_deref().unwrap_or("(unnamed)"),
            manifest.units.len(),
            manifest.units.len() - missing
        ),
        columns: Table::headers(&columns),
        rows,
        notes,
    };
    table.write(out, "sweep")?;
    let mut figures = Vec::new();
    let mut notes = Vec::new();
    for ((plant, controller), pts) in &points {
        let mut by_family: BTreeMap<&str, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
        let off_chart = pts.iter().filter(|p| p.2 > FIGURE_LOSS_CAP).count();
        for (f, t, l) in pts.iter().filter(|p| p.2 <= FIGURE_LOSS_CAP) {
            let e = by_family.entry(f.as_str()).or_default();
            e.0.push(*t);
            e.1.push(*l);
        }
        let mut series: Vec<Series> = by_family
            .into_iter()
            .map(|(f, (x, y))| Series {
                label: f.to_string(),
                x,
                y,
                draw: Draw::Marker,
            })
            .collect();
        let xy: Vec<(f64, f64)> = pts.iter().map(|(_, t, l)| (*t, *l)).collect();
        let front: Vec<(f64, f64)> = pareto_front(&xy)
            .into_iter()
            .filter(|p| p.1 <= FIGURE_LOSS_CAP)
            .collect();
        series.push(Series {
            label: "Pareto front".into(),
            x: front.iter().map(|p| p.0).collect(),
            y: front.iter().map(|p| p.1).collect(),
            draw: Draw::Line,
        });
        let plot = Plot {
            title: if off_chart == 0 {
                format!("Solve time vs economic loss, {plant}, {controller}")
            } else {
                format!(
                    "Solve time vs economic loss, {plant}, {controller} ({off_chart} {} with loss above {FIGURE_LOSS_CAP} % not drawn)",
                    if off_chart == 1 { "unit" } else { "units" }
                )
            },
            x_label: "mean solve time per step [s]".into(),
            y_label: "loss vs original model [%]".into(),
            series,
            references: vec![],
        };
        let stem = format!("tradeoff-{plant}-{controller}");
        if let Some(n) = crate::report::svg::write_figure(out, &stem, &plot)? {
            notes.push(n);
        }
        figures.push(stem);
    }
    Ok(Collected {
        table,
        figures,
        notes,
        missing,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-checked: (1,5) (2,3) (3,4) (4,1): (3,4) is dominated by (2,3).
    #[test]
    fn pareto_front_drops_dominated_points() {
        let f = pareto_front(&[(3.0, 4.0), (1.0, 5.0), (4.0, 1.0), (2.0, 3.0)]);
        assert_eq!(f, vec![(1.0, 5.0), (2.0, 3.0), (4.0, 1.0)]);
    }

    #[test]
    fn median_and_loss_by_hand() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        // -6000 against -6200: 200 worse out of 6200 = 3.2258 %.
        assert!((loss_percent(-6000.0, -6200.0) - 3.225806).abs() < 1e-5);
        assert_eq!(family("pod-tpwl-3"), "pod-tpwl");
        assert_eq!(family("nn-sigmoid"), "nn-sigmoid");
    }
}
