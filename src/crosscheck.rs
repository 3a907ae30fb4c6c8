//! Cross-checks against other backends, through two versioned JSON documents:
//!
//! - an **NLP instance** (`mpc-compare/nlp-instance/v1`): the NLP as a CasADi-serialized
//!   Function `nlp(x, p) -> (f, g)` in a file beside the JSON, plus bounds, parameters, initial
//!   guess (and multipliers), and the solver options. Any CasADi front end can load it
//!   (`scripts/crosscheck_casadi.py` does, from Python) and rebuild the same IPOPT problem;
//! - an **NLP result** (`mpc-compare/nlp-result/v1`): which backend solved which instance,
//!   status, objective, solution, multipliers, constraint violation, iterations, times.
//!
//! [`compare`] turns two results into a verdict (`mpc-compare crosscheck A B`). The same
//! command compares two **closed-loop runs** (`mpc-compare/closed-loop/v1`, written by
//! `solve --out`), step by step: [`compare_runs`] on the applied inputs, the solver statuses
//! and the accumulated objective (e.g. the same loop on the two IPOPT backends).
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use casadi_ffi::{Expr, Function, NlpInput, NlpSolution, Options};
use serde::{Deserialize, Serialize};

use crate::io::{read_json, write_json, Provenance};
use crate::nlp::backend::{Backend, Solver};

pub const INSTANCE_SCHEMA: &str = "mpc-compare/nlp-instance/v1";
pub const RESULT_SCHEMA: &str = "mpc-compare/nlp-result/v1";
/// The schema of a closed-loop run file (`solve --out`).
pub const CLOSED_LOOP_SCHEMA: &str = "mpc-compare/closed-loop/v1";

/// A self-contained NLP: min f(x, p) s.t. lbg <= g(x, p) <= ubg, lbx <= x <= ubx.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpInstance {
    pub schema: String,
    pub name: String,
    /// The serialized `nlp(x, p) -> (f, g)`, relative to the instance file.
    pub function_file: String,
    /// "SX" or "MX": how the Function was built (a loader should expand MX for equal derivatives).
    pub function_kind: String,
    pub n_x: usize,
    pub n_p: usize,
    pub n_g: usize,
    pub x0: Vec<f64>,
    pub p: Vec<f64>,
    /// Bounds; JSON has no infinity, so an absent bound is written as null.
    #[serde(with = "lower")]
    pub lbx: Vec<f64>,
    #[serde(with = "upper")]
    pub ubx: Vec<f64>,
    #[serde(with = "lower")]
    pub lbg: Vec<f64>,
    #[serde(with = "upper")]
    pub ubg: Vec<f64>,
    pub lam_x0: Option<Vec<f64>>,
    pub lam_g0: Option<Vec<f64>>,
    pub solver: String,
    /// nlpsol options (IPOPT's as `ipopt.<name>`).
    pub options: Options,
    pub provenance: Provenance,
}

/// Bounds as JSON: infinite values as null, null read back as -inf (lower) or +inf (upper).
macro_rules! bound_serde {
    ($m:ident, $inf:expr) => {
        mod $m {
            use serde::{Deserialize, Deserializer, Serializer};
            pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
                s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x)))
            }
            pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
                let v: Vec<Option<f64>> = Vec::deserialize(d)?;
                Ok(v.into_iter().map(|x| x.unwrap_or($inf)).collect())
            }
        }
    };
}
bound_serde!(lower, f64::NEG_INFINITY);
bound_serde!(upper, f64::INFINITY);

/// One backend's answer to an instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpResult {
    pub schema: String,
    pub backend: String,
    pub instance: String,
    pub status: String,
    pub success: bool,
    pub objective: f64,
    pub x: Vec<f64>,
    pub lam_x: Vec<f64>,
    pub lam_g: Vec<f64>,
    /// max over bounds and constraints of the violation at the solution.
    pub constraint_violation: f64,
    pub iterations: i64,
    pub t_wall_total: f64,
    pub provenance: Provenance,
}

/// The NLP Function of a problem, for export.
pub fn nlp_function<E: Expr>(x: &E, p: &E, f: &E, g: &E) -> Result<Function> {
    Ok(Function::new(
        "nlp",
        &[("x", x), ("p", p)],
        &[("f", f), ("g", g)],
    )?)
}

/// Write `<dir>/<name>.json` and `<dir>/<name>.casadi`; returns the JSON path.
pub fn export_instance(
    dir: &Path,
    name: &str,
    fun: &Function,
    kind: &str,
    input: &NlpInput,
    options: &Options,
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create export directory {}", dir.display()))?;
    let file = format!("{name}.casadi");
    fun.save(&dir.join(&file))
        .with_context(|| format!("saving {}", dir.join(&file).display()))?;
    let inst = NlpInstance {
        schema: INSTANCE_SCHEMA.into(),
        name: name.into(),
        function_file: file,
        function_kind: kind.into(),
        n_x: input.x0.len(),
        n_p: input.p.len(),
        n_g: input.lbg.len(),
        x0: input.x0.clone(),
        p: input.p.clone(),
        lbx: input.lbx.clone(),
        ubx: input.ubx.clone(),
        lbg: input.lbg.clone(),
        ubg: input.ubg.clone(),
        lam_x0: input.lam_x0.clone(),
        lam_g0: input.lam_g0.clone(),
        solver: "ipopt".into(),
        options: options.clone(),
        provenance: Provenance::collect(),
    };
    let path = dir.join(format!("{name}.json"));
    write_json(&path, &inst)?;
    Ok(path)
}

/// Load an instance; errors name the file.
pub fn load_instance(path: &Path) -> Result<NlpInstance> {
    let v = read_json(path, "NLP instance")?;
    if v.get("schema").and_then(|s| s.as_str()) != Some(INSTANCE_SCHEMA) {
        bail!(
            "{}: not an NLP instance (schema must be {INSTANCE_SCHEMA})",
            path.display()
        );
    }
    let inst: NlpInstance = serde_json::from_value(v)
        .with_context(|| format!("{}: malformed NLP instance", path.display()))?;
    let n = inst.n_x;
    for (what, len, want) in [
        ("x0", inst.x0.len(), n),
        ("lbx", inst.lbx.len(), n),
        ("ubx", inst.ubx.len(), n),
        ("p", inst.p.len(), inst.n_p),
        ("lbg", inst.lbg.len(), inst.n_g),
        ("ubg", inst.ubg.len(), inst.n_g),
    ] {
        if len != want {
            bail!(
                "{}: {what} has length {len}, expected {want}",
                path.display()
            );
        }
    }
    Ok(inst)
}

/// Load a result; errors name the file.
pub fn load_result(path: &Path) -> Result<NlpResult> {
    let v = read_json(path, "NLP result")?;
    if v.get("schema").and_then(|s| s.as_str()) != Some(RESULT_SCHEMA) {
        bail!(
            "{}: not an NLP result (schema must be {RESULT_SCHEMA})",
            path.display()
        );
    }
    serde_json::from_value(v).with_context(|| format!("{}: malformed NLP result", path.display()))
}

/// Max violation of bounds and constraints at (x, g).
pub fn violation(x: &[f64], g: &[f64], lbx: &[f64], ubx: &[f64], lbg: &[f64], ubg: &[f64]) -> f64 {
    let side = |v: &[f64], lo: &[f64], hi: &[f64]| {
        v.iter()
            .zip(lo.iter().zip(hi))
            .map(|(v, (l, h))| (l - v).max(v - h).max(0.0))
            .fold(0.0, f64::max)
    };
    side(x, lbx, ubx).max(side(g, lbg, ubg))
}

/// A result document from our own solve of `input`.
pub fn result_from_solution(
    backend: &str,
    instance: &str,
    input: &NlpInput,
    sol: &NlpSolution,
) -> NlpResult {
    NlpResult {
        schema: RESULT_SCHEMA.into(),
        backend: backend.into(),
        instance: instance.into(),
        status: sol.status.to_string(),
        success: sol.status.is_success(),
        objective: sol.f,
        x: sol.x.clone(),
        lam_x: sol.lam_x.clone(),
        lam_g: sol.lam_g.clone(),
        constraint_violation: violation(
            &sol.x, &sol.g, &input.lbx, &input.ubx, &input.lbg, &input.ubg,
        ),
        iterations: sol.iterations,
        t_wall_total: sol.t_wall_total,
        provenance: Provenance {
            ipopt_version: if backend == "ipopt-debian" {
                Backend::IpoptDebian.ipopt_version().into()
            } else {
                Backend::Casadi.ipopt_version().into()
            },
            ..Provenance::collect()
        },
    }
}

/// Solve an exported instance: with [`Backend::Casadi`] by this crate's CasADi nlpsol (result
/// backend "casadi-rust"; the loaded Function is called on fresh SX (or MX) symbols and handed
/// to a new nlpsol), with [`Backend::IpoptDebian`] by Debian's Ipopt driven from Rust on the
/// derivatives of the same Function (result backend "ipopt-debian").
pub fn solve_instance(path: &Path, backend: Backend) -> Result<NlpResult> {
    solve_instance_repeated(path, backend, 1)
}

/// [`solve_instance`] `repeats` times from the same start by the same solver: the result of
/// the first solve, with `t_wall_total` the shortest of the `repeats` (the timing comparison
/// of `bench --baseline`, which does the same on the Python side).
pub fn solve_instance_repeated(path: &Path, backend: Backend, repeats: usize) -> Result<NlpResult> {
    if repeats == 0 {
        bail!("at least one solve is needed");
    }
    let inst = load_instance(path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let fun = Function::load(&dir.join(&inst.function_file))
        .with_context(|| format!("loading {}", inst.function_file))?;
    let input = NlpInput {
        x0: inst.x0.clone(),
        p: inst.p.clone(),
        lbx: inst.lbx.clone(),
        ubx: inst.ubx.clone(),
        lbg: inst.lbg.clone(),
        ubg: inst.ubg.clone(),
        lam_x0: inst.lam_x0.clone(),
        lam_g0: inst.lam_g0.clone(),
    };
    if inst.solver != "ipopt" {
        bail!(
            "{}: solver '{}' is not supported (only ipopt)",
            path.display(),
            inst.solver
        );
    }
    let solver = Solver::from_function(
        backend,
        &fun,
        &inst.function_kind,
        "crosscheck",
        &inst.options,
    )?;
    let sol = solver.solve(&input)?;
    let mut best = sol.t_wall_total;
    for _ in 1..repeats {
        best = best.min(solver.solve(&input)?.t_wall_total);
    }
    let name = match backend {
        Backend::Casadi => "casadi-rust",
        Backend::IpoptDebian => "ipopt-debian",
    };
    let mut res = result_from_solution(name, &inst.name, &input, &sol);
    res.t_wall_total = best;
    Ok(res)
}

/// Tolerances of [`compare`].
#[derive(Debug, Clone, Copy)]
pub struct Tolerances {
    /// Relative objective difference.
    pub objective: f64,
    /// Max |x_a - x_b| / max(1, |x_b|).
    pub solution: f64,
    /// Constraint violation each result may have.
    pub violation: f64,
    /// Allowed difference in IPOPT iterations (None: reported, never a disagreement).
    pub iterations: Option<i64>,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            objective: 1e-8,
            solution: 1e-6,
            // IPOPT's default constr_viol_tol: what it accepts as feasible at convergence.
            violation: 1e-4,
            iterations: None,
        }
    }
}

impl Tolerances {
    /// The defaults for two closed-loop runs ([`compare_runs`]): applied inputs as
    /// [`Tolerances::default`]'s solution (1e-6), the accumulated objective to 1e-6 relative.
    /// Each step's NLP agrees to IPOPT's tolerance (inputs ~1e-8 apart), and the loop sums stage
    /// costs of a plant driven by those inputs: measured 2026-12-17 on alkylation EMPC, 3 steps,
    /// horizon 5, casadi vs ipopt-debian (`solve ... --out`, then `crosscheck`), inputs 1.0e-8
    /// and accumulated objective 7.0e-8 relative apart, beyond the NLP default of 1e-8.
    pub fn closed_loop() -> Self {
        Tolerances {
            objective: 1e-6,
            ..Tolerances::default()
        }
    }
}

/// One line of the verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub what: String,
    pub a: String,
    pub b: String,
    pub difference: String,
    pub tolerance: String,
    pub ok: bool,
}

/// Compare two results; every check with its verdict.
pub fn compare(a: &NlpResult, b: &NlpResult, tol: &Tolerances) -> Vec<Check> {
    let mut out = Vec::new();
    out.push(Check {
        what: "status".into(),
        a: a.status.clone(),
        b: b.status.clone(),
        difference: if a.status == b.status {
            "same"
        } else {
            "different"
        }
        .into(),
        tolerance: "same".into(),
        ok: a.status == b.status,
    });
    let rel = (a.objective - b.objective).abs() / b.objective.abs().max(1e-300);
    out.push(Check {
        what: "objective".into(),
        a: format!("{:.12e}", a.objective),
        b: format!("{:.12e}", b.objective),
        difference: format!("{rel:.2e} (relative)"),
        tolerance: format!("{:.0e}", tol.objective),
        ok: rel <= tol.objective || (a.objective == b.objective),
    });
    let (dx, ok_len) = if a.x.len() == b.x.len() {
        (
            a.x.iter()
                .zip(&b.x)
                .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
                .fold(0.0, f64::max),
            true,
        )
    } else {
        (f64::INFINITY, false)
    };
    out.push(Check {
        what: "solution x".into(),
        a: format!("{} values", a.x.len()),
        b: format!("{} values", b.x.len()),
        difference: if ok_len {
            format!("{dx:.2e} (max scaled)")
        } else {
            "lengths differ".into()
        },
        tolerance: format!("{:.0e}", tol.solution),
        ok: ok_len && dx <= tol.solution,
    });
    out.push(Check {
        what: "constraint violation".into(),
        a: format!("{:.2e}", a.constraint_violation),
        b: format!("{:.2e}", b.constraint_violation),
        difference: "-".into(),
        tolerance: format!("<= {:.0e} each", tol.violation),
        ok: a.constraint_violation <= tol.violation && b.constraint_violation <= tol.violation,
    });
    let di = (a.iterations - b.iterations).abs();
    out.push(Check {
        what: "IPOPT iterations".into(),
        a: a.iterations.to_string(),
        b: b.iterations.to_string(),
        difference: di.to_string(),
        tolerance: tol
            .iterations
            .map(|t| t.to_string())
            .unwrap_or_else(|| "reported".into()),
        ok: tol.iterations.is_none_or(|t| di <= t),
    });
    out
}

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

/// Relative difference |a - b| / |b| (0 when equal, also for a = b = 0).
fn relative(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs().max(1e-300)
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

    let rel = relative(a.accumulated_objective, b.accumulated_objective);
    out.push(Check {
        what: "accumulated objective".into(),
        a: format!("{:.12e}", a.accumulated_objective),
        b: format!("{:.12e}", b.accumulated_objective),
        difference: format!("{rel:.2e} (relative)"),
        tolerance: format!("{:.0e}", tol.objective),
        ok: rel <= tol.objective,
    });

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
