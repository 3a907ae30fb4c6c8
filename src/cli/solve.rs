//! `mpc-compare solve`: one closed loop of a controller on the original plant.
use std::path::PathBuf;

use anyhow::{bail, Result};
use mpc_compare::crosscheck::CLOSED_LOOP_SCHEMA;
use mpc_compare::io::{write_json, Provenance};
use mpc_compare::nlp::backend::{Backend, Method};
use mpc_compare::nlp::controller::Objective;
use mpc_compare::nlp::horizon::LtiForm;
use mpc_compare::surrogate::ModelSpec;

use super::options::{BackendArgs, CacheArgs, OutFileArgs, SolverArgs, TranscriptionArgs};
use super::{prepare_out_dir, study_data};

const EXAMPLES: &str = "Examples:
  mpc-compare solve --plant alkylation --controller empc --steps 5 --out run.json
  mpc-compare solve --plant bsm1 --model subspace --controller mpc --backend ipopt-debian
  mpc-compare solve --plant alkylation --controller mpc --export nlp/ --export-step 2";

/// Run one closed loop: a controller (mpc, empc) predicting with a model (original or a
/// surrogate) applied to the original plant; prints a one-row table.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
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
    #[arg(long, help_heading = "Solver options")]
    max_iter: Option<u32>,
    /// Radau collocation degree for continuous-time models (1..=4; default: alkylation 2, bsm1 1).
    #[arg(long, help_heading = "Transcription options")]
    degree: Option<usize>,
    /// Warm start: full (shifted primal and dual solution, IPOPT warm-start options), primal
    /// (shifted primal only) or off (every step cold).
    #[arg(long, default_value = "full", help_heading = "Solver options")]
    warm: String,
    /// Export one step's NLP (CasADi-serialized, with bounds, parameters, guess, options) and
    /// our result into this directory, for `crosscheck` against other backends.
    #[arg(long)]
    export: Option<PathBuf>,
    /// The step that `--export` writes.
    #[arg(long, default_value_t = 0)]
    export_step: usize,
    /// Transcription of the subspace LTI model: condensed (inputs only, states substituted),
    /// sparse (inputs and states, dynamics as equality constraints) or auto (condensed when the
    /// model has more states than inputs).
    #[arg(long, default_value = "auto", help_heading = "Transcription options")]
    lti: String,
    #[command(flatten)]
    economic: Box<EconomicArgs>,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    solver: SolverArgs,
    #[command(flatten)]
    transcription: TranscriptionArgs,
    #[command(flatten)]
    cache: CacheArgs,
    #[command(flatten)]
    output: OutFileArgs,
}

/// The economic objective's options (boxed: they keep `Args` small).
#[derive(clap::Args)]
struct EconomicArgs {
    /// Economic MPC: the plant's output limits (BSM1: the IWA effluent limits N_tot <= 18,
    /// S_NH <= 4, COD <= 100, BOD5 <= 10, TSS <= 30 g/m3) as soft constraints, on or off.
    #[arg(long, default_value = "on", help_heading = "Economic objective")]
    limits: String,
    /// Weight of the exact l1 penalty on limit violations (per g/m3 and stage; default: the
    /// study's, 1e4).
    #[arg(long, help_heading = "Economic objective")]
    limit_penalty: Option<f64>,
    /// BSM1 economic weight alpha of l_e = alpha EQ + beta OCI (default 1).
    #[arg(long, help_heading = "Economic objective")]
    alpha: Option<f64>,
    /// BSM1 economic weight beta of l_e = alpha EQ + beta OCI (default 1).
    #[arg(long, help_heading = "Economic objective")]
    beta: Option<f64>,
}

pub fn run(a: Args) -> Result<()> {
    let e = &a.economic;
    let mut plant = models::plant_by_name(&a.plant)?;
    let econ = if e.alpha.is_some() || e.beta.is_some() {
        if a.plant != "bsm1" {
            bail!("--alpha and --beta apply to --plant bsm1 only");
        }
        let w = models::bsm1::EconWeights {
            alpha: e.alpha.unwrap_or(1.0),
            beta: e.beta.unwrap_or(1.0),
        };
        if !(w.alpha.is_finite() && w.beta.is_finite() && w.alpha >= 0.0 && w.beta >= 0.0) {
            bail!("--alpha and --beta must be finite and non-negative");
        }
        plant = Box::new(models::Bsm1 {
            econ: w,
            ..models::Bsm1::exact()
        });
        Some(w)
    } else {
        (a.plant == "bsm1").then(models::bsm1::EconWeights::default)
    };
    let limits_on = match e.limits.as_str() {
        "on" => true,
        "off" => false,
        other => bail!("unknown --limits '{other}'; valid: on, off"),
    };
    if let Some(w) = e.limit_penalty {
        if !(w.is_finite() && w > 0.0) {
            bail!("--limit-penalty must be positive and finite, got {w}");
        }
        if !limits_on {
            bail!("--limit-penalty needs --limits on");
        }
    }
    if a.controller != "empc" && (e.limit_penalty.is_some() || e.limits != "on") {
        bail!("--limits and --limit-penalty apply to --controller empc only");
    }
    let spec = ModelSpec::parse(&a.model)?;
    if !Objective::NAMES.contains(&a.controller.as_str()) {
        bail!(
            "unknown controller '{}'; valid controllers: {}",
            a.controller,
            Objective::NAMES.join(", ")
        );
    }
    if a.steps == Some(0) {
        bail!("--steps must be at least 1");
    }
    if a.horizon == Some(0) {
        bail!("--horizon must be at least 1");
    }
    let method = match a.solver.methods()?.as_slice() {
        [m] => *m,
        _ => bail!("solve takes one --solver (bench compares several)"),
    };
    method.check_model(&a.model)?;
    let solver_options = a.solver.solver_options()?;
    if method != Method::Ipopt && (a.max_iter.is_some() || !a.solver.ipopt.is_empty()) {
        bail!(
            "--max-iter and --ipopt apply to --solver ipopt; use --solver-option for {}",
            method.name()
        );
    }
    let backend = a.backend.parse()?;
    if a.solver.jit && backend != Backend::Casadi {
        bail!("--jit applies to the casadi backend only");
    }
    let lti_form = LtiForm::parse(&a.lti)?;
    let forms = a.transcription.parse()?;
    // (warm start, warm duals)
    let warm = match a.warm.as_str() {
        "full" => (true, true),
        "primal" => (true, false),
        "off" => (false, false),
        other => bail!("unknown --warm '{other}'; valid: full, primal, off"),
    };
    let extra = a.solver.ipopt_options()?;
    a.output.check(&["json"])?;
    let dir = &a.cache.out_dir;
    prepare_out_dir(dir)?;
    let train = if spec == ModelSpec::Original {
        None
    } else {
        let train = study_data(plant.as_ref(), dir, false, a.cache.force)?;
        if a.cache.force {
            // Refit now; the setup below then loads the fresh surrogate from the cache.
            mpc_compare::pipeline::ensure_surrogate(
                plant.as_ref(),
                &train,
                &a.model,
                dir,
                true,
                |m| eprintln!("  {m}"),
            )?;
        }
        Some(train)
    };
    let dist = mpc_compare::sim::open_loop::disturbance(plant.as_ref(), None)?;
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
        dir,
    )?;
    if let Some(h) = a.horizon {
        setup.options.horizon = h;
    }
    if !limits_on {
        setup.options.limit_penalty = None;
    } else if let (Some(w), Some(_)) = (e.limit_penalty, setup.options.limit_penalty) {
        setup.options.limit_penalty = Some(w);
    }
    if let Some(m) = a.max_iter {
        setup.options.ipopt.insert("ipopt.max_iter", m as i64);
        setup.options.ipopt_warm.insert("ipopt.max_iter", m as i64);
    }
    if let Some(d) = a.degree {
        setup.options.degree = d;
    }
    if let Some(export) = &a.export {
        if a.export_step >= setup.steps {
            bail!(
                "--export-step {} is past the last step ({})",
                a.export_step,
                setup.steps - 1
            );
        }
        setup.export = Some((export.clone(), a.export_step));
    }
    setup.options.backend = backend;
    setup.options.solver = method;
    setup.options.solver_options = solver_options;
    setup.options.lti_form = lti_form;
    setup.options.weights = forms.weights;
    setup.options.nn = forms.nn;
    setup.options.graph = forms.graph;
    match warm {
        (false, _) => setup.options.warm_start = false,
        (true, false) => setup.options.warm_duals = false,
        (true, true) => {}
    }
    for (key, value) in extra {
        setup.options.ipopt.insert(&key, value);
    }
    if a.solver.jit {
        setup.options.compile = Some(mpc_compare::nlp::compiled::CompileSettings::new(
            &dir.join("compiled"),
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
                "step {k}: {} {} after {} iterations; fallback input applied",
                method.name(),
                o.status,
                o.iterations
            ));
        }
    })?;
    bar.finish_and_clear();
    let assessment = mpc_compare::study::assessment(plant.as_ref(), &res)?;
    let mut solve_times: Vec<f64> = res.steps.iter().map(|r| r.outcome.solve_seconds).collect();
    solve_times.sort_by(f64::total_cmp);
    let median_solve = solve_times[solve_times.len() / 2];
    let order = match &train {
        None => Some(plant.nx()),
        Some(train) => {
            let (s, _, _) = mpc_compare::pipeline::ensure_surrogate(
                plant.as_ref(),
                train,
                &a.model,
                dir,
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
    eprintln!("median solve {median_solve:.4} s");
    if let Some(a) = &assessment {
        let viol: Vec<String> = a
            .violations
            .iter()
            .map(|v| format!("{:?} {:.1} %", v.quantity, v.time_percent))
            .collect();
        let n = res.steps.len() as f64;
        eprintln!(
            "assessment: EQ {:.1} kg PU/d, OCI {:.1}, effluent S_NH {:.2} N_tot {:.2} g/m3; time in violation: {}; mean KLa5 {:.1} 1/d, mean Qa {:.0} m3/d",
            a.performance.eq,
            a.performance.oci,
            a.effluent.s_nh,
            a.effluent.n_tot,
            viol.join(", "),
            res.steps.iter().map(|r| r.u[0]).sum::<f64>() / n,
            res.steps.iter().map(|r| r.u[1]).sum::<f64>() / n,
        );
    }
    if let Some(out) = &a.output.out {
        let doc = serde_json::json!({
            "schema": CLOSED_LOOP_SCHEMA,
            "provenance": Provenance::collect(),
            "plant": plant.name(),
            "model": a.model,
            "controller": a.controller,
            "solver": method.name(),
            "horizon": horizon,
            "steady_state": ss,
            "controller_options": controller_options,
            "economic_objective": economic_json(&a.controller, econ, limits_on, &controller_options),
            "median_solve_seconds": median_solve,
            "assessment": assessment,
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

/// The economic objective's choice as recorded in the JSON: weights of l_e, the limits and
/// their penalty (null for tracking MPC and plants without weights).
fn economic_json(
    controller: &str,
    econ: Option<models::bsm1::EconWeights>,
    limits_on: bool,
    options: &serde_json::Value,
) -> serde_json::Value {
    if controller != "empc" {
        return serde_json::Value::Null;
    }
    serde_json::json!({
        "weights": econ,
        "limits": limits_on && !options["limit_penalty"].is_null(),
        "limit_penalty": options["limit_penalty"],
    })
}
