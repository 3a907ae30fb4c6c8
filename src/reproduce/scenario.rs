//! The BSM1 scenario tables: the IWA assessment of every closed loop (PI, every model x
//! controller) on one influent, and their figures (S_NH,e and N_tot,e with the limits, KLa5 and
//! Qa as steps).
//!
//! - `constant`: the constant-influent runs of the MPC/EMPC tables, assessed over the whole
//!   run, with the PI strategy from the same start over the same steps;
//! - `dry`: the IWA dry-weather file, 14 days (672 steps of 30 min), every row from the
//!   nominal steady state ([`study::dynamic_influent_start`]), assessed over days 7-14. The
//!   original model's NLP and the surrogates take the influent with the perfect forecast, the
//!   surrogates as their influent-input variants (`<model>-influent`, identified on the
//!   varying-influent training data; [`study::influent_use`]).
use std::path::Path;
use std::time::Instant;

use crate::sim::warm_up::WarmUp;
use anyhow::{Context, Result};
use models::bsm1::assessment::{Assessment, Quantity, LIMITS};
use models::bsm1::influent::Influent;
use models::bsm1::pi::PiParams;
use models::DynPlant;
use serde::Serialize;

use super::workers::{run_rows, RowJob, Workers};
use super::{fmt_opt, median, Progress};
use crate::data::DataSet;
use crate::io::{write_json, Provenance};
use crate::nlp::steady_state::SteadyState;
use crate::report::svg::{write_figure, Draw, Level, Plot, Series};
use crate::report::table::Table;
use crate::sim::closed_loop::{self, ClosedLoopResult};
use crate::sim::forecast::Forecast;
use crate::study::{self, InfluentUse};
use crate::surrogate::disturbance::EstimatorKind;

/// One row of a scenario table.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioRow {
    /// "pi" for the PI strategy.
    pub controller: String,
    /// The prediction model ("-" for PI).
    pub model: String,
    pub steps: usize,
    /// sum_k l_e(y_k, u_k) = EQ + OCI rates on the plant's samples (every row, whatever its
    /// controller minimises).
    pub economic_cost: f64,
    pub median_solve_seconds: f64,
    pub failures: usize,
    pub wall_seconds: f64,
    pub assessment: Option<Assessment>,
    /// Mean applied KLa5 (1/d) and Qa (m3/d) over the steps.
    pub mean_inputs: Vec<f64>,
    /// The influent is not in the model (surrogates on a dynamic influent).
    pub blind: bool,
    pub error: Option<String>,
}

/// A scenario's rows.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioResult {
    pub influent: String,
    pub steps: usize,
    /// The controllers' common warm-up (dry weather, `--dry-warm-up`; a deviation from the
    /// benchmark protocol when not `none`): the controller rows then run `controller_steps`
    /// steps from its end, the PI row is unchanged.
    pub warm_up: WarmUp,
    pub controller_steps: usize,
    /// The controller rows' assessment window (the PI row's is `window_days`).
    pub controller_window_days: (f64, f64),
    pub window_days: (f64, f64),
    pub rows: Vec<ScenarioRow>,
    pub wall_seconds: f64,
}

impl ScenarioResult {
    /// The row of `controller` with `model`, if it ran.
    pub fn row(&self, controller: &str, model: &str) -> Option<&ScenarioRow> {
        self.rows
            .iter()
            .find(|r| r.controller == controller && r.model == model && r.error.is_none())
    }
}

/// Samples of one row for the figures: (label, t, outputs, inputs) with the end sample.
pub(super) struct Trace {
    label: String,
    t: Vec<f64>,
    y: Vec<Vec<f64>>,
    u: Vec<Vec<f64>>,
}

/// Steps and window of a dry-weather run: the whole file (672 steps), or 6 steps in quick mode.
pub fn dry_weather_steps(quick: bool) -> usize {
    if quick {
        6
    } else {
        672
    }
}

/// The row of an MPC run.
pub(super) fn mpc_row(
    plant: &dyn DynPlant,
    dist: &Influent,
    model: &str,
    ctrl: &str,
    res: &ClosedLoopResult,
    window: (f64, f64),
    wall: f64,
    blind: bool,
) -> Result<(ScenarioRow, Trace)> {
    let (ts, _, _) = study::timing("bsm1")?;
    let mut cost = 0.0;
    for s in &res.steps {
        cost += plant.stage_cost_f64(&s.y, &s.u)?;
    }
    let assessment = study::assessment(plant, res, dist, window)?;
    let last = res.steps.last().expect("runs have steps");
    let mut t: Vec<f64> = res.steps.iter().map(|s| s.t).collect();
    t.push(last.t + ts);
    let mut y: Vec<Vec<f64>> = res.steps.iter().map(|s| s.y.clone()).collect();
    y.push(plant.output_f64(
        res.x.last().expect("end state"),
        &last.u,
        &dist.at(last.t + ts),
    )?);
    let row = ScenarioRow {
        controller: ctrl.into(),
        model: model.into(),
        steps: res.steps.len(),
        economic_cost: cost,
        median_solve_seconds: median(res.steps.iter().map(|s| s.outcome.solve_seconds).collect()),
        failures: res.failures,
        wall_seconds: wall,
        assessment,
        mean_inputs: mean_inputs(res.steps.iter().map(|s| s.u.as_slice())),
        blind,
        error: None,
    };
    let trace = Trace {
        label: format!("{model} {ctrl}"),
        t,
        y,
        u: res.steps.iter().map(|s| s.u.clone()).collect(),
    };
    Ok((row, trace))
}

/// The PI strategy (benchmark settings, KLa5 in the study's box [0, 240] so PI and the MPCs
/// share one input box) from `x0` over `steps` on `dist`.
pub(super) fn pi_row(
    plant: &dyn DynPlant,
    dist: &Influent,
    x0: &[f64],
    steps: usize,
    window: (f64, f64),
) -> Result<(ScenarioRow, Trace)> {
    let (ts, _, _) = study::timing("bsm1")?;
    let res = crate::sim::pi::run(&PiParams::study_box(), plant, dist, x0, ts, steps)?;
    let assessment = study::assess_samples(&res.samples(), dist, window)?;
    let all: Vec<&crate::sim::pi::PiStep> =
        res.steps.iter().chain(std::iter::once(&res.end)).collect();
    let row = ScenarioRow {
        controller: "pi".into(),
        model: "-".into(),
        steps,
        economic_cost: res.accumulated_objective,
        median_solve_seconds: f64::NAN,
        failures: 0,
        wall_seconds: res.wall_seconds,
        assessment: Some(assessment),
        mean_inputs: mean_inputs(res.steps.iter().map(|s| s.u.as_slice())),
        blind: false,
        error: None,
    };
    let trace = Trace {
        label: "PI".into(),
        t: all.iter().map(|s| s.t).collect(),
        y: all.iter().map(|s| s.y.clone()).collect(),
        u: res.steps.iter().map(|s| s.u.clone()).collect(),
    };
    Ok((row, trace))
}

fn error_row(controller: &str, model: &str, e: &anyhow::Error, wall: f64) -> ScenarioRow {
    ScenarioRow {
        controller: controller.into(),
        model: model.into(),
        steps: 0,
        economic_cost: f64::NAN,
        median_solve_seconds: f64::NAN,
        failures: 0,
        wall_seconds: wall,
        assessment: None,
        mean_inputs: vec![],
        blind: false,
        error: Some(format!("{e:#}")),
    }
}

fn mean_inputs<'a>(us: impl Iterator<Item = &'a [f64]>) -> Vec<f64> {
    let mut sum = [0.0; 2];
    let mut n = 0.0;
    for u in us {
        sum[0] += u[0];
        sum[1] += u[1];
        n += 1.0;
    }
    sum.iter().map(|v| v / n).collect()
}

/// The dry-weather scenario over `steps` steps: PI, then every model (original first) with
/// each controller, in the reproducing process or as worker processes ([`Workers`]); the
/// table's rows are in the same order either way.
#[allow(clippy::too_many_arguments)]
pub(super) fn dry_weather(
    plant: &dyn DynPlant,
    models: &[String],
    ss: &SteadyState,
    train: Option<&DataSet>,
    cache: &Path,
    out: &Path,
    steps: usize,
    workers: &Workers,
    warm_up: WarmUp,
    progress: &Progress,
) -> Result<ScenarioResult> {
    let started = Instant::now();
    let dry = Influent::named("dry")?;
    let (ts, _, _) = study::timing("bsm1")?;
    let window = study::evaluation_window(true, steps as f64 * ts);
    let x0 = study::dynamic_influent_start(plant);
    // With a warm-up the controllers start where the PI strategy leaves the plant at day 7
    // and run the rest of the scenario (in quick mode, its few steps from day 7).
    let warm = warm_up.start(plant, &dry, &x0, ts)?;
    let (t0, ctrl_steps) = match &warm {
        Some(w) if steps > w.steps => (w.t0, steps - w.steps),
        Some(w) => (w.t0, steps),
        None => (0.0, steps),
    };
    let ctrl_window = match &warm {
        Some(_) => {
            let (a, b) = study::evaluation_window(true, t0 + ctrl_steps as f64 * ts);
            (a.max(t0), b)
        }
        None => window,
    };
    let ctrl_x0 = warm.as_ref().map_or_else(|| x0.clone(), |w| w.x.clone());
    let mut rows = Vec::new();
    let mut traces = Vec::new();
    // The surrogates as their influent-input variants, on their own training data.
    let names: Vec<String> = models
        .iter()
        .map(|m| format!("{m}{}", crate::surrogate::INFLUENT_SUFFIX))
        .collect();
    let influent_spec = match (train, names.is_empty()) {
        (Some(t), false) => Some(crate::pipeline::training_spec_for(
            plant,
            &names[0],
            t.spec.seed,
        )?),
        _ => None,
    };
    let excitation = influent_spec
        .as_ref()
        .map(|s| s.excitation.label())
        .or_else(|| train.map(|t| t.spec.excitation.label()));
    // The PI row, the influent-input variants' training data and, with `fit`, their fits:
    // in this process before the rows, or, with workers, while the first rows run.
    let mut pi = None;
    let mut influent_train = None;
    let mut prepare = |fit: bool| -> Result<()> {
        let t = Instant::now();
        pi = Some(match pi_row(plant, &dry, &x0, steps, window) {
            Ok((r, tr)) => (r, Some(tr)),
            Err(e) => (error_row("pi", "-", &e, t.elapsed().as_secs_f64()), None),
        });
        progress.line(&format!(
            "bsm1 dry weather pi: {:.1} s",
            t.elapsed().as_secs_f64()
        ));
        progress.task_done();
        if let Some(spec) = &influent_spec {
            let none = models::simulate::ConstantDisturbance(plant.nominal().d);
            influent_train =
                Some(crate::pipeline::ensure_data(plant, &none, spec, cache, false, |_, _| {})?.0);
        }
        if let (true, Some(train)) = (fit, influent_train.as_ref().or(train)) {
            let settings = crate::surrogate::StudySettings::for_plant(plant)?;
            for m in &names {
                crate::pipeline::ensure_surrogate_with(
                    plant,
                    train,
                    m,
                    &settings,
                    cache,
                    false,
                    |_| {},
                )?;
            }
        }
        Ok(())
    };
    let pairs: Vec<(&str, &str)> = super::CONTROLLERS
        .iter()
        .flat_map(|c| {
            std::iter::once("original")
                .chain(names.iter().map(String::as_str))
                .map(move |m| (*c, m))
        })
        .collect();
    let run_file = |model: &str, ctrl: &str| {
        out.join("runs")
            .join(format!("bsm1-dry-{model}-{ctrl}.json"))
    };
    let report = |model: &str, ctrl: &str, res: &Result<ClosedLoopResult>, wall: f64| {
        progress.line(&format!(
            "bsm1 dry weather {model} {ctrl}: {}",
            match res {
                Err(e) => format!("ERROR {e:#}"),
                Ok(r) => format!(
                    "sum l_e {:.0}, median solve {:.3} s, {} failures, {wall:.1} s",
                    r.steps
                        .iter()
                        .map(|s| plant.stage_cost_f64(&s.y, &s.u).unwrap_or(f64::NAN))
                        .sum::<f64>(),
                    median(r.steps.iter().map(|s| s.outcome.solve_seconds).collect()),
                    r.failures
                ),
            }
        ));
        progress.task_done();
    };
    let runs: Vec<(Result<ClosedLoopResult>, f64)> = match workers.pooled() {
        Some(exe) => {
            std::fs::create_dir_all(out.join("logs"))
                .with_context(|| format!("cannot create {}", out.join("logs").display()))?;
            let order = start_order(&pairs, workers.jobs);
            let jobs: Vec<RowJob> = order
                .iter()
                .map(|&i| {
                    let (ctrl, model) = pairs[i];
                    RowJob {
                        model: model.into(),
                        controller: ctrl.into(),
                        influent: "dry".into(),
                        excitation: excitation.clone(),
                        steps: ctrl_steps,
                        warm_up,
                        run_file: run_file(model, ctrl),
                        log_file: out
                            .join("logs")
                            .join(format!("bsm1-dry-{model}-{ctrl}.log")),
                        needs_preparation: model != "original",
                    }
                })
                .collect();
            progress.line(&format!(
                "bsm1 dry weather: {} rows on {} worker processes (logs in {})",
                jobs.len(),
                workers.jobs,
                out.join("logs").display()
            ));
            let done = run_rows(
                workers,
                exe,
                cache,
                &jobs,
                || prepare(true),
                |i, o| {
                    report(
                        &jobs[i].model,
                        &jobs[i].controller,
                        &o.result,
                        o.wall_seconds,
                    )
                },
            )?;
            let mut by_pair: Vec<Option<(Result<ClosedLoopResult>, f64)>> =
                (0..pairs.len()).map(|_| None).collect();
            for (o, &i) in done.into_iter().zip(&order) {
                by_pair[i] = Some((o.result, o.wall_seconds));
            }
            by_pair
                .into_iter()
                .map(|o| o.expect("every row ran"))
                .collect()
        }
        None => {
            prepare(false)?;
            let train = influent_train.as_ref().or(train);
            let mut runs = Vec::new();
            for &(ctrl, model) in &pairs {
                let bar = progress.run_bar(ctrl_steps, format!("bsm1 dry weather {model} {ctrl}"));
                let t = Instant::now();
                let use_ = study::influent_use(model, false)?;
                let run = || -> Result<ClosedLoopResult> {
                    let mut setup = study::setup_from(
                        plant,
                        &dry,
                        model,
                        ctrl,
                        Some(ctrl_steps),
                        ss,
                        train,
                        cache,
                        ctrl_x0.clone(),
                        EstimatorKind::None,
                        &crate::surrogate::StudySettings::for_plant(plant)?,
                    )?;
                    setup.t0 = t0;
                    if use_.takes_forecast() {
                        setup.forecast = Some(Forecast::Perfect);
                    }
                    closed_loop::run(setup, |k, _, _| bar.set_position(k as u64))
                };
                let outcome = run();
                bar.finish_and_clear();
                // The closed loop's own wall time, as a worker's row reports it.
                let wall = outcome
                    .as_ref()
                    .map_or_else(|_| t.elapsed().as_secs_f64(), |r| r.wall_seconds);
                if let Ok(res) = &outcome {
                    let blind = matches!(use_, InfluentUse::Blind { .. });
                    write_json(
                        &run_file(model, ctrl),
                        &serde_json::json!({
                            "schema": crate::crosscheck::CLOSED_LOOP_SCHEMA,
                            "provenance": Provenance::collect(),
                            "plant": "bsm1", "model": model, "controller": ctrl,
                            "influent": { "name": "dry", "model_use": use_,
                                "forecast": (!blind).then_some("perfect"),
                                "warm_up": { "kind": warm_up.name(),
                                    "steps": warm.as_ref().map_or(0, |w| w.steps) } },
                            "result": res,
                        }),
                    )?;
                }
                report(model, ctrl, &outcome, wall);
                runs.push((outcome, wall));
            }
            runs
        }
    };
    let (pi_row, pi_trace) = pi.context("the PI row did not run")?;
    rows.push(pi_row);
    traces.extend(pi_trace);
    for (&(ctrl, model), (outcome, wall)) in pairs.iter().zip(runs) {
        let blind = matches!(
            study::influent_use(model, false)?,
            InfluentUse::Blind { .. }
        );
        let row = match outcome {
            Ok(res) => {
                let (r, tr) = mpc_row(plant, &dry, model, ctrl, &res, ctrl_window, wall, blind)?;
                if ctrl == "empc" {
                    traces.push(tr);
                }
                r
            }
            Err(e) => error_row(ctrl, model, &e, wall),
        };
        rows.push(row);
    }
    let result = ScenarioResult {
        influent: "dry".into(),
        steps,
        warm_up,
        controller_steps: ctrl_steps,
        controller_window_days: ctrl_window,
        window_days: window,
        rows,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    write_scenario(out, &result, &traces)?;
    Ok(result)
}

/// A dry-weather row's expected wall time (s, one worker): the row times of the full
/// 672-step run of docs/performance.md P37, by family (blended TPWL/POD-TPWL about 150 s plus
/// 70 s per linearisation point), and P69's for the condensed single-piece models. Only the
/// rows' start order depends on it.
fn expected_row_seconds(ctrl: &str, model: &str) -> f64 {
    let family = model
        .strip_suffix(crate::surrogate::INFLUENT_SUFFIX)
        .unwrap_or(model);
    let empc = ctrl == "empc";
    let points = family
        .strip_prefix("pod-tpwl-")
        .or_else(|| family.strip_prefix("tpwl-"))
        .and_then(|s| s.parse::<u32>().ok());
    match (family, points) {
        ("original", _) if empc => 574.0,
        ("original", _) => 133.0,
        (_, Some(1)) if empc => 45.0,
        (_, Some(1)) => 35.0,
        (_, Some(s)) => 150.0 + 70.0 * f64::from(s),
        ("subspace", _) => 60.0,
        _ if empc => 181.0,
        _ => 55.0,
    }
}

/// The rows' start order (indices into `pairs`): longest expected first, so the short rows
/// fill the last minutes of the workers; the original model's rows need no surrogate, so up
/// to `jobs - 1` of them (the longest) start before the surrogates are fitted, which takes
/// the remaining core.
fn start_order(pairs: &[(&str, &str)], jobs: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    let cost = |i: &usize| expected_row_seconds(pairs[*i].0, pairs[*i].1);
    order.sort_by(|a, b| cost(b).total_cmp(&cost(a)));
    let early: Vec<usize> = order
        .iter()
        .copied()
        .filter(|&i| pairs[i].1 == "original")
        .take(jobs.saturating_sub(1).max(1))
        .collect();
    early
        .iter()
        .copied()
        .chain(order.into_iter().filter(|i| !early.contains(i)))
        .collect()
}

/// [`dry_weather`] with its progress as plain lines on stderr (for callers outside
/// `reproduce`, e.g. the tests comparing the in-process and the worker-process routes).
#[allow(clippy::too_many_arguments)]
pub fn dry_weather_scenario(
    plant: &dyn DynPlant,
    models: &[String],
    ss: &SteadyState,
    train: Option<&DataSet>,
    cache: &Path,
    out: &Path,
    steps: usize,
    workers: &Workers,
    warm_up: WarmUp,
) -> Result<ScenarioResult> {
    std::fs::create_dir_all(out.join("runs"))
        .with_context(|| format!("cannot create {}", out.join("runs").display()))?;
    let progress = Progress::new(0);
    let res = dry_weather(
        plant, models, ss, train, cache, out, steps, workers, warm_up, &progress,
    );
    progress.overall.finish_and_clear();
    res
}

/// `reproduce --dry-weather only`: the BSM1 training data (cached; they give the seed of the
/// influent-input variants' data, which [`dry_weather`] makes and fits), then only the
/// dry-weather scenario; writes its table, figures and runs, `report.md` (the table and the
/// wall time) and `manifest.json`.
pub(super) fn dry_weather_only(
    opts: &super::Options,
    cache: &Path,
    started: Instant,
) -> Result<Vec<super::PlantResult>> {
    if opts.plants.iter().any(|p| p != "bsm1") {
        anyhow::bail!("--dry-weather only needs --plant bsm1");
    }
    let out = &opts.out;
    let models: Vec<String> = crate::pipeline::study_models("bsm1")
        .iter()
        .map(|s| s.to_string())
        .collect();
    let progress = Progress::new(2 + 2 * (1 + models.len() as u64));
    let plant = models::Bsm1::exact();
    let dist = crate::sim::open_loop::disturbance(&plant, None)?;
    let excitation = opts.excitation("bsm1")?;
    let train = super::study_data_with(
        &plant,
        dist.as_ref(),
        cache,
        false,
        excitation,
        opts.force,
        &progress,
    )?;
    progress.task_done();
    let ss = study::steady_state("bsm1")?;
    let dry = dry_weather(
        &plant,
        &models,
        &ss,
        Some(&train),
        cache,
        out,
        dry_weather_steps(opts.quick),
        &opts.workers,
        opts.dry_warm_up,
        &progress,
    )?;
    progress.overall.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let prov = Provenance::collect();
    let md = std::fs::read_to_string(out.join("iwa-bsm1-dry.md"))?;
    let mut report = format!(
        "# mpc-compare: BSM1 dry-weather scenario\n\nGenerated by `{}` in {wall:.1} s on {} CPUs \
         ({} worker process(es)); mpc-compare {}, CasADi {}, IPOPT {}, {}.\n\n{md}\n",
        prov.command.join(" "),
        prov.machine.cpus,
        opts.workers.jobs,
        prov.tool_version,
        prov.casadi_version,
        prov.ipopt_version,
        opts.blas_text(),
    );
    for fig in figure_stems("dry") {
        report += &format!("![{fig}]({fig}.svg)\n");
    }
    crate::io::write_atomic(&out.join("report.md"), report.as_bytes())?;
    let results = vec![super::PlantResult {
        plant: "bsm1".into(),
        steps: dry.steps,
        open_loop: vec![],
        runs: vec![],
        data_specs: vec![train.spec.clone()],
        steady_state_u: ss.u.clone(),
        steady_state_y0: ss.y[0],
        wall_seconds: wall,
        baseline: None,
        scenarios: vec![dry],
    }];
    super::report::write_manifest(out, opts, &results, wall)?;
    progress.line(&format!(
        "reproduce: BSM1 dry weather in {wall:.1} s; report {}",
        out.join("report.md").display()
    ));
    Ok(results)
}

/// The constant-influent scenario from the MPC/EMPC runs already made (`runs`: model,
/// controller, result, wall time) and the PI strategy from the same start.
pub(super) fn constant(
    plant: &dyn DynPlant,
    runs: &[(String, String, ClosedLoopResult)],
    steps: usize,
    out: &Path,
) -> Result<ScenarioResult> {
    let started = Instant::now();
    let dist = Influent::default();
    let (ts, _, _) = study::timing("bsm1")?;
    let window = study::evaluation_window(false, steps as f64 * ts);
    let (pi, pi_trace) = pi_row(
        plant,
        &dist,
        &study::closed_loop_start(plant),
        steps,
        window,
    )?;
    let mut rows = vec![pi];
    let mut traces = vec![pi_trace];
    for ctrl in super::CONTROLLERS {
        for (model, c, res) in runs.iter().filter(|r| r.1 == ctrl) {
            let (r, tr) = mpc_row(plant, &dist, model, c, res, window, res.wall_seconds, false)?;
            rows.push(r);
            if ctrl == "empc" {
                traces.push(tr);
            }
        }
    }
    let result = ScenarioResult {
        influent: "constant".into(),
        steps,
        warm_up: WarmUp::None,
        controller_steps: steps,
        controller_window_days: window,
        window_days: window,
        rows,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    write_scenario(out, &result, &traces)?;
    Ok(result)
}

/// The table of a scenario.
pub(super) fn scenario_table(s: &ScenarioResult) -> Table {
    let pct = |a: &Assessment, q: Quantity| format!("{:.1}", a.violation(q).time_percent);
    Table {
        title: format!(
            "IWA assessment, BSM1, {} influent ({} steps of 30 min, assessed over days {:.2}-{:.2})",
            s.influent, s.steps, s.window_days.0, s.window_days.1
        ),
        columns: Table::headers(&[
            "controller",
            "model",
            "EQ (kg PU/d)",
            "OCI",
            "AE (kWh/d)",
            "PE (kWh/d)",
            "N_tot > 18 (% time)",
            "S_NH > 4 (% time)",
            "other limits (% time)",
            "accumulated l_e",
            "median solve (s)",
            "failures",
            "wall (s)",
        ]),
        rows: s
            .rows
            .iter()
            .map(|r| {
                let model = if r.blind {
                    format!("{} (blind)", r.model)
                } else {
                    r.model.clone()
                };
                let Some(a) = (r.error.is_none()).then_some(()).and(r.assessment.as_ref()) else {
                    let mut v = vec![r.controller.clone(), model];
                    v.push(format!(
                        "error: {}",
                        r.error.as_deref().unwrap_or("").lines().next().unwrap_or("")
                    ));
                    v.extend(std::iter::repeat_n("-".to_string(), 10));
                    return v;
                };
                let others: f64 = LIMITS
                    .iter()
                    .filter(|(q, _)| !matches!(q, Quantity::NTot | Quantity::SNh))
                    .map(|(q, _)| a.violation(*q).time_percent)
                    .sum();
                vec![
                    r.controller.clone(),
                    model,
                    format!("{:.1}", a.performance.eq),
                    format!("{:.1}", a.performance.oci),
                    format!("{:.1}", a.performance.ae),
                    format!("{:.1}", a.performance.pe),
                    pct(a, Quantity::NTot),
                    pct(a, Quantity::SNh),
                    format!("{others:.1}"),
                    format!("{:.2}", r.economic_cost),
                    fmt_opt(Some(r.median_solve_seconds), 4),
                    r.failures.to_string(),
                    format!("{:.1}", r.wall_seconds),
                ]
            })
            .collect(),
        notes: vec![format!(
            "{}IWA assessment (2008 criteria, trapezoid on the 30-min samples, Qe = Q0(t) - Qw) over \
             the window; accumulated l_e = sum of EQ + OCI rates (alpha = beta = 1) on the plant's \
             samples, whatever the controller minimises. PI: the BSM1 default strategy (ideal \
             sensors) with KLa5 limited to the study's [0, 240]. {}",
            match s.warm_up {
                WarmUp::None => String::new(),
                w => format!(
                    "DEVIATION FROM THE BENCHMARK PROTOCOL (--dry-warm-up {}): days 0-7 run under \
                     the PI strategy for every row; each controller row runs {} steps from the \
                     plant state at day {:.2}, assessed over days {:.2}-{:.2}; the PI row runs the \
                     whole scenario as without the option. ",
                    w.name(),
                    s.controller_steps,
                    s.controller_window_days.0,
                    s.controller_window_days.0,
                    s.controller_window_days.1
                ),
            },
            if s.influent == "constant" {
                "Start: nominal steady state + 5 %."
            } else {
                "Start: the nominal steady state (constant influent, default inputs). The original \
                 model's NLP and the surrogates (their -influent variants, the influent a \
                 measured input) take the file's influent over the horizon (perfect forecast)."
            }
        )],
    }
}

fn write_scenario(out: &Path, s: &ScenarioResult, traces: &[Trace]) -> Result<()> {
    let stem = format!("iwa-bsm1-{}", s.influent);
    scenario_table(s).write(out, &stem)?;
    scenario_figures(out, s, traces)
}

/// File stems of a scenario's figures.
pub(super) fn figure_stems(influent: &str) -> Vec<String> {
    ["snh", "ntot", "kla5", "qa"]
        .iter()
        .map(|v| format!("closed-loop-bsm1-{influent}-{v}"))
        .collect()
}

fn scenario_figures(out: &Path, s: &ScenarioResult, traces: &[Trace]) -> Result<()> {
    use models::bsm1::assessment::Effluent;
    let stems = figure_stems(&s.influent);
    let limit = |q: Quantity| LIMITS.iter().find(|l| l.0 == q).expect("limit").1;
    let outputs: [(&str, Quantity, &str); 2] = [
        ("S_NH,e [g N/m³]", Quantity::SNh, "S_NH limit"),
        ("N_tot,e [g N/m³]", Quantity::NTot, "N_tot limit"),
    ];
    let title = format!("PI and economic MPC, BSM1, {} influent", s.influent);
    for (k, (label, q, lim)) in outputs.iter().enumerate() {
        let series = traces
            .iter()
            .map(|tr| Series {
                label: tr.label.clone(),
                x: tr.t.iter().map(|t| t * 24.0).collect(),
                y: tr
                    .y
                    .iter()
                    .map(|y| Effluent::from_outputs(y).get(*q))
                    .collect(),
                draw: Draw::Line,
            })
            .collect();
        let plot = Plot {
            title: title.clone(),
            x_label: "time [h]".into(),
            y_label: label.to_string(),
            series,
            references: vec![Level::limit(*lim, limit(*q))],
        };
        write_figure(out, &stems[k], &plot)?;
    }
    let (lo, hi) = ([0.0, 0.0], [models::bsm1::KLA5_MAX, models::bsm1::QA_MAX]);
    for (k, (j, label)) in [(0, "KLa5 [1/d]"), (1, "Qa [m³/d]")].iter().enumerate() {
        let series = traces
            .iter()
            .map(|tr| Series {
                label: tr.label.clone(),
                x: tr.t.iter().map(|t| t * 24.0).collect(),
                y: tr.u.iter().map(|u| u[*j]).collect(),
                draw: Draw::Step,
            })
            .collect();
        let plot = Plot {
            title: title.clone(),
            x_label: "time [h]".into(),
            y_label: label.to_string(),
            series,
            references: vec![
                Level::limit("lower bound", lo[*j]),
                Level::limit("upper bound", hi[*j]),
            ],
        };
        write_figure(out, &stems[2 + k], &plot)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The start order of the 14 dry-weather rows (P37's row times: the original EMPC 574 s,
    /// POD-TPWL-5 about 500 s, ..., subspace about 60 s): with two workers the original EMPC
    /// alone before the fits, then longest first, the original MPC (133 s) among the short rows,
    /// the condensed single-piece rows (P69: 35-45 s) last; with three workers both original
    /// rows first.
    #[test]
    fn rows_start_longest_first_with_the_original_rows_before_the_fits() {
        let models = [
            "original",
            "tpwl-1-influent",
            "pod-tpwl-1-influent",
            "pod-tpwl-4-influent",
            "pod-tpwl-5-influent",
            "subspace-influent",
            "nn-influent",
        ];
        let pairs: Vec<(&str, &str)> = ["mpc", "empc"]
            .iter()
            .flat_map(|c| models.iter().map(move |m| (*c, *m)))
            .collect();
        let names = |order: Vec<usize>| -> Vec<String> {
            order
                .iter()
                .map(|&i| format!("{}/{}", pairs[i].1, pairs[i].0))
                .collect()
        };
        let two = names(start_order(&pairs, 2));
        assert_eq!(two.len(), 14);
        assert_eq!(two[0], "original/empc");
        assert!(two[1].starts_with("pod-tpwl-5-influent"), "{two:?}");
        assert!(two[3].starts_with("pod-tpwl-4-influent"), "{two:?}");
        let pos = |v: &[String], s: &str| v.iter().position(|x| x == s).unwrap();
        assert!(
            pos(&two, "original/mpc") > pos(&two, "nn-influent/empc"),
            "{two:?}"
        );
        let mut last: Vec<&str> = two[11..].iter().map(String::as_str).collect();
        last.sort();
        assert_eq!(
            last,
            [
                "pod-tpwl-1-influent/empc",
                "pod-tpwl-1-influent/mpc",
                "tpwl-1-influent/mpc"
            ]
        );
        let three = names(start_order(&pairs, 3));
        assert_eq!(&three[..2], ["original/empc", "original/mpc"]);
    }

    /// The dry-weather scenario with the original model only, in quick mode (6 steps): the
    /// PI row's cost is the PI closed loop's (second route: `sim::pi::run` called directly),
    /// the EMPC row's the sum of l_e over its run file's steps, and the table and the four
    /// figures are written.
    #[test]
    fn dry_weather_rows_and_files() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("runs")).unwrap();
        let plant = models::Bsm1::exact();
        let ss = study::steady_state("bsm1").unwrap();
        let progress = Progress::new(3);
        let res = dry_weather(
            &plant,
            &[],
            &ss,
            None,
            &dir.path().join("cache"),
            dir.path(),
            dry_weather_steps(true),
            &Workers::in_process(),
            WarmUp::None,
            &progress,
        )
        .unwrap();
        assert_eq!(res.steps, 6);
        assert_eq!(res.rows.len(), 3, "PI, original MPC, original EMPC");
        assert!(res.rows.iter().all(|r| r.error.is_none()), "{:?}", res.rows);
        let dry = Influent::named("dry").unwrap();
        let (ts, _, _) = study::timing("bsm1").unwrap();
        let pi = crate::sim::pi::run(
            &PiParams::study_box(),
            &plant,
            &dry,
            &study::dynamic_influent_start(&plant),
            ts,
            6,
        )
        .unwrap();
        let row = res.row("pi", "-").unwrap();
        assert!(
            (row.economic_cost - pi.accumulated_objective).abs() < 1e-9 * pi.accumulated_objective
        );
        let run: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("runs/bsm1-dry-original-empc.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(run["influent"]["forecast"], "perfect");
        let cost: f64 = run["result"]["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["stage_cost"].as_f64().unwrap())
            .sum();
        let empc = res.row("empc", "original").unwrap();
        assert!(
            (empc.economic_cost - cost).abs() < 1e-9 * cost,
            "{} vs {cost}",
            empc.economic_cost
        );
        assert!(!empc.blind);
        for stem in figure_stems("dry")
            .iter()
            .chain(std::iter::once(&"iwa-bsm1-dry".to_string()))
        {
            assert!(
                dir.path().join(format!("{stem}.svg")).exists()
                    || dir.path().join(format!("{stem}.md")).exists(),
                "{stem}"
            );
        }
        let md = std::fs::read_to_string(dir.path().join("iwa-bsm1-dry.md")).unwrap();
        assert!(md.contains("| pi | - |"), "{md}");
    }

    /// The constant-influent scenario from existing runs (one original-model EMPC of 2 steps):
    /// the EMPC row's l_e is the run's accumulated objective (the EMPC minimises l_e, so the
    /// two routes agree), the PI row runs from the same start, and the table is written.
    #[test]
    fn constant_scenario_from_runs() {
        let dir = tempfile::tempdir().unwrap();
        let plant = models::Bsm1::exact();
        let ss = study::steady_state("bsm1").unwrap();
        let dist = Influent::default();
        let setup = study::setup(
            &plant,
            &dist,
            "original",
            "empc",
            Some(2),
            &ss,
            None,
            &dir.path().join("cache"),
        )
        .unwrap();
        let res = closed_loop::run(setup, |_, _, _| {}).unwrap();
        let objective = res.accumulated_objective;
        let runs = vec![("original".to_string(), "empc".to_string(), res)];
        let sc = constant(&plant, &runs, 2, dir.path()).unwrap();
        assert_eq!(sc.window_days, (0.0, 2.0 / 48.0));
        let empc = sc.row("empc", "original").unwrap();
        assert!((empc.economic_cost - objective).abs() < 1e-9 * objective.abs());
        let pi = sc.row("pi", "-").unwrap();
        assert_eq!(pi.steps, 2);
        assert!(pi.economic_cost > 0.0 && pi.assessment.is_some());
        let md = std::fs::read_to_string(dir.path().join("iwa-bsm1-constant.md")).unwrap();
        assert!(
            md.contains("constant influent") && md.contains("| empc | original |"),
            "{md}"
        );
        for stem in figure_stems("constant") {
            assert!(dir.path().join(format!("{stem}.svg")).exists(), "{stem}");
        }
    }
}
