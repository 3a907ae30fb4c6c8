//! The closed-loop tables (MPC and EMPC per plant) and the one-line summary of a run.
use crate::report::table::Table;
use crate::sim::closed_loop::ClosedLoopResult;

use super::{fmt_opt, RunRow};

pub(super) fn run_line(r: &RunRow) -> String {
    match &r.error {
        Some(e) => format!("{} {} {}: ERROR {e}", r.plant, r.model, r.controller),
        None => format!(
            "{} {} {}: {} steps, mean solve {:.3} s (paper {}), objective {:.2}, {} failures, build {:.2} s",
            r.plant,
            r.model,
            r.controller,
            r.steps,
            r.mean_solve_seconds,
            r.paper_seconds
                .map(|v| format!("{v} s"))
                .unwrap_or_else(|| "-".into()),
            r.objective,
            r.failures,
            r.build_seconds
        ),
    }
}

/// Tracked outputs of the study's tracking MPC.
fn tracked_outputs(plant: &str) -> Vec<usize> {
    match plant {
        "alkylation" => vec![0],
        _ => vec![
            models::bsm1::out::REACTOR_XS,
            models::bsm1::out::REACTOR_XS + 1,
        ],
    }
}

pub(super) fn final_offset(
    plant: &str,
    ss: &crate::nlp::steady_state::SteadyState,
    res: &ClosedLoopResult,
) -> Option<f64> {
    let last = res.steps.last()?;
    tracked_outputs(plant)
        .iter()
        .map(|&i| ((last.y[i] - ss.y[i]) / ss.y[i].abs().max(1e-12)).abs())
        .reduce(f64::max)
}

pub(super) fn closed_loop_table(plant: &str, ctrl: &str, steps: usize, rows: &[&RunRow]) -> Table {
    let what = if ctrl == "mpc" {
        "Tracking MPC"
    } else {
        "Economic MPC"
    };
    Table {
        title: format!("{what}, {plant} ({steps} closed-loop steps)"),
        columns: Table::headers(&[
            "model",
            "order",
            "mean solve ours (s)",
            "paper (s)",
            "speed-up (paper / ours)",
            "median (s)",
            "max (s)",
            "mean iterations",
            "objective ours",
            "objective paper",
            "relative difference",
            "failures",
            "build (s)",
        ]),
        rows: rows
            .iter()
            .map(|r| {
                if let Some(e) = &r.error {
                    let mut v = vec![r.model.clone(), fmt_opt(r.order.map(|o| o as f64), 0)];
                    v.push(format!("error: {}", e.lines().next().unwrap_or("")));
                    v.extend(std::iter::repeat_n("-".to_string(), 10));
                    return v;
                }
                vec![
                    r.model.clone(),
                    r.order.map(|o| o.to_string()).unwrap_or_else(|| "-".into()),
                    fmt_opt(Some(r.mean_solve_seconds), 4),
                    fmt_opt(r.paper_seconds, 2),
                    fmt_opt(r.paper_seconds.map(|p| p / r.mean_solve_seconds), 1),
                    fmt_opt(Some(r.median_solve_seconds), 4),
                    fmt_opt(Some(r.max_solve_seconds), 4),
                    fmt_opt(Some(r.mean_iterations), 1),
                    format!("{:.2}", r.objective),
                    fmt_opt(r.paper_objective, 2),
                    fmt_opt(
                        r.paper_objective
                            .map(|p| (r.objective - p) / p.abs().max(1e-12)),
                        3,
                    ),
                    r.failures.to_string(),
                    fmt_opt(Some(r.build_seconds), 2),
                ]
            })
            .collect(),
        notes: vec![format!(
            "Objective: the controller's stage cost accumulated on the original plant's sampled \
             trajectory over {steps} steps. The paper does not state its closed-loop length, so \
             objectives compare in ranking rather than in value; times are per-step IPOPT wall \
             times (paper: Python, MPCTools/CasADi + IPOPT on its machine; ours: this machine, \
             OMP_NUM_THREADS={}). Failures: IPOPT steps that did not succeed (the fallback \
             input was applied).{}",
            std::env::var("OMP_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
            if plant == "bsm1" && ctrl == "empc" {
                " PI (default strategy): BSM1's default PI control (KLa5 in [0, 240]) from the \
                 same start over the same steps, its l_e accumulated on the same samples."
            } else {
                ""
            }
        )],
    }
}
