//! `mpc-compare open-loop`: the surrogates' open-loop prediction errors beside the paper's.
use anyhow::{bail, Result};
use mpc_compare::surrogate::ModelSpec;

use super::options::CacheArgs;
use super::{prepare_out_dir, study_data};

const EXAMPLES: &str = "Examples:
  mpc-compare open-loop --plant alkylation
  mpc-compare open-loop --plant bsm1 --models subspace,nn --out-dir results";

/// Fit the study's surrogates and compare their open-loop predictions on a validation
/// signal, beside the paper's values (table as Markdown/CSV/JSON, figure as SVG/PNG).
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Comma-separated models (default: the study's models for the plant).
    #[arg(long, value_delimiter = ',')]
    models: Option<Vec<String>>,
    #[command(flatten)]
    cache: CacheArgs,
}

pub fn run(a: Args) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let list: Vec<String> = match a.models {
        Some(v) => v,
        None => mpc_compare::pipeline::study_models(plant.name())
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    for m in &list {
        if ModelSpec::parse(m)? == ModelSpec::Original {
            bail!(
                "'original' has no open-loop error (it is the reference); remove it from --models"
            );
        }
    }
    let dir = &a.cache.out_dir;
    prepare_out_dir(dir)?;
    let train = study_data(plant.as_ref(), dir, false, a.cache.force)?;
    let val = study_data(plant.as_ref(), dir, true, a.cache.force)?;
    let (table, _) = mpc_compare::pipeline::open_loop_study(
        plant.as_ref(),
        &train,
        &val,
        &list,
        dir,
        dir,
        a.cache.force,
        |m| eprintln!("{m}"),
    )?;
    println!("{}", table.markdown());
    println!(
        "wrote {}/open-loop-{}.{{md,csv,json,svg,png}}",
        dir.display(),
        plant.name()
    );
    Ok(())
}
