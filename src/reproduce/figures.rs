//! The step-response and closed-loop figures.
use std::path::Path;

use anyhow::Result;
use models::simulate::Disturbance;
use models::DynPlant;

use crate::data::{DataSet, DataSpec};
use crate::pipeline;
use crate::report::svg::{write_figure, Draw, Level, Plot, Series};
use crate::sim::closed_loop::ClosedLoopResult;

/// Time axis of the figures: (label, factor from model time units).
fn time_axis(plant: &dyn DynPlant) -> (&'static str, f64) {
    if plant.time_unit() == "s" {
        ("time [min]", 1.0 / 60.0)
    } else {
        ("time [h]", 24.0)
    }
}

/// Response of the plant and every surrogate to a step of the first input from the nominal
/// steady state (after the NN's past window of held input).
#[allow(clippy::too_many_arguments)]
pub(super) fn step_response_figure(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    base: &DataSpec,
    models: &[String],
    train: &DataSet,
    cache: &Path,
    out: &Path,
) -> Result<()> {
    let settings = crate::surrogate::StudySettings::for_plant(plant)?;
    let hold = settings.nn_window.n_past + 1;
    let after = match plant.name() {
        "alkylation" => 60,
        _ => 96,
    };
    let (lo, hi) = plant.input_bounds();
    let u0 = plant.nominal().u;
    let (j, step) = match plant.name() {
        // uQ5 (the study's plotted input) by +20 % of its range.
        "alkylation" => (4, 0.2 * (hi[4] - lo[4])),
        // KLa5 by +20 % of its range.
        _ => (0, 0.2 * (hi[0] - lo[0])),
    };
    let mut u1 = u0.clone();
    u1[j] = (u1[j] + step).min(hi[j]);
    let mut spec = base.clone();
    spec.samples = hold + after;
    spec.seed = 0;
    let u: Vec<Vec<f64>> = (0..spec.samples)
        .map(|k| if k < hold { u0.clone() } else { u1.clone() })
        .collect();
    let data = DataSet::simulate_inputs(plant, dist, &spec, u, |_, _| {})?;
    let (yi, label) = pipeline::plotted_output(plant.name());
    let (tl, tf) = time_axis(plant);
    let time: Vec<f64> = (0..data.len())
        .map(|k| (k as f64 - hold as f64) * spec.ts * tf)
        .collect();
    let mut series = vec![Series {
        label: "original".into(),
        x: time.clone(),
        y: data.y.iter().map(|r| r[yi]).collect(),
        draw: Draw::Line,
    }];
    for m in models {
        let (s, _, _) = pipeline::ensure_surrogate(plant, train, m, cache, false, |_| {})?;
        let p = s.predict_open_loop(&data)?;
        series.push(Series {
            label: m.clone(),
            x: time[..p.len()].to_vec(),
            y: p.iter().map(|r| r[yi]).collect(),
            draw: Draw::Line,
        });
    }
    let plot = Plot {
        title: format!(
            "Step responses, {}: {} +{}{} at t = 0",
            plant.name(),
            plant.input_names()[j],
            crate::report::svg::fmt_compact(step, 3),
            if plant.name() == "alkylation" {
                " (normalised)"
            } else {
                " 1/d"
            }
        ),
        x_label: tl.into(),
        y_label: label.into(),
        series,
        references: vec![],
    };
    write_figure(out, &format!("step-{}", plant.name()), &plot)?;
    Ok(())
}

/// What one closed-loop figure shows: a sampled output (line) or an applied input (held
/// piecewise constant over each sampling interval: a step line between its bounds).
enum Var {
    Output(OutputFn),
    Input(usize),
}

type OutputFn = Box<dyn Fn(&[f64]) -> f64>;
/// The target of a figure: its label and value.
type Target = Option<(&'static str, f64)>;

/// Closed-loop trajectories of every model for one controller: outputs as sampled lines with
/// the steady-state optimum as labelled target, inputs as zero-order-hold steps with their
/// bounds and the optimum input as labelled lines.
pub(super) fn closed_loop_figures(
    plant: &dyn DynPlant,
    ss: &crate::nlp::steady_state::SteadyState,
    ctrl: &str,
    runs: &[(String, String, ClosedLoopResult)],
    out: &Path,
) -> Result<()> {
    let (tl, tf) = time_axis(plant);
    let name = plant.name();
    let (ts, _, _) = crate::study::timing(name)?;
    let (lo, hi) = plant.input_bounds();
    let runs: Vec<&(String, String, ClosedLoopResult)> =
        runs.iter().filter(|r| r.1 == ctrl).collect();
    // (file stem, axis label with unit, what, target label and value)
    let vars: Vec<(&str, String, Var, Target)> = match name {
        "alkylation" => vec![
            (
                "cc4",
                "C_C4 [mol/m³]".to_string(),
                Var::Output(Box::new(|y: &[f64]| y[0])),
                Some(("y_s", ss.y[0])),
            ),
            (
                "uq5",
                "uQ5 [-] (normalised heat input)".to_string(),
                Var::Input(4),
                Some(("u_s", ss.u[4])),
            ),
        ],
        _ => {
            let qe = models::bsm1::CONSTANT_INFLUENT[13] - models::bsm1::QW;
            let xs = models::bsm1::out::REACTOR_XS;
            vec![
                (
                    "xs1",
                    "X_S in reactor 1 [g COD/m³]".to_string(),
                    Var::Output(Box::new(move |y: &[f64]| y[xs])),
                    Some(("optimum X_S,1", ss.y[xs])),
                ),
                (
                    "qa",
                    "Qa [m³/d]".to_string(),
                    Var::Input(1),
                    Some(("u_s", ss.u[1])),
                ),
                (
                    "kla5",
                    "KLa5 [1/d]".to_string(),
                    Var::Input(0),
                    Some(("u_s", ss.u[0])),
                ),
                (
                    "eq",
                    "EQ rate [kg PU/d]".to_string(),
                    Var::Output(Box::new(move |y: &[f64]| {
                        models::bsm1::indices::eq_rate(y, qe)
                    })),
                    None,
                ),
            ]
        }
    };
    for (stem, label, var, target) in vars {
        let series = runs
            .iter()
            .map(|(model, _, res)| {
                let t = res.steps.iter().map(|s| s.t * tf);
                match &var {
                    Var::Output(get) => Series {
                        label: model.clone(),
                        x: t.collect(),
                        y: res.steps.iter().map(|s| get(&s.y)).collect(),
                        draw: Draw::Line,
                    },
                    // Each input holds over [t_k, t_k + ts): one more edge than values.
                    Var::Input(j) => Series {
                        label: model.clone(),
                        x: t.chain(res.steps.last().map(|s| (s.t + ts) * tf)).collect(),
                        y: res.steps.iter().map(|s| s.u[*j]).collect(),
                        draw: Draw::Step,
                    },
                }
            })
            .collect();
        let mut references: Vec<Level> = target
            .map(|(l, v)| vec![Level::target(l, v)])
            .unwrap_or_default();
        if let Var::Input(j) = var {
            references.push(Level::limit("lower bound", lo[j]));
            references.push(Level::limit("upper bound", hi[j]));
        }
        let plot = Plot {
            title: format!(
                "{} closed loop, {name}",
                if ctrl == "mpc" {
                    "Tracking MPC"
                } else {
                    "Economic MPC"
                }
            ),
            x_label: tl.into(),
            y_label: label,
            series,
            references,
        };
        write_figure(out, &format!("closed-loop-{name}-{ctrl}-{stem}"), &plot)?;
    }
    Ok(())
}
