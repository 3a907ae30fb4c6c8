//! The commands of the `mpc-compare` binary, one module per command: each holds its clap
//! arguments (with an example in `--help`) and its handler `run(args) -> Result<()>`, as in
//! cargo's `src/bin/cargo/commands/`. Option groups that several commands take (solver,
//! transcription, backend, cache and output options) are defined once in [`options`] and
//! flattened into the commands.
//!
//! These modules live in the binary, not in the library: they only parse arguments, print and
//! call the library's public API (`mpc_compare::*`), so the library stays free of clap and
//! terminal output (progress bars, tables on stdout), and everything a command computes is
//! reachable from library code and tests without going through argument parsing.
use std::path::Path;

use anyhow::{bail, Context, Result};
use mpc_compare::data::Excitation;
use mpc_compare::numfmt::Compact;

pub mod bench;
pub mod crosscheck;
pub mod diagnose;
pub mod identify;
pub mod info;
pub mod nlp_solve;
pub mod open_loop;
pub mod options;
pub mod reproduce;
pub mod simulate;
pub mod solve;
pub mod sweep;

/// `v` when it is a positive finite number, else the error `--<name> must be a positive
/// number, got <v>` (the value in compact form).
pub fn positive(name: &str, v: f64) -> Result<f64> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        bail!("--{name} must be a positive number, got {}", Compact(v))
    }
}

/// Create `dir` and check that it is writable.
pub fn prepare_out_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("output directory {} is not writable", dir.display()))?;
    Ok(())
}

/// Training (or validation) data for the plant, from the cache or freshly simulated, with a
/// progress bar and a one-line summary on stderr.
pub fn study_data(
    plant: &dyn models::DynPlant,
    dir: &Path,
    validation: bool,
    excitation: Excitation,
    force: bool,
) -> Result<mpc_compare::data::DataSet> {
    let spec = mpc_compare::data::DataSpec::study_with(plant, validation, excitation)?;
    data_for_spec(plant, spec, dir, validation, force)
}

/// The training data of `model`: the study's, or the varying-influent data of an
/// influent-input surrogate ([`mpc_compare::pipeline::training_spec_for`]), with `excitation`
/// or the data's default.
pub fn training_data_for(
    plant: &dyn models::DynPlant,
    model: &str,
    dir: &Path,
    seed: u64,
    excitation: Option<Excitation>,
    force: bool,
) -> Result<mpc_compare::data::DataSet> {
    let mut spec = mpc_compare::pipeline::training_spec_for(plant, model, seed)?;
    if let Some(e) = excitation {
        spec = spec.with_excitation(plant, e)?;
    }
    data_for_spec(plant, spec, dir, false, force)
}

/// The validation data on the dry-weather influent file (the influent-input models' open-loop
/// table).
pub fn influent_validation_data(
    plant: &dyn models::DynPlant,
    dir: &Path,
    excitation: Option<Excitation>,
    force: bool,
) -> Result<mpc_compare::data::DataSet> {
    let excitation = excitation.unwrap_or(Excitation::INFLUENT_DEFAULT);
    let spec = mpc_compare::data::DataSpec::study_influent_with(plant, true, excitation)?;
    data_for_spec(plant, spec, dir, true, force)
}

fn data_for_spec(
    plant: &dyn models::DynPlant,
    spec: mpc_compare::data::DataSpec,
    dir: &Path,
    validation: bool,
    force: bool,
) -> Result<mpc_compare::data::DataSet> {
    let dist = mpc_compare::sim::open_loop::disturbance(plant, None)?;
    let bar = indicatif::ProgressBar::new(spec.samples as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len}, eta {eta}")
            .expect("valid template"),
    );
    let which = if validation { "validation" } else { "training" };
    bar.set_message(format!("{} {which} data", plant.name()));
    let started = std::time::Instant::now();
    let (ds, cached) =
        mpc_compare::pipeline::ensure_data(plant, dist.as_ref(), &spec, dir, force, |k, _| {
            bar.set_position(k as u64)
        })?;
    bar.finish_and_clear();
    eprintln!(
        "{}",
        mpc_compare::pipeline::data_summary(
            plant.name(),
            which,
            &ds,
            cached,
            started.elapsed().as_secs_f64()
        )
    );
    Ok(ds)
}
