//! `mpc-compare bench`: per-row solve-time distributions, IPOPT iterations, the split between
//! function evaluations and IPOPT's own time, the NLP build time (once per controller, shown
//! apart), and optionally the same first-step NLP solved by CasADi's Python interface in the
//! same run (`--baseline casadi-python`), as a ratio.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::io::{write_json, Provenance};
use crate::report::table::Table;
use crate::reproduce::{median, paper_closed_loop, study_data, Progress, CONTROLLERS, PLANTS};
use crate::sim::closed_loop;
use crate::study;

/// What to measure.
#[derive(Debug, Clone)]
pub struct Options {
    pub plants: Vec<String>,
    /// Models (empty: "original" and the study's surrogates).
    pub models: Vec<String>,
    pub controllers: Vec<String>,
    /// Closed-loop steps per row (default: the quick lengths of `reproduce`).
    pub steps: Option<usize>,
    /// "casadi-python": solve each row's first-step NLP with scripts/crosscheck_casadi.py too.
    pub baseline: Option<String>,
    pub out: PathBuf,
    /// Extra IPOPT/CasADi options for every row's solvers (cold, warm and retry).
    pub ipopt: Vec<(String, casadi_ffi::OptValue)>,
    /// Extra IPOPT options of the warm-started solves only (`--ipopt-warm`).
    pub ipopt_warm: Vec<(String, casadi_ffi::OptValue)>,
    /// Compiled NLP functions ([`crate::nlp::compiled`], cached in `<out>/cache/compiled`).
    pub jit: bool,
    /// How TPWL/POD-TPWL weights enter the NLPs.
    pub weights: crate::nlp::horizon::WeightForm,
    /// How the NN predictor enters the NLPs.
    pub nn: crate::nlp::horizon::NnForm,
    /// The CasADi graph of TPWL/POD-TPWL and NN horizons.
    pub graph: crate::nlp::horizon::Transcription,
    /// The tracked outputs in IPOPT's tracking NLPs.
    pub tracked: crate::nlp::horizon::TrackedForm,
    /// Single-piece TPWL/POD-TPWL models: condensed or collocation form.
    pub single_piece: crate::nlp::horizon::LtiForm,
    /// The per-step methods, each a row per (plant, model, controller) where it applies
    /// ([`crate::nlp::backend::Method::check_model`]).
    pub methods: Vec<crate::nlp::backend::Method>,
    /// Options of the non-IPOPT methods.
    pub solver_options: casadi_ffi::Options,
}

/// One benchmarked row.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub plant: String,
    pub model: String,
    pub controller: String,
    /// The per-step method.
    pub solver: String,
    /// This row's median over IPOPT's median on the same (plant, model, controller) in the
    /// same run, when IPOPT ran too.
    pub ratio_to_ipopt: Option<f64>,
    /// This row's accumulated objective relative to IPOPT's on the same row in the same run,
    /// |J - J_ipopt| / max(|J_ipopt|, 1), and whether that is within the tolerance for
    /// the method ([`objective_tolerance`]).
    pub objective_vs_ipopt: Option<f64>,
    pub within_tolerance: Option<bool>,
    /// RTI: median preparation and feedback times per step.
    pub preparation_seconds: Option<f64>,
    pub feedback_seconds: Option<f64>,
    pub accumulated_objective: f64,
    pub steps: usize,
    pub min_seconds: f64,
    pub median_seconds: f64,
    pub max_seconds: f64,
    pub mean_iterations: f64,
    /// Share of the solve time spent in NLP function evaluations (CasADi's t_wall_nlp_*).
    pub function_share: f64,
    pub build_seconds: f64,
    pub failures: usize,
    pub paper_seconds: Option<f64>,
    /// Our first-step solve time in the closed loop.
    pub first_step_seconds: f64,
    /// The exported first-step NLP solved [`BASELINE_REPEATS`] times from the same start by
    /// our CasADi nlpsol (loaded and called on fresh symbols, as the Python side does) and by
    /// CasADi's Python interface: the shortest of each.
    pub same_nlp_seconds: Option<f64>,
    pub baseline_seconds: Option<f64>,
    pub baseline_iterations: Option<i64>,
    /// The last step's NLP re-solved from its own solution ([`crate::nlp::controller::
    /// Controller::floor`]): a lower bound on a warm-started step's time with this NLP and
    /// these solver options.
    /// None when the last step fell back (no solution to start from).
    pub floor_seconds: Option<f64>,
    pub floor_iterations: Option<i64>,
    /// IPOPT's status of that re-solve (a failure is reported in the table, not hidden), or
    /// why there is none.
    pub floor_status: String,
    /// Whether the re-solve succeeded (IPOPT's own success test, `SolveStatus::is_success`).
    pub floor_solved: bool,
}

/// Solves of the exported first-step NLP on each side of the baseline comparison (the shortest
/// counts): two single cold solves of the same NLP by the same binary differed by up to 5.5 %
/// (alkylation POD-TPWL-3 EMPC, the closed loop's first step 0.841 s, the exported NLP 0.797 s,
/// `bench --baseline casadi-python` of 2026-12-14), more than the difference the comparison is
/// after.
pub const BASELINE_REPEATS: usize = 3;

fn python_baseline(instance: &Path, out: &Path) -> Result<crate::crosscheck::NlpResult> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/crosscheck_casadi.py");
    let script = if script.exists() {
        script
    } else {
        PathBuf::from("scripts/crosscheck_casadi.py")
    };
    let o = std::process::Command::new("python3")
        .arg(&script)
        .arg("--repeat")
        .arg(BASELINE_REPEATS.to_string())
        .arg(instance)
        .arg(out)
        .output()
        .context("cannot run python3 (scripts/setup.sh installs it with the casadi wheel)")?;
    if !o.status.success() {
        bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    crate::crosscheck::load_result(out)
}

/// " Extra options: k=v, ..." for the notes (empty without extra options).
fn extra_options_note(
    extra: &[(String, casadi_ffi::OptValue)],
    warm: &[(String, casadi_ffi::OptValue)],
) -> String {
    let kv = |o: &[(String, casadi_ffi::OptValue)]| {
        o.iter()
            .map(|(k, v)| format!("{k}={v:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut note = String::new();
    if !extra.is_empty() {
        note += &format!(" Extra options on every row: {}.", kv(extra));
    }
    if !warm.is_empty() {
        note += &format!(
            " Extra options of the warm-started IPOPT solves: {}.",
            kv(warm)
        );
    }
    note
}

/// The closed-loop objective tolerance of a method against IPOPT: converged methods (fatrop,
/// qp) 1e-6 relative, RTI 0.5 % (issue 22).
pub fn objective_tolerance(method: crate::nlp::backend::Method) -> f64 {
    match method {
        crate::nlp::backend::Method::Rti => 5e-3,
        _ => 1e-6,
    }
}

/// Run the benchmark; writes `bench.md`, `bench.csv`, `bench.json` into `out`. A method that
/// does not apply to a row (refused when its controller is built, e.g. fatrop without stage
/// structure, qp on a non-quadratic objective) is left out of the table with its one-line
/// reason in the notes.
pub fn run(opts: &Options) -> Result<Vec<BenchRow>> {
    if let Some(b) = &opts.baseline {
        if b != "casadi-python" {
            bail!("unknown baseline '{b}'; valid: casadi-python");
        }
    }
    for p in &opts.plants {
        if !PLANTS.contains(&p.as_str()) {
            bail!("unknown plant '{p}'; valid plants: {}", PLANTS.join(", "));
        }
    }
    for c in &opts.controllers {
        if !CONTROLLERS.contains(&c.as_str()) {
            bail!("unknown controller '{c}'; valid controllers: mpc, empc");
        }
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create output directory {}", opts.out.display()))?;
    let cache = opts.out.join("cache");
    let progress = Progress::new(0);
    let mut rows = Vec::new();
    let mut refused: Vec<String> = Vec::new();
    for name in &opts.plants {
        let plant = models::plant_by_name(name)?;
        let plant = plant.as_ref();
        let dist = crate::sim::open_loop::disturbance(plant, None)?;
        let models: Vec<String> = if opts.models.is_empty() {
            std::iter::once("original")
                .chain(crate::pipeline::study_models(name).iter().copied())
                .map(String::from)
                .collect()
        } else {
            opts.models.clone()
        };
        let needs_data = models.iter().any(|m| m != "original");
        let train = if needs_data {
            Some(study_data(
                plant,
                dist.as_ref(),
                &cache,
                false,
                false,
                &progress,
            )?)
        } else {
            None
        };
        let ss = study::steady_state(name)?;
        let steps = match opts.steps {
            Some(0) => bail!("--steps must be at least 1"),
            Some(s) => s,
            None => crate::reproduce::closed_loop_steps(name, true)?,
        };
        for ctrl in &opts.controllers {
            for model in &models {
                let mut ipopt_median = None;
                let mut ipopt_objective = None;
                for &method in &opts.methods {
                    if method.check_model(model).is_err() {
                        continue;
                    }
                    let export = opts.out.join("nlp").join(format!("{name}-{model}-{ctrl}"));
                    let mut setup = study::setup(
                        plant,
                        dist.as_ref(),
                        model,
                        ctrl,
                        Some(steps),
                        &ss,
                        train.as_ref(),
                        &cache,
                    )?;
                    // The CasADi-Python baseline compares IPOPT's first-step NLP only.
                    let baseline = opts
                        .baseline
                        .as_ref()
                        .filter(|_| method == crate::nlp::backend::Method::Ipopt);
                    setup.export = baseline.map(|_| (export.clone(), 0));
                    for (key, value) in &opts.ipopt {
                        setup.options.ipopt.insert(key, value.clone());
                    }
                    for (key, value) in &opts.ipopt_warm {
                        setup.options.ipopt_warm.insert(key, value.clone());
                    }
                    setup.options.weights = opts.weights;
                    setup.options.nn = opts.nn;
                    setup.options.graph = opts.graph;
                    setup.options.tracked = opts.tracked;
                    setup.options.single_piece = opts.single_piece;
                    setup.floor = true;
                    setup.options.solver = method;
                    setup.options.solver_options = opts.solver_options.clone();
                    if opts.jit {
                        setup.options.compile = Some(crate::nlp::compiled::CompileSettings::new(
                            &cache.join("compiled"),
                        ));
                    }
                    let bar = progress.run_bar(steps, format!("{name} {model} {ctrl}"));
                    let t = Instant::now();
                    let res = closed_loop::run(setup, |k, _, _| bar.set_position(k as u64));
                    bar.finish_and_clear();
                    let res = match res {
                        Ok(r) => r,
                        Err(e) if method != crate::nlp::backend::Method::Ipopt => {
                            let why = format!("{e:#}").replace('\n', " ");
                            progress.line(&format!(
                                "{name} {model} {ctrl} {}: not applicable: {why}",
                                method.name()
                            ));
                            refused.push(format!("{name} {model} {ctrl} {}: {why}", method.name()));
                            continue;
                        }
                        Err(e) => return Err(e),
                    };
                    let times: Vec<f64> =
                        res.steps.iter().map(|s| s.outcome.solve_seconds).collect();
                    let func: f64 = res.steps.iter().map(|s| s.outcome.function_seconds).sum();
                    let total: f64 = times.iter().sum();
                    let floor = res.floor.as_ref();
                    let (same_nlp_seconds, baseline_seconds, baseline_iterations) = match baseline {
                        Some(_) => {
                            let instance = export.join("step0.json");
                            let ours = crate::crosscheck::solve_instance_repeated(
                                &instance,
                                crate::nlp::backend::Backend::Casadi,
                                BASELINE_REPEATS,
                            )?;
                            let r = python_baseline(
                                &instance,
                                &export.join("step0.casadi-python.json"),
                            )?;
                            (
                                Some(ours.t_wall_total),
                                Some(r.t_wall_total),
                                Some(r.iterations),
                            )
                        }
                        None => (None, None, None),
                    };
                    let paper =
                        paper_closed_loop(name, model)
                            .map(|p| if ctrl == "mpc" { p[0] } else { p[2] });
                    let med = median(times.clone());
                    if method == crate::nlp::backend::Method::Ipopt {
                        ipopt_median = Some(med);
                        ipopt_objective = Some(res.accumulated_objective);
                    }
                    let objective_vs_ipopt = ipopt_objective
                        .map(|j: f64| (res.accumulated_objective - j).abs() / j.abs().max(1.0));
                    let split = |f: fn(&crate::nlp::controller::StepOutcome) -> Option<f64>| {
                        let v: Vec<f64> = res.steps.iter().filter_map(|s| f(&s.outcome)).collect();
                        (!v.is_empty()).then(|| median(v))
                    };
                    let row = BenchRow {
                        plant: name.clone(),
                        model: model.clone(),
                        controller: ctrl.clone(),
                        solver: method.name().to_string(),
                        ratio_to_ipopt: ipopt_median.map(|i| med / i),
                        objective_vs_ipopt,
                        within_tolerance: objective_vs_ipopt
                            .map(|r| r <= objective_tolerance(method) && res.failures == 0),
                        preparation_seconds: split(|o| o.preparation_seconds),
                        feedback_seconds: split(|o| o.feedback_seconds),
                        accumulated_objective: res.accumulated_objective,
                        steps: res.steps.len(),
                        min_seconds: times.iter().copied().fold(f64::INFINITY, f64::min),
                        median_seconds: median(times.clone()),
                        max_seconds: res.max_solve_seconds,
                        mean_iterations: res.mean_iterations,
                        function_share: func / total.max(1e-300),
                        build_seconds: res.build_seconds,
                        failures: res.failures,
                        paper_seconds: paper,
                        first_step_seconds: times[0],
                        same_nlp_seconds,
                        baseline_seconds,
                        baseline_iterations,
                        floor_seconds: floor.map(|f| f.solve_seconds),
                        floor_iterations: floor.map(|f| f.iterations),
                        floor_solved: floor.is_some_and(|f| f.status.is_success()),
                        floor_status: floor
                            .map_or("last step fell back".into(), |f| f.status.to_string()),
                    };
                    progress.line(&format!(
                    "{name} {model} {ctrl}: median {:.4} s ({} steps, {:.1} s wall), functions {:.0} %, build {:.2} s",
                    row.median_seconds,
                    row.steps,
                    t.elapsed().as_secs_f64(),
                    100.0 * row.function_share,
                    row.build_seconds
                ));
                    rows.push(row);
                }
            }
        }
    }
    let f = crate::reproduce::fmt_opt;
    let table = Table {
        title: "Per-step solve times (wall time per closed-loop step, per solver)".into(),
        columns: [
            "plant",
            "model",
            "controller",
            "solver",
            "median / IPOPT median",
            "RTI preparation / feedback (s)",
            "accumulated objective",
            "objective vs IPOPT (rel.)",
            "steps",
            "min (s)",
            "median (s)",
            "max (s)",
            "paper (s)",
            "paper / median",
            "floor (s)",
            "paper / floor",
            "mean iterations",
            "function evaluations (% of solve)",
            "build (s)",
            "failures",
            "first step ours (s)",
            "same NLP ours (s)",
            "same NLP CasADi-Python (s)",
            "ours / CasADi-Python",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows: rows
            .iter()
            .map(|r| {
                vec![
                    r.plant.clone(),
                    r.model.clone(),
                    r.controller.clone(),
                    r.solver.clone(),
                    f(r.ratio_to_ipopt, 3),
                    match (r.preparation_seconds, r.feedback_seconds) {
                        (Some(p), Some(b)) => format!("{p:.4} / {b:.4}"),
                        _ => "-".into(),
                    },
                    format!("{:.6}", r.accumulated_objective),
                    match (r.objective_vs_ipopt, r.within_tolerance) {
                        (Some(d), Some(ok)) => {
                            format!("{d:.1e} ({})", if ok { "within" } else { "OUTSIDE" })
                        }
                        _ => "-".into(),
                    },
                    r.steps.to_string(),
                    format!("{:.4}", r.min_seconds),
                    format!("{:.4}", r.median_seconds),
                    format!("{:.4}", r.max_seconds),
                    f(r.paper_seconds, 2),
                    f(r.paper_seconds.map(|p| p / r.median_seconds), 1),
                    match (r.floor_seconds, r.floor_iterations) {
                        // A QP backend reports no iteration count (-1).
                        (Some(s), Some(i)) if r.floor_solved && i < 0 => format!("{s:.4}"),
                        (Some(s), Some(i)) if r.floor_solved => {
                            format!("{s:.4} ({i} it.)")
                        }
                        _ => format!("- ({})", r.floor_status),
                    },
                    f(
                        r.paper_seconds
                            .zip(r.floor_seconds)
                            .filter(|_| r.floor_solved)
                            .map(|(p, s)| p / s),
                        1,
                    ),
                    if r.mean_iterations < 0.0 {
                        "-".to_string()
                    } else {
                        format!("{:.1}", r.mean_iterations)
                    },
                    if r.function_share.is_sign_negative() {
                        "-".to_string()
                    } else {
                        format!("{:.0}", 100.0 * r.function_share)
                    },
                    format!("{:.2}", r.build_seconds),
                    r.failures.to_string(),
                    format!("{:.4}", r.first_step_seconds),
                    f(r.same_nlp_seconds, 4),
                    f(r.baseline_seconds, 4),
                    f(r.same_nlp_seconds.zip(r.baseline_seconds).map(|(a, b)| a / b), 2),
                ]
            })
            .collect(),
        notes: std::iter::once(format!(
            "Measured on {} CPUs with OMP_NUM_THREADS={}; the NLP is built once per row (build \
             column) and every step only solves. The CasADi-Python baseline solves the row's \
             exported first-step NLP (same options) through scripts/crosscheck_casadi.py in the \
             same run, {} times from the same start, and so does our CasADi nlpsol on the same \
             exported NLP (same NLP columns, shortest of each; the first-step column is the \
             closed loop's own cold solve). Floor: the last step's NLP re-solved by the warm solver from its own \
             primal-dual solution, a lower bound on any warm-started step with this NLP and \
             these options; paper / floor bounds the ratio a better initialisation could reach. \
             TPWL/POD-TPWL weights: {}; NN: {}; graphs: {}; tracked outputs: {}; single-piece \
             TPWL/POD-TPWL: {} (auto: condensed under ipopt).{}{}",
            Provenance::collect().machine.cpus,
            std::env::var("OMP_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
            BASELINE_REPEATS,
            opts.weights.name(),
            opts.nn.name(),
            opts.graph.name(),
            opts.tracked.name(),
            opts.single_piece.name(),
            extra_options_note(&opts.ipopt, &opts.ipopt_warm),
            if opts.jit {
                " NLP functions compiled (gcc -O1, --jit); the build column includes a compile \
                 unless the library was cached."
            } else {
                ""
            }
        ))
        .chain(std::iter::once(
            "Objective vs IPOPT: the accumulated closed-loop objective relative to IPOPT's on \
             the same row in this run; within = inside the tolerance of issue 22 (converged \
             methods 1e-6, RTI 0.5 %) and no fallback."
                .to_string(),
        ))
        .chain(refused.iter().map(|r| format!("Refused or failed (no row): {r}")))
        .collect(),
    };
    table.write(&opts.out, "bench")?;
    write_json(
        &opts.out.join("bench-rows.json"),
        &serde_json::json!({
            "schema": "mpc-compare/bench/v1",
            "provenance": Provenance::collect(),
            "extra_options": opts.ipopt.iter().map(|(k, v)| (k.clone(), format!("{v:?}"))).collect::<std::collections::BTreeMap<_, _>>(),
            "extra_warm_options": opts.ipopt_warm.iter().map(|(k, v)| (k.clone(), format!("{v:?}"))).collect::<std::collections::BTreeMap<_, _>>(),
            "compiled_functions": opts.jit,
            "weights": opts.weights.name(),
            "nn": opts.nn.name(),
            "graph": opts.graph.name(),
            "tracked": opts.tracked.name(),
            "single_piece": opts.single_piece.name(),
            "rows": rows,
        }),
    )?;
    println!("{}", table.markdown());
    Ok(rows)
}
