//! `mpc-compare diagnose`: economic-consistency diagnostics of the surrogates against the
//! plant (steady-state gains and their signs, economic regret, open-loop error on a closed
//! loop's operating region) and their rank correlation with the EMPC loss.
use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use mpc_compare::diagnose::{self, Diagnosis, EmpcRun, PlantReference};
use mpc_compare::io::{write_json, Provenance};
use mpc_compare::surrogate::ModelSpec;

use super::options::{CacheArgs, DataArgs};
use super::{prepare_out_dir, study_data, training_data_for};

const EXAMPLES: &str = "Examples:
  mpc-compare diagnose --plant alkylation --model subspace
  mpc-compare diagnose --plant alkylation --empc runs/*.json --out diag.json";

/// Diagnose surrogates against the plant: steady-state gain matrices at the nominal input and
/// at the economic optimum (sign agreement, scaled error), the economic optimum computed with
/// the surrogate and its regret on the plant, and with `--empc` the open-loop error on each
/// EMPC run's own inputs and the Spearman rank correlation of every measure with the EMPC loss.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Surrogates, comma-separated (default: the study's surrogates of the plant).
    #[arg(long, value_delimiter = ',')]
    model: Option<Vec<String>>,
    /// EMPC closed-loop results (`solve --controller empc --out`), one per model and one of the
    /// original model (the reference of the loss).
    #[arg(long, num_args = 1..)]
    empc: Vec<PathBuf>,
    /// Write the diagnostics (with the gain matrices) as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    cache: CacheArgs,
}

fn read_empc(path: &std::path::Path, plant: &str) -> Result<(String, EmpcRun)> {
    let v = mpc_compare::io::read_json(path, "closed-loop result")?;
    let field = |k: &str| {
        v.get(k)
            .with_context(|| format!("{}: no '{k}' (not a `solve --out` file?)", path.display()))
    };
    if field("plant")?.as_str() != Some(plant) {
        bail!("{}: a run of another plant", path.display());
    }
    if field("controller")?.as_str() != Some("empc") {
        bail!("{}: not an EMPC run", path.display());
    }
    let model = field("model")?.as_str().unwrap_or_default().to_string();
    let res = field("result")?;
    let j = res["accumulated_objective"]
        .as_f64()
        .with_context(|| format!("{}: no accumulated objective", path.display()))?;
    let x0: Vec<f64> = serde_json::from_value(res["x"][0].clone())
        .with_context(|| format!("{}: no initial state", path.display()))?;
    let u: Vec<Vec<f64>> = res["steps"]
        .as_array()
        .map(|s| {
            s.iter()
                .filter_map(|r| serde_json::from_value(r["u"].clone()).ok())
                .collect()
        })
        .unwrap_or_default();
    Ok((
        model,
        EmpcRun {
            objective: j,
            x0,
            u,
        },
    ))
}

pub fn run(a: Args) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let list: Vec<String> = match a.model {
        Some(v) => v,
        None => mpc_compare::pipeline::study_models(plant.name())
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    for m in &list {
        if ModelSpec::parse(m)? == ModelSpec::Original {
            bail!("'original' is the plant itself; diagnose a surrogate (remove it from --model)");
        }
    }
    if let Some(out) = &a.out {
        super::options::check_output_path(out, &["json"])?;
    }
    let mut runs = BTreeMap::new();
    for p in &a.empc {
        let (m, r) = read_empc(p, plant.name())?;
        runs.insert(m, r);
    }
    let dir = &a.cache.out_dir;
    prepare_out_dir(dir)?;
    let excitation = a.data.excitation(plant.name())?;
    let train = study_data(plant.as_ref(), dir, false, excitation, a.cache.force)?;
    let started = std::time::Instant::now();
    let mut reference = PlantReference::new(plant.as_ref())?;
    let ss = mpc_compare::study::steady_state(plant.name())?;
    let (ts, _, _) = mpc_compare::study::timing(plant.name())?;
    let mut rows: Vec<Diagnosis> = Vec::new();
    // The influent-input models' own training data, made when first needed.
    let mut influent_train = None;
    for m in &list {
        let data = if mpc_compare::surrogate::influent_input(m) {
            if influent_train.is_none() {
                influent_train = Some(training_data_for(
                    plant.as_ref(),
                    m,
                    dir,
                    mpc_compare::pipeline::STUDY_DATA_SEED,
                    a.data.given(plant.name())?,
                    a.cache.force,
                )?);
            }
            influent_train.as_ref().expect("made above")
        } else {
            &train
        };
        let (s, _, _) = mpc_compare::pipeline::ensure_surrogate(
            plant.as_ref(),
            data,
            m,
            dir,
            a.cache.force,
            |_| {},
        )?;
        let d =
            diagnose::diagnose_surrogate(m, &s, plant.as_ref(), &mut reference, &ss.x, ts, &runs)
                .with_context(|| format!("diagnosing {m}"))?;
        eprintln!("{m}: {:.1} s", d.seconds);
        rows.push(d);
    }
    let total = started.elapsed().as_secs_f64();
    let loss = |m: &str| diagnose::empc_loss(&runs, m);
    println!("| model | sign agreement nominal | sign agreement u* | gain error nominal | gain error u* | regret | u*_M | closed-loop-region error | EMPC loss |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let fmt = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
    for d in &rows {
        println!(
            "| {} | {:.2} | {:.2} | {:.3} | {:.3} | {:.4} | {:?} | {} | {} |",
            d.model,
            d.sign_agreement_nominal,
            d.sign_agreement_optimum,
            d.gain_error_nominal,
            d.gain_error_optimum,
            d.regret,
            d.model_optimum
                .u
                .iter()
                .map(|v| (v * 1e3).round() / 1e3)
                .collect::<Vec<_>>(),
            fmt(d.closed_loop_error),
            fmt(loss(&d.model)),
        );
    }
    eprintln!(
        "{} surrogates diagnosed in {total:.1} s (plant reference included)",
        rows.len()
    );
    // Rank correlations with the EMPC loss over the rows that have one.
    let measures: Vec<(String, Vec<Option<f64>>)> = diagnose::MEASURES
        .iter()
        .map(|(name, f)| (name.to_string(), rows.iter().map(f).collect()))
        .collect();
    let losses: Vec<Option<f64>> = rows.iter().map(|d| d.empc_loss).collect();
    let mut correlations = serde_json::Map::new();
    for c in diagnose::rank_correlations(&measures, &losses) {
        println!(
            "Spearman rank correlation with the EMPC loss, {}: {:.2} ({} rows)",
            c.measure, c.rho, c.rows
        );
        correlations.insert(c.measure, c.rho.into());
    }
    if let Some(out) = &a.out {
        write_json(
            out,
            &serde_json::json!({
                "schema": "mpc-compare/diagnose/v1",
                "provenance": Provenance::collect(),
                "plant": plant.name(),
                "gain_step_relative": diagnose::GAIN_STEP,
                "plant_optimum": reference.optimum,
                "plant_gain_nominal": reference.gain_nominal,
                "rows": rows,
                "empc_loss": rows.iter().map(|d| (d.model.clone(), loss(&d.model))).collect::<BTreeMap<_, _>>(),
                "spearman_with_empc_loss": correlations,
                "seconds": total,
            }),
        )?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
