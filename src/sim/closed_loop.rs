//! The closed loop: at each sampling time the plant state is measured and mapped to the
//! model's initial condition, the controller solves, the first move is applied to the ORIGINAL
//! plant (exact model, stiff integrator), and the next solve is warm-started.
//!
//! Initial-condition maps: the full state (original, TPWL); its POD projection (POD-TPWL); a
//! steady-state Kalman filter on the identified model driven by the measured outputs and
//! applied inputs (subspace; Q = I, R = 0.01 I in the model's scaled coordinates, started at
//! x = 0); the last N_past measured samples (NN; before the start the plant is taken to have
//! been at its initial state with the nominal input).
use anyhow::{bail, Context, Result};
use models::integrator::{DenseLu, OdeOptions};
use models::simulate::{Disturbance, Simulator};
use models::DynPlant;
use serde::{Deserialize, Serialize};

use crate::nlp::controller::{Controller, ControllerOptions, Objective, StepOutcome};
use crate::nlp::horizon::{Forms, Horizon, PredictionModel};
use crate::surrogate::linalg::Matrix;
use crate::surrogate::pod::PodBasis;
use crate::surrogate::subspace::SubspaceModel;

/// How the plant measurement becomes the controller's parameter vector.
pub enum InitMap {
    FullState,
    Pod(PodBasis),
    Kalman(Box<KalmanFilter>),
    Window {
        n_past: usize,
        u_hist: Vec<Vec<f64>>,
        y_hist: Vec<Vec<f64>>,
    },
}

/// Steady-state Kalman filter for the scaled LTI model.
pub struct KalmanFilter {
    model: SubspaceModel,
    gain: Matrix,
    x_pred: Vec<f64>,
}

impl KalmanFilter {
    pub fn new(model: &SubspaceModel) -> Result<Self> {
        let (a, c) = (&model.lti.a, &model.lti.c);
        let (n, l) = (a.rows, c.rows);
        let mut p = Matrix::identity(n);
        let mut gain = Matrix::zeros(n, l);
        for _ in 0..400 {
            // S = C P C^T + R, K = P C^T S^-1, P+ = A (P - K C P) A^T + Q
            let pct = p.matmul(&c.transpose());
            let mut s = c.matmul(&pct);
            for i in 0..l {
                s.set(i, i, s.get(i, i) + 1e-2);
            }
            let mut lu = DenseLu::default();
            if !lu.factor(l, &s.data) {
                bail!("Kalman filter: singular innovation covariance");
            }
            // K^T = S^-1 (P C^T)^T, column by column of (P C^T)^T.
            let pct_t = pct.transpose();
            let mut kt = Matrix::zeros(l, n);
            for j in 0..n {
                let mut col: Vec<f64> = (0..l).map(|i| pct_t.get(i, j)).collect();
                lu.solve(&mut col);
                for i in 0..l {
                    kt.set(i, j, col[i]);
                }
            }
            gain = kt.transpose();
            let kcp = gain.matmul(c).matmul(&p);
            let mut post = p.clone();
            for z in 0..post.data.len() {
                post.data[z] -= kcp.data[z];
            }
            let mut next = a.matmul(&post).matmul(&a.transpose());
            for i in 0..n {
                next.set(i, i, next.get(i, i) + 1.0);
            }
            p = next;
        }
        Ok(KalmanFilter {
            model: model.clone(),
            gain,
            x_pred: vec![0.0; n],
        })
    }

    /// Measurement update with the physical output y; returns the filtered state.
    pub fn update(&mut self, y: &[f64]) -> Vec<f64> {
        let m = &self.model;
        let cx = m.lti.c.mul_vec(&self.x_pred);
        let innov: Vec<f64> = (0..y.len())
            .map(|j| (y[j] - m.y_ref[j]) / m.y_scale[j] - cx[j])
            .collect();
        let corr = self.gain.mul_vec(&innov);
        (0..self.x_pred.len())
            .map(|i| self.x_pred[i] + corr[i])
            .collect()
    }

    /// Time update with the filtered state and the applied physical input.
    pub fn predict(&mut self, x_filt: &[f64], u: &[f64]) {
        let m = &self.model;
        let us: Vec<f64> = (0..u.len())
            .map(|j| (u[j] - m.u_ref[j]) / m.u_scale[j])
            .collect();
        let ax = m.lti.a.mul_vec(x_filt);
        let bu = m.lti.b.mul_vec(&us);
        self.x_pred = (0..ax.len()).map(|i| ax[i] + bu[i]).collect();
    }
}

impl InitMap {
    /// The controller parameters for the measured state x and output y.
    fn params(&mut self, x: &[f64], y: &[f64]) -> Vec<f64> {
        match self {
            InitMap::FullState => x.to_vec(),
            InitMap::Pod(b) => b.project(x),
            InitMap::Kalman(k) => k.update(y),
            InitMap::Window {
                n_past,
                u_hist,
                y_hist,
            } => {
                let mut p = Vec::new();
                let len = u_hist.len();
                for t in len + 1 - *n_past..len {
                    p.extend(&u_hist[t]);
                    p.extend(&y_hist[t]);
                }
                p.extend(y);
                p
            }
        }
    }
    /// Record the applied input (and the measured output) after a step.
    fn after_step(&mut self, params: &[f64], y: &[f64], u: &[f64]) {
        match self {
            InitMap::Kalman(k) => k.predict(params, u),
            InitMap::Window { u_hist, y_hist, .. } => {
                u_hist.push(u.to_vec());
                y_hist.push(y.to_vec());
            }
            _ => {}
        }
    }
}

/// Per-step record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepRecord {
    pub k: usize,
    pub t: f64,
    pub y: Vec<f64>,
    pub u: Vec<f64>,
    pub stage_cost: f64,
    pub outcome: StepOutcome,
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
}

/// Everything a closed loop needs.
pub struct ClosedLoopSetup<'a> {
    pub plant: &'a dyn DynPlant,
    pub dist: &'a dyn Disturbance,
    pub model: PredictionModel,
    pub init: InitMap,
    pub objective: Objective,
    pub options: ControllerOptions,
    pub ts: f64,
    pub steps: usize,
    pub x0: Vec<f64>,
    /// Initial guess state in model coordinates (for the first, cold solve) and input.
    pub x_guess: Vec<f64>,
    pub u_guess: Vec<f64>,
    /// Export the NLP instance and our result of this step into this directory
    /// (`step<k>.json`, `step<k>.casadi`, `step<k>.result.json`).
    pub export: Option<(std::path::PathBuf, usize)>,
    /// After the last step, re-solve its NLP from its own solution ([`Controller::floor`]).
    pub floor: bool,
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
        x0,
        x_guess,
        u_guess,
        export,
        floor,
    } = setup;
    if steps == 0 {
        bail!("the closed loop needs at least one step");
    }
    let horizon = Horizon::build_with(
        &model,
        options.horizon,
        ts,
        options.degree,
        &plant.input_bounds(),
        Forms {
            transcription: options.graph,
            lti: options.lti_form,
            weights: options.weights,
            nn: options.nn,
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
        let t = k as f64 * ts;
        let y = plant.output_f64(&x, &u_prev, &dist.at(t))?;
        let p = init.params(&x, &y);
        if k == 0 {
            // Cold start from the model simulated from its initial condition when it can be.
            if let PredictionModel::Continuous { model: m, .. } = &model {
                match ctrl
                    .horizon
                    .simulated_guess(m.as_ref(), &p, &u_guess, ts, options.degree)
                {
                    Ok(g) => {
                        guess = g;
                        guess_kind = "model simulated from x0".into();
                    }
                    Err(e) => {
                        guess_kind =
                            format!("steady state repeated (simulating the model failed: {e})")
                    }
                }
            }
            if let PredictionModel::Lti(m) = &model {
                guess = ctrl.horizon.lti_guess(&m.model, &p, &u_guess);
                guess_kind = if ctrl.horizon.states_per_block > 0 {
                    "model simulated from the state estimate".into()
                } else {
                    "steady input repeated (condensed LTI: no state variables)".into()
                };
            }
        }
        let outcome = ctrl
            .step(&p, &guess, &u_prev)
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
        init.after_step(&p, &y, &u);
        progress(k + 1, steps, &outcome);
        records.push(StepRecord {
            k,
            t,
            y,
            u: u.clone(),
            stage_cost,
            outcome,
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
    })
}
