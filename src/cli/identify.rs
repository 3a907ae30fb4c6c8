//! `mpc-compare identify`: fit one surrogate on the plant's training data.
use anyhow::{bail, Result};
use mpc_compare::surrogate::{ModelSpec, SURROGATE_NAMES};

use super::options::{CacheArgs, DataArgs, SurrogateArgs};
use super::{prepare_out_dir, training_data_for};

const EXAMPLES: &str = "Examples:
  mpc-compare identify --plant alkylation --model subspace
  mpc-compare identify --plant bsm1 --model pod-tpwl-1 --out-dir results --force
  mpc-compare identify --plant alkylation --model pod-tpwl-3 --pod-order 10 --data-seed 3
  mpc-compare identify --plant bsm1 --model subspace-influent
  mpc-compare identify --plant bsm1 --model tpwl-1 --excitation wide";

/// Fit one surrogate on the plant's training data (generated and cached on first use).
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Model: tpwl-<S>, pod-tpwl-<S>, subspace, nn, nn-sigmoid, nn-swish; for bsm1 each also
    /// with the suffix -influent (the influent as a measured input, identified on data with a
    /// varying influent).
    #[arg(long)]
    model: String,
    #[command(flatten)]
    surrogate: SurrogateArgs,
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    cache: CacheArgs,
}

pub fn run(a: Args) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let spec = ModelSpec::parse(&a.model)?;
    if spec == ModelSpec::Original {
        bail!("'original' is the plant itself; choose a surrogate ({SURROGATE_NAMES})");
    }
    let settings = a.surrogate.settings(plant.as_ref())?;
    let excitation = a.data.given(plant.name())?;
    let dir = &a.cache.out_dir;
    prepare_out_dir(dir)?;
    let train = training_data_for(
        plant.as_ref(),
        &a.model,
        dir,
        a.surrogate.data_seed,
        excitation,
        a.cache.force,
    )?;
    let (s, secs, cached) = mpc_compare::pipeline::ensure_surrogate_with(
        plant.as_ref(),
        &train,
        &a.model,
        &settings,
        dir,
        a.cache.force,
        |m| eprintln!("  {m}"),
    )?;
    let path =
        mpc_compare::pipeline::surrogate_path(dir, plant.as_ref(), &a.model, &train, &settings)?;
    println!(
        "{} {}: order {}, {} in {secs:.2} s; {}",
        plant.name(),
        s.name(),
        s.order()
            .map(|o| o.to_string())
            .unwrap_or_else(|| "-".into()),
        if cached { "cached, fitted" } else { "fitted" },
        path.display()
    );
    if let mpc_compare::surrogate::Surrogate::PodTpwl(m) = &s {
        let eig: Vec<String> = m
            .largest_real_eigenvalues()
            .iter()
            .map(|v| format!("{v:.4}"))
            .collect();
        println!(
            "{} projection; largest real part of the eigenvalues of Ahat_i per point (1/{}): {}",
            m.projection.name(),
            models::PlantInfo::time_unit(m),
            eig.join(", ")
        );
    }
    Ok(())
}
