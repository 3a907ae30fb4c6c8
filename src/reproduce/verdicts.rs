//! Verdicts on the six conclusions of STUDY.md, computed from a reproduction's numbers.
use serde::Serialize;

use super::{median, PlantResult, RunRow, CONTROLLERS};
use crate::pipeline;

/// A verdict on one of the paper's conclusions, from our numbers.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    pub conclusion: String,
    pub verdict: String,
    pub why: String,
}

fn find<'a>(res: &'a PlantResult, model: &str, ctrl: &str) -> Option<&'a RunRow> {
    res.runs
        .iter()
        .find(|r| r.model == model && r.controller == ctrl && r.error.is_none())
}

fn open_loop_error(res: &PlantResult, model: &str) -> Option<f64> {
    res.open_loop
        .iter()
        .find(|r| r.model == model)
        .map(|r| r.error)
}

/// Ranks 0..n-1 of `v` in ascending order; tied values share the average of the ranks they
/// occupy (e.g. [1, 2, 2, 3] -> [0, 1.5, 1.5, 3]).
fn average_ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
    let mut r = vec![0.0; v.len()];
    let mut start = 0;
    while start < idx.len() {
        let mut end = start + 1;
        while end < idx.len() && v[idx[end]] == v[idx[start]] {
            end += 1;
        }
        // Positions start..end hold one tied value: each gets their mean, (start + end - 1) / 2.
        let mean = (start + end - 1) as f64 / 2.0;
        for &i in &idx[start..end] {
            r[i] = mean;
        }
        start = end;
    }
    r
}

/// Spearman rank correlation of paired values (NaN-free input): the Pearson correlation of
/// their average ranks, so ties are handled; 0 when either side is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (average_ranks(a), average_ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt().max(1e-300)
}

/// Verdicts on the six conclusions of STUDY.md, computed from the runs.
pub fn verdicts(results: &[PlantResult]) -> Vec<Verdict> {
    let mut v = Vec::new();
    // 1. Approximations do not always solve faster.
    {
        let mut slower = Vec::new();
        let mut more_iters = 0;
        let mut count = 0;
        for p in results {
            for ctrl in CONTROLLERS {
                let Some(orig) = find(p, "original", ctrl) else {
                    continue;
                };
                for r in p
                    .runs
                    .iter()
                    .filter(|r| r.controller == ctrl && r.model != "original" && r.error.is_none())
                {
                    count += 1;
                    if r.mean_solve_seconds >= orig.mean_solve_seconds {
                        slower.push(format!(
                            "{} {} {} ({:.3} s vs original {:.3} s, {:.0} vs {:.0} iterations)",
                            p.plant,
                            r.model,
                            ctrl,
                            r.mean_solve_seconds,
                            orig.mean_solve_seconds,
                            r.mean_iterations,
                            orig.mean_iterations
                        ));
                        if r.mean_iterations > orig.mean_iterations {
                            more_iters += 1;
                        }
                    }
                }
            }
        }
        v.push(Verdict {
            conclusion: "1. Approximation models do not always solve faster: fewer flops per iteration can mean more iterations.".into(),
            verdict: if slower.is_empty() { "refuted" } else { "confirmed" }.into(),
            why: if slower.is_empty() {
                format!("every one of {count} surrogate rows solves faster per step than the original model with the same controller")
            } else {
                format!(
                    "{} of {count} surrogate rows are not faster than the original model ({} of them need more iterations): {}",
                    slower.len(),
                    more_iters,
                    slower.join("; ")
                )
            },
        });
    }
    // 2. The same method behaves differently on different plants.
    {
        let alk = results.iter().find(|p| p.plant == "alkylation");
        let bsm = results.iter().find(|p| p.plant == "bsm1");
        let (verdict, why) = match (alk, bsm) {
            (Some(a), Some(b)) => {
                let a3 = open_loop_error(a, "pod-tpwl-3").unwrap_or(f64::NAN);
                let a5 = open_loop_error(a, "pod-tpwl-5").unwrap_or(f64::NAN);
                let b1 = open_loop_error(b, "pod-tpwl-1").unwrap_or(f64::NAN);
                let b5 = open_loop_error(b, "pod-tpwl-5").unwrap_or(f64::NAN);
                let helps_alk = a5 < a3;
                let helps_bsm = b5 < b1;
                let verdict = if helps_alk && !helps_bsm {
                    "confirmed"
                } else if helps_alk == helps_bsm {
                    "refuted"
                } else {
                    "inverted"
                };
                (
                    verdict.to_string(),
                    format!(
                        "open-loop error with more POD-TPWL points: alkylation 3 -> 5 points {a3:.4} -> {a5:.4} ({}), BSM1 1 -> 5 points {b1:.4} -> {b5:.4} ({})",
                        if helps_alk { "helps" } else { "does not help" },
                        if helps_bsm { "helps" } else { "does not help" }
                    ),
                )
            }
            _ => (
                "not tested".into(),
                "needs both plants (run with --plant all)".into(),
            ),
        };
        v.push(Verdict {
            conclusion: "2. The same method behaves differently on different plants (more TPWL points help alkylation, not BSM1).".into(),
            verdict,
            why,
        });
    }
    // 3. Tracking MPC needs accuracy and structure for offset-free tracking.
    {
        let mut parts = Vec::new();
        let mut confirmed = true;
        for p in results {
            let Some(orig) = find(p, "original", "mpc").and_then(|r| r.final_offset) else {
                continue;
            };
            let mut worst: Option<(String, f64)> = None;
            for r in p
                .runs
                .iter()
                .filter(|r| r.controller == "mpc" && r.model != "original")
            {
                if let Some(o) = r.final_offset {
                    if worst.as_ref().is_none_or(|w| o > w.1) {
                        worst = Some((r.model.clone(), o));
                    }
                }
            }
            if let Some((m, o)) = worst {
                if o <= 10.0 * orig.max(1e-6) {
                    confirmed = false;
                }
                parts.push(format!(
                    "{}: original's final relative offset {orig:.2e}, largest surrogate offset {o:.2e} ({m})",
                    p.plant
                ));
            }
        }
        v.push(Verdict {
            conclusion: "3. Tracking MPC needs model accuracy and structure for offset-free tracking.".into(),
            verdict: if parts.is_empty() {
                "not tested"
            } else if confirmed {
                "confirmed"
            } else {
                "not supported"
            }
            .into(),
            why: if parts.is_empty() {
                "no tracking run completed".into()
            } else {
                format!(
                    "{} (a surrogate's offset over 10x the original's counts as support; the closed loops are short, so offsets are transient as well as structural)",
                    parts.join("; ")
                )
            },
        });
    }
    // 4. EMPC needs accuracy over the whole operating range.
    {
        let mut parts = Vec::new();
        let mut rhos = Vec::new();
        for p in results {
            let Some(orig) = find(p, "original", "empc") else {
                continue;
            };
            let mut err = Vec::new();
            let mut loss = Vec::new();
            for r in p
                .runs
                .iter()
                .filter(|r| r.controller == "empc" && r.model != "original" && r.error.is_none())
            {
                if let Some(e) = open_loop_error(p, &r.model) {
                    err.push(e);
                    loss.push(r.objective - orig.objective);
                }
            }
            if err.len() >= 3 {
                let rho = spearman(&err, &loss);
                rhos.push(rho);
                parts.push(format!(
                    "{}: rank correlation between open-loop error and economic loss vs the original model = {rho:.2} over {} surrogates",
                    p.plant,
                    err.len()
                ));
            }
        }
        let verdict = if rhos.is_empty() {
            "not tested"
        } else if rhos.iter().all(|r| *r > 0.3) {
            "confirmed"
        } else if rhos.iter().any(|r| *r > 0.3) {
            "partly confirmed"
        } else {
            "not supported"
        };
        v.push(Verdict {
            conclusion: "4. EMPC needs accuracy over the whole operating range.".into(),
            verdict: verdict.into(),
            why: if parts.is_empty() {
                "too few completed EMPC runs".into()
            } else {
                format!(
                    "{} (> 0.3 counts as support: less accurate models lose more)",
                    parts.join("; ")
                )
            },
        });
    }
    // 5. POD-TPWL cost grows with the number of points; more points do not always help.
    {
        let mut parts = Vec::new();
        let mut grows = 0;
        let mut cases = 0;
        let mut not_better = 0;
        for p in results {
            let pods: Vec<&str> = pipeline::study_models(&p.plant)
                .iter()
                .copied()
                .filter(|m| m.starts_with("pod-tpwl-"))
                .collect();
            let (Some(first), Some(last)) = (pods.first(), pods.last()) else {
                continue;
            };
            for ctrl in CONTROLLERS {
                if let (Some(a), Some(b)) = (find(p, first, ctrl), find(p, last, ctrl)) {
                    cases += 1;
                    if b.mean_solve_seconds > a.mean_solve_seconds {
                        grows += 1;
                    }
                    let better = b.objective < a.objective;
                    if !better {
                        not_better += 1;
                    }
                    parts.push(format!(
                        "{} {ctrl}: {first} -> {last}: {:.3} -> {:.3} s/step, objective {:.2} -> {:.2}",
                        p.plant, a.mean_solve_seconds, b.mean_solve_seconds, a.objective, b.objective
                    ));
                }
            }
        }
        v.push(Verdict {
            conclusion: "5. TPWL-POD cost grows quickly with the number of points; more points do not always help.".into(),
            verdict: if cases == 0 {
                "not tested"
            } else if grows == cases && not_better > 0 {
                "confirmed"
            } else if grows > 0 || not_better > 0 {
                "partly confirmed"
            } else {
                "refuted"
            }
            .into(),
            why: format!(
                "{}; cost grows in {grows} of {cases} cases, the objective does not improve in {not_better}",
                parts.join("; ")
            ),
        });
    }
    // 6. Multi-step NN: accurate but non-smooth, which hurts the optimiser.
    {
        let mut parts = Vec::new();
        let mut accurate = 0;
        let mut hurts = 0;
        let mut cases = 0;
        for p in results {
            let errs: Vec<f64> = p.open_loop.iter().map(|r| r.error).collect();
            let nn_err = open_loop_error(p, "nn");
            if let Some(e) = nn_err {
                if e <= median(errs) {
                    accurate += 1;
                }
            }
            for ctrl in CONTROLLERS {
                let iters: Vec<f64> = p
                    .runs
                    .iter()
                    .filter(|r| r.controller == ctrl && r.model != "nn" && r.error.is_none())
                    .map(|r| r.mean_iterations)
                    .collect();
                if let Some(nn) = find(p, "nn", ctrl) {
                    cases += 1;
                    let med = median(iters);
                    if nn.mean_iterations > med || nn.failures > 0 {
                        hurts += 1;
                    }
                    parts.push(format!(
                        "{} {ctrl}: NN {:.1} iterations/step ({} failures) vs median {:.1} of the other models",
                        p.plant, nn.mean_iterations, nn.failures, med
                    ));
                }
            }
            if let Some(e) = nn_err {
                parts.push(format!("{} NN open-loop error {e:.4}", p.plant));
            }
        }
        v.push(Verdict {
            conclusion: "6. Multi-step NN predictors are accurate but non-smooth, which hurts the optimiser.".into(),
            verdict: if cases == 0 {
                "not tested"
            } else if hurts == 0 {
                "refuted"
            } else if hurts == cases {
                "confirmed"
            } else {
                "partly confirmed"
            }
            .into(),
            why: format!(
                "{}; NN at or below the median open-loop error on {accurate} of {} plant(s). Our NN uses smooth activations (swish, sigmoid), so the NLP is smooth.",
                parts.join("; "),
                results.len()
            ),
        });
    }
    if let Some(b) = results.iter().find(|p| p.plant == "bsm1") {
        v.push(bsm1_economic_sanity(b));
    }
    v
}

/// The BSM1 sanity check: the original-model EMPC reaches the lowest accumulated economic cost
/// among the BSM1 models' EMPC rows on the plant, or comes within 1 % of it; when a surrogate
/// wins, the measured reason: time in violation of the nitrogen limits and the mean inputs of
/// both rows (constant-influent scenario).
pub(super) fn bsm1_economic_sanity(p: &PlantResult) -> Verdict {
    let conclusion =
        "BSM1 sanity: the original-model EMPC reaches the lowest accumulated economic cost among the BSM1 models (or within 1 %).".to_string();
    let rows: Vec<&RunRow> = p
        .runs
        .iter()
        .filter(|r| r.controller == "empc" && r.error.is_none() && r.objective.is_finite())
        .collect();
    let (Some(orig), Some(best)) = (
        rows.iter().find(|r| r.model == "original"),
        rows.iter()
            .min_by(|a, b| a.objective.total_cmp(&b.objective)),
    ) else {
        return Verdict {
            conclusion,
            verdict: "not measured".into(),
            why: "no original-model EMPC row ran".into(),
        };
    };
    let gap = (orig.objective - best.objective) / best.objective.abs().max(1e-12);
    if gap <= 0.01 {
        let runner = rows
            .iter()
            .filter(|r| r.model != "original")
            .min_by(|a, b| a.objective.total_cmp(&b.objective));
        return Verdict {
            conclusion,
            verdict: "confirmed".into(),
            why: format!(
                "original {:.2}{}",
                orig.objective,
                runner
                    .map(|r| format!(
                        ", best surrogate {} {:.2} ({:+.2} % against the original)",
                        r.model,
                        r.objective,
                        100.0 * (r.objective - orig.objective) / orig.objective.abs().max(1e-12)
                    ))
                    .unwrap_or_default()
            ),
        };
    }
    let scenario = p.scenarios.iter().find(|s| s.influent == "constant");
    // (description, time in violation of N_tot plus S_NH in %)
    let describe = |model: &str| -> (String, f64) {
        use models::bsm1::assessment::Quantity;
        let Some((r, a)) = scenario
            .and_then(|s| s.row("empc", model))
            .and_then(|r| r.assessment.as_ref().map(|a| (r, a)))
        else {
            return (format!("{model}: not assessed"), f64::NAN);
        };
        let (n, h) = (
            a.violation(Quantity::NTot).time_percent,
            a.violation(Quantity::SNh).time_percent,
        );
        (
            format!(
                "{model}: N_tot > 18 for {n:.1} %, S_NH > 4 for {h:.1} % of the time, mean KLa5 {:.1} 1/d, mean Qa {:.0} m3/d",
                r.mean_inputs.first().copied().unwrap_or(f64::NAN),
                r.mean_inputs.get(1).copied().unwrap_or(f64::NAN)
            ),
            n + h,
        )
    };
    let (d_orig, v_orig) = describe("original");
    let (d_best, v_best) = describe(&best.model);
    let reason = if v_orig > v_best {
        format!(
            "the surrogate meets the nitrogen limits more of the time: the original model's {}-step horizon sees them too late, so its plan lowers aeration first and violates later, which costs more on the plant than the surrogate's plan",
            crate::study::timing("bsm1").map(|t| t.1).unwrap_or(0)
        )
    } else if v_orig < v_best {
        "the surrogate's lower cost comes with more time in violation of the nitrogen limits"
            .to_string()
    } else {
        "the violation times are equal; the difference is in the inputs".to_string()
    };
    let below = |cost: f64| 100.0 * (orig.objective - cost) / cost.abs().max(1e-12);
    let mut cheaper: Vec<String> = rows
        .iter()
        .filter(|r| r.model != "original" && below(r.objective) > 1.0)
        .map(|r| {
            format!(
                "{} {:.2} ({:.2} %)",
                r.model,
                r.objective,
                below(r.objective)
            )
        })
        .collect();
    if let Some(pi) = p.baseline.as_ref().filter(|b| b.objective.is_finite()) {
        if pi.objective < orig.objective {
            cheaper.push(format!(
                "the PI strategy {:.2} ({:.2} %)",
                pi.objective,
                below(pi.objective)
            ));
        }
    }
    let horizon = crate::study::timing("bsm1").map(|t| t.1).unwrap_or(0);
    Verdict {
        conclusion,
        verdict: "refuted".into(),
        why: format!(
            "{} reaches {:.2}, {:.2} % below the original's {:.2}. Cheaper than the original by more than 1 %: {}. Measured: {d_orig}; {d_best}. Hence {reason}. The cause is the horizon, not the model: the paper's N = {horizon} (5 h) stays the default of these tables, and with N = 20 (10 h, `solve --plant bsm1 --controller empc --horizon 20`) the original-model EMPC meets every limit and is the cheapest row of the 48-step constant-influent run (1045936.87, 0.60 % below the best surrogate and within 0.03 % of the 24-h horizon's 1046242.21; docs/performance.md P24, P26, P31)",
            best.model,
            best.objective,
            100.0 * gap,
            orig.objective,
            cheaper.join(", "),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::OpenLoopRow;

    fn run(plant: &str, model: &str, ctrl: &str, secs: f64, iters: f64, obj: f64) -> RunRow {
        RunRow {
            plant: plant.into(),
            model: model.into(),
            controller: ctrl.into(),
            order: None,
            steps: 3,
            mean_solve_seconds: secs,
            median_solve_seconds: secs,
            max_solve_seconds: secs,
            mean_iterations: iters,
            objective: obj,
            failures: 0,
            build_seconds: 0.0,
            wall_seconds: 0.0,
            paper_seconds: None,
            paper_objective: None,
            final_offset: None,
            error: None,
            solvers: vec![],
        }
    }

    fn open(model: &str, error: f64) -> OpenLoopRow {
        OpenLoopRow {
            model: model.into(),
            order: None,
            error,
            error_unit: f64::NAN,
            paper: None,
            fit_seconds: 0.0,
            predict_seconds: 0.0,
            failure: None,
        }
    }

    fn plant(name: &str, open_loop: Vec<OpenLoopRow>, runs: Vec<RunRow>) -> PlantResult {
        PlantResult {
            plant: name.into(),
            steps: 3,
            open_loop,
            runs,
            data_specs: vec![],
            steady_state_u: vec![],
            steady_state_y0: 0.0,
            wall_seconds: 0.0,
            baseline: None,
            scenarios: vec![],
        }
    }

    /// The BSM1 sanity verdict: within 1 % of the lowest is confirmed (1000 against 995:
    /// 0.50 %), more is refuted and names the winner and the gap (1000 against 980: 2.04 %).
    #[test]
    fn bsm1_sanity_allows_one_percent() {
        let rows = |best: f64| {
            vec![
                run("bsm1", "original", "empc", 0.1, 10.0, 1000.0),
                run("bsm1", "subspace", "empc", 0.1, 10.0, best),
                run("bsm1", "nn", "mpc", 0.1, 10.0, 1.0),
            ]
        };
        let v = bsm1_economic_sanity(&plant("bsm1", vec![], rows(995.0)));
        assert_eq!(v.verdict, "confirmed", "{}", v.why);
        assert_why(&v, "best surrogate subspace 995.00 (-0.50 %");
        let v = bsm1_economic_sanity(&plant("bsm1", vec![], rows(980.0)));
        assert_eq!(v.verdict, "refuted", "{}", v.why);
        assert_why(
            &v,
            "subspace reaches 980.00, 2.04 % below the original's 1000.00",
        );
        assert_why(&v, "original: not assessed");
        assert_why(&v, "more than 1 %: subspace 980.00 (2.04 %)");
        // The PI baseline cheaper than the original is named too; N = 20 is the measured cure.
        let mut p = plant("bsm1", vec![], rows(980.0));
        p.baseline = Some(run(
            "bsm1",
            "PI (default strategy)",
            "pi",
            f64::NAN,
            f64::NAN,
            990.0,
        ));
        let v = bsm1_economic_sanity(&p);
        assert_why(&v, "the PI strategy 990.00 (1.01 %)");
        assert_why(&v, "with N = 20 (10 h");
    }

    fn assert_why(v: &Verdict, part: &str) {
        assert!(v.why.contains(part), "{}", v.why);
    }

    fn verdict_of(v: &[Verdict], number: &str) -> String {
        v.iter()
            .find(|x| x.conclusion.starts_with(number))
            .unwrap_or_else(|| panic!("no verdict {number}"))
            .verdict
            .clone()
    }

    /// Hand computation: ranks of [1, 2, 2, 3] are [0, 1.5, 1.5, 3]; three equal values share
    /// rank 1 = (0 + 1 + 2) / 3.
    #[test]
    fn ties_share_the_average_rank() {
        assert_eq!(
            average_ranks(&[1.0, 2.0, 2.0, 3.0]),
            vec![0.0, 1.5, 1.5, 3.0]
        );
        assert_eq!(average_ranks(&[5.0, 5.0, 5.0]), vec![1.0, 1.0, 1.0]);
        assert_eq!(average_ranks(&[3.0, 1.0, 2.0]), vec![2.0, 0.0, 1.0]);
    }

    /// Without ties: rho = 1 - 6 sum d^2 / (n (n^2 - 1)); for ranks (0,1,2,3) vs (1,0,3,2),
    /// sum d^2 = 4, rho = 1 - 24/60 = 0.6. With ties (hand computation of the Pearson
    /// correlation of average ranks): a = [1, 2, 2, 3] -> [0, 1.5, 1.5, 3], b = [1, 2, 3, 4]
    /// -> [0, 1, 2, 3]: cov = 4.5, var_a = 4.5, var_b = 5, rho = 4.5 / sqrt(22.5) = 0.9487.
    /// Ranking ties by position instead gives [0, 1, 2, 3] and rho = 1.
    #[test]
    fn spearman_matches_hand_computations() {
        let rho = spearman(&[1.0, 2.0, 3.0, 4.0], &[2.0, 1.0, 4.0, 3.0]);
        assert!((rho - 0.6).abs() < 1e-12, "{rho}");
        let rho = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 2.0, 3.0, 4.0]);
        assert!((rho - 4.5 / 22.5f64.sqrt()).abs() < 1e-12, "{rho}");
        let rho = spearman(&[1.0, 2.0, 3.0], &[30.0, 20.0, 10.0]);
        assert!((rho + 1.0).abs() < 1e-12, "{rho}");
        // A constant side has no ranking: 0, not NaN.
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), 0.0);
    }

    /// Conclusion 1: a surrogate row no faster than the original confirms it; all faster refutes.
    #[test]
    fn conclusion_1_follows_the_solve_times() {
        let slow = plant(
            "alkylation",
            vec![],
            vec![
                run("alkylation", "original", "mpc", 0.10, 10.0, 0.0),
                run("alkylation", "tpwl-3", "mpc", 0.20, 30.0, 0.0),
                run("alkylation", "nn", "mpc", 0.05, 5.0, 0.0),
            ],
        );
        let v = verdicts(&[slow]);
        assert_eq!(verdict_of(&v, "1."), "confirmed");
        assert!(
            v[0].why.starts_with("1 of 2 surrogate rows"),
            "{}",
            v[0].why
        );
        assert_why(&v[0], "1 of them need more iterations");
        let fast = plant(
            "alkylation",
            vec![],
            vec![
                run("alkylation", "original", "mpc", 0.10, 10.0, 0.0),
                run("alkylation", "tpwl-3", "mpc", 0.05, 30.0, 0.0),
            ],
        );
        assert_eq!(verdict_of(&verdicts(&[fast]), "1."), "refuted");
    }

    /// Conclusion 2 from the open-loop errors of both plants.
    #[test]
    fn conclusion_2_compares_the_plants() {
        let with = |a3: f64, a5: f64, b1: f64, b5: f64| {
            let a = plant(
                "alkylation",
                vec![open("pod-tpwl-3", a3), open("pod-tpwl-5", a5)],
                vec![],
            );
            let b = plant(
                "bsm1",
                vec![open("pod-tpwl-1", b1), open("pod-tpwl-5", b5)],
                vec![],
            );
            verdict_of(&verdicts(&[a, b]), "2.")
        };
        assert_eq!(with(0.02, 0.01, 0.1, 0.2), "confirmed");
        assert_eq!(with(0.02, 0.01, 0.2, 0.1), "refuted");
        assert_eq!(with(0.01, 0.02, 0.2, 0.1), "inverted");
        // Equal errors do not count as helping (strictly smaller is required).
        assert_eq!(with(0.01, 0.01, 0.1, 0.1), "refuted");
        let alone = plant("alkylation", vec![], vec![]);
        assert_eq!(verdict_of(&verdicts(&[alone]), "2."), "not tested");
    }

    /// Conclusion 4 with tied open-loop errors: errors [0.1, 0.2, 0.2, 0.4] against losses
    /// [1, 3, 2, 4]: average ranks [0, 1.5, 1.5, 3] vs [0, 2, 1, 3], rho = 4.5 / sqrt(22.5)
    /// = 0.9487 > 0.3 (confirmed). Reversed losses give -0.9487 (not supported).
    #[test]
    fn conclusion_4_ranks_with_ties() {
        let table = |losses: [f64; 4]| {
            let models = ["tpwl-3", "tpwl-5", "pod-tpwl-3", "nn"];
            let errors = [0.1, 0.2, 0.2, 0.4];
            let mut runs = vec![run("alkylation", "original", "empc", 0.1, 10.0, -100.0)];
            for (m, l) in models.iter().zip(losses) {
                runs.push(run("alkylation", m, "empc", 0.1, 10.0, -100.0 + l));
            }
            let open_loop = models.iter().zip(errors).map(|(m, e)| open(m, e)).collect();
            verdicts(&[plant("alkylation", open_loop, runs)])
        };
        let v = table([1.0, 3.0, 2.0, 4.0]);
        assert_eq!(verdict_of(&v, "4."), "confirmed");
        assert_why(&v[3], "= 0.95 over 4 surrogates");
        let v = table([4.0, 2.0, 3.0, 1.0]);
        assert_eq!(verdict_of(&v, "4."), "not supported");
        assert_why(&v[3], "= -0.95 over 4 surrogates");
    }

    /// Conclusion 3: a surrogate's final offset over 10x the original's supports it.
    #[test]
    fn conclusion_3_compares_offsets() {
        let with = |orig: f64, sur: f64| {
            let mut o = run("alkylation", "original", "mpc", 0.1, 10.0, 0.0);
            o.final_offset = Some(orig);
            let mut s = run("alkylation", "subspace", "mpc", 0.1, 10.0, 0.0);
            s.final_offset = Some(sur);
            verdict_of(&verdicts(&[plant("alkylation", vec![], vec![o, s])]), "3.")
        };
        assert_eq!(with(1e-4, 2e-3), "confirmed");
        assert_eq!(
            with(1e-4, 1e-3),
            "not supported",
            "exactly 10x is not over 10x"
        );
        assert_eq!(verdict_of(&verdicts(&[]), "3."), "not tested");
    }

    /// Conclusion 6: NN iterations above the median of the other models (ties at the median
    /// do not count) or NN failures.
    #[test]
    fn conclusion_6_uses_the_median() {
        let with = |nn_iters: f64, nn_failures: usize| {
            let mut nn = run("alkylation", "nn", "mpc", 0.1, nn_iters, 0.0);
            nn.failures = nn_failures;
            let runs = vec![
                run("alkylation", "original", "mpc", 0.1, 10.0, 0.0),
                run("alkylation", "tpwl-3", "mpc", 0.1, 20.0, 0.0),
                run("alkylation", "subspace", "mpc", 0.1, 40.0, 0.0),
                nn,
            ];
            let open_loop = vec![open("nn", 0.01), open("tpwl-3", 0.02)];
            verdicts(&[plant("alkylation", open_loop, runs)])
        };
        // Median of 10, 20, 40 is 20.
        assert_eq!(verdict_of(&with(21.0, 0), "6."), "confirmed");
        assert_eq!(verdict_of(&with(20.0, 0), "6."), "refuted");
        assert_eq!(verdict_of(&with(5.0, 1), "6."), "confirmed");
        let v = with(5.0, 0);
        assert_why(&v[5], "median open-loop error on 1 of 1");
    }
    /// Conclusion 5 between the first and last POD-TPWL model of the plant (alkylation:
    /// pod-tpwl-3 and pod-tpwl-5).
    #[test]
    fn conclusion_5_compares_first_and_last_pod() {
        let with = |secs5: f64, obj5: f64| {
            let runs = vec![
                run("alkylation", "pod-tpwl-3", "mpc", 0.1, 10.0, 5.0),
                run("alkylation", "pod-tpwl-5", "mpc", secs5, 10.0, obj5),
            ];
            verdict_of(&verdicts(&[plant("alkylation", vec![], runs)]), "5.")
        };
        assert_eq!(with(0.2, 5.0), "confirmed", "slower, equal objective");
        assert_eq!(with(0.2, 4.0), "partly confirmed", "slower and better");
        assert_eq!(with(0.05, 4.0), "refuted", "faster and better");
        assert_eq!(
            with(0.1, 5.0),
            "partly confirmed",
            "equal time is not growth"
        );
    }
}
