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
//! - `report.md`, `manifest.json`.
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use models::simulate::Disturbance;
use models::DynPlant;
use serde::Serialize;

use crate::data::{DataSet, DataSpec};
use crate::io::{write_atomic, write_json, Provenance};
use crate::pipeline::{self, OpenLoopRow};
use crate::report::svg::{write_figure, Plot, Series};
use crate::report::table::Table;
use crate::sim::closed_loop::{self, ClosedLoopResult};
use crate::study;

mod verdicts;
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
}

/// Progress: an overall bar and a bar per closed loop on a terminal, plain lines otherwise.
pub(crate) struct Progress {
    multi: MultiProgress,
    pub(crate) overall: ProgressBar,
    tty: bool,
}

impl Progress {
    pub(crate) fn new(total: u64) -> Self {
        let tty = std::io::stderr().is_terminal();
        let multi = MultiProgress::new();
        let overall = if tty {
            let b = multi.add(ProgressBar::new(total));
            b.set_style(
                ProgressStyle::with_template("reproduce [{bar:40}] {pos}/{len} tasks, {elapsed}")
                    .expect("valid template"),
            );
            b
        } else {
            ProgressBar::hidden()
        };
        Progress {
            multi,
            overall,
            tty,
        }
    }
    pub(crate) fn line(&self, msg: &str) {
        if self.tty {
            let _ = self.multi.println(msg);
        } else {
            eprintln!("{msg}");
        }
    }
    pub(crate) fn task_done(&self) {
        self.overall.inc(1);
    }
    pub(crate) fn run_bar(&self, steps: usize, msg: String) -> ProgressBar {
        if !self.tty {
            return ProgressBar::hidden();
        }
        let b = self
            .multi
            .insert_before(&self.overall, ProgressBar::new(steps as u64));
        b.set_style(
            ProgressStyle::with_template("  {msg} [{bar:30}] {pos}/{len} steps")
                .expect("valid template"),
        );
        b.set_message(msg);
        b
    }
}

/// Run the whole reproduction. Returns the per-plant results (also written to `manifest.json`).
pub fn run(opts: &Options) -> Result<Vec<PlantResult>> {
    let started = Instant::now();
    for p in &opts.plants {
        if !PLANTS.contains(&p.as_str()) {
            bail!("unknown plant '{p}'; valid plants: {}", PLANTS.join(", "));
        }
    }
    let out = &opts.out;
    std::fs::create_dir_all(out.join("runs"))
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let probe = out.join(".write-test");
    write_atomic(&probe, b"ok")
        .with_context(|| format!("output directory {} is not writable", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    let cache = out.join("cache");
    let total: u64 = opts
        .plants
        .iter()
        .map(|p| 3 + 2 * (1 + pipeline::study_models(p).len() as u64))
        .sum();
    let progress = Progress::new(total);
    let mut results = Vec::new();
    for name in &opts.plants {
        results.push(reproduce_plant(name, opts, &cache, &progress)?);
    }
    progress.overall.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    write_report(out, opts, &results, wall)?;
    write_manifest(out, opts, &results, wall)?;
    progress.line(&format!(
        "reproduce: {} plant(s) in {wall:.1} s; report {}",
        results.len(),
        out.join("report.md").display()
    ));
    Ok(results)
}

pub(crate) fn study_data(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    cache: &Path,
    validation: bool,
    force: bool,
    progress: &Progress,
) -> Result<DataSet> {
    let spec = DataSpec::study(plant, validation)?;
    let kind = if validation { "validation" } else { "training" };
    let bar = progress.run_bar(spec.samples, format!("{} {kind} data", plant.name()));
    let t = Instant::now();
    let (ds, cached) = pipeline::ensure_data(plant, dist, &spec, cache, force, |k, _| {
        bar.set_position(k as u64)
    })?;
    bar.finish_and_clear();
    progress.line(&format!(
        "{} {kind} data: {} samples, seed {}, {} ({:.1} s)",
        plant.name(),
        ds.len(),
        ds.spec.seed,
        if cached { "cached" } else { "simulated" },
        t.elapsed().as_secs_f64()
    ));
    Ok(ds)
}

fn reproduce_plant(
    name: &str,
    opts: &Options,
    cache: &Path,
    progress: &Progress,
) -> Result<PlantResult> {
    let started = Instant::now();
    let out = &opts.out;
    let plant = models::plant_by_name(name)?;
    let plant = plant.as_ref();
    let dist = crate::sim::open_loop::disturbance(plant, None)?;
    let train = study_data(plant, dist.as_ref(), cache, false, opts.force, progress)?;
    let val = study_data(plant, dist.as_ref(), cache, true, opts.force, progress)?;
    progress.task_done();
    let models: Vec<String> = pipeline::study_models(name)
        .iter()
        .map(|s| s.to_string())
        .collect();
    let (_, open_loop) =
        pipeline::open_loop_study(plant, &train, &val, &models, cache, out, opts.force, |m| {
            // Per-epoch NN training lines would drown the summary; the fit time is reported.
            if !m.contains(": epoch ") {
                progress.line(&format!("{name} {m}"))
            }
        })?;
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
            let row = match outcome {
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
                },
            };
            progress.line(&run_line(&row));
            runs.push(row);
            progress.task_done();
        }
    }
    for ctrl in CONTROLLERS {
        let rows: Vec<&RunRow> = runs.iter().filter(|r| r.controller == ctrl).collect();
        closed_loop_table(name, ctrl, steps, &rows).write(out, &format!("{ctrl}-{name}"))?;
        closed_loop_figures(plant, &ss, ctrl, &trajectories, out)?;
    }
    Ok(PlantResult {
        plant: name.into(),
        steps,
        open_loop,
        runs,
        data_specs: vec![train.spec.clone(), val.spec.clone()],
        steady_state_u: ss.u.clone(),
        steady_state_y0: ss.y[0],
        wall_seconds: started.elapsed().as_secs_f64(),
    })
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
    mut on_step: impl FnMut(usize),
) -> Result<ClosedLoopResult> {
    let setup = study::setup(
        plant,
        dist,
        model,
        ctrl,
        Some(steps),
        ss,
        Some(train),
        cache,
    )?;
    closed_loop::run(setup, |k, _, _| on_step(k))
}

fn run_line(r: &RunRow) -> String {
    match &r.error {
        Some(e) => format!("{} {} {}: ERROR {e}", r.plant, r.model, r.controller),
        None => format!(
            "{} {} {}: {} steps, mean solve {:.3} s (paper {}), objective {:.2}, {} failures, build {:.2} s",
            r.plant,
            r.model,
            r.controller,
            r.steps,
            r.mean_solve_seconds,
            r.paper_seconds
                .map(|v| format!("{v} s"))
                .unwrap_or_else(|| "-".into()),
            r.objective,
            r.failures,
            r.build_seconds
        ),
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

/// Tracked outputs of the study's tracking MPC.
fn tracked_outputs(plant: &str) -> Vec<usize> {
    match plant {
        "alkylation" => vec![0],
        _ => vec![
            models::bsm1::out::REACTOR_XS,
            models::bsm1::out::REACTOR_XS + 1,
        ],
    }
}

fn final_offset(
    plant: &str,
    ss: &crate::nlp::steady_state::SteadyState,
    res: &ClosedLoopResult,
) -> Option<f64> {
    let last = res.steps.last()?;
    tracked_outputs(plant)
        .iter()
        .map(|&i| ((last.y[i] - ss.y[i]) / ss.y[i].abs().max(1e-12)).abs())
        .reduce(f64::max)
}

pub(crate) fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "-".into())
}

fn closed_loop_table(plant: &str, ctrl: &str, steps: usize, rows: &[&RunRow]) -> Table {
    let what = if ctrl == "mpc" {
        "Tracking MPC"
    } else {
        "Economic MPC"
    };
    Table {
        title: format!("{what}, {plant} ({steps} closed-loop steps)"),
        columns: [
            "model",
            "order",
            "mean solve ours (s)",
            "paper (s)",
            "speed-up (paper / ours)",
            "median (s)",
            "max (s)",
            "mean iterations",
            "objective ours",
            "objective paper",
            "relative difference",
            "failures",
            "build (s)",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows: rows
            .iter()
            .map(|r| {
                if let Some(e) = &r.error {
                    let mut v = vec![r.model.clone(), fmt_opt(r.order.map(|o| o as f64), 0)];
                    v.push(format!("error: {}", e.lines().next().unwrap_or("")));
                    v.extend(std::iter::repeat_n("-".to_string(), 10));
                    return v;
                }
                vec![
                    r.model.clone(),
                    r.order.map(|o| o.to_string()).unwrap_or_else(|| "-".into()),
                    format!("{:.4}", r.mean_solve_seconds),
                    fmt_opt(r.paper_seconds, 2),
                    fmt_opt(r.paper_seconds.map(|p| p / r.mean_solve_seconds), 1),
                    format!("{:.4}", r.median_solve_seconds),
                    format!("{:.4}", r.max_solve_seconds),
                    format!("{:.1}", r.mean_iterations),
                    format!("{:.2}", r.objective),
                    fmt_opt(r.paper_objective, 2),
                    fmt_opt(
                        r.paper_objective
                            .map(|p| (r.objective - p) / p.abs().max(1e-12)),
                        3,
                    ),
                    r.failures.to_string(),
                    format!("{:.2}", r.build_seconds),
                ]
            })
            .collect(),
        notes: vec![format!(
            "Objective: the controller's stage cost accumulated on the original plant's sampled \
             trajectory over {steps} steps. The paper does not state its closed-loop length, so \
             objectives compare in ranking rather than in value; times are per-step IPOPT wall \
             times (paper: Python, MPCTools/CasADi + IPOPT on its machine; ours: this machine, \
             OMP_NUM_THREADS={}). Failures: IPOPT steps that did not succeed (the fallback \
             input was applied).",
            std::env::var("OMP_NUM_THREADS").unwrap_or_else(|_| "unset".into())
        )],
    }
}

/// Time axis of the figures: (label, factor from model time units).
fn time_axis(plant: &dyn DynPlant) -> (&'static str, f64) {
    if plant.time_unit() == "s" {
        ("time [min]", 1.0 / 60.0)
    } else {
        ("time [h]", 24.0)
    }
}

/// Response of the plant and every surrogate to a step of the first input from the nominal
/// steady state (after the NN's past window of held input).
#[allow(clippy::too_many_arguments)]
fn step_response_figure(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    base: &DataSpec,
    models: &[String],
    train: &DataSet,
    cache: &Path,
    out: &Path,
) -> Result<()> {
    let settings = crate::surrogate::StudySettings::for_plant(plant)?;
    let hold = settings.nn_window.n_past + 1;
    let after = match plant.name() {
        "alkylation" => 60,
        _ => 96,
    };
    let (lo, hi) = plant.input_bounds();
    let u0 = plant.nominal().u;
    let (j, step) = match plant.name() {
        // uQ5 (the study's plotted input) by +20 % of its range.
        "alkylation" => (4, 0.2 * (hi[4] - lo[4])),
        // KLa5 by +20 % of its range.
        _ => (0, 0.2 * (hi[0] - lo[0])),
    };
    let mut u1 = u0.clone();
    u1[j] = (u1[j] + step).min(hi[j]);
    let mut spec = base.clone();
    spec.samples = hold + after;
    spec.seed = 0;
    let u: Vec<Vec<f64>> = (0..spec.samples)
        .map(|k| if k < hold { u0.clone() } else { u1.clone() })
        .collect();
    let data = DataSet::simulate_inputs(plant, dist, &spec, u, |_, _| {})?;
    let (yi, label) = pipeline::plotted_output(plant.name());
    let (tl, tf) = time_axis(plant);
    let time: Vec<f64> = (0..data.len())
        .map(|k| (k as f64 - hold as f64) * spec.ts * tf)
        .collect();
    let mut series = vec![Series {
        label: "original".into(),
        x: time.clone(),
        y: data.y.iter().map(|r| r[yi]).collect(),
    }];
    for m in models {
        let (s, _, _) = pipeline::ensure_surrogate(plant, train, m, cache, false, |_| {})?;
        let p = s.predict_open_loop(&data)?;
        series.push(Series {
            label: m.clone(),
            x: time[..p.len()].to_vec(),
            y: p.iter().map(|r| r[yi]).collect(),
        });
    }
    let plot = Plot {
        title: format!(
            "Step responses, {}: {} +{:.3} at t = 0",
            plant.name(),
            plant.input_names()[j],
            step
        ),
        x_label: tl.into(),
        y_label: label.into(),
        series,
        references: vec![],
    };
    write_figure(out, &format!("step-{}", plant.name()), &plot)?;
    Ok(())
}

/// Closed-loop trajectories of every model for one controller.
fn closed_loop_figures(
    plant: &dyn DynPlant,
    ss: &crate::nlp::steady_state::SteadyState,
    ctrl: &str,
    runs: &[(String, String, ClosedLoopResult)],
    out: &Path,
) -> Result<()> {
    let (tl, tf) = time_axis(plant);
    let name = plant.name();
    let runs: Vec<&(String, String, ClosedLoopResult)> =
        runs.iter().filter(|r| r.1 == ctrl).collect();
    type Getter = Box<dyn Fn(&[f64], &[f64]) -> f64>;
    let vars: Vec<(&str, String, Getter, Option<f64>)> = match name {
        "alkylation" => vec![
            (
                "cc4",
                "C_C4 [mol/m^3]".to_string(),
                Box::new(|y: &[f64], _: &[f64]| y[0]),
                Some(ss.y[0]),
            ),
            (
                "uq5",
                "uQ5 (normalised)".to_string(),
                Box::new(|_: &[f64], u: &[f64]| u[4]),
                Some(ss.u[4]),
            ),
        ],
        _ => {
            let qe = models::bsm1::CONSTANT_INFLUENT[13] - models::bsm1::QW;
            let xs = models::bsm1::out::REACTOR_XS;
            vec![
                (
                    "xs1",
                    "X_S in reactor 1 [g COD/m^3]".to_string(),
                    Box::new(move |y: &[f64], _: &[f64]| y[xs]),
                    Some(ss.y[xs]),
                ),
                (
                    "qa",
                    "Qa [m^3/d]".to_string(),
                    Box::new(|_: &[f64], u: &[f64]| u[1]),
                    Some(ss.u[1]),
                ),
                (
                    "kla5",
                    "KLa5 [1/d]".to_string(),
                    Box::new(|_: &[f64], u: &[f64]| u[0]),
                    Some(ss.u[0]),
                ),
                (
                    "eq",
                    "EQ rate [kg PU/d]".to_string(),
                    Box::new(move |y: &[f64], _: &[f64]| models::bsm1::indices::eq_rate(y, qe)),
                    None,
                ),
            ]
        }
    };
    for (stem, label, get, reference) in vars {
        let series = runs
            .iter()
            .map(|(model, _, res)| Series {
                label: model.clone(),
                x: res.steps.iter().map(|s| s.t * tf).collect(),
                y: res.steps.iter().map(|s| get(&s.y, &s.u)).collect(),
            })
            .collect();
        let plot = Plot {
            title: format!(
                "{} closed loop, {name}",
                if ctrl == "mpc" {
                    "Tracking MPC"
                } else {
                    "Economic MPC"
                }
            ),
            x_label: tl.into(),
            y_label: label,
            series,
            references: reference
                .map(|v| vec![("steady-state optimum".to_string(), v)])
                .unwrap_or_default(),
        };
        write_figure(out, &format!("closed-loop-{name}-{ctrl}-{stem}"), &plot)?;
    }
    Ok(())
}

fn figure_link(out: &Path, stem: &str) -> String {
    let png = format!("{stem}.png");
    if out.join(&png).exists() {
        format!("![{stem}]({png})\n")
    } else {
        format!("![{stem}]({stem}.svg)\n")
    }
}

fn write_report(out: &Path, opts: &Options, results: &[PlantResult], wall: f64) -> Result<()> {
    let prov = Provenance::collect();
    let mut s = String::new();
    s += "# mpc-compare: reproduction of the study\n\n";
    s += &format!(
        "Generated by `{}` in {wall:.1} s on {} {} ({} CPUs, OMP_NUM_THREADS={}); mpc-compare {}, CasADi {}, IPOPT {}.{}\n\n",
        prov.command.join(" "),
        prov.machine.os,
        prov.machine.arch,
        prov.machine.cpus,
        prov.machine.omp_num_threads.clone().unwrap_or_else(|| "unset".into()),
        prov.tool_version,
        prov.casadi_version,
        prov.ipopt_version,
        if opts.quick {
            " **Quick mode**: short closed loops; times and objectives are indicative only."
        } else {
            ""
        }
    );
    s += "Our values stand beside the paper's (STUDY.md). Speed-up = paper's per-step time / ours. \
          Settings, defaults and the choices where the paper is silent are documented in the README.\n\n";
    s += "## The paper's conclusions\n\n| conclusion | verdict | why |\n|---|---|---|\n";
    for v in verdicts(results) {
        s += &format!(
            "| {} | **{}** | {} |\n",
            v.conclusion,
            v.verdict,
            v.why.replace('|', "/")
        );
    }
    s += "\n";
    for p in results {
        s += &format!("## {}\n\n", p.plant);
        let stem = format!("open-loop-{}", p.plant);
        s += &std::fs::read_to_string(out.join(format!("{stem}.md")))
            .with_context(|| format!("reading {stem}.md"))?;
        s += "\n";
        s += &figure_link(out, &stem);
        s += "\n";
        s += &figure_link(out, &format!("step-{}", p.plant));
        s += "\n";
        for ctrl in CONTROLLERS {
            let stem = format!("{ctrl}-{}", p.plant);
            s += &std::fs::read_to_string(out.join(format!("{stem}.md")))
                .with_context(|| format!("reading {stem}.md"))?;
            s += "\n";
            let vars: &[&str] = if p.plant == "alkylation" {
                &["cc4", "uq5"]
            } else {
                &["xs1", "qa", "kla5", "eq"]
            };
            for var in vars {
                s += &figure_link(out, &format!("closed-loop-{}-{ctrl}-{var}", p.plant));
            }
            s += "\n";
        }
    }
    write_atomic(&out.join("report.md"), s.as_bytes())
}

fn write_manifest(out: &Path, opts: &Options, results: &[PlantResult], wall: f64) -> Result<()> {
    let controller_options = crate::nlp::controller::ControllerOptions::new(0);
    let plants: Vec<serde_json::Value> = results
        .iter()
        .map(|p| {
            let (ts, horizon, _) = study::timing(&p.plant).unwrap_or((f64::NAN, 0, 0));
            serde_json::json!({
                "plant": p.plant,
                "sampling_time": ts,
                "horizon": horizon,
                "collocation_degree": study::collocation_degree(&p.plant),
                "closed_loop_steps": p.steps,
                "data": p.data_specs.iter().map(|s| serde_json::json!({
                    "seed": s.seed, "samples": s.samples, "spec_hash": s.hash(),
                })).collect::<Vec<_>>(),
                "steady_state_u": p.steady_state_u,
                "wall_seconds": p.wall_seconds,
                "open_loop": p.open_loop,
                "runs": p.runs,
            })
        })
        .collect();
    let mut files: Vec<String> = std::fs::read_dir(out)?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    files.push("manifest.json".into());
    files.sort();
    write_json(
        &out.join("manifest.json"),
        &serde_json::json!({
            "schema": "mpc-compare/reproduce-manifest/v1",
            "provenance": Provenance::collect(),
            "quick": opts.quick,
            "force": opts.force,
            "fit_version": pipeline::FIT_VERSION,
            "controller_options": controller_options,
            "wall_seconds": wall,
            "plants": plants,
            "files": files,
        }),
    )
}
