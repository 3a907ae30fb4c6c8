//! The economic-consistency diagnostics ([`crate::diagnose`]) of every surrogate of a plant as
//! a reproduction table, `diagnostics-<plant>.{md,csv,json}`, computed on the reproduction's
//! own EMPC runs; and in `report.md` the Spearman rank correlation of each measure with the
//! EMPC loss per plant and pooled over both plants' rows, with a verdict on the paper's
//! conclusion 4 (EMPC needs accuracy over the whole operating range).
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use models::DynPlant;
use serde::Serialize;

use crate::data::DataSet;
use crate::diagnose::{self, Correlation, Diagnosis, EmpcRun, PlantReference, Point};
use crate::io::{write_atomic, write_json, Provenance};
use crate::pipeline::OpenLoopRow;
use crate::report::table::Table;
use crate::sim::closed_loop::ClosedLoopResult;

use super::{fmt_opt, Verdict};

/// The measure of the open-loop table (the validation signal), beside the diagnostics'.
pub const OPEN_LOOP: &str = "open-loop error (validation)";

/// One plant's diagnostics table and its rank correlations.
#[derive(Debug, Clone, Serialize)]
pub struct PlantDiagnostics {
    pub plant: String,
    /// The plant's economic steady state (u*, its outputs, l_e*).
    pub plant_optimum: Option<Point>,
    pub rows: Vec<Diagnosis>,
    /// Per row: the open-loop error of the validation signal (the open-loop table's).
    pub open_loop: Vec<Option<f64>>,
    /// Surrogates that could not be diagnosed, with the reason.
    pub failures: Vec<(String, String)>,
    pub correlations: Vec<Correlation>,
    pub seconds: f64,
}

impl PlantDiagnostics {
    /// Every measure (oriented: larger is worse) with its value per row.
    pub fn measures(&self) -> Vec<(String, Vec<Option<f64>>)> {
        let mut m: Vec<(String, Vec<Option<f64>>)> = diagnose::MEASURES
            .iter()
            .map(|(name, f)| (name.to_string(), self.rows.iter().map(f).collect()))
            .collect();
        m.push((OPEN_LOOP.to_string(), self.open_loop.clone()));
        m
    }

    pub fn losses(&self) -> Vec<Option<f64>> {
        self.rows.iter().map(|d| d.empc_loss).collect()
    }
}

/// The EMPC runs of a reproduction's closed loops, by model.
pub fn empc_runs(trajectories: &[(String, String, ClosedLoopResult)]) -> BTreeMap<String, EmpcRun> {
    trajectories
        .iter()
        .filter(|(_, ctrl, r)| ctrl == "empc" && !r.x.is_empty())
        .map(|(m, _, r)| {
            (
                m.clone(),
                EmpcRun {
                    objective: r.accumulated_objective,
                    x0: r.x[0].clone(),
                    u: r.steps.iter().map(|s| s.u.clone()).collect(),
                },
            )
        })
        .collect()
}

/// Diagnose every surrogate of `models` (fitted on `train`, from the cache) against the plant,
/// with the reproduction's EMPC runs, and write `diagnostics-<plant>.{md,csv,json}`.
#[allow(clippy::too_many_arguments)]
pub(super) fn run(
    plant: &dyn DynPlant,
    models: &[String],
    train: &DataSet,
    cache: &Path,
    trajectories: &[(String, String, ClosedLoopResult)],
    open_loop: &[OpenLoopRow],
    out: &Path,
    mut log: impl FnMut(&str),
) -> Result<PlantDiagnostics> {
    let started = Instant::now();
    let name = plant.name();
    let runs = empc_runs(trajectories);
    let ss = crate::study::steady_state(name)?;
    let (ts, _, _) = crate::study::timing(name)?;
    let mut result = PlantDiagnostics {
        plant: name.into(),
        plant_optimum: None,
        rows: vec![],
        open_loop: vec![],
        failures: vec![],
        correlations: vec![],
        seconds: 0.0,
    };
    match PlantReference::new(plant) {
        Err(e) => result
            .failures
            .push(("plant".into(), format!("the plant's reference: {e:#}"))),
        Ok(mut reference) => {
            result.plant_optimum = Some(reference.optimum.clone());
            for m in models {
                let diagnosed =
                    crate::pipeline::ensure_surrogate(plant, train, m, cache, false, |_| {})
                        .and_then(|(s, _, _)| {
                            diagnose::diagnose_surrogate(
                                m,
                                &s,
                                plant,
                                &mut reference,
                                &ss.x,
                                ts,
                                &runs,
                            )
                        });
                match diagnosed {
                    Ok(d) => {
                        log(&format!("{name} {m} diagnosed in {:.1} s", d.seconds));
                        result.open_loop.push(
                            open_loop
                                .iter()
                                .find(|r| &r.model == m)
                                .map(|r| r.error)
                                .filter(|e| e.is_finite()),
                        );
                        result.rows.push(d);
                    }
                    Err(e) => result.failures.push((m.clone(), format!("{e:#}"))),
                }
            }
        }
    }
    result.correlations = diagnose::rank_correlations(&result.measures(), &result.losses());
    result.seconds = started.elapsed().as_secs_f64();
    let stem = format!("diagnostics-{name}");
    let t = table(&result);
    write_atomic(&out.join(format!("{stem}.md")), t.markdown().as_bytes())?;
    write_atomic(&out.join(format!("{stem}.csv")), t.csv().as_bytes())?;
    write_json(
        &out.join(format!("{stem}.json")),
        &serde_json::json!({
            "schema": "mpc-compare/reproduce-diagnostics/v1",
            "provenance": Provenance::collect(),
            "title": t.title,
            "columns": t.columns,
            "rows": t.rows,
            "notes": t.notes,
            "gain_step_relative": diagnose::GAIN_STEP,
            "diagnostics": result,
        }),
    )?;
    Ok(result)
}

fn fmt_u(u: &[f64]) -> String {
    let v: Vec<String> = u
        .iter()
        .map(|x| {
            if x.abs() >= 100.0 {
                format!("{x:.0}")
            } else if x.abs() >= 10.0 {
                format!("{x:.1}")
            } else {
                format!("{x:.3}")
            }
        })
        .collect();
    format!("({})", v.join("; "))
}

/// The diagnostics table of one plant (one row per surrogate, failures as `error:` rows).
pub fn table(p: &PlantDiagnostics) -> Table {
    let mut rows: Vec<Vec<String>> = p
        .rows
        .iter()
        .zip(&p.open_loop)
        .map(|(d, ol)| {
            vec![
                d.model.clone(),
                format!("{:.2}", d.sign_agreement_nominal),
                format!("{:.2}", d.sign_agreement_optimum),
                format!("{:.3}", d.gain_error_nominal),
                format!("{:.3}", d.gain_error_optimum),
                format!("{:.4}", d.regret),
                fmt_u(&d.model_optimum.u),
                fmt_opt(d.closed_loop_error, 4),
                fmt_opt(*ol, 4),
                fmt_opt(d.empc_loss, 4),
            ]
        })
        .collect();
    for (m, e) in &p.failures {
        let mut r = vec![
            m.clone(),
            format!("error: {}", e.lines().next().unwrap_or("")),
        ];
        r.extend(std::iter::repeat_n("-".to_string(), 8));
        rows.push(r);
    }
    let optimum = p
        .plant_optimum
        .as_ref()
        .map(|o| format!("u* = {}, l_e* = {:.4} per stage", fmt_u(&o.u), o.cost))
        .unwrap_or_else(|| "the plant's optimum did not solve".into());
    let mut notes = vec![];
    if p.plant == "bsm1" {
        notes.push(
            "BSM1's closed-loop-region error scales each output by its range over the run \
             itself (the open-loop table's measure): on a short run the outputs that barely move \
             dominate it (values of 1e5 on 3 steps), so it is meaningful on the study's 48 steps \
             only."
                .to_string(),
        );
    }
    Table {
        title: format!("Economic-consistency diagnostics, {}", p.plant),
        columns: Table::headers(&[
            "model",
            "sign agreement nominal",
            "sign agreement u*",
            "gain error nominal",
            "gain error u*",
            "regret",
            "u*_M",
            "closed-loop-region error",
            "open-loop error (validation)",
            "EMPC loss",
        ]),
        rows,
        notes: vec![format!(
            "Plant: {optimum}. Gains G = d y_ss / d u of the surrogate and the plant by central \
             differences (step {} of each input's range) of steady states solved at fixed inputs, \
             at the nominal input and at u*; sign agreement over the pairs whose scaled plant gain \
             exceeds 1e-6 of the largest; gain error |G_M - G_p|_F / |G_p|_F of the scaled gains. \
             Regret: (l_e of the plant at u*_M - l_e*) / |l_e*|, u*_M the surrogate's own economic \
             steady-state optimum. Closed-loop-region error: the surrogate and the plant simulated \
             from this reproduction's EMPC start on the inputs its EMPC applied (the open-loop \
             table's measure). EMPC loss: (J_M - J_original) / |J_original| of the EMPC table. \
             {:.1} s for the plant reference and {} surrogates (docs/diagnostics.md).",
            diagnose::GAIN_STEP,
            p.seconds,
            p.rows.len()
        )]
        .into_iter()
        .chain(notes)
        .collect(),
    }
}

/// Pooled over the plants: every measure's values and the losses, rows concatenated.
fn pooled(diags: &[PlantDiagnostics]) -> Vec<Correlation> {
    let mut measures: Vec<(String, Vec<Option<f64>>)> = Vec::new();
    let mut loss = Vec::new();
    for p in diags {
        for (k, (name, v)) in p.measures().into_iter().enumerate() {
            if measures.len() <= k {
                measures.push((name, vec![]));
            }
            measures[k].1.extend(v);
        }
        loss.extend(p.losses());
    }
    diagnose::rank_correlations(&measures, &loss)
}

fn critical(n: usize) -> String {
    diagnose::spearman_critical_5pct(n)
        .map(|c| format!("{c:.3}"))
        .unwrap_or_else(|| "-".into())
}

/// The rank-correlation table of report.md: per plant and pooled, with the critical values.
pub fn correlation_table(diags: &[PlantDiagnostics]) -> Table {
    let pool = pooled(diags);
    let names: Vec<String> = diagnose::MEASURES
        .iter()
        .map(|(n, _)| n.to_string())
        .chain(std::iter::once(OPEN_LOOP.to_string()))
        .collect();
    let cell = |c: Option<&Correlation>| {
        c.map(|c| {
            let star = if diagnose::spearman_significant(c.rho, c.rows) {
                " *"
            } else {
                ""
            };
            format!("{:.2} ({} rows){star}", c.rho, c.rows)
        })
        .unwrap_or_else(|| "-".into())
    };
    let mut columns = vec!["measure (larger: worse)".to_string()];
    columns.extend(diags.iter().map(|p| p.plant.clone()));
    columns.push("pooled".into());
    let rows = names
        .iter()
        .map(|n| {
            let mut r = vec![n.clone()];
            for p in diags {
                r.push(cell(p.correlations.iter().find(|c| &c.measure == n)));
            }
            r.push(cell(pool.iter().find(|c| &c.measure == n)));
            r
        })
        .collect();
    let ns: Vec<usize> = diags
        .iter()
        .map(|p| p.losses().iter().flatten().count())
        .chain(std::iter::once(
            diags
                .iter()
                .map(|p| p.losses().iter().flatten().count())
                .sum(),
        ))
        .collect();
    let crit: Vec<String> = ns
        .iter()
        .map(|&n| format!("{} for {n} rows", critical(n)))
        .collect();
    Table {
        title: "Spearman rank correlation of each diagnostic with the EMPC loss".into(),
        columns,
        rows,
        notes: vec![format!(
            "Spearman's rho (ties averaged) over the surrogate rows with an EMPC loss; pooled: both \
             plants' rows together (relative regrets and losses; the error measures are each \
             plant's own). * marks rho at or above the one-sided 5 % critical value (Zar 1972): {}. \
             A positive rho: the measure ranks the losses.",
            crit.join(", ")
        )],
    }
}

/// The verdict on conclusion 4 from the diagnostics: does accuracy over the whole operating
/// range (the steady-state economics, measured by the regret) predict the EMPC loss, where the
/// open-loop errors (validation signal, closed-loop region) do not? `None` without rows.
pub fn conclusion_4(diags: &[PlantDiagnostics]) -> Option<Verdict> {
    let pool = pooled(diags);
    let get = |v: &[Correlation], n: &str| v.iter().find(|c| c.measure == n).cloned();
    let significant = |c: &Correlation| diagnose::spearman_significant(c.rho, c.rows);
    let regret_pool = get(&pool, "economic regret")?;
    let mut parts = Vec::new();
    for p in diags {
        let show = |n: &str| {
            get(&p.correlations, n)
                .map(|c| format!("{n} {:.2}", c.rho))
                .unwrap_or_else(|| format!("{n} -"))
        };
        parts.push(format!(
            "{} ({} rows, 5 % critical value {}): {}, {}, {}, {}",
            p.plant,
            p.losses().iter().flatten().count(),
            critical(p.losses().iter().flatten().count()),
            show("economic regret"),
            show("gain error at u*"),
            show("closed-loop-region error"),
            show(OPEN_LOOP)
        ));
    }
    let best = pool
        .iter()
        .max_by(|a, b| a.rho.total_cmp(&b.rho))
        .cloned()
        .expect("the regret is in the pool");
    let open_loop_predicts = ["closed-loop-region error", OPEN_LOOP]
        .iter()
        .filter_map(|n| get(&pool, n))
        .any(|c| significant(&c));
    // The regret significant within a plant's own rows.
    let regret_in_a_plant = diags
        .iter()
        .any(|p| get(&p.correlations, "economic regret").is_some_and(|c| significant(&c)));
    let verdict = if significant(&regret_pool) && !open_loop_predicts {
        "confirmed"
    } else if significant(&best) || regret_in_a_plant {
        "partly confirmed"
    } else {
        "not supported"
    };
    Some(Verdict {
        conclusion: "4. EMPC needs accuracy over the whole operating range (economic-consistency diagnostics).".into(),
        verdict: verdict.into(),
        why: format!(
            "pooled over {} rows: economic regret (the steady-state economics over the whole input box) {:.2}{}, the best measure {} {:.2} (5 % critical value {}); {}. Confirmed when the pooled regret ranks the losses significantly and neither open-loop error does; partly when some measure does pooled or the regret does within a plant.",
            regret_pool.rows,
            regret_pool.rho,
            if significant(&regret_pool) { " (significant)" } else { " (not significant)" },
            best.measure,
            best.rho,
            critical(regret_pool.rows),
            parts.join("; ")
        ),
    })
}

/// The report's section: the diagnostics tables of the plants and the correlations.
pub fn report_section(out: &Path, diags: &[PlantDiagnostics]) -> Result<String> {
    let mut s = String::from("## Economic-consistency diagnostics\n\n");
    for p in diags {
        let stem = format!("diagnostics-{}", p.plant);
        s += &std::fs::read_to_string(out.join(format!("{stem}.md")))
            .map_err(|e| anyhow::anyhow!("reading {stem}.md: {e}"))?;
        s += "\n";
    }
    s += &correlation_table(diags).markdown();
    s += "\n";
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(model: &str, regret: f64, cl: f64, loss: f64) -> Diagnosis {
        let p = Point {
            u: vec![0.0],
            y: vec![0.0],
            cost: -1.0,
            solved: true,
        };
        Diagnosis {
            model: model.into(),
            sign_agreement_nominal: 1.0,
            sign_agreement_optimum: 1.0,
            gain_error_nominal: regret * 2.0,
            gain_error_optimum: cl,
            pairs: 1,
            gain_optimum: vec![vec![1.0]],
            plant_gain_optimum: vec![vec![1.0]],
            model_optimum: p.clone(),
            plant_at_model_optimum: p,
            regret,
            closed_loop_error: Some(cl),
            empc_loss: Some(loss),
            seconds: 0.1,
        }
    }

    fn plant(name: &str, rows: Vec<Diagnosis>, open_loop: Vec<f64>) -> PlantDiagnostics {
        let mut p = PlantDiagnostics {
            plant: name.into(),
            plant_optimum: None,
            rows,
            open_loop: open_loop.into_iter().map(Some).collect(),
            failures: vec![("nn".into(), "did not solve\nsecond line".into())],
            correlations: vec![],
            seconds: 1.0,
        };
        p.correlations = diagnose::rank_correlations(&p.measures(), &p.losses());
        p
    }

    /// Hand-made rows: on both plants the regret orders the six losses exactly (rho 1 per
    /// plant); the closed-loop and open-loop errors are the losses' ranks permuted to rho
    /// 1 - 6 * 14 / 210 = 0.6 on the first plant. Pooled over 12 rows the regret (relative
    /// values, the second plant's regrets ten times the first's and its losses interleaved)
    /// has the hand-counted rho; the 5 % critical values are 0.829 (6 rows) and 0.503 (12).
    #[test]
    fn correlation_table_and_conclusion_4_from_hand_made_rows() {
        let losses = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06];
        // Ranks of the errors: (2, 1, 4, 3, 6, 5) -> sum d^2 = 6; rho = 1 - 36/210.
        let errs = [2.0, 1.0, 4.0, 3.0, 6.0, 5.0];
        let a: Vec<Diagnosis> = (0..6)
            .map(|k| row(&format!("m{k}"), 0.1 * (k + 1) as f64, errs[k], losses[k]))
            .collect();
        let b: Vec<Diagnosis> = (0..6)
            .map(|k| {
                row(
                    &format!("m{k}"),
                    (k + 1) as f64,
                    7.0 - errs[k],
                    losses[k] + 0.005,
                )
            })
            .collect();
        let pa = plant("alkylation", a, errs.to_vec());
        let pb = plant("bsm1", b, errs.iter().map(|e| 7.0 - e).collect());
        let get = |p: &PlantDiagnostics, n: &str| {
            p.correlations.iter().find(|c| c.measure == n).unwrap().rho
        };
        assert!((get(&pa, "economic regret") - 1.0).abs() < 1e-12);
        assert!((get(&pa, "closed-loop-region error") - (1.0 - 36.0 / 210.0)).abs() < 1e-12);
        assert!((get(&pb, "closed-loop-region error") + (1.0 - 36.0 / 210.0)).abs() < 1e-12);
        let diags = [pa, pb];
        let t = correlation_table(&diags);
        assert_eq!(
            t.columns,
            ["measure (larger: worse)", "alkylation", "bsm1", "pooled"]
        );
        assert_eq!(t.rows.len(), 6);
        let regret = t.rows.iter().find(|r| r[0] == "economic regret").unwrap();
        assert_eq!(regret[1], "1.00 (6 rows) *");
        // Pooled: regrets 0.1..0.6 and 1..6 rank as 0.1 < ... < 0.6 < 1 < ... < 6 (rows 0-5,
        // then 6-11); the losses 0.01..0.06 and 0.015..0.065 interleave: ranks 0, 2, 4, 6, 8,
        // 10 and 1, 3, 5, 7, 9, 11. sum d^2 = (0+1+4+9+16+25) + (25+16+9+4+1+0) = 110, rho =
        // 1 - 6 * 110 / (12 * 143) = 0.6154, above 0.503.
        let rho = 1.0 - 6.0 * 110.0 / (12.0 * 143.0);
        assert_eq!(regret[3], format!("{rho:.2} (12 rows) *"));
        assert!(t.notes[0].contains("0.829 for 6 rows, 0.829 for 6 rows, 0.503 for 12 rows"));
        let v = conclusion_4(&diags).unwrap();
        // The regret is significant; the closed-loop error pools to 0 (the plants cancel),
        // so conclusion 4 is confirmed by the diagnostics.
        assert_eq!(v.verdict, "confirmed", "{}", v.why);
        assert!(v.why.contains("economic regret (the steady-state economics over the whole input box) 0.62 (significant)"), "{}", v.why);
        // The failure is an error row of the plant's table.
        let tab = table(&diags[0]);
        assert_eq!(tab.rows.len(), 7);
        assert_eq!(tab.rows[6][1], "error: did not solve");
        assert_eq!(tab.rows[6].len(), tab.columns.len());
    }

    /// With a measure that does not rank the losses anywhere, the verdict is not supported.
    #[test]
    fn conclusion_4_not_supported_without_a_significant_measure() {
        let losses = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06];
        let regrets = [0.3, 0.1, 0.6, 0.2, 0.5, 0.4];
        let a: Vec<Diagnosis> = (0..6)
            .map(|k| row("m", regrets[k], regrets[k], losses[k]))
            .collect();
        let p = plant("alkylation", a, regrets.to_vec());
        let v = conclusion_4(&[p]).unwrap();
        assert_eq!(v.verdict, "not supported", "{}", v.why);
    }
}
