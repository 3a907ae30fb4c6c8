//! `mpc-compare reproduce`: every table and figure of the study for one or both plants, side by
//! side with the paper's numbers, plus `report.md` (with a verdict on each of the paper's six
//! conclusions) and `manifest.json` (versions, seeds, options, machine, wall times).
//!
//! Layout of the output directory:
//! - `cache/`: data sets and surrogates (content-hashed; reused unless `--force`);
//! - `open-loop-<plant>.{md,csv,json,svg,png}`, `step-<plant>.{svg,png}`;
//! - `mpc-<plant>.{md,csv,json}`, `empc-<plant>.{md,csv,json}`;
//! - `closed-loop-<plant>-<mpc|empc>-<variable>.{svg,png}`;
//! - `runs/<plant>-<model>-<controller>.json`: every closed loop in full;
//! - `diagnostics-<plant>.{md,csv,json}`: the economic-consistency diagnostics of every
//!   surrogate on the EMPC runs ([`diagnostics`]);
//! - `report.md`, `manifest.json`.
//!
//! This module runs the plants, models and controllers; `tables`, `figures` and `report`
//! write what they produced, `verdicts` judges the paper's conclusions from it, and
//! `progress` draws the progress bars.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use models::simulate::Disturbance;
use models::DynPlant;
use serde::Serialize;

use crate::data::{DataSet, DataSpec, Excitation};
use crate::io::{write_atomic, write_json, Provenance};
use crate::pipeline::{self, OpenLoopRow};
use crate::sim::closed_loop::{self, ClosedLoopResult};
use crate::study;

pub mod diagnostics;
mod figures;
mod progress;
mod report;
pub mod scenario;
mod tables;
mod verdicts;
pub mod workers;
use figures::{closed_loop_figures, step_response_figure};
pub(crate) use progress::Progress;
use report::{write_manifest, write_report};
pub use tables::Reference;
use tables::{closed_loop_table, final_offset, run_line};
pub use verdicts::spearman;
pub use verdicts::{verdicts, Verdict};

pub const PLANTS: [&str; 2] = ["alkylation", "bsm1"];
pub const CONTROLLERS: [&str; 2] = ["mpc", "empc"];

/// What to reproduce.
#[derive(Debug, Clone)]
pub struct Options {
    pub plants: Vec<String>,
    /// Short closed loops (alkylation 4 steps, BSM1 3 steps) for a run of a few minutes.
    pub quick: bool,
    pub out: PathBuf,
    /// Regenerate data and refit surrogates even when cached.
    pub force: bool,
    /// Run the BSM1 dry-weather scenario (its own table and figures; see [`scenario`]).
    pub dry_weather: bool,
    /// Only the BSM1 dry-weather scenario (training data, surrogates, its table, figures and
    /// runs; no open-loop or constant-influent tables).
    pub dry_weather_only: bool,
    /// The dry-weather controllers' common warm-up (`--dry-warm-up`, a deviation from the
    /// benchmark protocol unless `none`).
    pub dry_warm_up: crate::sim::warm_up::WarmUp,
    /// How the dry-weather rows run: in this process or as worker processes.
    pub workers: workers::Workers,
    /// A long-horizon original-model EMPC run over the BSM1 closed loop's steps: the BSM1 EMPC
    /// table gets each row's gap to it.
    pub bsm1_reference: Option<PathBuf>,
    /// Per-step methods besides IPOPT (the reference and the tables' own columns): each adds a
    /// column group to the closed-loop tables.
    pub solvers: Vec<crate::nlp::backend::Method>,
    /// The data's excitation (`--excitation`: wide, paper, paper:A), resolved per plant by
    /// [`Excitation::for_plant`]; `None`: the study's.
    pub excitation: Option<String>,
}

impl Options {
    /// The OpenBLAS of the run's IPOPT for the reports: the `--blas` choice and, once loaded
    /// in this process, the library's build string.
    pub fn blas_text(&self) -> String {
        let choice = self.workers.blas.name();
        match casadi_ffi::blas_config() {
            Some(b) => format!("--blas {choice} ({b})"),
            None => format!("--blas {choice}"),
        }
    }

    /// The excitation of `plant`'s data sets.
    pub fn excitation(&self, plant: &str) -> Result<Excitation> {
        Excitation::for_plant(self.excitation.as_deref(), plant)
    }
}

/// Closed-loop length per plant: the study defaults ([`study::timing`]) or the quick ones.
pub fn closed_loop_steps(plant: &str, quick: bool) -> Result<usize> {
    let (_, _, full) = study::timing(plant)?;
    Ok(match (quick, plant) {
        (false, _) => full,
        (true, "alkylation") => 4,
        (true, _) => 3,
    })
}

/// The paper's per-step solve time (s) and accumulated objective: (MPC time, MPC objective,
/// EMPC time, EMPC objective), STUDY.md's tables.
pub fn paper_closed_loop(plant: &str, model: &str) -> Option<[f64; 4]> {
    Some(match (plant, model) {
        ("alkylation", "original") => [1.16, 23564.71, 0.68, -6867.40],
        ("alkylation", "tpwl-3") => [4.28, 15619.71, 0.67, -4244.25],
        ("alkylation", "tpwl-5") => [2.36, 22655.89, 0.88, -6840.55],
        ("alkylation", "pod-tpwl-3") => [0.52, 46990.54, 0.60, -3012.19],
        ("alkylation", "pod-tpwl-5") => [0.73, 48512.75, 1.39, -6825.65],
        ("alkylation", "subspace") => [0.07, 49933.00, 0.06, -6739.46],
        ("alkylation", "nn") => [0.27, 182511.67, 0.52, -5396.95],
        ("bsm1", "original") => [39.63, 1170.32, 396.07, 115862.71],
        ("bsm1", "tpwl-1") => [4.75, 3891.11, 7.06, 118614.70],
        ("bsm1", "pod-tpwl-1") => [2.46, 1403.76, 5.64, 122521.16],
        ("bsm1", "pod-tpwl-4") => [2.78, 4736.07, 23.68, 138520.05],
        ("bsm1", "pod-tpwl-5") => [2.84, 4736.07, 42.16, 138520.05],
        ("bsm1", "subspace") => [0.48, 11696.64, 6.86, 121468.84],
        ("bsm1", "nn") => [9.62, 6647.17, 12.65, 135274.59],
        _ => return None,
    })
}

/// One closed-loop row of the MPC/EMPC tables.
#[derive(Debug, Clone, Serialize)]
pub struct RunRow {
    pub plant: String,
    pub model: String,
    pub controller: String,
    pub order: Option<usize>,
    pub steps: usize,
    pub mean_solve_seconds: f64,
    pub median_solve_seconds: f64,
    pub max_solve_seconds: f64,
    pub mean_iterations: f64,
    pub objective: f64,
    pub failures: usize,
    pub build_seconds: f64,
    pub wall_seconds: f64,
    pub paper_seconds: Option<f64>,
    pub paper_objective: Option<f64>,
    /// Tracking: max over the tracked outputs of |y - y_s| / |y_s| at the last step.
    pub final_offset: Option<f64>,
    /// Set when the run could not be carried out (the rest of the row is then NaN).
    pub error: Option<String>,
    /// The same closed loop with the other per-step methods of `reproduce --solver`.
    pub solvers: Vec<SolverRun>,
}

/// One row's closed loop with another per-step method than IPOPT (`reproduce --solver`).
#[derive(Debug, Clone, Serialize)]
pub struct SolverRun {
    pub solver: String,
    /// Why the method was not run on this row (it does not apply, or its controller could not
    /// be built); the numbers are then NaN.
    pub refused: Option<String>,
    pub mean_solve_seconds: f64,
    pub median_solve_seconds: f64,
    pub objective: f64,
    /// |J - J_ipopt| / max(|J_ipopt|, 1) against the row's IPOPT loop, and whether that is
    /// within the method's tolerance ([`crate::bench::objective_tolerance`]).
    pub objective_vs_ipopt: f64,
    pub within_tolerance: bool,
    pub failures: usize,
}

/// Everything one plant produced.
#[derive(Debug, Clone, Serialize)]
pub struct PlantResult {
    pub plant: String,
    pub steps: usize,
    pub open_loop: Vec<OpenLoopRow>,
    pub runs: Vec<RunRow>,
    pub data_specs: Vec<DataSpec>,
    pub steady_state_u: Vec<f64>,
    pub steady_state_y0: f64,
    pub wall_seconds: f64,
    /// BSM1: the default PI strategy over the constant-influent closed loop's steps (a row of
    /// the EMPC table; not a model, so outside `runs`).
    pub baseline: Option<RunRow>,
    /// BSM1: the IWA assessment tables per influent scenario (constant, and dry weather when
    /// asked).
    pub scenarios: Vec<scenario::ScenarioResult>,
}

/// Run the whole reproduction. Returns the per-plant results (also written to `manifest.json`).
pub fn run(opts: &Options) -> Result<Vec<PlantResult>> {
    let started = Instant::now();
    for p in &opts.plants {
        if !PLANTS.contains(&p.as_str()) {
            bail!("unknown plant '{p}'; valid plants: {}", PLANTS.join(", "));
        }
    }
    let reference = match &opts.bsm1_reference {
        Some(p) => Some(Reference::load(p, closed_loop_steps("bsm1", opts.quick)?)?),
        None => None,
    };
    let out = &opts.out;
    std::fs::create_dir_all(out.join("runs"))
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let probe = out.join(".write-test");
    write_atomic(&probe, b"ok")
        .with_context(|| format!("output directory {} is not writable", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    let cache = out.join("cache");
    if opts.dry_weather_only {
        return scenario::dry_weather_only(opts, &cache, started);
    }
    let total: u64 = opts
        .plants
        .iter()
        .map(|p| {
            let rows = 2 * (1 + pipeline::study_models(p).len() as u64);
            let dry = if p == "bsm1" && opts.dry_weather {
                1 + rows
            } else {
                0
            };
            3 + rows + dry
        })
        .sum();
    let progress = Progress::new(total);
    let mut results = Vec::new();
    let mut diags = Vec::new();
    for name in &opts.plants {
        let (result, diag) = reproduce_plant(name, opts, &cache, &progress, reference.as_ref())?;
        results.push(result);
        diags.push(diag);
    }
    progress.overall.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    write_report(out, opts, &results, &diags, wall)?;
    write_manifest(out, opts, &results, wall)?;
    progress.line(&format!(
        "reproduce: {} plant(s) in {wall:.1} s; report {}",
        results.len(),
        out.join("report.md").display()
    ));
    Ok(results)
}

/// [`study_data_with`] with the study's excitation.
pub(crate) fn study_data(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    cache: &Path,
    validation: bool,
    force: bool,
    progress: &Progress,
) -> Result<DataSet> {
    let excitation = Excitation::study(plant.name());
    study_data_with(plant, dist, cache, validation, excitation, force, progress)
}

/// The study's training or validation data with `excitation`, cached under `cache`.
pub(crate) fn study_data_with(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    cache: &Path,
    validation: bool,
    excitation: Excitation,
    force: bool,
    progress: &Progress,
) -> Result<DataSet> {
    let spec = DataSpec::study_with(plant, validation, excitation)?;
    let kind = if validation { "validation" } else { "training" };
    let bar = progress.run_bar(spec.samples, format!("{} {kind} data", plant.name()));
    let t = Instant::now();
    let (ds, cached) = pipeline::ensure_data(plant, dist, &spec, cache, force, |k, _| {
        bar.set_position(k as u64)
    })?;
    bar.finish_and_clear();
    progress.line(&pipeline::data_summary(
        plant.name(),
        kind,
        &ds,
        cached,
        t.elapsed().as_secs_f64(),
    ));
    Ok(ds)
}

fn reproduce_plant(
    name: &str,
    opts: &Options,
    cache: &Path,
    progress: &Progress,
    reference: Option<&Reference>,
) -> Result<(PlantResult, diagnostics::PlantDiagnostics)> {
    let started = Instant::now();
    let out = &opts.out;
    let plant = models::plant_by_name(name)?;
    let plant = plant.as_ref();
    let dist = crate::sim::open_loop::disturbance(plant, None)?;
    let excitation = opts.excitation(name)?;
    let train = study_data_with(
        plant,
        dist.as_ref(),
        cache,
        false,
        excitation,
        opts.force,
        progress,
    )?;
    let val = study_data_with(
        plant,
        dist.as_ref(),
        cache,
        true,
        excitation,
        opts.force,
        progress,
    )?;
    progress.task_done();
    let models: Vec<String> = pipeline::study_models(name)
        .iter()
        .map(|s| s.to_string())
        .collect();
    let (_, open_loop) = pipeline::open_loop_study(
        plant,
        &train,
        None,
        &val,
        &models,
        cache,
        out,
        opts.force,
        |m| {
            // Per-epoch NN training lines would drown the summary; the fit time is reported.
            if !m.contains(": epoch ") {
                progress.line(&format!("{name} {m}"))
            }
        },
    )?;
    progress.task_done();
    step_response_figure(plant, dist.as_ref(), &val.spec, &models, &train, cache, out)?;
    progress.task_done();
    let ss = study::steady_state(name)?;
    progress.line(&format!(
        "{name} economic steady state: u_s = {:?} ({}, {} iterations)",
        ss.u.iter()
            .map(|v| (v * 1e4).round() / 1e4)
            .collect::<Vec<_>>(),
        ss.status,
        ss.iterations
    ));
    let steps = closed_loop_steps(name, opts.quick)?;
    let mut runs = Vec::new();
    let mut trajectories: Vec<(String, String, ClosedLoopResult)> = Vec::new();
    let all_models: Vec<String> = std::iter::once("original".to_string())
        .chain(models.iter().cloned())
        .collect();
    for ctrl in CONTROLLERS {
        for model in &all_models {
            let bar = progress.run_bar(steps, format!("{name} {model} {ctrl}"));
            let t = Instant::now();
            let outcome = run_one(
                plant,
                dist.as_ref(),
                model,
                ctrl,
                steps,
                &ss,
                &train,
                cache,
                crate::nlp::backend::Method::Ipopt,
                |k| bar.set_position(k as u64),
            );
            bar.finish_and_clear();
            let order = if model == "original" {
                Some(plant.nx())
            } else {
                open_loop
                    .iter()
                    .find(|r| &r.model == model)
                    .and_then(|r| r.order)
            };
            let paper = paper_closed_loop(name, model);
            let (pt, po) = match (paper, ctrl) {
                (Some(p), "mpc") => (Some(p[0]), Some(p[1])),
                (Some(p), _) => (Some(p[2]), Some(p[3])),
                _ => (None, None),
            };
            let mut row = match outcome {
                Ok(res) => {
                    let path = out.join("runs").join(format!("{name}-{model}-{ctrl}.json"));
                    write_json(
                        &path,
                        &serde_json::json!({
                            "schema": "mpc-compare/closed-loop/v1",
                            "provenance": Provenance::collect(),
                            "plant": name, "model": model, "controller": ctrl,
                            "steady_state": ss,
                            "input_names": plant.input_names(),
                            "output_names": plant.output_names(),
                            "result": res,
                        }),
                    )?;
                    let row = RunRow {
                        plant: name.into(),
                        model: model.clone(),
                        controller: ctrl.into(),
                        order,
                        steps: res.steps.len(),
                        mean_solve_seconds: res.mean_solve_seconds,
                        median_solve_seconds: median(
                            res.steps.iter().map(|s| s.outcome.solve_seconds).collect(),
                        ),
                        max_solve_seconds: res.max_solve_seconds,
                        mean_iterations: res.mean_iterations,
                        objective: res.accumulated_objective,
                        failures: res.failures,
                        build_seconds: res.build_seconds,
                        wall_seconds: t.elapsed().as_secs_f64(),
                        paper_seconds: pt,
                        paper_objective: po,
                        final_offset: (ctrl == "mpc")
                            .then(|| final_offset(name, &ss, &res))
                            .flatten(),
                        error: None,
                        solvers: vec![],
                    };
                    trajectories.push((model.clone(), ctrl.to_string(), res));
                    row
                }
                Err(e) => RunRow {
                    plant: name.into(),
                    model: model.clone(),
                    controller: ctrl.into(),
                    order,
                    steps: 0,
                    mean_solve_seconds: f64::NAN,
                    median_solve_seconds: f64::NAN,
                    max_solve_seconds: f64::NAN,
                    mean_iterations: f64::NAN,
                    objective: f64::NAN,
                    failures: 0,
                    build_seconds: f64::NAN,
                    wall_seconds: t.elapsed().as_secs_f64(),
                    paper_seconds: pt,
                    paper_objective: po,
                    final_offset: None,
                    error: Some(format!("{e:#}")),
                    solvers: vec![],
                },
            };
            for &method in &opts.solvers {
                let bar =
                    progress.run_bar(steps, format!("{name} {model} {ctrl} {}", method.name()));
                let run = solver_run(method, model, row.objective, || {
                    run_one(
                        plant,
                        dist.as_ref(),
                        model,
                        ctrl,
                        steps,
                        &ss,
                        &train,
                        cache,
                        method,
                        |k| bar.set_position(k as u64),
                    )
                });
                bar.finish_and_clear();
                progress.line(&format!(
                    "{name} {model} {ctrl} {}: {}",
                    method.name(),
                    match &run.refused {
                        Some(why) => format!("not run: {why}"),
                        None => format!(
                            "mean solve {:.4} s, objective {:.2} ({:.1e} from IPOPT's), {} failures",
                            run.mean_solve_seconds, run.objective, run.objective_vs_ipopt, run.failures
                        ),
                    }
                ));
                row.solvers.push(run);
            }
            progress.line(&run_line(&row));
            runs.push(row);
            progress.task_done();
        }
    }
    let mut scenarios = Vec::new();
    let mut baseline = None;
    if name == "bsm1" {
        let constant = scenario::constant(plant, &trajectories, steps, out)?;
        baseline = constant.row("pi", "-").map(|pi| RunRow {
            plant: name.into(),
            model: "PI (default strategy)".into(),
            controller: "pi".into(),
            order: None,
            steps: pi.steps,
            mean_solve_seconds: f64::NAN,
            median_solve_seconds: f64::NAN,
            max_solve_seconds: f64::NAN,
            mean_iterations: f64::NAN,
            objective: pi.economic_cost,
            failures: 0,
            build_seconds: f64::NAN,
            wall_seconds: pi.wall_seconds,
            paper_seconds: None,
            paper_objective: None,
            final_offset: None,
            error: None,
            solvers: vec![],
        });
        scenarios.push(constant);
        if opts.dry_weather {
            scenarios.push(scenario::dry_weather(
                plant,
                &models,
                &ss,
                Some(&train),
                cache,
                out,
                scenario::dry_weather_steps(opts.quick),
                &opts.workers,
                opts.dry_warm_up,
                progress,
            )?);
        }
    }
    for ctrl in CONTROLLERS {
        let mut rows: Vec<&RunRow> = runs.iter().filter(|r| r.controller == ctrl).collect();
        if ctrl == "empc" {
            rows.extend(baseline.as_ref());
        }
        let reference = reference.filter(|_| name == "bsm1" && ctrl == "empc");
        closed_loop_table(name, ctrl, steps, &rows, reference)
            .write(out, &format!("{ctrl}-{name}"))?;
        closed_loop_figures(plant, &ss, ctrl, &trajectories, out)?;
    }
    let diag = diagnostics::run(
        plant,
        &models,
        &train,
        cache,
        &trajectories,
        &open_loop,
        out,
        |m| progress.line(m),
    )?;
    progress.line(&format!(
        "{name} diagnostics: {} surrogates in {:.1} s",
        diag.rows.len(),
        diag.seconds
    ));
    let result = PlantResult {
        plant: name.into(),
        steps,
        open_loop,
        runs,
        data_specs: vec![train.spec.clone(), val.spec.clone()],
        steady_state_u: ss.u.clone(),
        steady_state_y0: ss.y[0],
        wall_seconds: started.elapsed().as_secs_f64(),
        baseline,
        scenarios,
    };
    Ok((result, diag))
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn run_one(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    model: &str,
    ctrl: &str,
    steps: usize,
    ss: &crate::nlp::steady_state::SteadyState,
    train: &DataSet,
    cache: &Path,
    method: crate::nlp::backend::Method,
    mut on_step: impl FnMut(usize),
) -> Result<ClosedLoopResult> {
    let mut setup = study::setup(
        plant,
        dist,
        model,
        ctrl,
        Some(steps),
        ss,
        Some(train),
        cache,
    )?;
    setup.options.solver = method;
    closed_loop::run(setup, |k, _, _| on_step(k))
}

/// A row's closed loop with `method`: refused (with the reason, never fatal) when the method
/// does not apply to the model or its run fails; otherwise its times, objective (against
/// IPOPT's `ipopt_objective` on the same row) and failures.
pub(crate) fn solver_run(
    method: crate::nlp::backend::Method,
    model: &str,
    ipopt_objective: f64,
    run: impl FnOnce() -> Result<ClosedLoopResult>,
) -> SolverRun {
    let refused = |why: String| SolverRun {
        solver: method.name().into(),
        refused: Some(why.lines().next().unwrap_or("").to_string()),
        mean_solve_seconds: f64::NAN,
        median_solve_seconds: f64::NAN,
        objective: f64::NAN,
        objective_vs_ipopt: f64::NAN,
        within_tolerance: false,
        failures: 0,
    };
    if let Err(e) = method.check_model(model) {
        return refused(format!("{e:#}"));
    }
    match run() {
        Err(e) => refused(format!("{e:#}")),
        Ok(res) => {
            let rel = (res.accumulated_objective - ipopt_objective).abs()
                / ipopt_objective.abs().max(1.0);
            SolverRun {
                solver: method.name().into(),
                refused: None,
                mean_solve_seconds: res.mean_solve_seconds,
                median_solve_seconds: median(
                    res.steps.iter().map(|s| s.outcome.solve_seconds).collect(),
                ),
                objective: res.accumulated_objective,
                objective_vs_ipopt: rel,
                within_tolerance: rel <= crate::bench::objective_tolerance(method),
                failures: res.failures,
            }
        }
    }
}

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

pub(crate) fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "-".into())
}
