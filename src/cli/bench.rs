//! `mpc-compare bench`: solve-time distributions per row, optionally against CasADi-Python.
use std::path::PathBuf;

use anyhow::{bail, Result};

use super::options::{SolverArgs, TranscriptionArgs};

const EXAMPLES: &str = "Examples:
  mpc-compare bench --plant alkylation --model original,subspace --controller empc
  mpc-compare bench --plant bsm1 --steps 3 --baseline casadi-python --ipopt mu_strategy=monotone
  mpc-compare bench --plant alkylation --model original,subspace,nn --solver ipopt,qp,rti";

/// Per-row solve-time distributions, iterations, function-evaluation share and build time,
/// optionally against CasADi's Python interface on the same NLP.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation, bsm1 or all.
    #[arg(long, default_value = "all")]
    plant: String,
    /// Models, comma-separated (default: original and the study's surrogates).
    #[arg(long, value_delimiter = ',')]
    model: Vec<String>,
    /// Controllers, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "mpc,empc")]
    controller: Vec<String>,
    /// Closed-loop steps per row (default: 4 alkylation, 3 BSM1).
    #[arg(long)]
    steps: Option<usize>,
    /// Also solve each row's first-step NLP with this baseline: casadi-python.
    #[arg(long)]
    baseline: Option<String>,
    /// Output directory (bench.md/csv/json, exported NLPs, cache/; compiled functions of
    /// --jit in cache/compiled/).
    #[arg(long, default_value = "results/bench")]
    out: PathBuf,
    #[command(flatten)]
    solver: SolverArgs,
    #[command(flatten)]
    transcription: TranscriptionArgs,
}

pub fn run(a: Args) -> Result<()> {
    let plants = match a.plant.as_str() {
        "all" => mpc_compare::reproduce::PLANTS
            .iter()
            .map(|s| s.to_string())
            .collect(),
        p => vec![p.to_string()],
    };
    let forms = a.transcription.parse()?;
    let methods = a.solver.methods()?;
    let solver_options = a.solver.solver_options()?;
    if methods.contains(&mpc_compare::nlp::backend::Method::Rti) {
        mpc_compare::nlp::controller::check_rti_options(&solver_options)?;
    }
    if a.baseline.is_some() && a.solver.blas.parse()? != mpc_compare::nlp::blas::Blas::Wheel {
        bail!(
            "--baseline casadi-python runs on the casadi wheel's BLAS; compare with --blas wheel"
        );
    }
    a.solver.blas.select()?;
    mpc_compare::bench::run(&mpc_compare::bench::Options {
        plants,
        models: a.model,
        controllers: a.controller,
        steps: a.steps,
        baseline: a.baseline,
        out: a.out,
        ipopt: a.solver.ipopt_options()?,
        ipopt_warm: a.solver.ipopt_warm_options()?,
        jit: a.solver.jit,
        weights: forms.weights,
        nn: forms.nn,
        graph: forms.graph,
        tracked: forms.tracked,
        single_piece: forms.single_piece,
        methods,
        solver_options,
    })
    .map(|_| ())
}
