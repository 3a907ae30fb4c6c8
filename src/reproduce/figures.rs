//! The step-response and closed-loop figures.
use std::path::Path;

use anyhow::Result;
use models::simulate::Disturbance;
use models::DynPlant;

use crate::data::{DataSet, DataSpec};
use crate::pipeline;
use crate::report::svg::{write_figure, Plot, Series};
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
    }];
    for m in models {
        let (s, _, _) = pipeline::ensure_surrogate(plant, train, m, cache, false, |_| {})?;
        let p = s.predict_open_loop(&data)?;
        series.push(Series {
            label: m.clone(),
            x: time[..p.len()].to_vec(),
            y: p.iter().map(|r| r[yi]).collect(),
        });
    }
    let plot = Plot {
        title: format!(
            "Step responses, {}: {} +{:.3} at t = 0",
            plant.name(),
            plant.input_names()[j],
            step
        ),
        x_label: tl.into(),
        y_label: label.into(),
        series,
        references: vec![],
    };
    write_figure(out, &format!("step-{}", plant.name()), &plot)?;
    Ok(())
}

/// Closed-loop trajectories of every model for one controller.
pub(super) fn closed_loop_figures(
    plant: &dyn DynPlant,
    ss: &crate::nlp::steady_state::SteadyState,
    ctrl: &str,
    runs: &[(String, String, ClosedLoopResult)],
    out: &Path,
) -> Result<()> {
    let (tl, tf) = time_axis(plant);
    let name = plant.name();
    let runs: Vec<&(String, String, ClosedLoopResult)> =
        runs.iter().filter(|r| r.1 == ctrl).collect();
    type Getter = Box<dyn Fn(&[f64], &[f64]) -> f64>;
    let vars: Vec<(&str, String, Getter, Option<f64>)> = match name {
        "alkylation" => vec![
            (
                "cc4",
                "C_C4 [mol/m^3]".to_string(),
                Box::new(|y: &[f64], _: &[f64]| y[0]),
                Some(ss.y[0]),
            ),
            (
                "uq5",
                "uQ5 (normalised)".to_string(),
                Box::new(|_: &[f64], u: &[f64]| u[4]),
                Some(ss.u[4]),
            ),
        ],
        _ => {
            let qe = models::bsm1::CONSTANT_INFLUENT[13] - models::bsm1::QW;
            let xs = models::bsm1::out::REACTOR_XS;
            vec![
                (
                    "xs1",
                    "X_S in reactor 1 [g COD/m^3]".to_string(),
                    Box::new(move |y: &[f64], _: &[f64]| y[xs]),
                    Some(ss.y[xs]),
                ),
                (
                    "qa",
                    "Qa [m^3/d]".to_string(),
                    Box::new(|_: &[f64], u: &[f64]| u[1]),
                    Some(ss.u[1]),
                ),
                (
                    "kla5",
                    "KLa5 [1/d]".to_string(),
                    Box::new(|_: &[f64], u: &[f64]| u[0]),
                    Some(ss.u[0]),
                ),
                (
                    "eq",
                    "EQ rate [kg PU/d]".to_string(),
                    Box::new(move |y: &[f64], _: &[f64]| models::bsm1::indices::eq_rate(y, qe)),
                    None,
                ),
            ]
        }
    };
    for (stem, label, get, reference) in vars {
        let series = runs
            .iter()
            .map(|(model, _, res)| Series {
                label: model.clone(),
                x: res.steps.iter().map(|s| s.t * tf).collect(),
                y: res.steps.iter().map(|s| get(&s.y, &s.u)).collect(),
            })
            .collect();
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
            references: reference
                .map(|v| vec![("steady-state optimum".to_string(), v)])
                .unwrap_or_default(),
        };
        write_figure(out, &format!("closed-loop-{name}-{ctrl}-{stem}"), &plot)?;
    }
    Ok(())
}
