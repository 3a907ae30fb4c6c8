//! BSM1 tracking offsets of every surrogate held at the set-point's steady state, with and
//! without the output-disturbance estimator (docs/performance.md P53):
//!
//! ```text
//! cargo run --release --example bsm1_offset -- CACHE_DIR [--models m1,m2,..] [--steps N]
//!     [--settle-tol TOL]
//! ```
//!
//! The set-point is the study's: XS_1, XS_2 at the economic steady state u* (solved by IPOPT
//! on the NLP plant). The plant starts at its own steady state at u* (the exact plant simulated
//! at u* from the NLP's steady state until a day changes no state by more than TOL (1e-9) of
//! its scale, [`mpc_compare::study::settled_state`]),
//! and the tracked set-points are the plant's outputs there, so a model without mismatch holds
//! the plant where it is. Per model and estimator: the relative deviation of XS_1, XS_2 from
//! the set-points after each step (the worse of the two), printed at the last step and as the
//! worst over the last three steps, with the step-10 input target and disturbance estimate.
//! Three estimators: none, output-disturbance as `solve` builds it (started from the measured
//! state / the model's origin / the window at rest, d = 0), and output-disturbance started at
//! its fixed point for the plant at rest (`disturbance::estimator_at_rest_for`).
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use models::simulate::ConstantDisturbance;
use models::{Bsm1, DynPlant, PlantInfo};
use mpc_compare::sim::closed_loop;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::{
    estimator_at_rest_for, ContinuousDisturbanceFilter, DisturbanceTuning, EstimatorKind, StateMap,
};
use mpc_compare::surrogate::StudySettings;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let mut cache = None;
    let mut models: Vec<String> = [
        "original",
        "tpwl-1",
        "pod-tpwl-1",
        "pod-tpwl-4",
        "pod-tpwl-5",
        "subspace",
        "nn",
    ]
    .map(String::from)
    .to_vec();
    let mut steps: usize = 10;
    let mut tol: f64 = 1e-9;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--models" => {
                models = args
                    .next()
                    .context("--models needs a list")?
                    .split(',')
                    .map(String::from)
                    .collect()
            }
            "--steps" => steps = args.next().context("--steps needs a number")?.parse()?,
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
    let plant = Bsm1::exact();
    let dist = ConstantDisturbance(plant.nominal().d);
    let spec = mpc_compare::data::DataSpec::study(&plant, false)?;
    let (train, _) =
        mpc_compare::pipeline::ensure_data(&plant, &dist, &spec, &cache, false, |_, _| {})?;
    let ss = study::steady_state("bsm1")?;
    let tracked = [
        models::bsm1::out::REACTOR_XS,
        models::bsm1::out::REACTOR_XS + 1,
    ];
    let t0 = std::time::Instant::now();
    let (held, days, drift) = study::settled_state(&plant, &dist, &ss, tol)?;
    println!(
        "plant steady state at u* = {:?}: XS = ({:.4}, {:.4}) against the NLP's ({:.4}, {:.4}); \
         relative change of the state over the last of {days} days {drift:.1e} ({:.1} s)",
        ss.u,
        held.y[tracked[0]],
        held.y[tracked[1]],
        ss.y[tracked[0]],
        ss.y[tracked[1]],
        t0.elapsed().as_secs_f64()
    );
    let settings = StudySettings::for_plant(&plant)?;
    println!("| model | estimator | step {steps} | worst of steps {}-{steps} | u_s at step {steps} | d at step {steps} | s |", steps.saturating_sub(2));
    println!("|---|---|---|---|---|---|---|");
    let (ts, _, _) = study::timing("bsm1")?;
    for model in &models {
        for (kind, at_rest) in [
            (EstimatorKind::None, false),
            (EstimatorKind::OutputDisturbance, false),
            (EstimatorKind::OutputDisturbance, true),
        ] {
            let t = std::time::Instant::now();
            let mut s = study::setup_from(
                &plant,
                &dist,
                model,
                "mpc",
                Some(steps),
                &held,
                Some(&train),
                &cache,
                held.x.clone(),
                kind,
                &settings,
            )?;
            if at_rest {
                s.init = if model == "original" {
                    Box::new(
                        ContinuousDisturbanceFilter::new(
                            study::nlp_plant("bsm1")?,
                            StateMap::Identity,
                            ts,
                            &held.x,
                            &held.u,
                            &held.u,
                            DisturbanceTuning::default(),
                        )?
                        .at_rest(&held.x, &held.u, &held.y)?,
                    )
                } else {
                    let (sur, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
                        &plant,
                        &train,
                        model,
                        &settings,
                        &cache,
                        false,
                        |_| {},
                    )?;
                    estimator_at_rest_for(&sur, ts, &s.x_guess, &held.u, &held.u, &held.y)?
                };
            }
            let label = if at_rest {
                "output-disturbance at rest"
            } else {
                kind.name()
            };
            let res = match closed_loop::run(s, |_, _, _| {}) {
                Ok(r) => r,
                Err(e) => {
                    println!("| {model} | {label} | error: {e:#} | | | | |");
                    continue;
                }
            };
            let dev: Vec<f64> = res
                .steps
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    let y = plant
                        .output_f64(&res.x[k + 1], &r.u, &plant.nominal().d)
                        .expect("plant output");
                    tracked
                        .iter()
                        .map(|&i| ((y[i] - held.y[i]) / held.y[i]).abs())
                        .fold(0.0, f64::max)
                })
                .collect();
            let last = res.steps.last().expect("steps");
            let worst = dev[dev.len().saturating_sub(3)..]
                .iter()
                .fold(0.0f64, |a, &b| a.max(b));
            let fmt = |v: &Option<Vec<f64>>| {
                v.as_ref().map_or("-".to_string(), |v| {
                    v.iter()
                        .map(|x| format!("{x:.4}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                })
            };
            let d = last
                .disturbance
                .as_ref()
                .map(|d| Some(tracked.iter().map(|&i| d[i.min(d.len() - 1)]).collect()));
            println!(
                "| {model} | {label} | {:.2e} | {:.2e} | {} | {} | {:.0} | failures {}",
                dev.last().copied().unwrap_or(f64::NAN),
                worst,
                fmt(&last.target),
                fmt(&d.flatten()),
                t.elapsed().as_secs_f64(),
                res.failures
            );
            let per_step: Vec<String> = dev.iter().map(|v| format!("{v:.1e}")).collect();
            println!("  per step: {}; u: {:?}", per_step.join(" "), last.u);
        }
    }
    Ok(())
}
