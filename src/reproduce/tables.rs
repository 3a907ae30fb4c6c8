//! The closed-loop tables (MPC and EMPC per plant) and the one-line summary of a run.
use crate::report::table::Table;
use crate::sim::closed_loop::ClosedLoopResult;

use super::{fmt_opt, RunRow};

pub(super) fn run_line(r: &RunRow) -> String {
    match &r.error {
        Some(e) => format!("{} {} {}: ERROR {e}", r.plant, r.model, r.controller),
        None => format!(
            "{} {} {}: {} steps, mean solve {:.3} s (paper {}), objective {:.2}, {} failures, build {:.2} s",
            r.plant,
            r.model,
            r.controller,
            r.steps,
            r.mean_solve_seconds,
            r.paper_seconds
                .map(|v| format!("{v} s"))
                .unwrap_or_else(|| "-".into()),
            r.objective,
            r.failures,
            r.build_seconds
        ),
    }
}

/// Tracked outputs of the study's tracking MPC.
fn tracked_outputs(plant: &str) -> Vec<usize> {
    match plant {
        "alkylation" => vec![0],
        _ => vec![
            models::bsm1::out::REACTOR_XS,
            models::bsm1::out::REACTOR_XS + 1,
        ],
    }
}

pub(super) fn final_offset(
    plant: &str,
    ss: &crate::nlp::steady_state::SteadyState,
    res: &ClosedLoopResult,
) -> Option<f64> {
    let last = res.steps.last()?;
    tracked_outputs(plant)
        .iter()
        .map(|&i| ((last.y[i] - ss.y[i]) / ss.y[i].abs().max(1e-12)).abs())
        .reduce(f64::max)
}

/// The table of one controller's rows; with `reference` (its horizon and accumulated
/// objective over the same steps) a last column with each row's gap to it.
pub(super) fn closed_loop_table(
    plant: &str,
    ctrl: &str,
    steps: usize,
    rows: &[&RunRow],
    reference: Option<&Reference>,
) -> Table {
    let what = if ctrl == "mpc" {
        "Tracking MPC"
    } else {
        "Economic MPC"
    };
    let mut table = Table {
        title: format!("{what}, {plant} ({steps} closed-loop steps)"),
        columns: Table::headers(&[
            "model",
            "order",
            "mean solve ours (s)",
            "paper (s)",
            "speed-up (paper / ours)",
            "median (s)",
            "max (s)",
            "mean iterations",
            "objective ours",
            "objective paper",
            "relative difference",
            "failures",
            "build (s)",
        ]),
        rows: rows
            .iter()
            .map(|r| {
                if let Some(e) = &r.error {
                    let mut v = vec![r.model.clone(), fmt_opt(r.order.map(|o| o as f64), 0)];
                    v.push(format!("error: {}", e.lines().next().unwrap_or("")));
                    v.extend(std::iter::repeat_n("-".to_string(), 10));
                    return v;
                }
                vec![
                    r.model.clone(),
                    r.order.map(|o| o.to_string()).unwrap_or_else(|| "-".into()),
                    fmt_opt(Some(r.mean_solve_seconds), 4),
                    fmt_opt(r.paper_seconds, 2),
                    fmt_opt(r.paper_seconds.map(|p| p / r.mean_solve_seconds), 1),
                    fmt_opt(Some(r.median_solve_seconds), 4),
                    fmt_opt(Some(r.max_solve_seconds), 4),
                    fmt_opt(Some(r.mean_iterations), 1),
                    format!("{:.2}", r.objective),
                    fmt_opt(r.paper_objective, 2),
                    fmt_opt(
                        r.paper_objective
                            .map(|p| (r.objective - p) / p.abs().max(1e-12)),
                        3,
                    ),
                    r.failures.to_string(),
                    fmt_opt(Some(r.build_seconds), 2),
                ]
            })
            .collect(),
        notes: vec![format!(
            "Objective: the controller's stage cost accumulated on the original plant's sampled \
             trajectory over {steps} steps. The paper does not state its closed-loop length, so \
             objectives compare in ranking rather than in value; times are per-step IPOPT wall \
             times (paper: Python, MPCTools/CasADi + IPOPT on its machine; ours: this machine, \
             OMP_NUM_THREADS={}). Failures: IPOPT steps that did not succeed (the fallback \
             input was applied).{}",
            std::env::var("OMP_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
            if plant == "bsm1" && ctrl == "empc" {
                " PI (default strategy): BSM1's default PI control (KLa5 in [0, 240]) from the \
                 same start over the same steps, its l_e accumulated on the same samples."
            } else {
                ""
            }
        )],
    };
    solver_columns(&mut table, rows);
    if let Some(r) = reference {
        table
            .columns
            .push(format!("gap to the N = {} reference", r.horizon));
        for (row, r_) in table.rows.iter_mut().zip(rows) {
            row.push(if r_.error.is_some() {
                "-".into()
            } else {
                format!(
                    "{:+.2} %",
                    100.0 * (r_.objective - r.objective) / r.objective.abs().max(1e-12)
                )
            });
        }
        table.notes.push(format!(
            "Gap: (objective - reference) / reference, the reference the original-model EMPC with an N = {}-step horizon over the same {} steps ({}, sum l_e {:.2}).",
            r.horizon,
            r.steps,
            r.path.display(),
            r.objective
        ));
    }
    table
}

/// One column group per extra per-step method (`reproduce --solver`): mean solve time,
/// accumulated objective, its difference from IPOPT's on the same row, failures. A method that
/// does not apply to a row is a dash with the reason as a numbered note.
fn solver_columns(table: &mut Table, rows: &[&RunRow]) {
    let names: Vec<String> = rows
        .iter()
        .find(|r| !r.solvers.is_empty())
        .map(|r| r.solvers.iter().map(|s| s.solver.clone()).collect())
        .unwrap_or_default();
    for name in &names {
        for c in ["mean solve (s)", "objective", "vs IPOPT (rel.)", "failures"] {
            table.columns.push(format!("{name} {c}"));
        }
    }
    let mut reasons: Vec<String> = Vec::new();
    for (cells, r) in table.rows.iter_mut().zip(rows) {
        for name in &names {
            let Some(s) = r.solvers.iter().find(|s| &s.solver == name) else {
                cells.extend(std::iter::repeat_n("-".to_string(), 4));
                continue;
            };
            if let Some(why) = &s.refused {
                let note = format!("{name} on {}: {why}", r.model);
                let k = match reasons.iter().position(|n| n == &note) {
                    Some(k) => k,
                    None => {
                        reasons.push(note);
                        reasons.len() - 1
                    }
                };
                cells.push(format!("- [{}]", k + 1));
                cells.extend(std::iter::repeat_n("-".to_string(), 3));
                continue;
            }
            cells.push(fmt_opt(Some(s.mean_solve_seconds), 4));
            cells.push(format!("{:.2}", s.objective));
            cells.push(format!(
                "{:.1e} ({})",
                s.objective_vs_ipopt,
                if s.within_tolerance {
                    "within"
                } else {
                    "outside"
                }
            ));
            cells.push(s.failures.to_string());
        }
    }
    if !names.is_empty() {
        table.notes.push(format!(
            "Other per-step methods ({}): the same closed loop with that method instead of IPOPT; \
             vs IPOPT: |J - J_IPOPT| / max(|J_IPOPT|, 1) of the accumulated objectives, within or \
             outside the method's tolerance (converged methods 1e-6, rti 5e-3).",
            names.join(", ")
        ));
    }
    for (k, why) in reasons.iter().enumerate() {
        table.notes.push(format!("[{}] Not run: {why}", k + 1));
    }
}

/// A closed loop given as the reference of the BSM1 EMPC table (`reproduce --bsm1-reference`,
/// a `solve --out` file of the original-model EMPC with a long horizon).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Reference {
    pub path: std::path::PathBuf,
    pub horizon: usize,
    pub steps: usize,
    pub objective: f64,
}

impl Reference {
    /// Read and check a reference: BSM1, original model, EMPC, constant influent, `steps` steps.
    pub fn load(path: &std::path::Path, steps: usize) -> anyhow::Result<Self> {
        use anyhow::{bail, Context};
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the reference {}", path.display()))?;
        let doc: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a JSON closed loop", path.display()))?;
        let what = (
            doc["plant"].as_str(),
            doc["model"].as_str(),
            doc["controller"].as_str(),
        );
        if what != (Some("bsm1"), Some("original"), Some("empc")) {
            bail!(
                "{}: the reference must be a bsm1 original-model empc run (solve --out)",
                path.display()
            );
        }
        if doc["influent"]["dynamic"].as_bool() == Some(true) {
            bail!(
                "{}: the reference must run on the constant influent",
                path.display()
            );
        }
        let n = doc["result"]["steps"].as_array().map_or(0, Vec::len);
        let (Some(horizon), Some(objective)) = (
            doc["horizon"].as_u64(),
            doc["result"]["accumulated_objective"].as_f64(),
        ) else {
            bail!("{}: no horizon or accumulated objective", path.display());
        };
        if n != steps {
            bail!(
                "{}: the reference has {n} steps, the BSM1 closed loops {steps}",
                path.display()
            );
        }
        Ok(Reference {
            path: path.to_path_buf(),
            horizon: horizon as usize,
            steps,
            objective,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(model: &str, objective: f64) -> RunRow {
        RunRow {
            plant: "bsm1".into(),
            model: model.into(),
            controller: "empc".into(),
            order: None,
            steps: 3,
            mean_solve_seconds: 0.1,
            median_solve_seconds: 0.1,
            max_solve_seconds: 0.1,
            mean_iterations: 5.0,
            objective,
            failures: 0,
            build_seconds: 1.0,
            wall_seconds: 1.0,
            paper_seconds: None,
            paper_objective: None,
            final_offset: None,
            error: None,
            solvers: vec![],
        }
    }

    /// A reference file is checked (plant, model, controller, steps), and the gap column is
    /// (objective - reference) / reference: 1010 against 1000 is +1.00 %, 990 is -1.00 %.
    #[test]
    fn reference_gap_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ref.json");
        let doc = |model: &str| {
            serde_json::json!({
                "plant": "bsm1", "model": model, "controller": "empc", "horizon": 48,
                "result": { "accumulated_objective": 1000.0, "steps": [{}, {}, {}] },
            })
            .to_string()
        };
        std::fs::write(&path, doc("original")).unwrap();
        let r = Reference::load(&path, 3).unwrap();
        assert_eq!((r.horizon, r.steps, r.objective), (48, 3, 1000.0));
        let e = Reference::load(&path, 4).unwrap_err().to_string();
        assert!(e.contains("has 3 steps"), "{e}");
        std::fs::write(&path, doc("nn")).unwrap();
        let e = Reference::load(&path, 3).unwrap_err().to_string();
        assert!(e.contains("original-model empc"), "{e}");
        let rows = [row("original", 1010.0), row("nn", 990.0)];
        let refs: Vec<&RunRow> = rows.iter().collect();
        let t = closed_loop_table("bsm1", "empc", 3, &refs, Some(&r));
        assert_eq!(t.columns.last().unwrap(), "gap to the N = 48 reference");
        assert_eq!(t.rows[0].last().unwrap(), "+1.00 %");
        assert_eq!(t.rows[1].last().unwrap(), "-1.00 %");
        let plain = closed_loop_table("bsm1", "empc", 3, &refs, None);
        assert_eq!(plain.columns.len() + 1, t.columns.len());
    }

    /// `reproduce --solver`: a column group per method after the paper's columns; a refused
    /// method is a dash with a numbered note, a row without the method (the PI baseline) dashes
    /// only; the difference from IPOPT as computed by `solver_run` (|1001 - 1000| / 1000 = 1e-3,
    /// within rti's 5e-3).
    #[test]
    fn solver_column_groups() {
        use crate::nlp::backend::Method;
        use crate::reproduce::solver_run;
        let ok = solver_run(Method::Rti, "tpwl-1", 1000.0, || {
            Ok(crate::sim::closed_loop::ClosedLoopResult {
                steps: vec![],
                x: vec![],
                accumulated_objective: 1001.0,
                mean_solve_seconds: 0.01,
                max_solve_seconds: 0.01,
                mean_iterations: 1.0,
                failures: 0,
                retries: 0,
                build_seconds: 0.0,
                wall_seconds: 0.0,
                initial_guess: String::new(),
                floor: None,
                solver_settings: None,
            })
        });
        assert!((ok.objective_vs_ipopt - 1e-3).abs() < 1e-12 && ok.within_tolerance);
        let no = solver_run(Method::Qp, "tpwl-1", 1000.0, || {
            unreachable!("refused first")
        });
        assert!(
            no.refused.as_deref().unwrap().contains("subspace"),
            "{no:?}"
        );
        let mut a = row("tpwl-1", 1000.0);
        a.solvers = vec![ok, no];
        let b = row("PI (default strategy)", 900.0);
        let refs = [&a, &b];
        let t = closed_loop_table("bsm1", "empc", 3, &refs, None);
        let base = closed_loop_table("bsm1", "empc", 3, &[&b], None)
            .columns
            .len();
        assert_eq!(t.columns.len(), base + 8);
        assert_eq!(t.columns[base], "rti mean solve (s)");
        assert_eq!(t.rows[0][base + 2], "1.0e-3 (within)");
        assert_eq!(t.rows[0][base + 4], "- [1]");
        assert!(t.rows[1][base..].iter().all(|c| c == "-"));
        assert!(
            t.notes
                .iter()
                .any(|n| n.starts_with("[1] Not run: qp on tpwl-1")),
            "{:?}",
            t.notes
        );
        assert!(t.rows.iter().all(|r| r.len() == t.columns.len()));
    }
}
