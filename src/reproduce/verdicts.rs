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

/// Spearman rank correlation of paired values (NaN-free input).
fn spearman(a: &[f64], b: &[f64]) -> f64 {
    fn ranks(v: &[f64]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        for (rank, &i) in idx.iter().enumerate() {
            r[i] = rank as f64;
        }
        r
    }
    let (ra, rb) = (ranks(a), ranks(b));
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
    v
}
