//! `mpc-compare crosscheck`: two NLP results, or two closed-loop runs, compared within
//! tolerances; exit code 1 on disagreement.
use std::path::PathBuf;

use anyhow::{bail, Result};
use mpc_compare::crosscheck::{
    compare, compare_runs, load_comparable, Check, Comparable, Tolerances,
};
use mpc_compare::numfmt::Compact;

const EXAMPLES: &str = "Examples:
  mpc-compare crosscheck nlp/step0.result.json nlp/python.json
  mpc-compare solve --plant alkylation --controller empc --steps 3 --out casadi.json
  mpc-compare solve --plant alkylation --controller empc --steps 3 --backend ipopt-debian --out debian.json
  mpc-compare crosscheck casadi.json debian.json";

/// Compare two NLP result files (any backend writing the schema), or two closed-loop runs
/// (`solve --out`: applied inputs, statuses per step, accumulated objective); exit code 1 when
/// they disagree beyond the tolerances.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// File A: an NLP result (schema mpc-compare/nlp-result/v1) or a closed-loop run
    /// (mpc-compare/closed-loop/v1).
    a: PathBuf,
    /// File B (the reference), of the same kind as A.
    b: PathBuf,
    /// Relative tolerance on the objective (closed-loop runs: the accumulated objective)
    /// [default: 1e-8; closed-loop runs: 1e-5].
    #[arg(long)]
    tol_objective: Option<f64>,
    /// Tolerance on max |x_a - x_b| / max(1, |x_b|) (closed-loop runs: on the applied inputs u
    /// over all steps) [default: 1e-6].
    #[arg(long)]
    tol_x: Option<f64>,
    /// Allowed constraint violation of each result (default: IPOPT's own constr_viol_tol,
    /// the feasibility it accepts as converged). NLP results only.
    #[arg(long, default_value = "1e-4")]
    tol_violation: f64,
    /// Allowed difference in IPOPT iterations (closed loops: per step; default: reported only).
    #[arg(long)]
    tol_iterations: Option<i64>,
}

pub fn run(a: Args) -> Result<()> {
    let given = [
        ("tol-objective", a.tol_objective),
        ("tol-x", a.tol_x),
        ("tol-violation", Some(a.tol_violation)),
    ];
    for (name, v) in given {
        match v {
            Some(v) if !(v >= 0.0 && v.is_finite()) => {
                bail!("--{name} must be a non-negative number, got {}", Compact(v))
            }
            _ => {}
        }
    }
    // Kind-specific defaults, replaced by the tolerances given.
    let with = |d: Tolerances| Tolerances {
        objective: a.tol_objective.unwrap_or(d.objective),
        solution: a.tol_x.unwrap_or(d.solution),
        violation: a.tol_violation,
        iterations: a.tol_iterations,
    };
    let (checks, what, backends, note) = match (load_comparable(&a.a)?, load_comparable(&a.b)?) {
        (Comparable::Nlp(ra), Comparable::Nlp(rb)) => {
            let checks = compare(&ra, &rb, &with(Tolerances::default()));
            let feasible = checks
                .iter()
                .any(|c| c.what == "constraint violation" && c.ok);
            let note = ra.success && rb.success && ra.status == rb.status && feasible;
            (checks, ra.instance, (ra.backend, rb.backend), note)
        }
        (Comparable::ClosedLoop(ra), Comparable::ClosedLoop(rb)) => {
            let checks = compare_runs(&ra, &rb, &with(Tolerances::closed_loop()));
            (checks, ra.label(), (ra.backend, rb.backend), false)
        }
        (ka, _) => {
            let kind = |nlp: bool| {
                if nlp {
                    "an NLP result"
                } else {
                    "a closed-loop run"
                }
            };
            let a_nlp = matches!(ka, Comparable::Nlp(_));
            bail!(
                "{} is {} but {} is {}; compare two files of the same kind",
                a.a.display(),
                kind(a_nlp),
                a.b.display(),
                kind(!a_nlp)
            )
        }
    };
    print_table(&checks, &backends);
    let ok = checks.iter().all(|c| c.ok);
    println!(
        "{what}: {} and {} {}",
        a.a.display(),
        a.b.display(),
        if ok { "agree" } else { "disagree" }
    );
    if !ok && note {
        println!(
            "note: both solves converged to feasible points with the same status; a nonconvex NLP \
             can have several local optima, and different IPOPT builds may reach different ones"
        );
    }
    if !ok {
        // The documented verdict exit code: 1 = disagreement (errors also exit 1, with a message).
        std::process::exit(1);
    }
    Ok(())
}

fn print_table(checks: &[Check], (a, b): &(String, String)) {
    println!("| check | A ({a}) | B ({b}) | difference | tolerance | verdict |");
    println!("|---|---|---|---|---|---|");
    for c in checks {
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            c.what,
            c.a,
            c.b,
            c.difference,
            c.tolerance,
            if c.ok { "agree" } else { "DISAGREE" }
        );
    }
}
