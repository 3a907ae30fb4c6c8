//! The rows that use the output-disturbance estimator, per plant and model, with the subspace
//! filter's disturbance covariance q_d chosen (docs/performance.md P61):
//!
//! ```text
//! cargo run --release --example offset_rows -- CACHE_DIR --plant alkylation|bsm1
//!     [--models subspace,nn] [--qd 1,1e-2,1e-4] [--nn-qd Q] [--rows mpc,rest,empc]
//!     [--steps N] [--empc-steps N] [--settle-tol TOL]
//! ```
//!
//! Rows (each with `--estimator output-disturbance`):
//! - `mpc`: the study's tracking MPC from its default start (the filter as `solve` starts
//!   it), the relative deviation of the tracked outputs from their set-points at the plant
//!   state after the last step (the worse one) and the worst of the last three steps;
//! - `rest`: the tracking MPC from the plant at rest at the set-point input u* (the plant
//!   simulated at u* until a piece changes no state by more than TOL of its scale,
//!   [`mpc_compare::study::settled_state`]), set-points the plant's outputs there, the filter
//!   at its fixed point and the first NLP warm, as `solve --estimator-start rest`;
//! - `empc`: the study's EMPC from its default start, the accumulated cost.
//!
//! `--qd` applies to the subspace model's filter only (its covariances otherwise those of
//! [`LtiDisturbanceFilter::TUNING`]); `--nn-qd` sets the q_d of the NN's per-step filter
//! ([`PerStepDisturbanceFilter`], r = 1e-4: q_d = 1e-4 gives the default gain 0.62, 1e4 a gain
//! of 1 - 1e-8, the unfiltered j-step errors); other models run once with their own filter.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use models::simulate::ConstantDisturbance;
use models::{Alkylation, Bsm1, DynPlant};
use mpc_compare::nlp::controller::Objective;
use mpc_compare::sim::closed_loop::{self, ClosedLoopResult, ClosedLoopSetup};
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::{
    at_rest_for_model, DisturbanceTuning, EstimatorKind, LtiDisturbanceFilter,
    PerStepDisturbanceFilter,
};
use mpc_compare::surrogate::{StudySettings, Surrogate};

fn list(v: Option<String>, what: &str) -> Result<Vec<String>> {
    Ok(v.with_context(|| format!("{what} needs a list"))?
        .split(',')
        .map(String::from)
        .collect())
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let mut cache = None;
    let mut plant_name = "alkylation".to_string();
    let mut models = vec!["subspace".to_string()];
    let mut qds: Vec<f64> = vec![LtiDisturbanceFilter::TUNING.q_d];
    let mut rows = vec!["mpc".to_string(), "rest".to_string(), "empc".to_string()];
    let mut steps = 10usize;
    let mut empc_steps: Option<usize> = None;
    let mut tol = 1e-7;
    let mut nn_qd: Option<f64> = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--plant" => plant_name = args.next().context("--plant needs a name")?,
            "--models" => models = list(args.next(), "--models")?,
            "--rows" => rows = list(args.next(), "--rows")?,
            "--qd" => {
                qds = list(args.next(), "--qd")?
                    .iter()
                    .map(|s| s.parse::<f64>().with_context(|| format!("--qd '{s}'")))
                    .collect::<Result<_>>()?
            }
            "--steps" => steps = args.next().context("--steps needs a number")?.parse()?,
            "--empc-steps" => {
                empc_steps = Some(
                    args.next()
                        .context("--empc-steps needs a number")?
                        .parse()?,
                )
            }
            "--nn-qd" => nn_qd = Some(args.next().context("--nn-qd needs a number")?.parse()?),
            "--settle-tol" => {
                tol = args
                    .next()
                    .context("--settle-tol needs a number")?
                    .parse()?
            }
            other if cache.is_none() => cache = Some(PathBuf::from(other)),
            other => bail!("unexpected argument '{other}'"),
        }
    }
    let cache = cache.unwrap_or_else(|| PathBuf::from("results"));
    let plant: Box<dyn DynPlant> = match plant_name.as_str() {
        "alkylation" => Box::new(Alkylation),
        "bsm1" => Box::new(Bsm1::exact()),
        other => bail!("unknown plant '{other}'; valid: alkylation, bsm1"),
    };
    let plant = plant.as_ref();
    let dist = ConstantDisturbance(plant.nominal().d);
    let spec = mpc_compare::data::DataSpec::study(plant, false)?;
    let (train, _) =
        mpc_compare::pipeline::ensure_data(plant, &dist, &spec, &cache, false, |_, _| {})?;
    let ss = study::steady_state(plant.name())?;
    let settings = StudySettings::for_plant(plant)?;
    let held = if rows.iter().any(|r| r == "rest") {
        let (held, pieces, change) = study::settled_state(plant, &dist, &ss, tol)?;
        println!("plant at rest at u*: {pieces} pieces, last change {change:.1e}");
        Some(held)
    } else {
        None
    };
    let (ts, _, _) = study::timing(plant.name())?;
    println!("| model | q_d | row | step {steps} (EMPC: J) | worst of the last 3 | failures | s |");
    println!("|---|---|---|---|---|---|---|");
    for model in &models {
        let sur = mpc_compare::pipeline::ensure_surrogate_with(
            plant,
            &train,
            model,
            &settings,
            &cache,
            false,
            |_| {},
        )?
        .0;
        let qd_list: Vec<Option<f64>> = match &sur {
            Surrogate::Subspace(_) => qds.iter().copied().map(Some).collect(),
            _ => vec![None],
        };
        for q_d in qd_list {
            for row in &rows {
                let t = std::time::Instant::now();
                let (controller, from_rest) = match row.as_str() {
                    "mpc" => ("mpc", false),
                    "rest" => ("mpc", true),
                    "empc" => ("empc", false),
                    other => bail!("unknown row '{other}'; valid: mpc, rest, empc"),
                };
                let base = held.as_ref().filter(|_| from_rest).unwrap_or(&ss);
                let x0 = if from_rest {
                    base.x.clone()
                } else {
                    study::closed_loop_start(plant)
                };
                let n = if controller == "empc" {
                    empc_steps
                } else {
                    Some(steps)
                };
                let mut s = study::setup_from(
                    plant,
                    &dist,
                    model,
                    controller,
                    n,
                    base,
                    Some(&train),
                    &cache,
                    x0,
                    EstimatorKind::OutputDisturbance,
                    &settings,
                )?;
                let u0 = if from_rest {
                    base.u.clone()
                } else {
                    plant.nominal().u
                };
                let tuning = q_d.map(|q_d| DisturbanceTuning {
                    q_d,
                    ..LtiDisturbanceFilter::TUNING
                });
                if from_rest {
                    s.init = match (&sur, tuning) {
                        (Surrogate::Subspace(m), Some(t)) => Box::new(
                            LtiDisturbanceFilter::with_tuning(&m.model, &u0, t)?
                                .at_rest(&u0, &base.y)?,
                        ),
                        _ => at_rest_for_model(
                            Some(&sur),
                            || unreachable!("a surrogate"),
                            ts,
                            &s.x_guess,
                            &u0,
                            &base.y,
                        )?,
                    };
                    warm_first(&mut s);
                } else if let (Surrogate::Subspace(m), Some(t)) = (&sur, tuning) {
                    s.init = Box::new(LtiDisturbanceFilter::with_tuning(
                        &m.model,
                        &sur.nominal_input(&u0),
                        t,
                    )?);
                }
                let tracked = match &s.objective {
                    Objective::Tracking { outputs, y_s, .. } => {
                        Some((outputs.clone(), y_s.clone()))
                    }
                    Objective::Economic => None,
                };
                if let (Surrogate::Nn(m), Some(q_d)) = (&sur, nn_qd) {
                    let t = DisturbanceTuning {
                        q_d,
                        ..DisturbanceTuning::default()
                    };
                    let un = sur.nominal_input(&u0);
                    let y0 = plant.output_f64(&s.x0, &u0, &plant.nominal().d)?;
                    let f = PerStepDisturbanceFilter::new(&m.model, &un, &y0, t)?;
                    s.init = Box::new(if from_rest { f.at_rest(&un, &y0) } else { f });
                }
                let q_d = q_d.or(nn_qd.filter(|_| matches!(sur, Surrogate::Nn(_))));
                let qd_label = q_d.map_or("-".to_string(), |q| format!("{q:.0e}"));
                let res = match closed_loop::run(s, |_, _, _| {}) {
                    Ok(r) => r,
                    Err(e) => {
                        println!("| {model} | {qd_label} | {row} | error: {e:#} | | | |");
                        continue;
                    }
                };
                let secs = t.elapsed().as_secs_f64();
                match tracked {
                    Some((outputs, y_s)) => {
                        let dev = deviations(plant, &res, &outputs, &y_s)?;
                        let worst = dev[dev.len().saturating_sub(3)..]
                            .iter()
                            .fold(0.0f64, |a, &b| a.max(b));
                        println!(
                            "| {model} | {qd_label} | {row} | {:.2e} | {worst:.2e} | {} | {secs:.0} |",
                            dev.last().copied().unwrap_or(f64::NAN),
                            res.failures
                        );
                        let per: Vec<String> = dev.iter().map(|v| format!("{v:.1e}")).collect();
                        println!("  per step: {}", per.join(" "));
                    }
                    None => println!(
                        "| {model} | {qd_label} | {row} | {:.2} | - | {} | {secs:.0} |",
                        res.accumulated_objective, res.failures
                    ),
                }
            }
        }
    }
    Ok(())
}

/// The first NLP with the warm-start options, the cold iteration limit kept (as `solve
/// --estimator-start rest`).
fn warm_first(s: &mut ClosedLoopSetup<'_>) {
    let max_iter = s.options.ipopt.get("ipopt.max_iter").cloned();
    s.options.ipopt = s.options.ipopt.clone().merged(&s.options.ipopt_warm);
    if let Some(m) = max_iter {
        s.options.ipopt.insert("ipopt.max_iter", m);
    }
}

/// Relative deviation of the tracked outputs from their set-points after each step (the
/// worse one).
fn deviations(
    plant: &dyn DynPlant,
    res: &ClosedLoopResult,
    outputs: &[usize],
    y_s: &[f64],
) -> Result<Vec<f64>> {
    res.steps
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let y = plant.output_f64(&res.x[k + 1], &r.u, &plant.nominal().d)?;
            Ok(outputs
                .iter()
                .zip(y_s)
                .map(|(&i, s)| ((y[i] - s) / s).abs())
                .fold(0.0, f64::max))
        })
        .collect()
}
