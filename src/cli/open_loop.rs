//! `mpc-compare open-loop`: the surrogates' open-loop prediction errors beside the paper's.
use anyhow::{bail, Result};
use mpc_compare::surrogate::{ModelSpec, INFLUENT_SUFFIX};

use super::options::{CacheArgs, DataArgs};
use super::{influent_validation_data, prepare_out_dir, study_data, training_data_for};

const EXAMPLES: &str = "Examples:
  mpc-compare open-loop --plant alkylation
  mpc-compare open-loop --plant bsm1 --models subspace,nn --out-dir results
  mpc-compare open-loop --plant bsm1 --influent dry
  mpc-compare open-loop --plant bsm1 --excitation paper:0.2
  mpc-compare open-loop --plant bsm1 --models pod-tpwl-4 --pod-projection galerkin";

/// Fit the study's surrogates and compare their open-loop predictions on a validation
/// signal, beside the paper's values (table as Markdown/CSV/JSON, figure as SVG/PNG).
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Comma-separated models (default: the study's models for the plant; with --influent dry
    /// also their -influent variants).
    #[arg(long, value_delimiter = ',')]
    models: Option<Vec<String>>,
    /// bsm1: validate on the dry-weather influent file (`dry`, 14 days) instead of the constant
    /// influent; the -influent models are identified on the varying-influent training data.
    #[arg(long)]
    influent: Option<String>,
    /// Left projection of the pod-tpwl models: galerkin or lyapunov (default: the study's for
    /// the plant).
    #[arg(long, value_name = "NAME")]
    pod_projection: Option<String>,
    /// Which training states the tpwl/pod-tpwl linearisation points may be: distance or
    /// stable (default: the study's for the plant, distance alkylation, stable bsm1).
    #[arg(long, value_name = "RULE")]
    tpwl_points: Option<String>,
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    cache: CacheArgs,
}

pub fn run(a: Args) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let dry = match a.influent.as_deref() {
        None => false,
        Some("dry") if plant.name() == "bsm1" => true,
        Some(other) => bail!(
            "open-loop --influent takes 'dry' (the dry-weather file) with --plant bsm1, not '{other}'"
        ),
    };
    let study = mpc_compare::pipeline::study_models(plant.name());
    let list: Vec<String> = match a.models {
        Some(v) => v,
        None if dry => study
            .iter()
            .map(|s| s.to_string())
            .chain(study.iter().map(|s| format!("{s}{INFLUENT_SUFFIX}")))
            .collect(),
        None => study.iter().map(|s| s.to_string()).collect(),
    };
    for m in &list {
        if ModelSpec::parse(m)? == ModelSpec::Original {
            bail!(
                "'original' has no open-loop error (it is the reference); remove it from --models"
            );
        }
    }
    // Every option checked before any data are simulated.
    let mut settings = mpc_compare::surrogate::StudySettings::for_plant(plant.as_ref())?;
    if let Some(p) = &a.pod_projection {
        settings.pod_projection = mpc_compare::surrogate::pod::PodProjection::parse(p)
            .map_err(|e| anyhow::anyhow!("--pod-projection: {e}"))?;
    }
    if let Some(r) = &a.tpwl_points {
        settings.tpwl_points = mpc_compare::surrogate::tpwl::PointRule::parse(r)
            .map_err(|e| anyhow::anyhow!("--tpwl-points: {e}"))?;
    }
    let excitation = a.data.excitation(plant.name())?;
    let given = a.data.given(plant.name())?;
    let dir = &a.cache.out_dir;
    prepare_out_dir(dir)?;
    let train = study_data(plant.as_ref(), dir, false, excitation, a.cache.force)?;
    let (val, influent_train) = if dry {
        (
            influent_validation_data(plant.as_ref(), dir, given, a.cache.force)?,
            Some(training_data_for(
                plant.as_ref(),
                INFLUENT_SUFFIX,
                dir,
                mpc_compare::pipeline::STUDY_DATA_SEED,
                given,
                a.cache.force,
            )?),
        )
    } else {
        (
            study_data(plant.as_ref(), dir, true, excitation, a.cache.force)?,
            None,
        )
    };
    let (table, _) = mpc_compare::pipeline::open_loop_study_with(
        plant.as_ref(),
        &train,
        influent_train.as_ref(),
        &val,
        &list,
        &settings,
        (dir, dir),
        a.cache.force,
        |m| eprintln!("{m}"),
    )?;
    println!("{}", table.markdown());
    println!(
        "wrote {}/open-loop-{}{}.{{md,csv,json,svg,png}}",
        dir.display(),
        plant.name(),
        if dry { "-dry" } else { "" }
    );
    Ok(())
}
