//! The study's closed-loop settings (STUDY.md) and the assembly of one (plant, model,
//! controller) run.
//!
//! Defaults chosen here (the paper is silent):
//! - closed-loop length: alkylation 20 steps (40 min; the paper's EMPC objective -6867 is about
//!   18 steps of the optimal stage cost -383), BSM1 48 steps (1 day);
//! - closed-loop start: alkylation the published code's InitPoint (8 % from x_s); BSM1 the
//!   nominal steady state with every state raised by 5 %, constant influent;
//! - BSM1 tracking: deviations of XS_1, XS_2 relative to their targets and inputs relative to
//!   their upper bounds (the study asks to scale); alkylation tracking in the study's raw units.
use std::path::Path;

use anyhow::{bail, Result};
use models::simulate::Disturbance;
use models::{Alkylation, Bsm1, DynPlant};

use crate::data::DataSet;
use crate::nlp::controller::{ControllerOptions, Objective, OutputDisturbance};
use crate::nlp::horizon::{NlpModel, PredictionModel};
use crate::nlp::steady_state::{economic_steady_state, SteadyState, TargetProblem};
use crate::sim::closed_loop::ClosedLoopSetup;
use crate::surrogate::disturbance::{
    ContinuousDisturbanceFilter, DisturbanceTuning, EstimatorKind, StateMap,
};
use crate::surrogate::estimator::{Estimator, FullState};
use crate::surrogate::ModelSpec;

/// Sampling time (model units), horizon and default closed-loop length per plant.
pub fn timing(plant: &str) -> Result<(f64, usize, usize)> {
    match plant {
        "alkylation" => Ok((120.0, 15, 20)),
        "bsm1" => Ok((1.0 / 48.0, 10, 48)),
        other => bail!("no study timing for plant '{other}'"),
    }
}

/// Radau collocation degree of continuous-time models inside the NLP, per plant.
///
/// Alkylation: 2 (order 3 per 2-min sampling interval). Against degree 3 on the original
/// model's closed loops (`mpc-compare solve --plant alkylation --controller mpc|empc --degree
/// 3|2|1`, 20 steps): accumulated objective MPC 9549.25 / 9549.64 / 9710.54, EMPC -6189.02 /
/// -6188.83 / -6207.12; outputs within 7e-5 (degree 2) and 1.6e-3 (degree 1) relative; inputs
/// within 0.15 (normalised) in the first three MPC steps and 0.014 in EMPC with degree 2, up to
/// the whole range with degree 1; mean s per step 0.088 / 0.050 / 0.024 (MPC), 0.093 / 0.039
/// / 0.019 (EMPC): the KKT blocks of 50 instead of 75 state values per interval halve the
/// factorisations. On the TPWL/POD-TPWL rows (same command with `--model`, degree 3 -> 2):
/// sum of the eight mean step times 3.96 -> 1.62 s, every EMPC objective equal or better
/// (TPWL-3 -5378 -> -6094, POD-TPWL-3 -5100 -> -6080: fewer excursions to worse local optima),
/// TPWL-3 MPC 2.4 % worse (9732 -> 9961), TPWL-5 MPC slower (0.19 -> 0.37 s, 6 -> 26
/// iterations per step). BSM1: 1 (implicit Euler over each 30 min
/// interval, L-stable): on the original model's tracking MPC over 10 steps it gives the same
/// moves as degree 3 to within 0.3 % after the first step and the same objective (0.83 vs
/// 0.82), while each solve is about 6x cheaper and the cold first solve converges (31
/// iterations, 0.85 s) where degree 3 stops at the iteration limit (500 iterations, 75 s)
/// (`mpc-compare solve --plant bsm1 --controller mpc --steps 10 --degree 1|3`).
pub fn collocation_degree(plant: &str) -> usize {
    match plant {
        "bsm1" => 1,
        _ => 2,
    }
}

/// The plant variant used inside NLPs (BSM1: smooth settler; alkylation: as is).
pub fn nlp_plant(plant: &str) -> Result<Box<dyn NlpModel>> {
    match plant {
        "alkylation" => Ok(Box::new(Alkylation)),
        "bsm1" => Ok(Box::new(Bsm1::smooth())),
        other => bail!("unknown plant '{other}'"),
    }
}

/// Default weight of the exact l1 penalty on the effluent limits of BSM1's economic MPC (per
/// g/m3 of violation and stage, on l_e in kg PU/d + OCI units); chosen by the measurement in
/// docs/performance.md ("BSM1 EMPC with effluent limits").
pub const LIMIT_PENALTY: f64 = 1e4;

/// The study's output-limit penalty: [`LIMIT_PENALTY`] for economic MPC on a plant with output
/// limits (BSM1), none otherwise (tracking MPC, alkylation).
pub fn default_limit_penalty(plant: &dyn DynPlant, controller: &str) -> Result<Option<f64>> {
    let has_limits = !plant.output_limits_f64(&vec![0.0; plant.ny()])?.is_empty();
    Ok((controller == "empc" && has_limits).then_some(LIMIT_PENALTY))
}

/// The IWA assessment of a BSM1 closed loop over `window` (see [`evaluation_window`]): one
/// sample per step (the plant's outputs at t_k with the input applied on [t_k, t_k + ts)) and
/// the final state's outputs at the end, Qe = Q0(t) - Qw of the influent `dist`. `None` for
/// other plants.
pub fn assessment(
    plant: &dyn DynPlant,
    res: &crate::sim::closed_loop::ClosedLoopResult,
    dist: &dyn Disturbance,
    window: (f64, f64),
) -> Result<Option<models::bsm1::assessment::Assessment>> {
    if plant.name() != "bsm1" || res.steps.is_empty() {
        return Ok(None);
    }
    let (ts, _, _) = timing(plant.name())?;
    let last = res.steps.last().expect("non-empty");
    let x_end = res.x.last().expect("final state");
    let t_end = last.t + ts;
    let y_end = plant.output_f64(x_end, &last.u, &dist.at(t_end))?;
    let mut rows: Vec<(f64, &[f64], &[f64])> = res
        .steps
        .iter()
        .map(|r| (r.t, r.y.as_slice(), r.u.as_slice()))
        .collect();
    rows.push((t_end, &y_end, &last.u));
    Ok(Some(assess_samples(&rows, dist, window)?))
}

/// The IWA assessment of BSM1 samples (t, outputs with the 41 BSM1 outputs first, applied
/// u = (KLa5, Qa)) over `window`, Qe = Q0(t) - Qw of `dist`.
pub fn assess_samples(
    rows: &[(f64, &[f64], &[f64])],
    dist: &dyn Disturbance,
    window: (f64, f64),
) -> Result<models::bsm1::assessment::Assessment> {
    use models::bsm1::{indices::Sample, NY, QW};
    let samples: Vec<Sample<'_>> = rows
        .iter()
        .map(|&(t, y, u)| Sample {
            t,
            y: &y[..NY],
            u,
            qe: dist.at(t)[13] - QW,
        })
        .collect();
    Ok(models::bsm1::assessment::Assessment::evaluate(
        &samples, window.0, window.1,
    )?)
}

/// The assessment window of a BSM1 run over [0, `t_end`] d: days 7-14 (the IWA protocol of
/// the 14-day influent files) when the influent is dynamic and the run covers them, the whole
/// run otherwise (constant influent, shorter runs).
pub fn evaluation_window(dynamic: bool, t_end: f64) -> (f64, f64) {
    if dynamic && t_end >= 14.0 - 1e-9 {
        (7.0, 14.0)
    } else {
        (0.0, t_end)
    }
}

/// What a model's controller does with a dynamic (file) influent: the one place where this is
/// decided for every model family.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum InfluentUse {
    /// The original model's NLP takes the influent over the horizon as parameters
    /// ([`crate::sim::forecast::Forecast`]).
    Parameters,
    /// The surrogate takes the influent as a measured input (the models named with
    /// [`crate::surrogate::INFLUENT_SUFFIX`]): its prediction reads the same forecast slots of
    /// the horizon's parameters as the original model's NLP.
    Input,
    /// A surrogate without influent input run under the file only on the explicit request
    /// (`--influent-blind`): its controller predicts with the constant influent while the plant
    /// sees the file. The warning is recorded.
    Blind { warning: String },
}

impl InfluentUse {
    /// Whether the controller's horizon takes the influent forecast.
    pub fn takes_forecast(&self) -> bool {
        matches!(self, InfluentUse::Parameters | InfluentUse::Input)
    }
}

/// [`InfluentUse`] of `model` under a dynamic influent. A surrogate identified on the constant
/// influent is an error naming the fix (its `-influent` variant) unless `blind` asks to run it
/// blind.
pub fn influent_use(model: &str, blind: bool) -> Result<InfluentUse> {
    use crate::surrogate::{influent_input, INFLUENT_SUFFIX};
    Ok(match ModelSpec::parse(model)? {
        ModelSpec::Original => InfluentUse::Parameters,
        _ if influent_input(model) => InfluentUse::Input,
        _ if blind => InfluentUse::Blind {
            warning: format!(
                "{model} was identified on the constant influent and has no influent input: its controller predicts with the constant influent while the plant sees the influent file"
            ),
        },
        _ => bail!(
            "model '{model}' was identified on the constant influent and has no influent input; use '{model}{INFLUENT_SUFFIX}' (identified with the influent as a measured input), or --influent-blind to run it blind"
        ),
    })
}

/// The closed-loop start for a dynamic influent: the nominal steady state (constant influent,
/// default inputs), the state the 14-day files are designed to start from; the assessment
/// from day 7 on leaves the start's transient out.
pub fn dynamic_influent_start(plant: &dyn DynPlant) -> Vec<f64> {
    plant.nominal().x
}

/// The closed-loop initial state.
pub fn closed_loop_start(plant: &dyn DynPlant) -> Vec<f64> {
    match plant.name() {
        "alkylation" => Alkylation::initial_state_code(),
        _ => plant.nominal().x.iter().map(|v| v * 1.05).collect(),
    }
}

/// The plant's own steady state at the input of `ss` (the steady state of the NLP plant,
/// which may differ from the plant: BSM1's NLP variant smooths the settler): the plant
/// simulated at `ss.u` from `ss.x` one day (alkylation: one hour) at a time until the largest
/// change of a state over that time, relative to the state's scale
/// ([`crate::nlp::state_scale`]), is below `tol`, at most 1000 pieces. Returns it as a
/// [`SteadyState`] with the plant's outputs, the number of pieces simulated and the last
/// piece's relative change.
pub fn settled_state(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    ss: &SteadyState,
    tol: f64,
) -> Result<(SteadyState, usize, f64)> {
    let piece = match plant.name() {
        "alkylation" => 3600.0,
        _ => 1.0,
    };
    let scale = crate::nlp::state_scale(&ss.x);
    let mut sim = models::simulate::Simulator::new(plant, Default::default())?;
    let mut x = ss.x.clone();
    let mut change = f64::INFINITY;
    let mut pieces = 0;
    for k in 0..1000 {
        pieces = k + 1;
        let before = x.clone();
        let t = k as f64 * piece;
        sim.advance(&mut x, &ss.u, t, t + piece, dist)?;
        change = x
            .iter()
            .zip(&before)
            .zip(&scale)
            .map(|((a, b), s)| ((a - b) / s).abs())
            .fold(0.0, f64::max);
        if change < tol {
            break;
        }
    }
    let y = plant.output_f64(&x, &ss.u, &dist.at(0.0))?;
    Ok((SteadyState { x, y, ..ss.clone() }, pieces, change))
}

/// The economic steady state on the NLP variant of the original plant.
pub fn steady_state(plant: &str) -> Result<SteadyState> {
    let p: Box<dyn DynPlant> = nlp_plant(plant)?;
    let ss = economic_steady_state(p.as_ref(), p.as_ref())?;
    if !ss.status.is_success() {
        bail!(
            "the economic steady-state optimisation of {plant} failed: {}",
            ss.status
        );
    }
    Ok(ss)
}

/// The tracking objective of the study for `plant` around the steady state `ss`.
pub fn tracking_objective(plant: &str, ss: &SteadyState) -> Result<Objective> {
    match plant {
        "alkylation" => Ok(Objective::Tracking {
            outputs: vec![0],
            q: vec![1.0],
            r: vec![7.5, 5.0, 5.0, 6.0, 5.0, 4.9e-4, 4.9e-4],
            pf: vec![10.0],
            y_s: vec![ss.y[0]],
            u_s: ss.u.clone(),
            y_norm: vec![1.0],
            u_norm: vec![1.0; 7],
        }),
        "bsm1" => {
            let (i1, i2) = (
                models::bsm1::out::REACTOR_XS,
                models::bsm1::out::REACTOR_XS + 1,
            );
            Ok(Objective::Tracking {
                outputs: vec![i1, i2],
                q: vec![100.0, 100.0],
                r: vec![100.0, 100.0],
                pf: vec![1000.0, 1000.0],
                y_s: vec![ss.y[i1], ss.y[i2]],
                u_s: ss.u.clone(),
                y_norm: vec![ss.y[i1], ss.y[i2]],
                u_norm: vec![models::bsm1::KLA5_MAX, models::bsm1::QA_MAX],
            })
        }
        other => bail!("no tracking objective for plant '{other}'"),
    }
}

/// Assemble a closed-loop run of `model` with `controller` ("mpc" or "empc") from the study's
/// start ([`closed_loop_start`]).
#[allow(clippy::too_many_arguments)]
pub fn setup<'a>(
    plant: &'a dyn DynPlant,
    dist: &'a dyn Disturbance,
    model: &str,
    controller: &str,
    steps: Option<usize>,
    ss: &SteadyState,
    train: Option<&DataSet>,
    dir: &Path,
) -> Result<ClosedLoopSetup<'a>> {
    setup_with_estimator(
        plant,
        dist,
        model,
        controller,
        steps,
        ss,
        train,
        dir,
        EstimatorKind::None,
    )
}

/// [`setup`] with the chosen estimator. `output-disturbance`: the model's estimator replaced
/// by its disturbance-augmented filter ([`crate::surrogate::disturbance`]), d added to the
/// predicted outputs, and for tracking MPC the target problem recomputing u_s from d.
#[allow(clippy::too_many_arguments)]
pub fn setup_with_estimator<'a>(
    plant: &'a dyn DynPlant,
    dist: &'a dyn Disturbance,
    model: &str,
    controller: &str,
    steps: Option<usize>,
    ss: &SteadyState,
    train: Option<&DataSet>,
    dir: &Path,
    estimator: EstimatorKind,
) -> Result<ClosedLoopSetup<'a>> {
    let x0 = closed_loop_start(plant);
    let settings = crate::surrogate::StudySettings::for_plant(plant)?;
    setup_from(
        plant, dist, model, controller, steps, ss, train, dir, x0, estimator, &settings,
    )
}

/// [`setup_with_estimator`] from the plant state `x0`, the surrogate fitted with `settings`
/// (the study's: [`crate::surrogate::StudySettings::for_plant`]).
#[allow(clippy::too_many_arguments)]
pub fn setup_from<'a>(
    plant: &'a dyn DynPlant,
    dist: &'a dyn Disturbance,
    model: &str,
    controller: &str,
    steps: Option<usize>,
    ss: &SteadyState,
    train: Option<&DataSet>,
    dir: &Path,
    x0: Vec<f64>,
    estimator: EstimatorKind,
    settings: &crate::surrogate::StudySettings,
) -> Result<ClosedLoopSetup<'a>> {
    let (ts, horizon, default_steps) = timing(plant.name())?;
    let objective = match controller {
        "mpc" => tracking_objective(plant.name(), ss)?,
        "empc" => Objective::Economic,
        other => bail!(
            "unknown controller '{other}'; valid controllers: {}",
            Objective::NAMES.join(", ")
        ),
    };
    let spec = ModelSpec::parse(model)?;
    let nominal = plant.nominal();
    let disturbed = estimator == EstimatorKind::OutputDisturbance;
    let (pred, init, x_guess): (_, Box<dyn Estimator>, _) = if spec == ModelSpec::Original {
        let init: Box<dyn Estimator> = if disturbed {
            Box::new(ContinuousDisturbanceFilter::new(
                nlp_plant(plant.name())?,
                StateMap::Identity,
                ts,
                &ss.x,
                &ss.u,
                &ss.u,
                DisturbanceTuning::default(),
            )?)
        } else {
            Box::new(FullState)
        };
        (
            PredictionModel::Continuous {
                model: nlp_plant(plant.name())?,
                bounded: true,
            },
            init,
            ss.x.clone(),
        )
    } else {
        let data = match train {
            Some(d) => d,
            None => bail!("model '{model}' needs the training data"),
        };
        let (s, _, _) = crate::pipeline::ensure_surrogate_with(
            plant,
            data,
            model,
            settings,
            dir,
            false,
            |_| {},
        )?;
        let y0 = plant.output_f64(&x0, &nominal.u, &nominal.d)?;
        let x_guess = s.state_guess(&ss.x);
        let init = if disturbed {
            crate::surrogate::disturbance::estimator_for(&s, ts, &x_guess, &ss.u, &nominal.u, &y0)?
        } else {
            s.estimator(&nominal.u, &y0)?
        };
        (PredictionModel::from(s), init, x_guess)
    };
    // The NN: one disturbance per predicted step (d_1..d_Nf, `PerStepDisturbanceFilter`).
    let disturbance = disturbed.then_some(match &pred {
        PredictionModel::Nn(m) => OutputDisturbance {
            first_output: 1,
            per_step: Some(m.model.window.n_future),
        },
        _ => OutputDisturbance::constant(0),
    });
    let target = match (&objective, disturbed) {
        (Objective::Tracking { .. }, true) => Some(TargetProblem::new(
            &pred,
            &objective,
            &plant.input_bounds(),
            &x_guess,
            &ss.y,
        )?),
        _ => None,
    };
    Ok(ClosedLoopSetup {
        plant,
        dist,
        model: pred,
        init,
        objective,
        options: ControllerOptions {
            degree: collocation_degree(plant.name()),
            limit_penalty: default_limit_penalty(plant, controller)?,
            disturbance,
            ..ControllerOptions::new(horizon)
        },
        ts,
        steps: steps.unwrap_or(default_steps),
        t0: 0.0,
        x0,
        x_guess,
        u_guess: ss.u.clone(),
        export: None,
        floor: false,
        target,
        forecast: None,
    })
}
