//! The closed loop: at each sampling time the plant state is measured and mapped to the
//! model's initial condition, the controller solves, the first move is applied to the ORIGINAL
//! plant (exact model, stiff integrator), and the next solve is warm-started.
//!
//! The model's initial condition comes from the estimator the model provides
//! ([`Estimator`]: full state, POD projection, Kalman filter, past window); the loop only calls
//! `estimate` before each solve and `advance` after applying the input.
use anyhow::{bail, Context, Result};
use models::integrator::OdeOptions;
use models::simulate::{Disturbance, Simulator};
use models::DynPlant;
use serde::{Deserialize, Serialize};

use crate::nlp::backend::Method;
use crate::nlp::controller::{Controller, ControllerOptions, Objective, StepOutcome};
use crate::nlp::horizon::{Forms, Horizon, LtiForm, PredictionModel};
use crate::nlp::steady_state::TargetProblem;
use crate::sim::forecast::Forecast;
use crate::surrogate::estimator::Estimator;

/// Per-step record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepRecord {
    pub k: usize,
    pub t: f64,
    pub y: Vec<f64>,
    pub u: Vec<f64>,
    pub stage_cost: f64,
    pub outcome: StepOutcome,
    /// With an output-disturbance estimator: the estimate d of this step (one per output).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<Vec<f64>>,
    /// With an output-disturbance estimator and tracking MPC: the input target u_s of this step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<Vec<f64>>,
}

/// A closed-loop run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClosedLoopResult {
    pub steps: Vec<StepRecord>,
    pub x: Vec<Vec<f64>>,
    /// sum_k of the controller's stage cost on the plant's trajectory (the paper's measure).
    pub accumulated_objective: f64,
    pub mean_solve_seconds: f64,
    pub max_solve_seconds: f64,
    pub mean_iterations: f64,
    pub failures: usize,
    /// Steps whose warm solve failed and were re-solved cold (see `Controller::step`).
    #[serde(default)]
    pub retries: usize,
    pub build_seconds: f64,
    pub wall_seconds: f64,
    /// How the first (cold) solve was initialised.
    pub initial_guess: String,
    /// The last step's NLP re-solved from its own solution, when asked for
    /// ([`ClosedLoopSetup::floor`]) and that step was solved (not a fallback).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor: Option<StepOutcome>,
    /// The warm steps' solver's options as built (IPOPT's, or RTI's with its effective choices:
    /// convexification place, condensing, whether its functions are compiled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_settings: Option<casadi_ffi::Options>,
}

/// Everything a closed loop needs.
pub struct ClosedLoopSetup<'a> {
    pub plant: &'a dyn DynPlant,
    pub dist: &'a dyn Disturbance,
    pub model: PredictionModel,
    /// The model's initial-condition map / state estimator.
    pub init: Box<dyn Estimator>,
    pub objective: Objective,
    pub options: ControllerOptions,
    pub ts: f64,
    pub steps: usize,
    /// Time of the first step (d): 0, or the end of a warm-up ([`super::warm_up`]); step k
    /// is at t0 + k ts on `dist`.
    pub t0: f64,
    pub x0: Vec<f64>,
    /// Initial guess state in model coordinates (for the first, cold solve) and input.
    pub x_guess: Vec<f64>,
    pub u_guess: Vec<f64>,
    /// Export the NLP instance and our result of this step into this directory
    /// (`step<k>.json`, `step<k>.casadi`, `step<k>.result.json`).
    pub export: Option<(std::path::PathBuf, usize)>,
    /// After the last step, re-solve its NLP from its own solution ([`Controller::floor`]).
    pub floor: bool,
    /// Offset-free tracking: the steady-state target problem solved with each step's
    /// disturbance estimate (with `options.disturbance` and a tracking objective).
    pub target: Option<TargetProblem>,
    /// The disturbance over the horizon as NLP parameters, forecast this way (the original
    /// model and the influent-input surrogates; `None`: the model's nominal disturbance is
    /// built in).
    pub forecast: Option<Forecast>,
}

/// The single-piece TPWL/POD-TPWL transcription for the controller's method: IPOPT takes
/// `options.single_piece` as it is; the other methods work on the collocation form's stage
/// structure, so `auto` means sparse there and `condensed` is refused.
fn single_piece_form(options: &ControllerOptions) -> Result<LtiForm> {
    match (options.single_piece, options.solver) {
        (form, Method::Ipopt) => Ok(form),
        (LtiForm::Condensed, method) => bail!(
            "--single-piece condensed applies to --solver ipopt (--solver {} works on the \
             collocation form's stages); use --single-piece sparse or auto",
            method.name()
        ),
        _ => Ok(LtiForm::Sparse),
    }
}

/// Run the closed loop; `progress(k, steps, outcome)` after each step.
pub fn run(
    setup: ClosedLoopSetup<'_>,
    mut progress: impl FnMut(usize, usize, &StepOutcome),
) -> Result<ClosedLoopResult> {
    let started = std::time::Instant::now();
    let ClosedLoopSetup {
        plant,
        dist,
        model,
        mut init,
        objective,
        options,
        ts,
        steps,
        t0,
        x0,
        x_guess,
        u_guess,
        export,
        floor,
        mut target,
        forecast,
    } = setup;
    if steps == 0 {
        bail!("the closed loop needs at least one step");
    }
    // A model NLP on a forecast disturbance takes the model's forecast variant where it has one
    // (BSM1: the settler's flux smoothing for moving layers, docs/performance.md P32).
    let model = match model {
        PredictionModel::Continuous { model, bounded } if forecast.is_some() => {
            PredictionModel::Continuous {
                model: model.for_forecast().unwrap_or(model),
                bounded,
            }
        }
        other => other,
    };
    let horizon = Horizon::build_with(
        &model,
        options.horizon,
        ts,
        options.degree,
        &plant.input_bounds(),
        Forms {
            transcription: options.graph,
            lti: options.lti_form,
            single_piece: single_piece_form(&options)?,
            weights: options.weights,
            nn: options.nn,
            disturbance: forecast.is_some(),
        },
    )?;
    let mut ctrl = Controller::new(horizon, &objective, plant, &options)?;
    let build_seconds = ctrl.build_seconds;
    let mut guess = ctrl.horizon.guess(&u_guess, &x_guess)?;
    let mut guess_kind = "steady state repeated".to_string();
    let mut sim = Simulator::new(plant, OdeOptions::default())?;
    let mut x = x0;
    let mut xs = vec![x.clone()];
    let mut records = Vec::with_capacity(steps);
    let mut u_prev = u_guess.clone();
    for k in 0..steps {
        let t = t0 + k as f64 * ts;
        let y = plant.output_f64(&x, &u_prev, &dist.at(t))?;
        let est = init.estimate(&x, &y);
        // The horizon's own parameters: the model's initial condition, then (with a forecast)
        // the disturbance slots; `nic` is the initial condition's length.
        let np = ctrl.horizon.np;
        let nslots = ctrl
            .horizon
            .disturbance
            .as_ref()
            .map_or(0, |s| s.nd * s.times.len());
        let nic = np - nslots;
        // With an output disturbance the estimate is [initial condition; d], and tracking adds
        // the target u_s recomputed from d: p = [initial condition; slots; d; u_s].
        let disturbance = options
            .disturbance
            .map(|_| est[nic..].to_vec())
            .filter(|d| !d.is_empty());
        let mut p_nlp = est[..nic].to_vec();
        if let (Some(f), Some(slots)) = (forecast, &ctrl.horizon.disturbance) {
            p_nlp.extend(f.values(dist, t, slots));
        }
        p_nlp.extend(&est[nic..]);
        let mut u_target = None;
        if let (Some(t), Some(d)) = (target.as_mut(), &disturbance) {
            let us = t
                .solve(d)
                .with_context(|| format!("target problem at step {k}"))?;
            p_nlp.extend(&us);
            u_target = Some(us);
        }
        if k == 0 {
            // Cold start from the model simulated from its initial condition when it can be.
            let (g, kind) =
                ctrl.horizon
                    .cold_guess(&model, &est[..nic], &u_guess, ts, options.degree);
            if let Some(g) = g {
                guess = g;
            }
            guess_kind = kind;
        }
        let outcome = ctrl
            .step(&p_nlp, &guess, &u_prev)
            .with_context(|| format!("controller at step {k}"))?;
        if let Some((dir, at)) = &export {
            if *at == k {
                ctrl.export_last(dir, &format!("step{k}"))?;
            }
        }
        let u = outcome.u.clone();
        let stage_cost = objective.stage_cost(plant, &y, &u)?;
        sim.advance(&mut x, &u, t, t + ts, dist)
            .with_context(|| format!("plant at step {k}"))?;
        // A discrete-time influent-input model's estimator also takes d(t_k).
        init.advance(&est, &y, &model.estimator_input(&u, &dist.at(t)));
        progress(k + 1, steps, &outcome);
        records.push(StepRecord {
            k,
            t,
            y,
            u: u.clone(),
            stage_cost,
            outcome,
            disturbance,
            target: u_target,
        });
        xs.push(x.clone());
        u_prev = u;
    }
    // The floor needs the last step's solution: none when that step fell back.
    let last_solved = records.last().is_some_and(|r| !r.outcome.fallback);
    let floor = if floor && last_solved {
        Some(ctrl.floor()?)
    } else {
        None
    };
    let n = records.len() as f64;
    Ok(ClosedLoopResult {
        accumulated_objective: records.iter().map(|r| r.stage_cost).sum(),
        mean_solve_seconds: records.iter().map(|r| r.outcome.solve_seconds).sum::<f64>() / n,
        max_solve_seconds: records
            .iter()
            .map(|r| r.outcome.solve_seconds)
            .fold(0.0, f64::max),
        mean_iterations: records
            .iter()
            .map(|r| r.outcome.iterations as f64)
            .sum::<f64>()
            / n,
        failures: records.iter().filter(|r| r.outcome.fallback).count(),
        retries: records
            .iter()
            .filter(|r| r.outcome.retried_after.is_some())
            .count(),
        steps: records,
        x: xs,
        build_seconds,
        wall_seconds: started.elapsed().as_secs_f64(),
        initial_guess: guess_kind,
        floor,
        solver_settings: Some(ctrl.solver_options().clone()),
    })
}
