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
    /// (J_M - J_original) / |J_original| of the model's EMPC run, when both runs were given.
    pub empc_loss: Option<f64>,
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
        empc_loss: None,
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

/// An EMPC closed loop of one model: its accumulated objective, the plant's start and the
/// applied inputs (one per step).
#[derive(Debug, Clone)]
pub struct EmpcRun {
    pub objective: f64,
    pub x0: Vec<f64>,
    pub u: Vec<Vec<f64>>,
}

/// The EMPC loss of `model` against the original model's run: (J_M - J_o) / |J_o|.
pub fn empc_loss(runs: &std::collections::BTreeMap<String, EmpcRun>, model: &str) -> Option<f64> {
    let jo = runs.get("original")?.objective;
    let jm = runs.get(model)?.objective;
    Some((jm - jo) / jo.abs().max(1e-300))
}

/// Diagnose one fitted surrogate: (a) and (b) of [`diagnose`] from its state guess at the
/// plant's steady state `x_s`, and with its EMPC run `run` (and the original model's in
/// `runs`) (c) on that run's inputs and the EMPC loss.
pub fn diagnose_surrogate(
    name: &str,
    s: &crate::surrogate::Surrogate,
    plant: &dyn DynPlant,
    reference: &mut PlantReference,
    x_s: &[f64],
    ts: f64,
    runs: &std::collections::BTreeMap<String, EmpcRun>,
) -> Result<Diagnosis> {
    let pred = PredictionModel::from(s.clone());
    let mut d = diagnose(name, &pred, &s.state_guess(x_s), plant, reference)?;
    if let Some(r) = runs.get(name) {
        d.closed_loop_error = Some(closed_loop_error(plant, s, &r.x0, &r.u, ts)?);
        d.empc_loss = empc_loss(runs, name);
    }
    Ok(d)
}

/// A diagnostic measure of a row (larger: worse), if the row has it.
pub type Measure = fn(&Diagnosis) -> Option<f64>;

/// The measures whose rank correlation with the EMPC loss is reported, each oriented so that
/// larger is worse.
pub const MEASURES: [(&str, Measure); 5] = [
    ("sign disagreement at u*", |d| {
        Some(1.0 - d.sign_agreement_optimum)
    }),
    ("gain error at u*", |d| Some(d.gain_error_optimum)),
    ("gain error nominal", |d| Some(d.gain_error_nominal)),
    ("economic regret", |d| Some(d.regret)),
    ("closed-loop-region error", |d| d.closed_loop_error),
];

/// One measure's Spearman rank correlation with the EMPC loss over `rows` rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Correlation {
    pub measure: String,
    pub rho: f64,
    pub rows: usize,
}

/// Spearman's rho of each named measure (values per row, `None` where a row lacks it) with
/// `loss`, over the rows that have both; measures with fewer than 3 such rows are left out.
pub fn rank_correlations(
    measures: &[(String, Vec<Option<f64>>)],
    loss: &[Option<f64>],
) -> Vec<Correlation> {
    measures
        .iter()
        .filter_map(|(name, v)| {
            let (a, b): (Vec<f64>, Vec<f64>) = v
                .iter()
                .zip(loss)
                .filter_map(|(m, l)| Some(((*m)?, (*l)?)))
                .filter(|(m, l)| m.is_finite() && l.is_finite())
                .unzip();
            (a.len() >= 3).then(|| Correlation {
                measure: name.clone(),
                rho: crate::reproduce::spearman(&a, &b),
                rows: a.len(),
            })
        })
        .collect()
}

/// The one-sided 5 % critical value of Spearman's rho for n pairs (no ties), n = 4..=12
/// (Zar 1972, J. Am. Stat. Assoc. 67, 578, Table 1; the n <= 8 values are checked against the
/// exact permutation distribution in the tests); beyond 12 the large-sample value
/// 1.645 / sqrt(n - 1).
pub fn spearman_critical_5pct(n: usize) -> Option<f64> {
    const TABLE: [f64; 9] = [1.0, 0.900, 0.829, 0.714, 0.643, 0.600, 0.564, 0.536, 0.503];
    match n {
        0..=3 => None,
        4..=12 => Some(TABLE[n - 4]),
        _ => Some(1.645 / ((n - 1) as f64).sqrt()),
    }
}

/// Whether rho over n pairs reaches the one-sided 5 % critical value
/// ([`spearman_critical_5pct`], tabulated to 3 decimals: a rho within 5e-4 below it is the
/// tabulated attainable value).
pub fn spearman_significant(rho: f64, n: usize) -> bool {
    spearman_critical_5pct(n).is_some_and(|k| rho >= k - 5e-4)
}

#[cfg(test)]
mod tests {
    use super::compare_gains;

    /// Every permutation of 0..n (Heap's algorithm).
    fn permutations(n: usize) -> Vec<Vec<f64>> {
        let mut a: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut c = vec![0; n];
        let mut out = vec![a.clone()];
        let mut i = 0;
        while i < n {
            if c[i] < i {
                if i % 2 == 0 {
                    a.swap(0, i);
                } else {
                    a.swap(c[i], i);
                }
                out.push(a.clone());
                c[i] += 1;
                i = 0;
            } else {
                c[i] = 0;
                i += 1;
            }
        }
        out
    }

    /// The tabulated critical values against the exact null distribution of rho (every
    /// permutation equally likely): P(rho >= r_crit) <= 0.05, and the next smaller attainable
    /// rho has a tail probability above 0.05.
    #[test]
    fn spearman_critical_values_match_the_permutation_distribution() {
        for n in 4..=8 {
            let x: Vec<f64> = (0..n).map(|i| i as f64).collect();
            let mut rhos: Vec<f64> = permutations(n)
                .iter()
                .map(|p| crate::reproduce::spearman(&x, p))
                .collect();
            rhos.sort_by(|a, b| b.total_cmp(a));
            let total = rhos.len() as f64;
            let tail = |r: f64| rhos.iter().filter(|&&v| v >= r - 1e-9).count() as f64 / total;
            let crit = super::spearman_critical_5pct(n).unwrap();
            // The smallest attainable rho that the table declares significant.
            let lowest = rhos
                .iter()
                .copied()
                .filter(|&v| super::spearman_significant(v, n))
                .fold(f64::INFINITY, f64::min);
            assert!((lowest - crit).abs() < 5e-4, "n = {n}: {lowest} vs {crit}");
            assert!(
                tail(lowest) <= 0.05,
                "n = {n}: P(rho >= {lowest}) = {}",
                tail(lowest)
            );
            let below = rhos.iter().copied().find(|&v| v < lowest - 1e-9).unwrap();
            assert!(tail(below) > 0.05, "n = {n}: {below} also significant");
        }
    }

    /// Rows without a loss or a measure drop out of that measure's correlation; a measure that
    /// orders the losses exactly has rho 1, a reversed one -1.
    #[test]
    fn rank_correlations_use_the_rows_that_have_both() {
        let loss = [Some(0.1), Some(0.5), None, Some(0.3), Some(0.2)];
        let measures = vec![
            (
                "same order".to_string(),
                vec![Some(1.0), Some(9.0), Some(5.0), Some(4.0), Some(2.0)],
            ),
            (
                "reversed".to_string(),
                vec![Some(4.0), Some(1.0), Some(0.0), Some(2.0), Some(3.0)],
            ),
            (
                "two rows".to_string(),
                vec![None, None, Some(1.0), Some(1.0), Some(2.0)],
            ),
        ];
        let c = super::rank_correlations(&measures, &loss);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].rows, c[0].rho), (4, 1.0));
        assert!((c[1].rho + 1.0).abs() < 1e-12);
    }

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
