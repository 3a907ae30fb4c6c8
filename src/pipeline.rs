//! The study's pipeline stages with content-hashed caching under an output directory:
//! `DIR/data/<plant>-<train|validation>-<hash>.{json,csv}` and
//! `DIR/surrogates/<plant>-<model>-<hash>.json` (hash = the training data spec's hash).
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use models::simulate::Disturbance;
use models::DynPlant;
use serde::Serialize;

use crate::data::{DataSet, DataSpec};
use crate::report::svg::{Draw, Plot, Series};
use crate::report::table::Table;
use crate::surrogate::{ModelSpec, StudySettings, Surrogate};

/// The models of the study's open-loop and control tables, per plant.
pub fn study_models(plant: &str) -> &'static [&'static str] {
    match plant {
        "alkylation" => &[
            "tpwl-3",
            "tpwl-5",
            "pod-tpwl-3",
            "pod-tpwl-5",
            "subspace",
            "nn",
        ],
        "bsm1" => &[
            "tpwl-1",
            "pod-tpwl-1",
            "pod-tpwl-4",
            "pod-tpwl-5",
            "subspace",
            "nn",
        ],
        _ => &[],
    }
}

/// The paper's open-loop error per model (STUDY.md: alkylation NRMSE, BSM1 RMSE).
pub fn paper_open_loop(plant: &str, model: &str) -> Option<f64> {
    let v = match (plant, model) {
        ("alkylation", "tpwl-3") | ("alkylation", "pod-tpwl-3") => 0.008,
        ("alkylation", "tpwl-5") | ("alkylation", "pod-tpwl-5") => 0.002,
        ("alkylation", "subspace") | ("alkylation", "nn") => 0.005,
        ("bsm1", "tpwl-1") => 0.056,
        ("bsm1", "pod-tpwl-1") | ("bsm1", "pod-tpwl-5") => 0.057,
        ("bsm1", "pod-tpwl-4") => 0.059,
        ("bsm1", "subspace") => 0.070,
        ("bsm1", "nn") => 0.067,
        _ => return None,
    };
    Some(v)
}

fn ensure_dir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).with_context(|| format!("cannot create directory {}", p.display()))
}

/// The one-line report after [`ensure_data`]: plant, kind of data, samples, seed, whether it
/// came from the cache, and the seconds it took.
pub fn data_summary(plant: &str, kind: &str, ds: &DataSet, cached: bool, seconds: f64) -> String {
    format!(
        "{plant} {kind} data: {} samples, seed {}, {} ({seconds:.1} s)",
        ds.len(),
        ds.spec.seed,
        if cached { "cached" } else { "simulated" },
    )
}

/// Seed of the study's validation signal; the training data take any other seed (the study's: 1).
pub const VALIDATION_SEED: u64 = 2;
/// The study's training data seed.
pub const STUDY_DATA_SEED: u64 = 1;

/// The study's training data spec for `plant` with the signal drawn from `seed` (>= 1 and not
/// the validation seed 2); the error names the setting `data_seed`.
pub fn training_spec(plant: &dyn DynPlant, seed: u64) -> Result<DataSpec> {
    if seed == 0 || seed == VALIDATION_SEED {
        anyhow::bail!(
            "data_seed {seed} is not allowed: a training seed is >= 1 and not {VALIDATION_SEED} (the validation signal's)"
        );
    }
    let mut spec = DataSpec::study(plant, false)?;
    spec.seed = seed;
    Ok(spec)
}

/// The training data spec of `model` with the signal drawn from `seed`: the study's
/// ([`training_spec`]), or for an influent-input surrogate ([`crate::surrogate::INFLUENT_SUFFIX`])
/// the same signal under the varying influent ([`DataSpec::study_influent`]).
pub fn training_spec_for(plant: &dyn DynPlant, model: &str, seed: u64) -> Result<DataSpec> {
    let mut spec = training_spec(plant, seed)?;
    if crate::surrogate::influent_input(model) {
        spec = DataSpec {
            seed,
            ..DataSpec::study_influent(plant, false)?
        };
    }
    Ok(spec)
}

/// Load the cached data set for `spec` or generate and save it.
pub fn ensure_data(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    spec: &DataSpec,
    dir: &Path,
    force: bool,
    mut progress: impl FnMut(usize, usize),
) -> Result<(DataSet, bool)> {
    let ddir = dir.join("data");
    ensure_dir(&ddir)?;
    let kind = if spec.seed == VALIDATION_SEED {
        "validation"
    } else {
        "train"
    };
    let stem = format!("{}-{kind}-{}", plant.name(), spec.hash());
    let path = ddir.join(format!("{stem}.json"));
    if path.exists() && !force {
        if let Ok(ds) = DataSet::load(&path, plant) {
            if ds.spec == *spec {
                return Ok((ds, true));
            }
        }
    }
    let ds = DataSet::generate(plant, dist, spec, &mut progress)?;
    ds.save(&ddir, &stem, plant)?;
    Ok((ds, false))
}

/// Version of the fitting code; bump when an algorithm or default changes so caches refit.
pub const FIT_VERSION: u32 = 4;

/// Cache key of a surrogate: training data spec (its seed included), model name, surrogate
/// settings, fit version. The study's settings give the keys of earlier versions.
pub fn surrogate_key(model: &str, data: &DataSet, settings: &StudySettings) -> Result<String> {
    use sha2::{Digest, Sha256};
    let text = serde_json::to_string(&(data.spec.hash(), model, settings, FIT_VERSION))?;
    Ok(Sha256::digest(text.as_bytes())
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Path of a cached surrogate.
pub fn surrogate_path(
    dir: &Path,
    plant: &dyn DynPlant,
    model: &str,
    data: &DataSet,
    settings: &StudySettings,
) -> Result<PathBuf> {
    Ok(dir.join("surrogates").join(format!(
        "{}-{model}-{}.json",
        plant.name(),
        surrogate_key(model, data, settings)?
    )))
}

/// [`ensure_surrogate_with`] with the study's surrogate settings.
pub fn ensure_surrogate(
    plant: &dyn DynPlant,
    data: &DataSet,
    model: &str,
    dir: &Path,
    force: bool,
    progress: impl FnMut(&str),
) -> Result<(Surrogate, f64, bool)> {
    let settings = StudySettings::for_plant(plant)?;
    ensure_surrogate_with(plant, data, model, &settings, dir, force, progress)
}

/// Load the cached surrogate fitted on `data` with `settings` or fit and save it. Returns
/// (model, fit seconds, cached).
pub fn ensure_surrogate_with(
    plant: &dyn DynPlant,
    data: &DataSet,
    model: &str,
    settings: &StudySettings,
    dir: &Path,
    force: bool,
    progress: impl FnMut(&str),
) -> Result<(Surrogate, f64, bool)> {
    let spec = ModelSpec::parse(model)?;
    let wants = crate::surrogate::influent_input(model);
    match (wants, data.spec.influent.is_some()) {
        (true, false) => anyhow::bail!(
            "model '{model}' takes the influent as an input and is identified on the varying-influent training data (pipeline::training_spec_for), not on the constant-influent data"
        ),
        (false, true) => anyhow::bail!(
            "the varying-influent training data identify the influent-input models only: use '{model}{}'",
            crate::surrogate::INFLUENT_SUFFIX
        ),
        _ => {}
    }
    ensure_dir(&dir.join("surrogates"))?;
    let path = surrogate_path(dir, plant, model, data, settings)?;
    if path.exists() && !force {
        if let Ok(f) = Surrogate::load(&path, plant) {
            if f.training_data_hash == data.spec.hash() && f.surrogate.takes_influent() == wants {
                return Ok((f.surrogate, f.fit_seconds, true));
            }
        }
    }
    let t = Instant::now();
    let s = Surrogate::fit(plant, data, &spec, settings, progress)
        .with_context(|| format!("fitting {model}"))?;
    let secs = t.elapsed().as_secs_f64();
    s.save(&path, plant, data, secs)?;
    Ok((s, secs, false))
}

/// One row of the open-loop comparison.
#[derive(Debug, Clone, Serialize)]
pub struct OpenLoopRow {
    pub model: String,
    pub order: Option<usize>,
    pub error: f64,
    /// The RMSE in the NN's [-1, 1] scaling ([`open_loop_error_unit`]), the measure that can be
    /// set beside the paper's BSM1 figures.
    pub error_unit: f64,
    pub paper: Option<f64>,
    pub fit_seconds: f64,
    pub predict_seconds: f64,
    /// Why the open-loop prediction stopped, when it did (the error is then NaN; e.g. a model
    /// whose simulation diverges under an input it was not identified on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

/// The error measure of the open-loop tables over samples `range`:
/// alkylation: NRMSE = sqrt(mean (y_hat - y)^2) / y_s with y_s = 5526 (STUDY.md);
/// BSM1: RMSE over all 41 outputs of (y_hat - y) / (max - min of that output on the validation
/// data; outputs whose range is below 1e-9 of their magnitude are left out).
pub fn open_loop_error(
    plant: &str,
    pred: &[Vec<f64>],
    truth: &[Vec<f64>],
    range: std::ops::Range<usize>,
) -> f64 {
    if plant == "alkylation" {
        let n = range.len() as f64;
        let mse: f64 = range
            .map(|k| (pred[k][0] - truth[k][0]).powi(2))
            .sum::<f64>()
            / n;
        return mse.sqrt() / 5526.0;
    }
    range_scaled_rmse(pred, truth, &truth[range.clone()], range, 1.0)
}

/// RMSE over samples `range` of `factor` (y_hat - y) / (max - min of that output over the rows
/// `scale_rows`); outputs whose range is below 1e-9 of their magnitude are left out.
fn range_scaled_rmse(
    pred: &[Vec<f64>],
    truth: &[Vec<f64>],
    scale_rows: &[Vec<f64>],
    range: std::ops::Range<usize>,
    factor: f64,
) -> f64 {
    let ny = truth[0].len();
    let mut lo = vec![f64::INFINITY; ny];
    let mut hi = vec![f64::NEG_INFINITY; ny];
    for r in scale_rows {
        for j in 0..ny {
            lo[j] = lo[j].min(r[j]);
            hi[j] = hi[j].max(r[j]);
        }
    }
    let used: Vec<usize> = (0..ny)
        .filter(|&j| hi[j] - lo[j] > 1e-9 * hi[j].abs().max(1e-12))
        .collect();
    let mut acc = 0.0;
    let mut count = 0.0;
    for k in range {
        for &j in &used {
            acc += (factor * (pred[k][j] - truth[k][j]) / (hi[j] - lo[j])).powi(2);
            count += 1.0;
        }
    }
    (acc / count).sqrt()
}

/// The open-loop error in the scaling of the NN's data (STUDY.md: "scaled data in [-1, 1]"):
/// RMSE over samples `range` and the outputs of 2 (y_hat - y) / (max - min of that output on the
/// training data `train_y`); outputs constant on the training data are left out, as in
/// [`open_loop_error`]. With a validation range equal to the training range this is twice the
/// range-scaled RMSE; it is our guess at the paper's BSM1 "open-loop RMSE", which the paper
/// does not define.
///
/// ```
/// use mpc_compare::pipeline::open_loop_error_unit;
/// // One output spanning [0, 4] on the training data; errors 1 and -1: 2 * 1 / 4 = 0.5.
/// let train = vec![vec![0.0], vec![4.0]];
/// let truth = vec![vec![1.0], vec![2.0]];
/// let pred = vec![vec![2.0], vec![1.0]];
/// assert!((open_loop_error_unit(&pred, &truth, &train, 0..2) - 0.5).abs() < 1e-15);
/// ```
pub fn open_loop_error_unit(
    pred: &[Vec<f64>],
    truth: &[Vec<f64>],
    train_y: &[Vec<f64>],
    range: std::ops::Range<usize>,
) -> f64 {
    range_scaled_rmse(pred, truth, train_y, range, 2.0)
}

/// Output plotted in the open-loop figure: C_C4 (alkylation), effluent S_NH (BSM1).
pub fn plotted_output(plant: &str) -> (usize, &'static str) {
    match plant {
        "alkylation" => (0, "C_C4 [mol/m³]"),
        _ => (models::bsm1::asm1::SNH, "effluent S_NH [g N/m³]"),
    }
}

/// Fit every model on the training data (cached under `dir`), predict the validation data
/// open loop, and write the table and figure into `out`. `log` receives progress lines.
#[allow(clippy::too_many_arguments)]
pub fn open_loop_study(
    plant: &dyn DynPlant,
    train: &DataSet,
    influent_train: Option<&DataSet>,
    val: &DataSet,
    models_list: &[String],
    dir: &Path,
    out: &Path,
    force: bool,
    log: impl FnMut(&str),
) -> Result<(Table, Vec<OpenLoopRow>)> {
    let settings = StudySettings::for_plant(plant)?;
    open_loop_study_with(
        plant,
        train,
        influent_train,
        val,
        models_list,
        &settings,
        (dir, out),
        force,
        log,
    )
}

/// [`open_loop_study`] with given surrogate settings (`dirs`: the cache and the output
/// directory).
#[allow(clippy::too_many_arguments)]
pub fn open_loop_study_with(
    plant: &dyn DynPlant,
    train: &DataSet,
    influent_train: Option<&DataSet>,
    val: &DataSet,
    models_list: &[String],
    settings: &StudySettings,
    (dir, out): (&Path, &Path),
    force: bool,
    mut log: impl FnMut(&str),
) -> Result<(Table, Vec<OpenLoopRow>)> {
    let mut rows = Vec::new();
    let mut preds = Vec::new();
    for m in models_list {
        // The influent-input models train on their own data.
        let data = match (crate::surrogate::influent_input(m), influent_train) {
            (true, Some(d)) => d,
            (true, None) => anyhow::bail!("model '{m}' needs the varying-influent training data"),
            (false, _) => train,
        };
        let (s, fit_seconds, cached) =
            ensure_surrogate_with(plant, data, m, settings, dir, force, |msg| {
                log(&format!("  {m}: {msg}"))
            })?;
        log(&format!(
            "{m}: {} in {fit_seconds:.2} s",
            if cached {
                "loaded from cache (fitted"
            } else {
                "fitted"
            }
        ));
        let t = Instant::now();
        let (p, failure) = match s.predict_open_loop(val) {
            Ok(p) => match p.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
                // A prediction that overflows without stopping its integrator diverged.
                Some(k) => {
                    log(&format!("{m}: open-loop prediction diverges at sample {k}"));
                    (
                        None,
                        Some(format!(
                            "the prediction is not finite from sample {k} on (diverges)"
                        )),
                    )
                }
                None => (Some(p), None),
            },
            Err(e) => {
                log(&format!("{m}: open-loop prediction failed: {e:#}"));
                (None, Some(format!("{e:#}")))
            }
        };
        rows.push(OpenLoopRow {
            model: m.clone(),
            order: s.order(),
            error: f64::NAN,
            error_unit: f64::NAN,
            paper: paper_open_loop(plant.name(), m),
            fit_seconds,
            predict_seconds: t.elapsed().as_secs_f64(),
            failure,
        });
        preds.push(p);
    }
    // Common evaluation window: skip the NN's measured past window, end where every model predicts.
    let start = settings.nn_window.n_past;
    let end = preds
        .iter()
        .flatten()
        .map(|p| p.len())
        .min()
        .unwrap_or(0)
        .min(val.len());
    for (row, p) in rows.iter_mut().zip(&preds) {
        if let Some(p) = p {
            row.error = open_loop_error(plant.name(), p, &val.y, start..end);
            let own = match crate::surrogate::influent_input(&row.model) {
                true => influent_train.unwrap_or(train),
                false => train,
            };
            row.error_unit = open_loop_error_unit(p, &val.y, &own.y, start..end);
        }
    }
    let bsm1 = plant.name() == "bsm1";
    let metric = if plant.name() == "alkylation" {
        "NRMSE"
    } else {
        "RMSE (range-scaled)"
    };
    let under = match &val.spec.influent {
        Some(i) if i.variation == 0.0 => format!(", {} influent file", i.base),
        Some(_) => ", varying influent".into(),
        None => String::new(),
    };
    let excitation = val.spec.excitation.label();
    let mut columns = vec![
        "model".into(),
        "order".into(),
        format!("{metric} ours"),
        format!("{metric} paper"),
        "ours / paper".into(),
    ];
    if bsm1 {
        columns.extend(["RMSE [-1, 1] ours".into(), "[-1, 1] / paper".into()]);
    }
    columns.push("fit time (s)".into());
    let ratio = |v: f64, p: Option<f64>| {
        p.map(|p| format!("{:.2}", v / p))
            .unwrap_or_else(|| "-".into())
    };
    let table = Table {
        title: format!(
            "Open-loop prediction error, {} (validation signal, seed {}, excitation {excitation}{under})",
            plant.name(),
            val.spec.seed
        ),
        columns,
        rows: rows
            .iter()
            .map(|r| {
                let failed = r.failure.is_some();
                let value = |v: f64| match failed {
                    true => "failed (see notes)".to_string(),
                    false => format!("{v:.4}"),
                };
                let mut row = vec![
                    r.model.clone(),
                    r.order.map(|o| o.to_string()).unwrap_or_else(|| "-".into()),
                    value(r.error),
                    r.paper
                        .map(|p| format!("{p:.3}"))
                        .unwrap_or_else(|| "-".into()),
                    ratio(r.error, r.paper),
                ];
                if bsm1 {
                    row.extend([value(r.error_unit), ratio(r.error_unit, r.paper)]);
                }
                row.push(format!("{:.2}", r.fit_seconds));
                row
            })
            .collect(),
        notes: std::iter::once(format!(
            "Samples {start}..{end} of {} ({} {} sampling); every column on this validation signal (excitation {excitation}, seed {}; training data: excitation {}, seed {}). {}",
            val.len(),
            val.spec.ts,
            plant.time_unit(),
            val.spec.seed,
            train.spec.excitation.label(),
            train.spec.seed,
            if plant.name() == "alkylation" {
                "NRMSE = sqrt(mean((y_hat - y)^2)) / y_s, y_s = 5526 (STUDY.md)."
            } else {
                "RMSE (range-scaled): of (y_hat - y) / range(y) over the 41 outputs with a non-zero range on the validation data. RMSE [-1, 1]: of 2 (y_hat - y) / range(y) with each output's range on the training data (the NN's scaling), our guess at the paper's undefined measure."
            }
        ))
        .chain(rows.iter().filter_map(|r| {
            r.failure
                .as_ref()
                .map(|f| format!("{}: the open-loop prediction failed: {f}", r.model))
        }))
        .collect(),
    };
    let stem = match &val.spec.influent {
        Some(i) => format!("open-loop-{}-{}", plant.name(), i.base),
        None => format!("open-loop-{}", plant.name()),
    };
    table.write(out, &stem)?;
    // Figure: the plotted output of every model against the plant.
    let (j, label) = plotted_output(plant.name());
    let t_unit = if plant.time_unit() == "s" {
        ("min", 1.0 / 60.0)
    } else {
        ("d", 1.0)
    };
    let time = |n: usize| {
        (0..n)
            .map(|k| k as f64 * val.spec.ts * t_unit.1)
            .collect::<Vec<_>>()
    };
    let show = end.min(if plant.name() == "alkylation" {
        600
    } else {
        960
    });
    let mut series = vec![Series {
        label: "original".into(),
        x: time(show),
        y: val.y[..show].iter().map(|r| r[j]).collect(),
        draw: Draw::Line,
    }];
    for (row, p) in rows.iter().zip(&preds) {
        let Some(p) = p else { continue };
        series.push(Series {
            label: row.model.clone(),
            x: time(show),
            y: p[..show].iter().map(|r| r[j]).collect(),
            draw: Draw::Line,
        });
    }
    let plot = Plot {
        title: format!("Open-loop responses, {} (validation signal)", plant.name()),
        x_label: format!("time [{}]", t_unit.0),
        y_label: label.into(),
        series,
        references: vec![],
    };
    if let Some(note) = crate::report::svg::write_figure(out, &stem, &plot)? {
        log(&note);
    }
    Ok((table, rows))
}
