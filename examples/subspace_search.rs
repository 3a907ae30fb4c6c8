//! Search of the identification choices of the alkylation subspace model with the
//! economic-consistency diagnostics as the cheap criterion (docs/diagnostics.md):
//!
//! ```text
//! cargo run --release --example subspace_search -- [CACHE_DIR] [--closed-loop 'LABEL;...']
//! ```
//!
//! For each candidate (order, block rows, how B and D are estimated, D = 0, the SVD weighting,
//! the excitation amplitude of the training signal around the nominal input) it fits the model
//! on the seeded training data and prints its gain dC_C4/duQ5, S_14 (the 15-stage horizon's
//! dC_C4/duQ5 for a move at stage 0, the applied input: the sum of the first 15 step-response
//! coefficients), the economic regret of its steady-state optimum, uQ5 of that optimum, the
//! spectral radius of A and the open-loop NRMSE on the study's validation signal. With
//! `--closed-loop`, the named candidates (and the original model) also run the study's 20-step
//! EMPC and tracking MPC; the EMPC loss is
//! against the original model's EMPC.
use std::path::PathBuf;

use anyhow::{Context, Result};
use models::simulate::ConstantDisturbance;
use models::{Alkylation, DynPlant, PlantInfo};
use mpc_compare::data::signals::Signal;
use mpc_compare::data::{DataSet, DataSpec};
use mpc_compare::diagnose::{self, PlantReference};
use mpc_compare::nlp::horizon::PredictionModel;
use mpc_compare::pipeline;
use mpc_compare::sim::closed_loop;
use mpc_compare::surrogate::subspace::{BdEstimate, IdOptions, SubspaceModel, SvdWeighting};
use mpc_compare::surrogate::{StudySettings, SubspaceSurrogate, Surrogate};

struct Candidate {
    label: String,
    amplitude: f64,
    order: usize,
    block_rows: Option<usize>,
    opts: IdOptions,
}

fn cand(
    label: &str,
    amplitude: f64,
    order: usize,
    block_rows: Option<usize>,
    opts: IdOptions,
) -> Candidate {
    Candidate {
        label: label.into(),
        amplitude,
        order,
        block_rows,
        opts,
    }
}

fn candidates() -> Vec<Candidate> {
    let d = IdOptions::default();
    let oe = IdOptions {
        bd: BdEstimate::OutputError,
        ..d
    };
    let oe0 = IdOptions { zero_d: true, ..oe };
    let p0 = IdOptions { zero_d: true, ..d };
    let cva = IdOptions {
        weighting: SvdWeighting::Cva,
        ..d
    };
    let cva_oe = IdOptions {
        weighting: SvdWeighting::Cva,
        ..oe
    };
    let mut v = vec![cand("study (n 2, i 10, projection)", 1.0, 2, None, d)];
    for n in [1, 3, 4, 6, 8] {
        v.push(cand(&format!("order {n}"), 1.0, n, None, d));
    }
    for i in [3, 5, 20, 40] {
        v.push(cand(&format!("block rows {i}"), 1.0, 2, Some(i), d));
    }
    v.push(cand("B, D output error", 1.0, 2, None, oe));
    v.push(cand("B output error, D = 0", 1.0, 2, None, oe0));
    v.push(cand("B projection, D = 0", 1.0, 2, None, p0));
    v.push(cand("CVA weighting", 1.0, 2, None, cva));
    v.push(cand("CVA, B, D output error", 1.0, 2, None, cva_oe));
    for n in [3, 4] {
        v.push(cand(
            &format!("order {n}, B, D output error"),
            1.0,
            n,
            None,
            oe,
        ));
    }
    for a in [0.75, 0.5, 0.25] {
        v.push(cand(&format!("excitation {a}"), a, 2, None, d));
        v.push(cand(
            &format!("excitation {a}, B, D output error"),
            a,
            2,
            None,
            oe,
        ));
    }
    v
}

fn data(plant: &Alkylation, amplitude: f64, dir: &std::path::Path) -> Result<DataSet> {
    let mut spec = DataSpec::study(plant, false)?;
    if amplitude != 1.0 {
        let Signal::MultiLevel(ml) = &mut spec.signal else {
            anyhow::bail!("the alkylation study signal is multi-level");
        };
        // Around the nominal input u = 0: levels over amplitude x the box.
        ml.lo = ml.lo.iter().map(|v| v * amplitude).collect();
        ml.hi = ml.hi.iter().map(|v| v * amplitude).collect();
    }
    let dist = ConstantDisturbance(plant.nominal().d);
    Ok(pipeline::ensure_data(plant, &dist, &spec, dir, false, |_, _| {})?.0)
}

/// The plant's S_m (m < len) for uQ5 from the steady state (x_s, u_s): the change of C_C4 at
/// t_m per unit of a uQ5 step held from t_0, by central differences of +-0.01 (the plant has
/// no feedthrough, so S_0 = 0); the counterpart of `SubspaceModel::step_response` (by
/// linearity, the sum over t_0..t_m of the changes a one-stage move at t_0 causes).
fn plant_step_response(
    plant: &Alkylation,
    dist: &ConstantDisturbance,
    x_s: &[f64],
    u_s: &[f64],
    ts: f64,
    len: usize,
) -> Result<Vec<f64>> {
    let delta = 0.01;
    let mut ys = [vec![], vec![]];
    for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
        let mut u = u_s.to_vec();
        u[4] += sign * delta;
        let mut sim = models::simulate::Simulator::new(plant, Default::default())?;
        let mut x = x_s.to_vec();
        for m in 0..len {
            ys[side].push(plant.output_f64(&x, &u, &plant.nominal().d)?[0]);
            let t = m as f64 * ts;
            sim.advance(&mut x, &u, t, t + ts, dist)?;
        }
    }
    Ok((0..len)
        .map(|m| (ys[0][m] - ys[1][m]) / (2.0 * delta))
        .collect())
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let mut dir = PathBuf::from("results");
    let mut closed: Vec<String> = vec![];
    while let Some(a) = args.next() {
        if a == "--closed-loop" {
            closed = args
                .next()
                .context("--closed-loop needs labels")?
                .split(';')
                .map(|s| s.trim().to_string())
                .collect();
        } else {
            dir = PathBuf::from(a);
        }
    }
    let plant = Alkylation;
    let dist = ConstantDisturbance(plant.nominal().d);
    let val_spec = DataSpec::study(&plant, true)?;
    let (val, _) = pipeline::ensure_data(&plant, &dist, &val_spec, &dir, false, |_, _| {})?;
    let op = plant.nominal();
    let y_ref = plant.output_f64(&op.x, &op.u, &op.d)?;
    let mut reference = PlantReference::new(&plant)?;
    let start = StudySettings::for_plant(&plant)?.nn_window.n_past;
    println!(
        "plant: dC_C4/duQ5 at u* {:.2}, u* = {:?}",
        reference.gain_optimum[0][4], reference.optimum.u
    );
    let ss = mpc_compare::study::steady_state("alkylation")?;
    let plant_step = plant_step_response(&plant, &dist, &ss.x, &ss.u, val_spec.ts, 30)?;
    println!(
        "plant: step response from its economic steady state, S_14 {:.2}, S_29 {:.2}",
        plant_step[14], plant_step[29]
    );
    println!("| choice | dC_C4/duQ5 | S_14 | regret | uQ5 of u*_M | spectral radius | open-loop NRMSE (validation) | fit (s) |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut fitted = Vec::new();
    for c in candidates() {
        let train = data(&plant, c.amplitude, &dir)?;
        let t = std::time::Instant::now();
        let model = match SubspaceModel::fit_with(
            &train.u,
            &train.y,
            &op.u,
            &y_ref,
            Some(c.order),
            c.block_rows,
            &c.opts,
        ) {
            Ok(m) => m,
            Err(e) => {
                println!("| {} | error: {e:#} | | | | | | |", c.label);
                continue;
            }
        };
        let fit = t.elapsed().as_secs_f64();
        let radius = model.lti.spectral_radius_estimate();
        // The 15-stage horizon's dC_C4/duQ5 for a move at stage 0 (the applied input).
        let s14 = model.step_response(4, 0, 15)[14];
        let s = Surrogate::Subspace(SubspaceSurrogate {
            name: "subspace".into(),
            ts: train.spec.ts,
            model,
            influent: None,
        });
        let nrmse = s
            .predict_open_loop(&val)
            .map(|p| {
                let end = p.len().min(val.len());
                pipeline::open_loop_error("alkylation", &p, &val.y, start..end)
            })
            .unwrap_or(f64::NAN);
        let pred = PredictionModel::from(s.clone());
        let d = diagnose::diagnose(
            "subspace",
            &pred,
            &s.state_guess(&[]),
            &plant,
            &mut reference,
        );
        match d {
            Ok(d) => println!(
                "| {} | {:.2} | {s14:.2} | {:.4} | {:+.3} | {:.4} | {:.4} | {:.2} |",
                c.label, d.gain_optimum[0][4], d.regret, d.model_optimum.u[4], radius, nrmse, fit
            ),
            Err(e) => println!(
                "| {} | diagnose failed: {e:#} | {s14:.2} | | | {radius:.4} | {nrmse:.4} | {fit:.2} |",
                c.label
            ),
        }
        if closed.contains(&c.label) {
            fitted.push((c, s, train));
        }
    }
    if closed.is_empty() {
        return Ok(());
    }
    let run = |model: &str,
               ctrl: &str,
               train: Option<&DataSet>,
               cache: &std::path::Path|
     -> Result<(f64, f64)> {
        // (accumulated objective, mean applied uQ5)
        let setup = mpc_compare::study::setup(&plant, &dist, model, ctrl, None, &ss, train, cache)?;
        let r = closed_loop::run(setup, |_, _, _| {})?;
        let q5 = r.steps.iter().map(|s| s.u[4]).sum::<f64>() / r.steps.len().max(1) as f64;
        Ok((r.accumulated_objective, q5))
    };
    let tmp = tempfile::tempdir()?;
    let (j_empc, q_empc) = run("original", "empc", None, tmp.path())?;
    let (j_mpc, _) = run("original", "mpc", None, tmp.path())?;
    println!(
        "\noriginal: EMPC {j_empc:.2} (mean uQ5 {q_empc:+.3}), tracking MPC {j_mpc:.2} (20 steps)"
    );
    println!("| choice | EMPC objective | EMPC loss | EMPC mean uQ5 | tracking MPC objective |");
    println!("|---|---|---|---|---|");
    let settings = StudySettings::for_plant(&plant)?;
    for (c, s, train) in fitted {
        // The candidate stands in the cache where the study's subspace model would be.
        let cache = tempfile::tempdir()?;
        let path = pipeline::surrogate_path(cache.path(), &plant, "subspace", &train, &settings)?;
        std::fs::create_dir_all(path.parent().expect("has a parent"))?;
        s.save(&path, &plant, &train, 0.0)?;
        let (e, q) = run("subspace", "empc", Some(&train), cache.path())?;
        let (m, _) = run("subspace", "mpc", Some(&train), cache.path())?;
        println!(
            "| {} | {e:.2} | {:.4} | {q:+.3} | {m:.2} |",
            c.label,
            (e - j_empc) / j_empc.abs()
        );
    }
    Ok(())
}
