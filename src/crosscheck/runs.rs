//! Closed-loop run files ([`CLOSED_LOOP_SCHEMA`], written by `solve --out`) as far as a
//! cross-check compares them, and [`compare_runs`]: the same loop by two backends, step by step.
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::Deserialize;

use super::{objective_check, Check, NlpResult, Tolerances, CLOSED_LOOP_SCHEMA, RESULT_SCHEMA};
use crate::io::read_json;

/// One step of a closed-loop run, as far as a cross-check compares it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStep {
    pub k: usize,
    /// The input applied to the plant.
    pub u: Vec<f64>,
    /// IPOPT's status of the step's solve.
    pub status: String,
    /// True when the solve failed and the fallback input was applied.
    pub fallback: bool,
    pub iterations: i64,
}

/// The comparable part of a closed-loop run file ([`CLOSED_LOOP_SCHEMA`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopRun {
    pub plant: String,
    pub model: String,
    pub controller: String,
    /// The NLP backend of the run (`controller_options.backend`; "-" when not recorded).
    pub backend: String,
    pub steps: Vec<RunStep>,
    /// sum_k of the stage cost on the plant's trajectory.
    pub accumulated_objective: f64,
}

impl ClosedLoopRun {
    /// "plant model controller": what the run is of.
    pub fn label(&self) -> String {
        format!("{} {} {}", self.plant, self.model, self.controller)
    }
}

/// The run file as written; fields a cross-check does not compare are ignored.
#[derive(Deserialize)]
struct RunFile {
    plant: String,
    model: String,
    controller: String,
    #[serde(default)]
    controller_options: serde_json::Value,
    result: RunFileResult,
}

#[derive(Deserialize)]
struct RunFileResult {
    steps: Vec<RunFileStep>,
    accumulated_objective: f64,
}

#[derive(Deserialize)]
struct RunFileStep {
    k: usize,
    u: Vec<f64>,
    outcome: RunFileOutcome,
}

#[derive(Deserialize)]
struct RunFileOutcome {
    status: String,
    fallback: bool,
    iterations: i64,
}

/// A file `crosscheck` compares: an NLP result or a closed-loop run.
#[derive(Debug, Clone, PartialEq)]
pub enum Comparable {
    Nlp(Box<NlpResult>),
    ClosedLoop(ClosedLoopRun),
}

/// Load an NLP result or a closed-loop run, by its schema; errors name the file.
pub fn load_comparable(path: &Path) -> Result<Comparable> {
    let v = read_json(path, "result file")?;
    match v.get("schema").and_then(|s| s.as_str()) {
        Some(RESULT_SCHEMA) => Ok(Comparable::Nlp(
            serde_json::from_value(v)
                .with_context(|| format!("{}: malformed NLP result", path.display()))?,
        )),
        Some(CLOSED_LOOP_SCHEMA) => {
            let f: RunFile = serde_json::from_value(v)
                .with_context(|| format!("{}: malformed closed-loop run", path.display()))?;
            let backend = f
                .controller_options
                .get("backend")
                .and_then(|b| b.as_str())
                .unwrap_or("-")
                .to_string();
            Ok(Comparable::ClosedLoop(ClosedLoopRun {
                plant: f.plant,
                model: f.model,
                controller: f.controller,
                backend,
                steps: f
                    .result
                    .steps
                    .into_iter()
                    .map(|s| RunStep {
                        k: s.k,
                        u: s.u,
                        status: s.outcome.status,
                        fallback: s.outcome.fallback,
                        iterations: s.outcome.iterations,
                    })
                    .collect(),
                accumulated_objective: f.result.accumulated_objective,
            }))
        }
        _ => bail!(
            "{}: not an NLP result or a closed-loop run (schema must be {RESULT_SCHEMA} or \
             {CLOSED_LOOP_SCHEMA})",
            path.display()
        ),
    }
}

/// Load a closed-loop run; errors name the file.
pub fn load_run(path: &Path) -> Result<ClosedLoopRun> {
    match load_comparable(path)? {
        Comparable::ClosedLoop(r) => Ok(r),
        Comparable::Nlp(_) => bail!(
            "{}: an NLP result, not a closed-loop run (schema {CLOSED_LOOP_SCHEMA})",
            path.display()
        ),
    }
}

/// Compare two closed-loop runs step by step: the same plant, model and controller and number
/// of steps; per step the same IPOPT status (and fallback); the applied inputs within
/// `tol.solution` (max over steps and inputs of |u_a - u_b| / max(1, |u_b|)); the accumulated
/// objective within `tol.objective` (relative); IPOPT iterations reported, or within
/// `tol.iterations` per step. `tol.violation` does not apply (a run records no NLP residuals).
pub fn compare_runs(a: &ClosedLoopRun, b: &ClosedLoopRun, tol: &Tolerances) -> Vec<Check> {
    let mut out = Vec::new();
    let same = |ok: bool| if ok { "same" } else { "different" }.to_string();
    let ok = a.label() == b.label();
    out.push(Check {
        what: "plant, model, controller".into(),
        a: a.label(),
        b: b.label(),
        difference: same(ok),
        tolerance: "same".into(),
        ok,
    });
    let ok = a.steps.len() == b.steps.len();
    out.push(Check {
        what: "steps".into(),
        a: a.steps.len().to_string(),
        b: b.steps.len().to_string(),
        difference: same(ok),
        tolerance: "same".into(),
        ok,
    });
    let pairs: Vec<(&RunStep, &RunStep)> = a.steps.iter().zip(&b.steps).collect();

    let outcome = |s: &RunStep| {
        if s.fallback {
            format!("{} (fallback)", s.status)
        } else {
            s.status.clone()
        }
    };
    let differing: Vec<&(&RunStep, &RunStep)> = pairs
        .iter()
        .filter(|(sa, sb)| outcome(sa) != outcome(sb))
        .collect();
    out.push(Check {
        what: "status per step".into(),
        a: status_summary(&a.steps),
        b: status_summary(&b.steps),
        difference: match differing.first() {
            None => "same".into(),
            Some((sa, sb)) => format!(
                "{} of {} steps differ, first step {}: {} vs {}",
                differing.len(),
                pairs.len(),
                sa.k,
                outcome(sa),
                outcome(sb)
            ),
        },
        tolerance: "same".into(),
        ok: differing.is_empty() && a.steps.len() == b.steps.len(),
    });

    // (max scaled difference, step, input) over all applied inputs.
    let mut worst: Option<(f64, usize, usize)> = None;
    let mut lengths_ok = true;
    for (sa, sb) in &pairs {
        if sa.u.len() != sb.u.len() {
            lengths_ok = false;
            continue;
        }
        for (j, (ua, ub)) in sa.u.iter().zip(&sb.u).enumerate() {
            let d = (ua - ub).abs() / ub.abs().max(1.0);
            let d = if d.is_nan() { f64::INFINITY } else { d };
            if worst.is_none_or(|(w, _, _)| d > w) {
                worst = Some((d, sa.k, j + 1));
            }
        }
    }
    let nu = |r: &ClosedLoopRun| r.steps.first().map_or(0, |s| s.u.len());
    let du = worst.map_or(0.0, |w| w.0);
    out.push(Check {
        what: "applied inputs u".into(),
        a: format!("{} steps x {}", a.steps.len(), nu(a)),
        b: format!("{} steps x {}", b.steps.len(), nu(b)),
        difference: match (lengths_ok, worst) {
            (false, _) => "input lengths differ".into(),
            (true, Some((d, k, j))) => format!("{d:.2e} (max scaled, step {k} input {j})"),
            (true, None) => "no steps".into(),
        },
        tolerance: format!("{:.0e}", tol.solution),
        ok: lengths_ok && du <= tol.solution,
    });

    out.push(objective_check(
        "accumulated objective",
        a.accumulated_objective,
        b.accumulated_objective,
        tol.objective,
    ));

    let total = |r: &ClosedLoopRun| r.steps.iter().map(|s| s.iterations).sum::<i64>();
    let di = pairs
        .iter()
        .map(|(sa, sb)| (sa.iterations - sb.iterations).abs())
        .max()
        .unwrap_or(0);
    out.push(Check {
        what: "IPOPT iterations".into(),
        a: format!("{} in all", total(a)),
        b: format!("{} in all", total(b)),
        difference: format!("{di} (max per step)"),
        tolerance: tol
            .iterations
            .map(|t| format!("{t} per step"))
            .unwrap_or_else(|| "reported".into()),
        ok: tol.iterations.is_none_or(|t| di <= t),
    });
    out
}

/// "3 Solve_Succeeded, 1 Maximum_Iterations_Exceeded (fallback)": the statuses of a run's
/// steps with their counts, in order of first appearance.
fn status_summary(steps: &[RunStep]) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for s in steps {
        let key = if s.fallback {
            format!("{} (fallback)", s.status)
        } else {
            s.status.clone()
        };
        match counts.iter_mut().find(|(k, _)| *k == key) {
            Some((_, n)) => *n += 1,
            None => counts.push((key, 1)),
        }
    }
    let parts: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
    if parts.is_empty() {
        "no steps".into()
    } else {
        parts.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(us: &[[f64; 2]], statuses: &[&str], j: f64) -> ClosedLoopRun {
        ClosedLoopRun {
            plant: "alkylation".into(),
            model: "original".into(),
            controller: "empc".into(),
            backend: "casadi".into(),
            steps: us
                .iter()
                .zip(statuses)
                .enumerate()
                .map(|(k, (u, s))| RunStep {
                    k,
                    u: u.to_vec(),
                    status: s.to_string(),
                    fallback: *s != "Solve_Succeeded",
                    iterations: 10 + k as i64,
                })
                .collect(),
            accumulated_objective: j,
        }
    }

    fn verdicts(c: &[Check]) -> Vec<(&str, bool)> {
        c.iter().map(|c| (c.what.as_str(), c.ok)).collect()
    }

    #[test]
    fn identical_runs_agree_and_each_difference_is_named() {
        let ok = ["Solve_Succeeded"; 3];
        let a = run(&[[0.1, 0.2], [0.3, -0.4], [0.5, 0.6]], &ok, -1234.5);
        let tol = Tolerances::default();
        assert!(compare_runs(&a, &a, &tol).iter().all(|c| c.ok));

        // One input moved by 1e-3 (scaled by max(1, |u|) = 1): only the input check fails,
        // and it names step 1, input 2 and the size 1e-3.
        let mut b = a.clone();
        b.steps[1].u[1] += 1e-3;
        let c = compare_runs(&a, &b, &tol);
        let bad: Vec<_> = verdicts(&c).into_iter().filter(|v| !v.1).collect();
        assert_eq!(bad, vec![("applied inputs u", false)]);
        let d = &c.iter().find(|c| !c.ok).unwrap().difference;
        assert!(
            d.starts_with("1.00e-3") && d.contains("step 1 input 2"),
            "{d}"
        );

        // A fallback at the last step: the status check fails and says which step.
        let b = run(
            &[[0.1, 0.2], [0.3, -0.4], [0.5, 0.6]],
            &[
                "Solve_Succeeded",
                "Solve_Succeeded",
                "Maximum_Iterations_Exceeded",
            ],
            -1234.5,
        );
        let c = compare_runs(&a, &b, &tol);
        let s = c.iter().find(|c| c.what == "status per step").unwrap();
        assert!(!s.ok);
        assert!(
            s.difference.contains("1 of 3 steps differ, first step 2"),
            "{}",
            s.difference
        );
        assert_eq!(
            s.b,
            "2 Solve_Succeeded, 1 Maximum_Iterations_Exceeded (fallback)"
        );

        // Accumulated objective 2e-8 relative apart: beyond the default 1e-8.
        let mut b = a.clone();
        b.accumulated_objective *= 1.0 + 2e-8;
        let c = compare_runs(&a, &b, &tol);
        assert!(
            !c.iter()
                .find(|c| c.what == "accumulated objective")
                .unwrap()
                .ok
        );

        // Runs of different lengths disagree (steps), without a panic on the zip.
        let mut b = a.clone();
        b.steps.pop();
        let c = compare_runs(&a, &b, &tol);
        assert!(!c.iter().find(|c| c.what == "steps").unwrap().ok);

        // A NaN input is a disagreement, not a silent pass.
        let mut b = a.clone();
        b.steps[0].u[0] = f64::NAN;
        assert!(!compare_runs(&a, &b, &tol).iter().all(|c| c.ok));
    }
}
