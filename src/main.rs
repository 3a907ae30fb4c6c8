//! The `mpc-compare` command line. Every failure is one line on stderr and a non-zero exit.
#![forbid(unsafe_code)]
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use models::integrator::OdeOptions;
use mpc_compare::io::{write_atomic, write_json, Provenance};
use mpc_compare::sim::open_loop::{self, InputSignal, OpenLoopSpec};
use mpc_compare::units::minutes_to_model;

#[derive(Parser)]
#[command(
    name = "mpc-compare",
    version,
    about = "Model approximation methods inside MPC: TPWL, POD, subspace ID and NN surrogates on benchmark plants"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a plant open loop with the stiff integrator (piecewise-constant inputs).
    Simulate(SimulateArgs),
    /// Fit one surrogate on the plant's training data (generated and cached on first use).
    Identify(IdentifyArgs),
    /// Fit the study's surrogates and compare their open-loop predictions on a validation
    /// signal, beside the paper's values (table as Markdown/CSV/JSON, figure as SVG/PNG).
    OpenLoop(OpenLoopArgs),
    /// Run one closed loop: a controller (mpc, empc) predicting with a model (original or a
    /// surrogate) applied to the original plant; prints a one-row table.
    Solve(SolveArgs),
    /// The whole study: data, surrogates, open-loop and closed-loop tables for every model and
    /// controller, figures, report.md (verdicts on the paper's conclusions) and manifest.json.
    Reproduce(ReproduceArgs),
    /// Per-row solve-time distributions, iterations, function-evaluation share and build time,
    /// optionally against CasADi's Python interface on the same NLP.
    Bench(BenchArgs),
    /// Compare two NLP result files (any backend writing the schema); exit code 1 when they
    /// disagree beyond the tolerances.
    Crosscheck(CrosscheckArgs),
    /// Solve an exported NLP instance with this crate's CasADi/IPOPT and write the result.
    NlpSolve(NlpSolveArgs),
    /// Print versions of the toolchain (crate, CasADi, IPOPT) and the plants available.
    Info,
}

#[derive(clap::Args)]
struct ReproduceArgs {
    /// Plant: alkylation, bsm1 or all.
    #[arg(long, default_value = "all")]
    plant: String,
    /// Short closed loops (alkylation 4 steps, BSM1 3 steps): the whole run in a few minutes.
    #[arg(long)]
    quick: bool,
    /// Output directory (tables, figures, report.md, manifest.json; cache/ inside).
    #[arg(long, default_value = "results/reproduce")]
    out: PathBuf,
    /// Regenerate the data and refit every surrogate even when cached.
    #[arg(long)]
    force: bool,
}

/// `--ipopt KEY=VALUE` arguments as typed CasADi options (a key without a dot is an IPOPT
/// option: `tol=1e-6` is `ipopt.tol`).
fn parse_ipopt_options(args: &[String]) -> Result<Vec<(String, casadi_ffi::OptValue)>> {
    let mut extra = Vec::new();
    for kv in args {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("--ipopt {kv}: expected KEY=VALUE"))?;
        let key = if k.contains('.') {
            k.to_string()
        } else {
            format!("ipopt.{k}")
        };
        let value: casadi_ffi::OptValue = if let Ok(i) = v.parse::<i64>() {
            i.into()
        } else if let Ok(f) = v.parse::<f64>() {
            f.into()
        } else {
            v.into()
        };
        extra.push((key, value));
    }
    Ok(extra)
}

#[derive(clap::Args)]
struct SolveArgs {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Model: original, tpwl-<S>, pod-tpwl-<S>, subspace, nn, nn-sigmoid, nn-swish.
    #[arg(long, default_value = "original")]
    model: String,
    /// Controller: mpc (tracking) or empc (economic).
    #[arg(long)]
    controller: String,
    /// Closed-loop steps (default: 20 for alkylation, 48 for bsm1).
    #[arg(long)]
    steps: Option<usize>,
    /// Prediction horizon (default: the study's, 15 / 10).
    #[arg(long)]
    horizon: Option<usize>,
    /// IPOPT iteration limit (forces failures when small; the fallback is then applied).
    #[arg(long)]
    max_iter: Option<u32>,
    /// Radau collocation degree for continuous-time models (1..=4; default: alkylation 2, bsm1 1).
    #[arg(long)]
    degree: Option<usize>,
    /// Warm start: full (shifted primal and dual solution, IPOPT warm-start options), primal
    /// (shifted primal only) or off (every step cold).
    #[arg(long, default_value = "full")]
    warm: String,
    /// Extra IPOPT/CasADi option KEY=VALUE (repeatable), e.g. ipopt.linear_solver=spral.
    #[arg(long = "ipopt", value_name = "KEY=VALUE")]
    ipopt: Vec<String>,
    /// Cache directory for data and surrogates.
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
    /// Write the full run (trajectories, per-step statistics) as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Export one step's NLP (CasADi-serialized, with bounds, parameters, guess, options) and
    /// our result into this directory, for `crosscheck` against other backends.
    #[arg(long)]
    export: Option<PathBuf>,
    /// The step that `--export` writes.
    #[arg(long, default_value_t = 0)]
    export_step: usize,
    /// NLP backend: casadi (CasADi's nlpsol, the wheel's Ipopt 3.14) or ipopt-debian (Debian's
    /// Ipopt 3.11 driven from Rust, callbacks into CasADi Functions).
    #[arg(long, default_value = "casadi")]
    backend: String,
    /// Evaluate the NLP functions from C code generated by CasADi and compiled with the system
    /// gcc (-O1), cached in <out-dir>/compiled/ by a hash of the code: the first run of an NLP
    /// compiles (tens of seconds for the NN, minutes for TPWL/POD-TPWL), later runs load it.
    /// casadi backend only.
    #[arg(long)]
    jit: bool,
    /// Transcription of the subspace LTI model: condensed (inputs only, states substituted),
    /// sparse (inputs and states, dynamics as equality constraints) or auto (condensed when the
    /// model has more states than inputs).
    #[arg(long, default_value = "auto")]
    lti: String,
    /// Transcription of the TPWL/POD-TPWL weights: lifted (the relative distances as decision
    /// variables with linear defining constraints), lifted-weights (the softmax weights as
    /// variables too), inline (the weights as expressions of the states) or auto (lifted when
    /// the model has more than one piece).
    #[arg(long, default_value = "auto")]
    weights: String,
    /// Transcription of the NN predictor: lifted (the hidden layers' pre-activations as
    /// decision variables with their defining constraints), inline (the outputs as explicit
    /// equations of the inputs) or auto (lifted when the last hidden layer has fewer units than
    /// the horizon has inputs).
    #[arg(long, default_value = "auto")]
    nn: String,
    /// CasADi graph of the TPWL/POD-TPWL and NN horizons (the original plants are SX, the
    /// subspace model MX from order 10): sx (scalar graphs), mx (matrix-valued graphs; an NN
    /// only in its inline form) or auto (MX for dense blended pieces and for an inline NN of
    /// 10,000 weights or more).
    #[arg(long, default_value = "auto")]
    graph: String,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Plant: alkylation, bsm1 or all.
    #[arg(long, default_value = "all")]
    plant: String,
    /// Models, comma-separated (default: original and the study's surrogates).
    #[arg(long, value_delimiter = ',')]
    model: Vec<String>,
    /// Controllers, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "mpc,empc")]
    controller: Vec<String>,
    /// Closed-loop steps per row (default: 4 alkylation, 3 BSM1).
    #[arg(long)]
    steps: Option<usize>,
    /// Also solve each row's first-step NLP with this baseline: casadi-python.
    #[arg(long)]
    baseline: Option<String>,
    /// Output directory (bench.md/csv/json, exported NLPs, cache/).
    #[arg(long, default_value = "results/bench")]
    out: PathBuf,
    /// Extra IPOPT/CasADi option KEY=VALUE for every row (repeatable), to measure an option
    /// against a run without it.
    #[arg(long = "ipopt", value_name = "KEY=VALUE")]
    ipopt: Vec<String>,
    /// Evaluate the NLP functions from compiled C code (as `solve --jit`; cached in
    /// <out>/cache/compiled/).
    #[arg(long)]
    jit: bool,
    /// Transcription of the TPWL/POD-TPWL weights, as `solve --weights`.
    #[arg(long, default_value = "auto")]
    weights: String,
    /// Transcription of the NN predictor, as `solve --nn`.
    #[arg(long, default_value = "auto")]
    nn: String,
    /// CasADi graph of the TPWL/POD-TPWL and NN horizons, as `solve --graph`.
    #[arg(long, default_value = "auto")]
    graph: String,
}

#[derive(clap::Args)]
struct CrosscheckArgs {
    /// Result file A (schema mpc-compare/nlp-result/v1).
    a: PathBuf,
    /// Result file B (the reference).
    b: PathBuf,
    /// Relative objective tolerance.
    #[arg(long, default_value_t = 1e-8)]
    tol_objective: f64,
    /// Tolerance on max |x_a - x_b| / max(1, |x_b|).
    #[arg(long, default_value_t = 1e-6)]
    tol_x: f64,
    /// Allowed constraint violation of each result (default: IPOPT's own constr_viol_tol,
    /// the feasibility it accepts as converged).
    #[arg(long, default_value_t = 1e-4)]
    tol_violation: f64,
    /// Allowed difference in IPOPT iterations (default: reported only).
    #[arg(long)]
    tol_iterations: Option<i64>,
}

#[derive(clap::Args)]
struct NlpSolveArgs {
    /// NLP instance file (schema mpc-compare/nlp-instance/v1).
    instance: PathBuf,
    /// Where to write the result (schema mpc-compare/nlp-result/v1).
    #[arg(long)]
    out: PathBuf,
    /// NLP backend: casadi (result backend "casadi-rust") or ipopt-debian.
    #[arg(long, default_value = "casadi")]
    backend: String,
    /// Solve the instance this many times from the same start; the result is the first
    /// solve's, its t_wall_total the shortest (as scripts/crosscheck_casadi.py --repeat).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
}

#[derive(clap::Args)]
struct IdentifyArgs {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Model: tpwl-<S>, pod-tpwl-<S>, subspace, nn, nn-sigmoid, nn-swish.
    #[arg(long)]
    model: String,
    /// Output directory (data sets and surrogates are cached under it).
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
    /// Regenerate the data and refit even if cached.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
struct OpenLoopArgs {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Comma-separated models (default: the study's models for the plant).
    #[arg(long, value_delimiter = ',')]
    models: Option<Vec<String>>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
    /// Regenerate the data and refit even if cached.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Duration in days.
    #[arg(long, conflicts_with_all = ["hours", "minutes"])]
    days: Option<f64>,
    /// Duration in hours.
    #[arg(long, conflicts_with = "minutes")]
    hours: Option<f64>,
    /// Duration in minutes.
    #[arg(long)]
    minutes: Option<f64>,
    /// Output sampling period in minutes (default: 15 for bsm1, 2 for alkylation).
    #[arg(long)]
    sample_minutes: Option<f64>,
    /// Initial state: "generic" (BSM1's generic start of the reference simulation; alkylation's
    /// InitPoint of the published code) or "nominal" (the published steady state).
    #[arg(long, default_value = "generic")]
    start: String,
    /// Piecewise-constant inputs: rows "t u_1 .. u_nu" in model time units (bsm1: days, physical
    /// KLa5 and Qa; alkylation: seconds, normalised inputs). Default: nominal inputs.
    #[arg(long)]
    input_file: Option<PathBuf>,
    /// BSM1 influent: constant (default), dry or rain (the IWA 14-day files; storm is not shipped) or FILE (t [d], 13 ASM1 concentrations, Q0; or the 22-column bsm2-python layout).
    #[arg(long)]
    influent: Option<PathBuf>,
    /// Integrator relative tolerance.
    #[arg(long, default_value_t = 1e-6)]
    rtol: f64,
    /// Integrator absolute tolerance.
    #[arg(long, default_value_t = 1e-6)]
    atol: f64,
    /// Write the trajectory: .json (with provenance and statistics) or .csv.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // --help and --version are successes; usage errors exit 2 with clap's message.
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // Keep IPOPT's and MUMPS' freed work arrays in the heap between solves (see
    // casadi_ffi::keep_freed_memory: page faults cost a small solve about 15 %).
    if !casadi_ffi::keep_freed_memory() {
        eprintln!("warning: glibc refused the malloc settings; small solves may be slower");
    }
    // SIGINT: remove the temporary files of writes in progress (complete files stay; caches are
    // reused by the next run), then exit 130 as a shell does.
    let _ = ctrlc::set_handler(|| {
        mpc_compare::io::remove_temporaries();
        eprintln!("\ninterrupted: partial files removed; re-running resumes from the cache");
        std::process::exit(130);
    });
    // The libcasadi loaded at run time must be the one we were built against (a pip upgrade
    // of the wheel keeps the library's file name); the message names scripts/setup.sh.
    if let Err(e) = casadi_ffi::check_installation() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Simulate(a) => simulate(a),
        Command::Identify(a) => identify(a),
        Command::OpenLoop(a) => open_loop_cmd(a),
        Command::Solve(a) => solve(a),
        Command::Reproduce(a) => reproduce(a),
        Command::Crosscheck(a) => crosscheck(a),
        Command::Bench(a) => {
            let plants = match a.plant.as_str() {
                "all" => mpc_compare::reproduce::PLANTS
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                p => vec![p.to_string()],
            };
            mpc_compare::bench::run(&mpc_compare::bench::Options {
                plants,
                models: a.model,
                controllers: a.controller,
                steps: a.steps,
                baseline: a.baseline,
                out: a.out,
                ipopt: parse_ipopt_options(&a.ipopt)?,
                jit: a.jit,
                weights: mpc_compare::nlp::horizon::WeightForm::parse(&a.weights)?,
                nn: mpc_compare::nlp::horizon::NnForm::parse(&a.nn)?,
                graph: mpc_compare::nlp::horizon::Transcription::parse(&a.graph)?,
            })
            .map(|_| ())
        }
        Command::NlpSolve(a) => nlp_solve(a),
        Command::Info => {
            let p = Provenance::collect();
            println!("mpc-compare {}", p.tool_version);
            println!(
                "CasADi {} ({}; loaded at run time: {})",
                p.casadi_version,
                casadi_ffi::casadi_lib_dir(),
                casadi_ffi::casadi_runtime_version()
            );
            println!("IPOPT {} (bundled with the casadi wheel)", p.ipopt_version);
            if casadi_ffi::debian_ipopt::available() {
                println!(
                    "Debian IPOPT {} (backend ipopt-debian)",
                    casadi_ffi::debian_ipopt::version()
                );
            } else {
                println!("Debian IPOPT: not built in (backend ipopt-debian unavailable; run scripts/setup.sh and rebuild)");
            }
            println!("plants: {}", models::PLANT_NAMES.join(", "));
            Ok(())
        }
    }
}

fn positive(name: &str, v: f64) -> Result<f64> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        bail!("--{name} must be a positive number, got {v}")
    }
}

fn simulate(a: SimulateArgs) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let unit = plant.time_unit();
    let minutes = match (a.days, a.hours, a.minutes) {
        (Some(d), _, _) => positive("days", d)? * 1440.0,
        (_, Some(h), _) => positive("hours", h)? * 60.0,
        (_, _, Some(m)) => positive("minutes", m)?,
        _ => bail!("give the duration with --days, --hours or --minutes"),
    };
    let default_sample = if plant.name() == "bsm1" { 15.0 } else { 2.0 };
    let sample_min = positive("sample-minutes", a.sample_minutes.unwrap_or(default_sample))?;
    let duration = minutes_to_model(minutes, unit)?;
    let sample = minutes_to_model(sample_min, unit)?.min(duration);
    positive("rtol", a.rtol)?;
    positive("atol", a.atol)?;
    let x0 = open_loop::initial_state(plant.as_ref(), &a.start)?;
    let inputs = match &a.input_file {
        Some(p) => InputSignal::from_file(p, plant.nu(), &plant.input_bounds())?,
        None => InputSignal::constant(plant.nominal().u),
    };
    let dist = open_loop::disturbance(plant.as_ref(), a.influent.as_deref())?;
    if let (Some(i), "bsm1") = (&a.influent, plant.name()) {
        models::bsm1::influent::Influent::named(&i.to_string_lossy())?
            .check_covers(0.0, duration)?;
    }
    if let Some(out) = &a.out {
        check_output_path(out)?;
    }
    let spec = OpenLoopSpec {
        duration,
        sample,
        x0,
        inputs,
        options: OdeOptions {
            rtol: a.rtol,
            atol: a.atol,
            ..Default::default()
        },
    };
    let n = (duration / sample).round().max(1.0) as u64;
    let bar = indicatif::ProgressBar::new(n);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} samples, {elapsed} elapsed, eta {eta}",
        )
        .expect("valid template"),
    );
    bar.set_message(format!("simulating {}", plant.name()));
    let traj = open_loop::run(plant.as_ref(), dist.as_ref(), &spec, |f| {
        bar.set_position((f * n as f64).round() as u64)
    })
    .with_context(|| format!("simulating {}", plant.name()))?;
    bar.finish_and_clear();

    let s = traj.integrator;
    let mut summary = format!(
        "{}: {} {unit} simulated in {:.2} s wall ({} steps, {} rejected, {} rhs, {} Jacobians, {} LU)",
        plant.name(),
        fmt_g(duration),
        traj.wall_seconds,
        s.steps,
        s.rejected,
        s.rhs_evals,
        s.jac_evals,
        s.lu_factorizations
    );
    let mut perf_json = serde_json::Value::Null;
    if plant.name() == "bsm1" {
        let last = traj.t.len() - 1;
        let p = models::bsm1::indices::Performance::evaluate(&[models::bsm1::indices::Sample {
            t: traj.t[last],
            y: &traj.y[last],
            u: &traj.u[last],
            qe: dist.at(traj.t[last])[13] - models::bsm1::QW,
        }]);
        summary += &format!(
            "; final EQ {:.2}, AE {:.2}, PE {:.2}, ME {:.1}, SP {:.2}, OCI {:.1}",
            p.eq, p.ae, p.pe, p.me, p.sp, p.oci
        );
        let avg = open_loop::bsm1_performance(&traj, dist.as_ref());
        perf_json = serde_json::json!({ "final_instantaneous": p, "run_average": avg });
    } else {
        let y = traj.y.last().expect("at least one sample");
        summary += &format!("; final {} = {:.4}", plant.output_names()[0], y[0]);
    }
    if let Some(out) = &a.out {
        write_trajectory(out, plant.as_ref(), &traj, &spec, &a, perf_json)?;
        summary += &format!("; wrote {}", out.display());
    }
    println!("{summary}");
    Ok(())
}

fn fmt_g(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

fn check_output_path(out: &std::path::Path) -> Result<()> {
    match out.extension().and_then(|e| e.to_str()) {
        Some("json") | Some("csv") => {}
        _ => bail!("--out {}: use a .json or .csv file name", out.display()),
    }
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    if !dir.is_dir() {
        bail!(
            "--out {}: directory {} does not exist",
            out.display(),
            dir.display()
        );
    }
    let probe = tempfile::NamedTempFile::new_in(dir);
    if probe.is_err() {
        bail!(
            "--out {}: directory {} is not writable",
            out.display(),
            dir.display()
        );
    }
    Ok(())
}

fn write_trajectory(
    out: &std::path::Path,
    plant: &dyn models::DynPlant,
    traj: &open_loop::Trajectory,
    spec: &OpenLoopSpec,
    a: &SimulateArgs,
    performance: serde_json::Value,
) -> Result<()> {
    if out.extension().and_then(|e| e.to_str()) == Some("csv") {
        let mut text = String::new();
        let mut header = vec![format!("t_{}", traj.time_unit)];
        header.extend(plant.input_names());
        header.extend(plant.output_names());
        header.extend(plant.state_names());
        text += &header.join(",");
        text.push('\n');
        for k in 0..traj.t.len() {
            let mut row = vec![format!("{:.17e}", traj.t[k])];
            row.extend(
                traj.u[k]
                    .iter()
                    .chain(&traj.y[k])
                    .chain(&traj.x[k])
                    .map(|v| format!("{v:.17e}")),
            );
            text += &row.join(",");
            text.push('\n');
        }
        return write_atomic(out, text.as_bytes());
    }
    let doc = serde_json::json!({
        "schema": "mpc-compare/simulation/v1",
        "provenance": Provenance::collect(),
        "plant": plant.name(),
        "start": a.start,
        "duration": spec.duration,
        "sample": spec.sample,
        "input_file": a.input_file,
        "influent": a.influent,
        "integrator": { "method": "TR-BDF2 (exact CasADi Jacobian)", "options": spec.options, "stats": traj.integrator },
        "wall_seconds": traj.wall_seconds,
        "state_names": plant.state_names(),
        "input_names": plant.input_names(),
        "output_names": plant.output_names(),
        "performance": performance,
        "trajectory": { "time_unit": traj.time_unit, "t": traj.t, "u": traj.u, "y": traj.y, "x": traj.x },
    });
    write_json(out, &doc)
}

fn prepare_out_dir(dir: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("output directory {} is not writable", dir.display()))?;
    Ok(())
}

/// Training (or validation) data for the plant, from the cache or freshly simulated.
fn study_data(
    plant: &dyn models::DynPlant,
    dir: &std::path::Path,
    validation: bool,
    force: bool,
) -> Result<mpc_compare::data::DataSet> {
    let spec = mpc_compare::data::DataSpec::study(plant, validation)?;
    let dist = open_loop::disturbance(plant, None)?;
    let bar = indicatif::ProgressBar::new(spec.samples as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len}, eta {eta}")
            .expect("valid template"),
    );
    bar.set_message(format!(
        "{} {} data",
        plant.name(),
        if validation { "validation" } else { "training" }
    ));
    let started = std::time::Instant::now();
    let (ds, cached) =
        mpc_compare::pipeline::ensure_data(plant, dist.as_ref(), &spec, dir, force, |k, _| {
            bar.set_position(k as u64)
        })?;
    bar.finish_and_clear();
    eprintln!(
        "{} {} data: {} samples, seed {}, {} ({:.1} s)",
        plant.name(),
        if validation { "validation" } else { "training" },
        ds.len(),
        ds.spec.seed,
        if cached { "cached" } else { "simulated" },
        started.elapsed().as_secs_f64()
    );
    Ok(ds)
}

fn identify(a: IdentifyArgs) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let spec = mpc_compare::surrogate::ModelSpec::parse(&a.model)?;
    if spec == mpc_compare::surrogate::ModelSpec::Original {
        bail!(
            "'original' is the plant itself; choose a surrogate ({})",
            mpc_compare::surrogate::SURROGATE_NAMES
        );
    }
    prepare_out_dir(&a.out_dir)?;
    let train = study_data(plant.as_ref(), &a.out_dir, false, a.force)?;
    let (s, secs, cached) = mpc_compare::pipeline::ensure_surrogate(
        plant.as_ref(),
        &train,
        &a.model,
        &a.out_dir,
        a.force,
        |m| eprintln!("  {m}"),
    )?;
    let path = mpc_compare::pipeline::surrogate_path(&a.out_dir, plant.as_ref(), &a.model, &train)?;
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
    Ok(())
}

fn open_loop_cmd(a: OpenLoopArgs) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let list: Vec<String> = match a.models {
        Some(v) => v,
        None => mpc_compare::pipeline::study_models(plant.name())
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    for m in &list {
        if mpc_compare::surrogate::ModelSpec::parse(m)?
            == mpc_compare::surrogate::ModelSpec::Original
        {
            bail!(
                "'original' has no open-loop error (it is the reference); remove it from --models"
            );
        }
    }
    prepare_out_dir(&a.out_dir)?;
    let train = study_data(plant.as_ref(), &a.out_dir, false, a.force)?;
    let val = study_data(plant.as_ref(), &a.out_dir, true, a.force)?;
    let (table, _) = mpc_compare::pipeline::open_loop_study(
        plant.as_ref(),
        &train,
        &val,
        &list,
        &a.out_dir,
        &a.out_dir,
        a.force,
        |m| eprintln!("{m}"),
    )?;
    println!("{}", table.markdown());
    println!(
        "wrote {}/open-loop-{}.{{md,csv,json,svg,png}}",
        a.out_dir.display(),
        plant.name()
    );
    Ok(())
}

fn solve(a: SolveArgs) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let spec = mpc_compare::surrogate::ModelSpec::parse(&a.model)?;
    if !mpc_compare::nlp::controller::Objective::NAMES.contains(&a.controller.as_str()) {
        bail!(
            "unknown controller '{}'; valid controllers: {}",
            a.controller,
            mpc_compare::nlp::controller::Objective::NAMES.join(", ")
        );
    }
    if a.steps == Some(0) {
        bail!("--steps must be at least 1");
    }
    if a.horizon == Some(0) {
        bail!("--horizon must be at least 1");
    }
    let backend = mpc_compare::nlp::backend::Backend::parse(&a.backend)?;
    if a.jit && backend != mpc_compare::nlp::backend::Backend::Casadi {
        bail!("--jit applies to the casadi backend only");
    }
    let lti_form = mpc_compare::nlp::horizon::LtiForm::parse(&a.lti)?;
    let weights = mpc_compare::nlp::horizon::WeightForm::parse(&a.weights)?;
    let nn_form = mpc_compare::nlp::horizon::NnForm::parse(&a.nn)?;
    let graph = mpc_compare::nlp::horizon::Transcription::parse(&a.graph)?;
    // (warm start, warm duals)
    let warm = match a.warm.as_str() {
        "full" => (true, true),
        "primal" => (true, false),
        "off" => (false, false),
        other => bail!("unknown --warm '{other}'; valid: full, primal, off"),
    };
    let extra = parse_ipopt_options(&a.ipopt)?;
    if let Some(out) = &a.out {
        check_output_path(out)?;
    }
    prepare_out_dir(&a.out_dir)?;
    let train = if spec == mpc_compare::surrogate::ModelSpec::Original {
        None
    } else {
        Some(study_data(plant.as_ref(), &a.out_dir, false, false)?)
    };
    let dist = open_loop::disturbance(plant.as_ref(), None)?;
    let ss = mpc_compare::study::steady_state(plant.name())?;
    eprintln!(
        "{} economic steady state: y_s[0] = {:.4}, u_s = {:?} ({}, {} iterations)",
        plant.name(),
        ss.y[0],
        ss.u.iter()
            .map(|v| (v * 1e4).round() / 1e4)
            .collect::<Vec<_>>(),
        ss.status,
        ss.iterations
    );
    let mut setup = mpc_compare::study::setup(
        plant.as_ref(),
        dist.as_ref(),
        &a.model,
        &a.controller,
        a.steps,
        &ss,
        train.as_ref(),
        &a.out_dir,
    )?;
    if let Some(h) = a.horizon {
        setup.options.horizon = h;
    }
    if let Some(m) = a.max_iter {
        setup.options.ipopt.insert("ipopt.max_iter", m as i64);
        setup.options.ipopt_warm.insert("ipopt.max_iter", m as i64);
    }
    if let Some(d) = a.degree {
        setup.options.degree = d;
    }
    if let Some(dir) = &a.export {
        if a.export_step >= setup.steps {
            bail!(
                "--export-step {} is past the last step ({})",
                a.export_step,
                setup.steps - 1
            );
        }
        setup.export = Some((dir.clone(), a.export_step));
    }
    setup.options.backend = backend;
    setup.options.lti_form = lti_form;
    setup.options.weights = weights;
    setup.options.nn = nn_form;
    setup.options.graph = graph;
    match warm {
        (false, _) => setup.options.warm_start = false,
        (true, false) => setup.options.warm_duals = false,
        (true, true) => {}
    }
    for (key, value) in extra {
        setup.options.ipopt.insert(&key, value);
    }
    if a.jit {
        setup.options.compile = Some(mpc_compare::nlp::compiled::CompileSettings::new(
            &a.out_dir.join("compiled"),
        ));
    }
    let steps = setup.steps;
    let controller_options = serde_json::to_value(&setup.options)?;
    let horizon = setup.options.horizon;
    let bar = indicatif::ProgressBar::new(steps as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} steps, eta {eta}")
            .expect("valid template"),
    );
    bar.set_message(format!("{} {} {}", plant.name(), a.model, a.controller));
    let res = mpc_compare::sim::closed_loop::run(setup, |k, _, o| {
        bar.set_position(k as u64);
        if o.fallback {
            bar.println(format!(
                "step {k}: IPOPT {} after {} iterations; fallback input applied",
                o.status, o.iterations
            ));
        }
    })?;
    bar.finish_and_clear();
    let order = match &spec {
        mpc_compare::surrogate::ModelSpec::Original => Some(plant.nx()),
        _ => {
            let train = train
                .as_ref()
                .expect("surrogate runs load the training data");
            let (s, _, _) = mpc_compare::pipeline::ensure_surrogate(
                plant.as_ref(),
                train,
                &a.model,
                &a.out_dir,
                false,
                |_| {},
            )?;
            s.order()
        }
    };
    println!("| plant | model | controller | order | steps | mean solve (s) | max solve (s) | mean iterations | objective | failures | build (s) |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    println!(
        "| {} | {} | {} | {} | {} | {:.4} | {:.4} | {:.1} | {:.2} | {} | {:.2} |",
        plant.name(),
        a.model,
        a.controller,
        order.map(|o| o.to_string()).unwrap_or_else(|| "-".into()),
        res.steps.len(),
        res.mean_solve_seconds,
        res.max_solve_seconds,
        res.mean_iterations,
        res.accumulated_objective,
        res.failures,
        res.build_seconds
    );
    if let Some(out) = &a.out {
        let doc = serde_json::json!({
            "schema": "mpc-compare/closed-loop/v1",
            "provenance": Provenance::collect(),
            "plant": plant.name(),
            "model": a.model,
            "controller": a.controller,
            "horizon": horizon,
            "steady_state": ss,
            "controller_options": controller_options,
            "training_data": train.as_ref().map(|t| serde_json::json!({ "seed": t.spec.seed, "spec_hash": t.spec.hash(), "samples": t.len() })),
            "input_names": plant.input_names(),
            "output_names": plant.output_names(),
            "result": res,
        });
        write_json(out, &doc)?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn reproduce(a: ReproduceArgs) -> Result<()> {
    let plants: Vec<String> = match a.plant.as_str() {
        "all" => mpc_compare::reproduce::PLANTS
            .iter()
            .map(|s| s.to_string())
            .collect(),
        p if mpc_compare::reproduce::PLANTS.contains(&p) => vec![p.to_string()],
        other => bail!(
            "unknown plant '{other}'; valid: {}, all",
            mpc_compare::reproduce::PLANTS.join(", ")
        ),
    };
    let opts = mpc_compare::reproduce::Options {
        plants,
        quick: a.quick,
        out: a.out,
        force: a.force,
    };
    let results = mpc_compare::reproduce::run(&opts)?;
    for p in &results {
        for ctrl in mpc_compare::reproduce::CONTROLLERS {
            let md = std::fs::read_to_string(opts.out.join(format!("{ctrl}-{}.md", p.plant)))?;
            println!("{md}");
        }
    }
    println!("report: {}", opts.out.join("report.md").display());
    Ok(())
}

fn nlp_solve(a: NlpSolveArgs) -> Result<()> {
    check_output_path(&a.out)?;
    let backend = mpc_compare::nlp::backend::Backend::parse(&a.backend)?;
    if a.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let res = mpc_compare::crosscheck::solve_instance_repeated(&a.instance, backend, a.repeat)?;
    eprintln!(
        "{}: {} after {} iterations, objective {:.12e}, {:.4} s (shortest of {})",
        a.instance.display(),
        res.status,
        res.iterations,
        res.objective,
        res.t_wall_total,
        a.repeat
    );
    write_json(&a.out, &res)?;
    Ok(())
}

fn crosscheck(a: CrosscheckArgs) -> Result<()> {
    use mpc_compare::crosscheck::{compare, load_result, Tolerances};
    let ra = load_result(&a.a)?;
    let rb = load_result(&a.b)?;
    let tol = Tolerances {
        objective: a.tol_objective,
        solution: a.tol_x,
        violation: a.tol_violation,
        iterations: a.tol_iterations,
    };
    let checks = compare(&ra, &rb, &tol);
    println!(
        "| check | A ({}) | B ({}) | difference | tolerance | verdict |",
        ra.backend, rb.backend
    );
    println!("|---|---|---|---|---|---|");
    for c in &checks {
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            c.what,
            c.a,
            c.b,
            c.difference,
            c.tolerance,
            if c.ok { "agree" } else { "DISAGREE" }
        );
    }
    let ok = checks.iter().all(|c| c.ok);
    println!(
        "{}: {} and {} {}",
        ra.instance,
        a.a.display(),
        a.b.display(),
        if ok { "agree" } else { "disagree" }
    );
    let feasible = checks
        .iter()
        .any(|c| c.what == "constraint violation" && c.ok);
    if !ok && ra.success && rb.success && ra.status == rb.status && feasible {
        println!(
            "note: both solves converged to feasible points with the same status; a nonconvex NLP \
             can have several local optima, and different IPOPT builds may reach different ones"
        );
    }
    if !ok {
        // The documented verdict exit code: 1 = disagreement (errors also exit 1, with a message).
        std::process::exit(1);
    }
    Ok(())
}
