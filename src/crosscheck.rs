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

mod runs;
pub use runs::{compare_runs, load_comparable, load_run, ClosedLoopRun, Comparable, RunStep};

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
            // Debian's Ipopt runs on Debian's BLAS, not the wheel's libraries.
            blas: (backend != "ipopt-debian")
                .then(casadi_ffi::blas_config)
                .flatten(),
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
    /// [`Tolerances::default`]'s solution (1e-6 scaled), the accumulated objective to 1e-5
    /// relative. Each step's NLP agrees to IPOPT's tolerance (inputs ~1e-8 apart, mostly
    /// inputs at a bound pushed inside by different amounts), and the loop then drives the plant
    /// with those inputs and sums economic stage costs, differences of large terms. Measured
    /// 2026-12-17, casadi vs ipopt-debian, EMPC on alkylation (`solve --plant alkylation
    /// --controller empc --out ...` on each backend, then `crosscheck`): the original model,
    /// 3 steps, horizon 5: inputs 1.0e-8, accumulated objective 7.0e-8 relative apart; the
    /// subspace model, 4 steps: inputs 1.0e-8, accumulated objective 1.2e-6 (its steps 2 and 3
    /// differ by 5.5e-4 and 2.8e-4 in stage costs of 129 and 44).
    pub fn closed_loop() -> Self {
        Tolerances {
            objective: 1e-5,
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

/// Objectives `a` and `b` within `tol` relative to |b| (equal values always agree, also 0 and 0).
pub(crate) fn objective_check(what: &str, a: f64, b: f64, tol: f64) -> Check {
    let rel = if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs().max(1e-300)
    };
    Check {
        what: what.into(),
        a: format!("{a:.12e}"),
        b: format!("{b:.12e}"),
        difference: format!("{rel:.2e} (relative)"),
        tolerance: format!("{tol:.0e}"),
        ok: rel <= tol,
    }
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
    out.push(objective_check(
        "objective",
        a.objective,
        b.objective,
        tol.objective,
    ));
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
