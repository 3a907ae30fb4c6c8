//! Economic-consistency diagnostics of a prediction model against the plant:
//!
//! (a) the steady-state gain matrix G_ij = d y_ss,i / d u_j of the model and of the plant at the
//!     nominal input and at the plant's economic optimum u*, by central differences of steady
//!     states solved at fixed inputs (one-sided at a bound), and the sign agreement over the
//!     input/output pairs whose plant gain is not negligible;
//! (b) the economic optimum computed with the model, u*_M = argmin l_e(y_M,ss(u), u) over U,
//!     and the economic regret l_e(y_ss(u*_M), u*_M) - l_e(y_ss(u*), u*) of applying it to the
//!     plant (relative to |l_e*|);
//! (c) the open-loop error on a closed loop's own operating region: model and plant simulated
//!     from the closed loop's start on its applied input sequence (optional, from a `solve`
//!     result file).
//!
//! The steady state of a model is that of [`SteadyMap`]: continuous models f(x, u) = 0, the
//! subspace model x = A x + B u, the NN the fixed point y = NN_1(window held at (u, y)).
use anyhow::{bail, Result};
use casadi_ffi::{ipopt_quiet_options, Expr, Nlp, NlpInput, NlpSolver, Sx};
use models::DynPlant;
use serde::Serialize;

use crate::nlp::horizon::PredictionModel;
use crate::nlp::steady_state::SteadyMap;

/// A model's steady states as one IPOPT problem: min l_e(y, u) s.t. h(z, u) = 0, y >= 0 (the
/// plant's Y), u in the box given at each solve (a point box fixes u: the steady state at u).
pub struct SteadyStates {
    solver: NlpSolver,
    map_lbx: Vec<f64>,
    map_ubx: Vec<f64>,
    start: Vec<f64>,
    nz: usize,
    ng: usize,
    ny: usize,
    u_scale: Vec<f64>,
    output: casadi_ffi::Function,
}

/// One steady state: the input, the model's outputs and the economic cost.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    pub u: Vec<f64>,
    pub y: Vec<f64>,
    pub cost: f64,
    pub solved: bool,
}

impl SteadyStates {
    /// The problem for `model`, costs from `cost_plant`, inputs in `u_bounds`. `exact_hessian`
    /// false: IPOPT's limited-memory Hessian, used for the surrogates (the steady states at
    /// fixed inputs are square systems that the constraint Jacobian solves; the exact Hessians
    /// of the NN and the multi-piece POD-TPWL models cost more to build than the solves):
    /// `mpc-compare diagnose --plant bsm1`, surrogates cached, 43.9 s exact -> 23.7 s, the same
    /// sign agreements and gain errors to the printed digits, regrets within 1e-4; alkylation
    /// the same table.
    pub fn new(
        model: &PredictionModel,
        cost_plant: &dyn DynPlant,
        u_bounds: &(Vec<f64>, Vec<f64>),
        x_start: &[f64],
        u_start: &[f64],
        exact_hessian: bool,
    ) -> Result<Self> {
        let m = SteadyMap::of(model, u_bounds, x_start, None)?;
        let cost = cost_plant.stage_cost_sx(&m.y, &m.u)?;
        let w = Sx::vertcat(&[m.z.clone(), m.ut.clone()])?;
        let g = Sx::vertcat(&[m.h.clone(), m.y.clone()])?;
        let solver = NlpSolver::new(
            "steady_states",
            "ipopt",
            &Nlp {
                x: &w,
                f: &cost,
                g: Some(&g),
                p: None,
            },
            &ipopt_quiet_options()
                .set("ipopt.tol", 1e-10)
                .set("ipopt.max_iter", 500)
                .set(
                    "ipopt.hessian_approximation",
                    if exact_hessian {
                        "exact"
                    } else {
                        "limited-memory"
                    },
                ),
        )?;
        let output =
            casadi_ffi::Function::new("steady_output", &[("w", &w)], &[("y", &m.y), ("l", &cost)])?;
        let nz = m.z0.len();
        let mut start = m.z0.clone();
        start.extend(u_start.iter().zip(&m.u_scale).map(|(u, s)| u / s));
        Ok(SteadyStates {
            solver,
            ng: m.h.rows(),
            ny: m.y.rows(),
            map_lbx: m.zlo,
            map_ubx: m.zhi,
            start,
            nz,
            u_scale: m.u_scale,
            output,
        })
    }

    /// The cheapest steady state with u in [lo, hi] (lo = hi: the steady state at that input),
    /// started from the last solution.
    pub fn solve(&mut self, lo: &[f64], hi: &[f64]) -> Result<Point> {
        let mut lbx = self.map_lbx.clone();
        let mut ubx = self.map_ubx.clone();
        lbx.extend(lo.iter().zip(&self.u_scale).map(|(u, s)| u / s));
        ubx.extend(hi.iter().zip(&self.u_scale).map(|(u, s)| u / s));
        let mut x0 = self.start.clone();
        for j in 0..lo.len() {
            x0[self.nz + j] = x0[self.nz + j].clamp(lbx[self.nz + j], ubx[self.nz + j]);
        }
        let mut lbg = vec![0.0; self.ng];
        let mut ubg = vec![0.0; self.ng];
        lbg.extend(vec![0.0; self.ny]);
        ubg.extend(vec![f64::INFINITY; self.ny]);
        let sol = self.solver.solve(&NlpInput {
            x0,
            lbx,
            ubx,
            lbg,
            ubg,
            ..Default::default()
        })?;
        let solved = sol.status.is_success() && sol.x.iter().all(|v| v.is_finite());
        let mut out = self.output.eval(&[&sol.x])?;
        let cost = out.remove(1)[0];
        let y = out.remove(0);
        let u = (0..lo.len())
            .map(|j| sol.x[self.nz + j] * self.u_scale[j])
            .collect();
        if solved {
            self.start = sol.x;
        }
        Ok(Point { u, y, cost, solved })
    }

    /// The steady-state gain matrix (ny x nu, rows of outputs) at `u` by central differences
    /// of step `rel` x (hi - lo) per input, one-sided at a bound.
    pub fn gain(
        &mut self,
        u: &[f64],
        bounds: &(Vec<f64>, Vec<f64>),
        rel: f64,
    ) -> Result<Vec<Vec<f64>>> {
        let nu = u.len();
        let mut g = vec![vec![0.0; nu]; self.ny];
        let base = self.solve(u, u)?;
        for j in 0..nu {
            let h = rel * (bounds.1[j] - bounds.0[j]);
            let up = (u[j] + h).min(bounds.1[j]);
            let dn = (u[j] - h).max(bounds.0[j]);
            let mut at = u.to_vec();
            at[j] = up;
            let yp = if up > u[j] {
                self.solve(&at, &at)?.y
            } else {
                base.y.clone()
            };
            at[j] = dn;
            let ym = if dn < u[j] {
                self.solve(&at, &at)?.y
            } else {
                base.y.clone()
            };
            for (i, row) in g.iter_mut().enumerate() {
                row[j] = (yp[i] - ym[i]) / (up - dn);
            }
        }
        Ok(g)
    }
}

/// Sign agreement of a model's gain matrix with the plant's: the fraction of pairs (i, j)
/// with |G_p,ij| above `1e-6` of the largest scaled plant gain whose signs agree; and the
/// relative Frobenius error |G_m - G_p| / |G_p| of the gains scaled by the input ranges and
/// output scales `y_scale` (so every pair counts in the units of the data).
pub fn compare_gains(
    model: &[Vec<f64>],
    plant: &[Vec<f64>],
    u_range: &[f64],
    y_scale: &[f64],
) -> (f64, f64, usize) {
    let scaled = |g: &[Vec<f64>], i: usize, j: usize| g[i][j] * u_range[j] / y_scale[i];
    let (ny, nu) = (plant.len(), u_range.len());
    let top = (0..ny)
        .flat_map(|i| (0..nu).map(move |j| (i, j)))
        .map(|(i, j)| scaled(plant, i, j).abs())
        .fold(0.0, f64::max);
    let (mut agree, mut count, mut num, mut den) = (0usize, 0usize, 0.0, 0.0);
    for i in 0..ny {
        for j in 0..nu {
            let (p, m) = (scaled(plant, i, j), scaled(model, i, j));
            num += (m - p).powi(2);
            den += p * p;
            if p.abs() > 1e-6 * top {
                count += 1;
                if p.signum() == m.signum() {
                    agree += 1;
                }
            }
        }
    }
    let frac = if count == 0 {
        1.0
    } else {
        agree as f64 / count as f64
    };
    (frac, (num / den.max(1e-300)).sqrt(), count)
}

/// The diagnostics of one model.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    pub model: String,
    /// Sign agreement (fraction of non-negligible pairs) at the nominal input and at u*.
    pub sign_agreement_nominal: f64,
    pub sign_agreement_optimum: f64,
    /// Relative error of the scaled gain matrix at the nominal input and at u*.
    pub gain_error_nominal: f64,
    pub gain_error_optimum: f64,
    /// Pairs counted in the sign agreement.
    pub pairs: usize,
    /// The gain matrices (model, plant) at u*.
    pub gain_optimum: Vec<Vec<f64>>,
    pub plant_gain_optimum: Vec<Vec<f64>>,
    /// The model's economic optimum u*_M and its cost as the model predicts it.
    pub model_optimum: Point,
    /// The plant's steady state at u*_M.
    pub plant_at_model_optimum: Point,
    /// (plant cost at u*_M - l_e*) / |l_e*|.
    pub regret: f64,
    /// Open-loop error on a closed loop's operating region (the plant's error metric), if a
    /// closed loop was given.
    pub closed_loop_error: Option<f64>,
    pub seconds: f64,
}

/// The plant's side, computed once per plant.
pub struct PlantReference {
    pub states: SteadyStates,
    pub optimum: Point,
    pub gain_nominal: Vec<Vec<f64>>,
    pub gain_optimum: Vec<Vec<f64>>,
    pub nominal_u: Vec<f64>,
    pub y_scale: Vec<f64>,
}

/// Step of the central differences, relative to each input's range.
pub const GAIN_STEP: f64 = 1e-3;

impl PlantReference {
    pub fn new(plant: &dyn DynPlant) -> Result<Self> {
        let bounds = plant.input_bounds();
        let model = PredictionModel::Continuous {
            model: crate::study::nlp_plant(plant.name())?,
            bounded: true,
        };
        let op = plant.nominal();
        let mut states = SteadyStates::new(&model, plant, &bounds, &op.x, &op.u, true)?;
        let optimum = states.solve(&bounds.0, &bounds.1)?;
        if !optimum.solved {
            bail!("the plant's economic steady state did not solve");
        }
        let gain_optimum = states.gain(&optimum.u, &bounds, GAIN_STEP)?;
        let gain_nominal = states.gain(&op.u, &bounds, GAIN_STEP)?;
        let y_nom = plant.output_f64(&op.x, &op.u, &op.d)?;
        Ok(PlantReference {
            states,
            optimum,
            gain_nominal,
            gain_optimum,
            nominal_u: op.u,
            y_scale: crate::nlp::state_scale(&y_nom),
        })
    }
}

/// Diagnose `model` (named `name`) against the plant reference.
pub fn diagnose(
    name: &str,
    model: &PredictionModel,
    x_start: &[f64],
    plant: &dyn DynPlant,
    reference: &mut PlantReference,
) -> Result<Diagnosis> {
    let t = std::time::Instant::now();
    let bounds = plant.input_bounds();
    let mut states =
        SteadyStates::new(model, plant, &bounds, x_start, &reference.nominal_u, false)?;
    let gain_nominal = states.gain(&reference.nominal_u, &bounds, GAIN_STEP)?;
    let gain_optimum = states.gain(&reference.optimum.u, &bounds, GAIN_STEP)?;
    let model_optimum = states.solve(&bounds.0, &bounds.1)?;
    let plant_at = reference.states.solve(&model_optimum.u, &model_optimum.u)?;
    let range: Vec<f64> = bounds.0.iter().zip(&bounds.1).map(|(l, h)| h - l).collect();
    let (sn, en, pairs) = compare_gains(
        &gain_nominal,
        &reference.gain_nominal,
        &range,
        &reference.y_scale,
    );
    let (so, eo, _) = compare_gains(
        &gain_optimum,
        &reference.gain_optimum,
        &range,
        &reference.y_scale,
    );
    let l_star = reference.optimum.cost;
    Ok(Diagnosis {
        model: name.to_string(),
        sign_agreement_nominal: sn,
        sign_agreement_optimum: so,
        gain_error_nominal: en,
        gain_error_optimum: eo,
        pairs,
        gain_optimum,
        plant_gain_optimum: reference.gain_optimum.clone(),
        regret: (plant_at.cost - l_star) / l_star.abs().max(1e-12),
        model_optimum,
        plant_at_model_optimum: plant_at,
        closed_loop_error: None,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// (c): the surrogate and the plant simulated open loop from a closed loop's start `x0` on its
/// applied inputs `u` (one per step), compared by the plant's open-loop error measure
/// ([`crate::pipeline::open_loop_error`]). Starts: TPWL the state, POD-TPWL its projection, the
/// subspace model its origin (it has no better initial state), the NN a window at rest at
/// (u_0, y_0). The input after the last step is held to let the NN predict to the end.
pub fn closed_loop_error(
    plant: &dyn DynPlant,
    s: &crate::surrogate::Surrogate,
    x0: &[f64],
    u: &[Vec<f64>],
    ts: f64,
) -> Result<f64> {
    use crate::surrogate::Surrogate;
    use models::integrator::OdeOptions;
    use models::simulate::{ConstantDisturbance, Simulator};
    if u.is_empty() {
        bail!("the closed loop has no steps");
    }
    let n = u.len();
    let simulate = |m: &dyn DynPlant, z0: Vec<f64>, d: Vec<f64>| -> Result<Vec<Vec<f64>>> {
        let mut sim = Simulator::new(m, OdeOptions::default())?;
        let dist = ConstantDisturbance(d.clone());
        let mut z = z0;
        let mut out = Vec::with_capacity(n);
        for (k, uk) in u.iter().enumerate() {
            out.push(m.output_f64(&z, uk, &d)?);
            sim.advance(&mut z, uk, k as f64 * ts, (k + 1) as f64 * ts, &dist)?;
        }
        Ok(out)
    };
    let truth = simulate(plant, x0.to_vec(), plant.nominal().d)?;
    // The constant (nominal) influent, also for the influent-input models.
    let inputs: Vec<Vec<f64>> = u.iter().map(|r| s.nominal_input(r)).collect();
    let pred = match s {
        Surrogate::Tpwl(m) => simulate(m, x0.to_vec(), m.d_nominal.clone())?,
        Surrogate::PodTpwl(m) => simulate(m, m.basis.project(x0), m.d_nominal.clone())?,
        Surrogate::Subspace(m) => m.model.simulate(&vec![0.0; m.model.lti.order()], &inputs),
        Surrogate::Nn(m) => {
            let w = m.model.window;
            let pad = w.n_past - 1;
            let mut us = vec![inputs[0].clone(); pad];
            us.extend(inputs.iter().cloned());
            us.extend(vec![inputs[n - 1].clone(); w.n_future + 1]);
            let ys = vec![truth[0].clone(); w.n_past];
            let y = m.model.rollout(&us, &ys);
            y[pad..].iter().take(n).cloned().collect()
        }
    };
    let end = pred.len().min(n);
    Ok(crate::pipeline::open_loop_error(
        plant.name(),
        &pred,
        &truth,
        0..end,
    ))
}

#[cfg(test)]
mod tests {
    use super::compare_gains;

    /// Hand-built 2 x 2 gains: one sign flipped of three counted pairs (the fourth plant gain
    /// is zero), scaled error sqrt(4 + 0.01) / sqrt(1 + 4 + 9).
    #[test]
    fn gain_comparison_counts_signs_and_scaled_error() {
        let plant = vec![vec![1.0, 2.0], vec![3.0, 0.0]];
        let model = vec![vec![-1.0, 2.0], vec![3.0, 0.1]];
        let (frac, err, n) = compare_gains(&model, &plant, &[1.0, 1.0], &[1.0, 1.0]);
        assert_eq!(n, 3);
        assert!((frac - 2.0 / 3.0).abs() < 1e-15);
        assert!((err - (4.01f64 / 14.0).sqrt()).abs() < 1e-15);
    }
}
