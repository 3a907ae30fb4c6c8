//! `mpc-compare solve`: one closed loop of a controller on the original plant.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use models::bsm1::influent::Influent;
use models::bsm1::pi::{PiParams, SensorModel};
use models::simulate::Disturbance;
use models::PlantInfo;
use mpc_compare::crosscheck::CLOSED_LOOP_SCHEMA;
use mpc_compare::io::{write_json, Provenance};
use mpc_compare::nlp::backend::{Backend, Method};
use mpc_compare::nlp::controller::Objective;
use mpc_compare::nlp::horizon::{LtiForm, WarmStates};
use mpc_compare::sim::forecast::Forecast;
use mpc_compare::sim::warm_up::WarmUp;
use mpc_compare::study::InfluentUse;
use mpc_compare::surrogate::disturbance::{at_rest_for_model, EstimatorKind, EstimatorStart};
use mpc_compare::surrogate::ModelSpec;

use super::options::{
    BackendArgs, CacheArgs, DataArgs, OutFileArgs, SolverArgs, SurrogateArgs, TranscriptionArgs,
};
use super::{prepare_out_dir, training_data_for};

const EXAMPLES: &str = "Examples:
  mpc-compare solve --plant alkylation --controller empc --steps 5 --out run.json
  mpc-compare solve --plant bsm1 --model subspace --controller mpc --backend ipopt-debian
  mpc-compare solve --plant alkylation --controller mpc --export nlp/ --export-step 2
  mpc-compare solve --plant bsm1 --controller empc --influent dry --forecast hold --out dry.json
  mpc-compare solve --plant bsm1 --controller pi --influent dry --pi-sensors benchmark --out pi.json";

/// Run one closed loop: a controller (mpc, empc) predicting with a model (original or a
/// surrogate) applied to the original plant, or BSM1's default PI strategy (pi); prints a
/// one-row table.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Model: original, tpwl-<S>, pod-tpwl-<S>, subspace, nn, nn-sigmoid, nn-swish.
    #[arg(long, default_value = "original")]
    model: String,
    /// Controller: mpc (tracking), empc (economic) or, for bsm1, pi (the default PI strategy).
    #[arg(long)]
    controller: String,
    /// Closed-loop steps (default: 20 for alkylation, 48 for bsm1, the whole influent file
    /// with a dynamic influent).
    #[arg(long)]
    steps: Option<usize>,
    /// Prediction horizon (default: the study's, 15 / 10).
    #[arg(long)]
    horizon: Option<usize>,
    /// IPOPT iteration limit (forces failures when small; the fallback is then applied).
    #[arg(long, help_heading = "Solver options")]
    max_iter: Option<u32>,
    /// BSM1, dynamic influent: `pi` runs days 0-7 of the file under the default PI strategy
    /// (KLa5 in [0, 240], the scenario's PI row) and the controller from the state it leaves at
    /// day 7 (--steps then counts from day 7; default: the rest of the file). A deviation from
    /// the benchmark protocol, which runs the controller over all 14 days; recorded in the
    /// JSON. `none` (default): the protocol.
    #[arg(long, default_value = "none")]
    warm_up: String,
    /// Radau collocation degree for continuous-time models (1..=4; default: alkylation 2, bsm1 1).
    #[arg(long, help_heading = "Transcription options")]
    degree: Option<usize>,
    /// Warm start: full (shifted primal and dual solution, IPOPT warm-start options), primal
    /// (shifted primal only) or off (every step cold).
    #[arg(long, default_value = "full", help_heading = "Solver options")]
    warm: String,
    /// States of a warm start: simulated (the shifted inputs simulated from the new initial
    /// condition by the horizon's own collocation equations, Newton on all intervals), shifted
    /// (the previous solution shifted, the last block repeated) or auto (simulated under
    /// --solver ipopt on horizons that read an influent forecast, shifted otherwise).
    #[arg(long, default_value = "auto", help_heading = "Solver options")]
    warm_states: String,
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
    /// State estimator: none (the model's own initial-condition map) or output-disturbance
    /// (offset-free: an integrating output disturbance estimated by a steady-state Kalman
    /// filter, added to the predicted outputs; tracking targets recomputed from it).
    #[arg(long, default_value = "none")]
    estimator: String,
    /// Start of the output-disturbance filter: model (the measured state, its POD projection,
    /// the subspace model's origin or the NN window at rest; d = 0) or rest (the filter's fixed
    /// point for the plant at rest at the start with the input held before it: the model's
    /// steady state, d = the measured output minus the model's; the first NLP is then started
    /// from that rest trajectory with the warm-start options).
    #[arg(long, default_value = "model")]
    estimator_start: String,
    #[command(flatten)]
    scenario: Box<ScenarioArgs>,
    #[command(flatten)]
    economic: Box<EconomicArgs>,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    solver: SolverArgs,
    #[command(flatten)]
    transcription: Box<TranscriptionArgs>,
    #[command(flatten)]
    surrogate: Box<SurrogateArgs>,
    #[command(flatten)]
    data: Box<DataArgs>,
    #[command(flatten)]
    cache: CacheArgs,
    #[command(flatten)]
    output: OutFileArgs,
}

/// The BSM1 influent and the PI controller's options (boxed: they keep `Args` small).
#[derive(clap::Args)]
struct ScenarioArgs {
    /// BSM1 influent: constant (default), dry, rain, storm (not shipped: an error) or FILE (the
    /// layouts of `simulate --influent`). The plant integrates it; the original model's NLP
    /// and the influent-input surrogates (names ending in -influent) take it over the horizon
    /// (--forecast); a surrogate without influent input is an error unless --influent-blind.
    #[arg(long)]
    influent: Option<String>,
    /// With a dynamic influent, run a surrogate identified on the constant influent anyway: its
    /// controller predicts with the constant influent (a warning, recorded in the JSON).
    #[arg(long)]
    influent_blind: bool,
    /// How the controller forecasts a dynamic influent over its horizon: perfect (the file's
    /// values at the stage and collocation times; the default) or hold (the value measured at
    /// the step's start held).
    #[arg(long)]
    forecast: Option<String>,
    /// --controller pi: sensors and actuator ideal (default) or benchmark (the BSM1 DO and
    /// nitrate sensor and KLa actuator lags).
    #[arg(long, default_value = "ideal", help_heading = "PI controller")]
    pi_sensors: String,
    /// --controller pi: upper limit of KLa5 (1/d; default the benchmark's 360; 240 gives the
    /// MPCs' input box).
    #[arg(long, help_heading = "PI controller")]
    pi_kla_max: Option<f64>,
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

/// The influent of a BSM1 run, checked before anything is written: the influent, whether it
/// is dynamic (a file), its name for the record, the forecast and the number of steps.
struct InfluentChoice {
    influent: Influent,
    dynamic: bool,
    name: String,
    forecast: Forecast,
    steps: usize,
    /// The warm-up before the controller's first step, and the steps it takes.
    warm_up: WarmUp,
    warm_steps: usize,
}

fn influent_choice(a: &Args) -> Result<Option<InfluentChoice>> {
    let warm_up = WarmUp::parse(&a.warm_up)?;
    if a.plant != "bsm1" {
        if warm_up != WarmUp::None {
            bail!("--warm-up applies to --plant bsm1 only");
        }
        if a.scenario.influent.is_some()
            || a.scenario.forecast.is_some()
            || a.scenario.influent_blind
        {
            bail!("--influent, --forecast and --influent-blind apply to --plant bsm1 only");
        }
        return Ok(None);
    }
    let name = a
        .scenario
        .influent
        .clone()
        .unwrap_or_else(|| "constant".into());
    let influent = Influent::named(&name)?;
    let dynamic = matches!(influent, Influent::Series { .. });
    if a.scenario.influent_blind && !dynamic {
        bail!("--influent-blind applies to a dynamic influent (--influent dry, rain or FILE)");
    }
    let forecast = match (&a.scenario.forecast, dynamic) {
        (Some(_), false) => {
            bail!("--forecast applies to a dynamic influent (--influent dry, rain or FILE)")
        }
        (Some(f), true) => Forecast::parse(f)?,
        (None, _) => Forecast::Perfect,
    };
    if warm_up != WarmUp::None && !dynamic {
        bail!("--warm-up applies to a dynamic influent (--influent dry, rain or FILE)");
    }
    if warm_up != WarmUp::None && a.controller == "pi" {
        bail!(
            "--warm-up applies to --controller mpc or empc (the warm-up is the PI strategy itself)"
        );
    }
    let (ts, _, default_steps) = mpc_compare::study::timing("bsm1")?;
    let warm_steps = warm_up.steps(ts);
    let steps = match (a.steps, influent.span()) {
        (Some(n), _) => n,
        (None, Some((_, end))) => (((end / ts) + 1e-9).floor() as usize).saturating_sub(warm_steps),
        (None, None) => default_steps,
    };
    if steps == 0 {
        bail!(
            "--steps must be at least 1 (the influent covers less than one step after the warm-up)"
        );
    }
    influent.check_covers(0.0, (warm_steps + steps) as f64 * ts)?;
    Ok(Some(InfluentChoice {
        influent,
        dynamic,
        name,
        forecast,
        steps,
        warm_up,
        warm_steps,
    }))
}

pub fn run(a: Args) -> Result<()> {
    let e = &a.economic;
    if a.steps == Some(0) {
        bail!("--steps must be at least 1");
    }
    let choice = influent_choice(&a)?;
    let blas = a.solver.blas.parse()?;
    if a.controller == "pi" {
        if blas != mpc_compare::nlp::blas::Blas::Wheel {
            bail!("--blas applies to the MPC controllers (the PI strategy solves no NLP)");
        }
        return run_pi(&a, choice);
    }
    if a.scenario.pi_sensors != "ideal" || a.scenario.pi_kla_max.is_some() {
        bail!("--pi-sensors and --pi-kla-max apply to --controller pi only");
    }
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
    if spec == ModelSpec::Original && (a.surrogate.given() || a.data.excitation.is_some()) {
        bail!("--pod-order, --pod-projection, --subspace-order, --nn-hidden, --data-seed and --excitation apply to surrogate models only, not 'original'");
    }
    let excitation = a.data.given(plant.name())?;
    let surrogate_settings = a.surrogate.settings(plant.as_ref())?;
    // What the model does with a dynamic influent, checked before any data are made.
    let influent_use = match &choice {
        Some(c) if c.dynamic => Some(mpc_compare::study::influent_use(
            &a.model,
            a.scenario.influent_blind,
        )?),
        _ => None,
    };
    if !Objective::NAMES.contains(&a.controller.as_str()) {
        bail!(
            "unknown controller '{}'; valid controllers: {}, pi (bsm1)",
            a.controller,
            Objective::NAMES.join(", ")
        );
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
    if method == Method::Qp
        && matches!(solver_options.get("qpsol"), Some(casadi_ffi::OptValue::Str(q)) if q == "hpipm")
    {
        bail!(mpc_compare::nlp::controller::QP_HPIPM_REFUSED);
    }
    if method == Method::Rti {
        mpc_compare::nlp::controller::check_rti_options(&solver_options)?;
    }
    if method == Method::Ipopt && !a.solver.solver_option.is_empty() {
        bail!("--solver-option applies to the non-IPOPT methods; use --ipopt for IPOPT's options");
    }
    if method != Method::Ipopt
        && (a.max_iter.is_some() || !a.solver.ipopt.is_empty() || !a.solver.ipopt_warm.is_empty())
    {
        bail!(
            "--max-iter, --ipopt and --ipopt-warm apply to --solver ipopt; use --solver-option for {}",
            method.name()
        );
    }
    let backend = a.backend.parse()?;
    if a.solver.jit && backend != Backend::Casadi {
        bail!("--jit applies to the casadi backend only");
    }
    if backend != Backend::Casadi && blas != mpc_compare::nlp::blas::Blas::Wheel {
        bail!("--blas applies to the casadi backend (Debian's Ipopt runs on Debian's BLAS)");
    }
    if a.solver.jit && !matches!(method, Method::Ipopt | Method::Rti) {
        bail!("compiled NLP functions (--jit) apply to --solver ipopt and rti only");
    }
    let lti_form = LtiForm::parse(&a.lti)?;
    let estimator = EstimatorKind::parse(&a.estimator)?;
    let estimator_start = EstimatorStart::parse(&a.estimator_start)?;
    if estimator_start == EstimatorStart::Rest && estimator != EstimatorKind::OutputDisturbance {
        bail!("--estimator-start rest needs --estimator output-disturbance");
    }
    let forms = a.transcription.parse()?;
    // (warm start, warm duals)
    let warm = match a.warm.as_str() {
        "full" => (true, true),
        "primal" => (true, false),
        "off" => (false, false),
        other => bail!("unknown --warm '{other}'; valid: full, primal, off"),
    };
    let extra = a.solver.ipopt_options()?;
    let extra_warm = a.solver.ipopt_warm_options()?;
    if !extra_warm.is_empty() && !warm.0 {
        bail!("--ipopt-warm needs warm-started solves; it does not apply with --warm off");
    }
    a.output.check(&["json"])?;
    a.solver.blas.select()?;
    let dir = &a.cache.out_dir;
    prepare_out_dir(dir)?;
    let train = if spec == ModelSpec::Original {
        None
    } else {
        let train = training_data_for(
            plant.as_ref(),
            &a.model,
            dir,
            a.surrogate.data_seed,
            excitation,
            a.cache.force,
        )?;
        if a.cache.force {
            // Refit now; the setup below then loads the fresh surrogate from the cache.
            mpc_compare::pipeline::ensure_surrogate_with(
                plant.as_ref(),
                &train,
                &a.model,
                &surrogate_settings,
                dir,
                true,
                |m| eprintln!("  {m}"),
            )?;
        }
        Some(train)
    };
    let dist: Box<dyn Disturbance> = match &choice {
        Some(c) => Box::new(c.influent.clone()),
        None => mpc_compare::sim::open_loop::disturbance(plant.as_ref(), None)?,
    };
    let dynamic = choice.as_ref().is_some_and(|c| c.dynamic);
    if let Some(InfluentUse::Blind { warning }) = &influent_use {
        eprintln!("warning: {warning}");
    }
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
    let x0 = if dynamic {
        mpc_compare::study::dynamic_influent_start(plant.as_ref())
    } else {
        mpc_compare::study::closed_loop_start(plant.as_ref())
    };
    let warm_start = match &choice {
        Some(c) => {
            let (ts, _, _) = mpc_compare::study::timing("bsm1")?;
            c.warm_up.start(plant.as_ref(), &c.influent, &x0, ts)?
        }
        None => None,
    };
    if let Some(w) = &warm_start {
        eprintln!(
            "warm-up (a deviation from the benchmark protocol): {} steps of the PI strategy, the controller from day {:.2}",
            w.steps, w.t0
        );
    }
    let x0 = warm_start.as_ref().map_or(x0, |w| w.x.clone());
    let mut setup = mpc_compare::study::setup_from(
        plant.as_ref(),
        dist.as_ref(),
        &a.model,
        &a.controller,
        choice.as_ref().map(|c| c.steps).or(a.steps),
        &ss,
        train.as_ref(),
        dir,
        x0,
        estimator,
        &surrogate_settings,
    )?;
    setup.t0 = warm_start.as_ref().map_or(0.0, |w| w.t0);
    if let (Some(u), Some(c)) = (&influent_use, &choice) {
        if u.takes_forecast() {
            setup.forecast = Some(c.forecast);
        }
    }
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
    setup.options.tracked = forms.tracked;
    setup.options.single_piece = forms.single_piece;
    setup.options.warm_states = WarmStates::parse(&a.warm_states)?;
    match warm {
        (false, _) => setup.options.warm_start = false,
        (true, false) => setup.options.warm_duals = false,
        (true, true) => {}
    }
    // The prediction model's surrogate (cached by the setup above): the rest start and the
    // order column read it.
    let surrogate = match &train {
        Some(train) => Some(
            mpc_compare::pipeline::ensure_surrogate_with(
                plant.as_ref(),
                train,
                &a.model,
                &surrogate_settings,
                dir,
                false,
                |_| {},
            )?
            .0,
        ),
        None => None,
    };
    if estimator_start == EstimatorStart::Rest {
        let (ts, _, _) = mpc_compare::study::timing(plant.name())?;
        let u0 = setup.u_guess.clone();
        let y0 = plant.output_f64(&setup.x0, &u0, &dist.at(setup.t0))?;
        let x_lin = surrogate
            .as_ref()
            .map_or_else(|| setup.x0.clone(), |s| s.state_guess(&setup.x0));
        setup.init = at_rest_for_model(
            surrogate.as_ref(),
            || Ok(mpc_compare::study::nlp_plant(plant.name())?),
            ts,
            &x_lin,
            &u0,
            &y0,
        )
        .context("--estimator-start rest")?;
        // The first NLP starts at the rest trajectory (the model simulated from its steady
        // state with u0 held), an optimum when the plant is at rest at the set-point: started
        // cold, IPOPT's barrier moves it off and a blended model's NLP can end in another local
        // optimum (docs/performance.md P55). The cold iteration limit is kept.
        let max_iter = setup.options.ipopt.get("ipopt.max_iter").cloned();
        setup.options.ipopt = setup
            .options
            .ipopt
            .clone()
            .merged(&setup.options.ipopt_warm);
        if let Some(m) = max_iter {
            setup.options.ipopt.insert("ipopt.max_iter", m);
        }
    }
    for (key, value) in extra {
        setup.options.ipopt.insert(&key, value);
    }
    for (key, value) in extra_warm {
        setup.options.ipopt_warm.insert(&key, value);
    }
    if a.solver.jit {
        setup.options.compile = Some(mpc_compare::nlp::compiled::CompileSettings::new(
            &dir.join("compiled"),
        ));
    }
    let steps = setup.steps;
    let setup_forecast = setup.forecast;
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
    let (ts, _, _) = mpc_compare::study::timing(plant.name())?;
    let t0 = warm_start.as_ref().map_or(0.0, |w| w.t0);
    let mut window =
        mpc_compare::study::evaluation_window(dynamic, t0 + res.steps.len() as f64 * ts);
    // After a warm-up only the controller's own samples are assessed.
    window.0 = window.0.max(t0);
    let assessment = mpc_compare::study::assessment(plant.as_ref(), &res, dist.as_ref(), window)?;
    let mut solve_times: Vec<f64> = res.steps.iter().map(|r| r.outcome.solve_seconds).collect();
    solve_times.sort_by(f64::total_cmp);
    let median_solve = solve_times[solve_times.len() / 2];
    let order = match &surrogate {
        None => Some(plant.nx()),
        Some(s) => s.order(),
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
        let inputs: Vec<&[f64]> = res.steps.iter().map(|r| r.u.as_slice()).collect();
        print_assessment(a, &inputs);
    }
    if let Some(out) = &a.output.out {
        let mut provenance = Provenance::collect();
        if backend != Backend::Casadi {
            // Debian's Ipopt runs the loop on Debian's BLAS (the wheel's only solved the
            // steady state).
            provenance.blas = None;
        }
        let doc = serde_json::json!({
            "schema": CLOSED_LOOP_SCHEMA,
            "provenance": provenance,
            "plant": plant.name(),
            "model": a.model,
            "controller": a.controller,
            "solver": method.name(),
            "horizon": horizon,
            "estimator": estimator.name(),
            "estimator_start": estimator_start.name(),
            "estimator_detail": mpc_compare::surrogate::disturbance::estimator_detail(estimator, surrogate.as_ref()),
            "steady_state": ss,
            "controller_options": controller_options,
            "economic_objective": economic_json(&a.controller, econ, limits_on, &controller_options),
            "influent": choice.as_ref().map(|c| influent_json(c, influent_use.as_ref(), &setup_forecast, window)),
            "median_solve_seconds": median_solve,
            "assessment": assessment,
            "training_data": train.as_ref().map(|t| serde_json::json!({ "seed": t.spec.seed, "spec_hash": t.spec.hash(), "samples": t.len() })),
            "surrogate_settings": train.as_ref().map(|_| &surrogate_settings),
            "input_names": plant.input_names(),
            "output_names": plant.output_names(),
            "result": res,
        });
        write_json(out, &doc)?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

/// The influent as recorded in the JSON: name, dynamic or not, the forecast the NLP used (null
/// when the NLP takes no influent), what the model does with it, the assessment window.
fn influent_json(
    c: &InfluentChoice,
    model_use: Option<&InfluentUse>,
    forecast: &Option<Forecast>,
    window: (f64, f64),
) -> serde_json::Value {
    serde_json::json!({
        "name": c.name,
        "dynamic": c.dynamic,
        "forecast": forecast.map(Forecast::name),
        "model_use": model_use,
        "evaluation_window_days": [window.0, window.1],
        "warm_up": {
            "kind": c.warm_up.name(),
            "steps": c.warm_steps,
            "deviation": (c.warm_up != WarmUp::None).then_some(
                "days 0-7 under the default PI strategy (KLa5 in [0, 240]), the controller from day 7: a deviation from the benchmark protocol"),
        },
    })
}

/// The assessment's summary line on stderr.
fn print_assessment(a: &models::bsm1::assessment::Assessment, inputs: &[&[f64]]) {
    let viol: Vec<String> = a
        .violations
        .iter()
        .map(|v| format!("{:?} {:.1} %", v.quantity, v.time_percent))
        .collect();
    let n = inputs.len() as f64;
    eprintln!(
        "assessment (days {:.2}-{:.2}): EQ {:.1} kg PU/d, OCI {:.1}, effluent S_NH {:.2} N_tot {:.2} g/m3; time in violation: {}; mean KLa5 {:.1} 1/d, mean Qa {:.0} m3/d",
        a.t_start,
        a.t_end,
        a.performance.eq,
        a.performance.oci,
        a.effluent.s_nh,
        a.effluent.n_tot,
        viol.join(", "),
        inputs.iter().map(|u| u[0]).sum::<f64>() / n,
        inputs.iter().map(|u| u[1]).sum::<f64>() / n,
    );
}

/// `--controller pi`: BSM1's default PI strategy on the plant, sampled on the MPC grid.
fn run_pi(a: &Args, choice: Option<InfluentChoice>) -> Result<()> {
    let Some(c) = choice else {
        bail!("--controller pi applies to --plant bsm1 only (the BSM1 default control strategy)");
    };
    if a.model != "original" {
        bail!("--controller pi uses no prediction model; drop --model");
    }
    let e = &a.economic;
    if e.limits != "on" || e.limit_penalty.is_some() {
        bail!("--limits and --limit-penalty apply to --controller empc only");
    }
    if a.horizon.is_some() || a.export.is_some() || a.max_iter.is_some() || a.degree.is_some() {
        bail!("--horizon, --export, --max-iter and --degree apply to the MPC controllers only");
    }
    let sensors = match a.scenario.pi_sensors.as_str() {
        "ideal" => SensorModel::Ideal,
        "benchmark" => SensorModel::Benchmark,
        other => bail!("unknown --pi-sensors '{other}'; valid: ideal, benchmark"),
    };
    let mut params = PiParams::benchmark().with_sensors(sensors);
    if let Some(hi) = a.scenario.pi_kla_max {
        if !(hi.is_finite() && hi > 0.0) {
            bail!("--pi-kla-max must be positive and finite, got {hi}");
        }
        params.oxygen.hi = hi;
    }
    let w = models::bsm1::EconWeights {
        alpha: e.alpha.unwrap_or(1.0),
        beta: e.beta.unwrap_or(1.0),
    };
    if !(w.alpha.is_finite() && w.beta.is_finite() && w.alpha >= 0.0 && w.beta >= 0.0) {
        bail!("--alpha and --beta must be finite and non-negative");
    }
    a.output.check(&["json"])?;
    let plant = models::Bsm1 {
        econ: w,
        ..models::Bsm1::exact()
    };
    let x0 = if c.dynamic {
        mpc_compare::study::dynamic_influent_start(&plant)
    } else {
        mpc_compare::study::closed_loop_start(&plant)
    };
    let (ts, _, _) = mpc_compare::study::timing("bsm1")?;
    let res = mpc_compare::sim::pi::run(&params, &plant, &c.influent, &x0, ts, c.steps)?;
    let window = mpc_compare::study::evaluation_window(c.dynamic, c.steps as f64 * ts);
    let assessment = mpc_compare::study::assess_samples(&res.samples(), &c.influent, window)?;
    println!("| plant | controller | influent | steps | objective | EQ | OCI | wall (s) |");
    println!("|---|---|---|---|---|---|---|---|");
    println!(
        "| bsm1 | pi | {} | {} | {:.2} | {:.1} | {:.1} | {:.2} |",
        c.name,
        res.steps.len(),
        res.accumulated_objective,
        assessment.performance.eq,
        assessment.performance.oci,
        res.wall_seconds
    );
    let inputs: Vec<&[f64]> = res.steps.iter().map(|s| s.u.as_slice()).collect();
    print_assessment(&assessment, &inputs);
    if let Some(out) = &a.output.out {
        let doc = serde_json::json!({
            "schema": PI_SCHEMA,
            "provenance": Provenance::collect(),
            "plant": "bsm1",
            "model": null,
            "controller": "pi",
            "pi": params,
            "economic_objective": { "weights": w },
            "influent": influent_json(&c, None, &None, window),
            "assessment": assessment,
            "input_names": plant.input_names(),
            "output_names": plant.output_names(),
            "result": res,
        });
        write_json(out, &doc)?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

/// Schema of `solve --controller pi`'s JSON: the closed-loop document's fields, with the PI
/// run ([`mpc_compare::sim::pi::PiClosedLoop`]) as `result`.
const PI_SCHEMA: &str = "mpc-compare/closed-loop-pi/v1";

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
