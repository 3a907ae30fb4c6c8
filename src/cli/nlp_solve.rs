//! `mpc-compare nlp-solve`: solve an exported NLP instance and write the result.
use std::path::PathBuf;

use anyhow::{bail, Result};
use mpc_compare::io::write_json;

use super::options::{check_output_path, BackendArgs};

const EXAMPLES: &str = "Examples:
  mpc-compare solve --plant alkylation --controller empc --steps 1 --export nlp/
  mpc-compare nlp-solve nlp/step0.json --backend ipopt-debian --out nlp/debian.json
  mpc-compare crosscheck nlp/step0.result.json nlp/debian.json";

/// Solve an exported NLP instance with this crate's CasADi/IPOPT and write the result.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// NLP instance file (schema mpc-compare/nlp-instance/v1).
    instance: PathBuf,
    /// Where to write the result (schema mpc-compare/nlp-result/v1).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    backend: BackendArgs,
    /// Solve the instance this many times from the same start; the result is the first
    /// solve's, its t_wall_total the shortest (as scripts/crosscheck_casadi.py --repeat).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
}

pub fn run(a: Args) -> Result<()> {
    check_output_path(&a.out, &["json"])?;
    let backend = a.backend.parse()?;
    if a.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let res = mpc_compare::crosscheck::solve_instance_repeated(&a.instance, backend, a.repeat)?;
    eprintln!(
        "{}: {} after {} iterations, objective {:.12e}, {:.4} s (shortest of {})",
        a.instance.display(),
        res.status,
        res.iterations,
        res.objective,
        res.t_wall_total,
        a.repeat
    );
    write_json(&a.out, &res)
}
