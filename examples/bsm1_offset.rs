//! BSM1 tracking offsets of every surrogate held at the set-point's steady state, with and
//! without the output-disturbance estimator (docs/performance.md P53):
//!
//! ```text
//! cargo run --release --example bsm1_offset -- CACHE_DIR [--models m1,m2,..] [--steps N]
//!     [--settle-tol TOL] [--estimators none,output-disturbance,at-rest] [--warm-first]
//!     [--detail] [--export DIR] [--subspace-qd Q]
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
//! its fixed point for the plant at rest (`disturbance::at_rest_for_model`; with
//! `--warm-first` also the first NLP started with the warm-start options, as `solve
//! --estimator-start rest` does). `--detail` prints every step's input, target, disturbance
//! and NLP objective, and for continuous models the controller's horizon at the rest
//! trajectory; `--export DIR` writes step 0's NLP per run; `--subspace-qd` sets the subspace
//! filter's disturbance covariance of the at-rest start (docs/performance.md P55).
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use models::simulate::ConstantDisturbance;
use models::{Bsm1, DynPlant, PlantInfo};
use mpc_compare::sim::closed_loop;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::{
    at_rest_for_model, DisturbanceTuning, EstimatorKind, LtiDisturbanceFilter,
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
    let mut starts: Vec<String> = ["none", "output-disturbance", "at-rest"]
        .map(String::from)
        .to_vec();
    let mut detail = false;
    let mut warm_first = false;
    let mut subspace_qd: Option<f64> = None;
    let mut export: Option<PathBuf> = None;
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
            "--estimators" => {
                starts = args
                    .next()
                    .context("--estimators needs a list")?
                    .split(',')
                    .map(String::from)
                    .collect()
            }
            "--detail" => detail = true,
            "--warm-first" => warm_first = true,
            "--subspace-qd" => {
                subspace_qd = Some(
                    args.next()
                        .context("--subspace-qd needs a number")?
                        .parse()?,
                )
            }
            "--export" => {
                export = Some(PathBuf::from(
                    args.next().context("--export needs a directory")?,
                ))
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
        for start in &starts {
            let (kind, at_rest) = match start.as_str() {
                "none" => (EstimatorKind::None, false),
                "output-disturbance" => (EstimatorKind::OutputDisturbance, false),
                "at-rest" => (EstimatorKind::OutputDisturbance, true),
                other => bail!(
                    "unknown estimator start '{other}'; valid: none, output-disturbance, at-rest"
                ),
            };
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
                let sur = match model.as_str() {
                    "original" => None,
                    _ => Some(
                        mpc_compare::pipeline::ensure_surrogate_with(
                            &plant,
                            &train,
                            model,
                            &settings,
                            &cache,
                            false,
                            |_| {},
                        )?
                        .0,
                    ),
                };
                s.init = match (&sur, subspace_qd) {
                    (Some(mpc_compare::surrogate::Surrogate::Subspace(m)), Some(q_d)) => Box::new(
                        LtiDisturbanceFilter::with_tuning(
                            &m.model,
                            &held.u,
                            DisturbanceTuning {
                                q_d,
                                ..LtiDisturbanceFilter::TUNING
                            },
                        )?
                        .at_rest(&held.u, &held.y)?,
                    ),
                    _ => at_rest_for_model(
                        sur.as_ref(),
                        || Ok(study::nlp_plant("bsm1")?),
                        ts,
                        &s.x_guess,
                        &held.u,
                        &held.y,
                    )?,
                };
            }
            if warm_first && at_rest {
                // As `solve --estimator-start rest`: the warm-start options, the cold
                // iteration limit kept.
                let max_iter = s.options.ipopt.get("ipopt.max_iter").cloned();
                s.options.ipopt = s.options.ipopt.clone().merged(&s.options.ipopt_warm);
                if let Some(m) = max_iter {
                    s.options.ipopt.insert("ipopt.max_iter", m);
                }
            }
            if let Some(dir) = &export {
                let dir = dir.join(format!("{model}-{start}"));
                std::fs::create_dir_all(&dir)?;
                s.export = Some((dir, 0));
            }
            if detail && at_rest {
                check_rest(&mut s, &held, &tracked)?;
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
            if detail {
                for (k, r) in res.steps.iter().enumerate() {
                    let d = r.disturbance.as_ref().map(|d| {
                        tracked
                            .iter()
                            .map(|&i| d[i.min(d.len() - 1)])
                            .collect::<Vec<_>>()
                    });
                    println!(
                        "  step {k}: u ({:.6}, {:.3}), u_s {}, d {}, deviation after {:.2e}, objective {:.3e} ({}, {} iterations)",
                        r.u[0],
                        r.u[1],
                        fmt(&r.target),
                        fmt(&d),
                        dev[k],
                        r.outcome.objective,
                        r.outcome.status,
                        r.outcome.iterations
                    );
                }
            }
        }
    }
    Ok(())
}

/// The controller's horizon at the filter's start for the plant at rest: the model's state
/// x_r and d from the filter's first estimate (zero innovation), the model simulated from x_r
/// with u* held as the horizon's point; prints the model's |f(x_r, u*) / s|_inf, the largest
/// scaled dynamics residual of the horizon there and the largest relative deviation of a
/// predicted tracked output plus d from the set-point.
fn check_rest(
    s: &mut mpc_compare::sim::closed_loop::ClosedLoopSetup<'_>,
    held: &mpc_compare::nlp::steady_state::SteadyState,
    tracked: &[usize],
) -> Result<()> {
    use mpc_compare::nlp::horizon::{Forms, Horizon, PredictionModel};
    let PredictionModel::Continuous { model, .. } = &s.model else {
        return Ok(());
    };
    let est = s.init.estimate(&held.x, &held.y);
    let nx = model.nx();
    let (xr, d) = est.split_at(nx);
    let (ts, n, _) = study::timing("bsm1")?;
    let h = Horizon::build_with(
        &s.model,
        n,
        ts,
        s.options.degree,
        &s.plant.input_bounds(),
        Forms::default(),
    )?;
    let scale = mpc_compare::nlp::state_scale(&model.nominal().x);
    let f = model.rhs_f64(xr, &held.u, &model.nominal().d)?;
    let fres = f
        .iter()
        .zip(&scale)
        .map(|(v, s)| (v / s).abs())
        .fold(0.0, f64::max);
    let w = h.simulated_guess(model.as_ref(), xr, &held.u, ts, s.options.degree)?;
    let out = h.expr.function()?.eval(&[&w, xr])?;
    let gres = out[0].iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let ny = h.ny;
    let ydev = (0..=n)
        .flat_map(|j| tracked.iter().map(move |&i| (j, i)))
        .map(|(j, i)| ((out[1][j * ny + i] + d[i] - held.y[i]) / held.y[i]).abs())
        .fold(0.0, f64::max);
    println!(
        "  at rest: |f(x_r, u*)/s| {fres:.1e}, horizon residual at the rest trajectory {gres:.1e}, predicted tracked outputs + d off the set-point by {ydev:.1e}"
    );
    Ok(())
}
