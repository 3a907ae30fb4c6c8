//! Economic steady-state optimisation:
//! (x_s, u_s) = argmin l_e(g(x, u), u)  s.t.  0 = f(x, u, d),  u in U,  y = g(x, u, d) >= 0.
//! Variables are scaled (x = s .* x~), the steady-state equations divided by s.
use anyhow::{bail, Result};
use casadi_ffi::{ipopt_quiet_options, Expr, Nlp, NlpInput, NlpSolver, SolveStatus, Sx};
use models::{DynPlant, PlantFunctions};
use serde::{Deserialize, Serialize};

use super::state_scale;

/// The optimum and IPOPT's verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteadyState {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub y: Vec<f64>,
    pub cost: f64,
    pub status: SolveStatus,
    pub iterations: i64,
}

/// Solve from the nominal operating point. `plant` supplies f, g (its smooth NLP variant where
/// it has one) and `cost` the economic stage cost l_e(y, u).
pub fn economic_steady_state(plant: &dyn DynPlant, cost: &dyn DynPlant) -> Result<SteadyState> {
    let op = plant.nominal();
    let (nx, nu) = (plant.nx(), plant.nu());
    let scale = state_scale(&op.x);
    let fun = PlantFunctions::new(plant)?;
    let w = Sx::sym("w", nx + nu, 1)?;
    let xs = w.rows_range(0..nx)?;
    let u = w.rows_range(nx..nx + nu)?;
    let x = xs * Sx::column(&scale);
    let d = Sx::column(&op.d);
    let xdot = fun.f.call(&[&x, &u, &d])?.remove(0);
    let y = fun.g.call(&[&x, &u, &d])?.remove(0);
    let f = cost.stage_cost_sx(&y, &u)?;
    let inv: Vec<f64> = scale.iter().map(|s| 1.0 / s).collect();
    let g = Sx::vertcat(&[xdot * Sx::column(&inv), y.clone()])?;
    let solver = NlpSolver::new(
        "steady_state",
        "ipopt",
        &Nlp {
            x: &w,
            f: &f,
            g: Some(&g),
            p: None,
        },
        &ipopt_quiet_options()
            .set("ipopt.tol", 1e-10)
            .set("ipopt.max_iter", 500),
    )?;
    let (ulo, uhi) = plant.input_bounds();
    let mut lbx = vec![0.0; nx];
    let mut ubx = vec![f64::INFINITY; nx];
    for i in 0..nx {
        if op.x[i] < 0.0 {
            lbx[i] = f64::NEG_INFINITY;
            ubx[i] = 0.0;
        }
    }
    lbx.extend(&ulo);
    ubx.extend(&uhi);
    let ny = plant.ny();
    let mut lbg = vec![0.0; nx];
    let mut ubg = vec![0.0; nx];
    lbg.extend(vec![0.0; ny]);
    ubg.extend(vec![f64::INFINITY; ny]);
    let mut x0: Vec<f64> = (0..nx).map(|i| op.x[i] / scale[i]).collect();
    x0.extend(&op.u);
    let sol = solver.solve(&NlpInput {
        x0,
        lbx,
        ubx,
        lbg,
        ubg,
        ..Default::default()
    })?;
    if sol.x.iter().any(|v| !v.is_finite()) {
        bail!(
            "steady-state optimisation returned non-finite values ({})",
            sol.status
        );
    }
    let x: Vec<f64> = (0..nx).map(|i| sol.x[i] * scale[i]).collect();
    let u = sol.x[nx..].to_vec();
    let y = plant.output_f64(&x, &u, &op.d)?;
    Ok(SteadyState {
        x,
        u,
        y,
        cost: sol.f,
        status: sol.status,
        iterations: sol.iterations,
    })
}

/// The steady-state target of offset-free tracking MPC for a prediction model with an output
/// disturbance d (Muske & Badgwell 2002): the input u_s closest to the set-point input u_sp
/// at which the model's steady state plus d meets the set-point of every tracked output,
///
/// ```text
/// min_{z, u}  sum_m r_m ((u_m - u_sp,m) / u_norm,m)^2 + W sum_i (e+_i + e-_i)
/// s.t.  h(z, u) = 0  (the model's steady state),
///       (y_i(z, u) + d_i - y_sp,i) / y_norm,i = e+_i - e-_i,  e+, e- >= 0,  u in U,
/// ```
///
/// the set-point equations softened with an exact l1 penalty (W = [`TARGET_PENALTY`]) so an
/// unreachable set-point still has a target (the nearest reachable one). Per family:
/// continuous models z = x (scaled), h = f(x, u) / s; the subspace model z = x, h = A x + B u - x;
/// the NN no z: y = NN_1 of the window held at (u, y_window) (the steady state the window
/// would show at the set-point).
pub struct TargetProblem {
    solver: NlpSolver,
    lbx: Vec<f64>,
    ubx: Vec<f64>,
    lbg: Vec<f64>,
    ubg: Vec<f64>,
    /// The last solution (the next solve starts from it).
    start: Vec<f64>,
    nz: usize,
    nu: usize,
    /// The model's outputs (the length of d).
    ny: usize,
    u_scale: Vec<f64>,
    /// The last target found (returned again when a solve fails).
    last: Vec<f64>,
}

/// Weight of the l1 penalty on the set-point equations of [`TargetProblem`] (scaled units).
pub const TARGET_PENALTY: f64 = 1e4;

impl TargetProblem {
    /// The target problem of `model` for the tracking objective `objective`, inputs bounded by
    /// `u_bounds`; `x_start` (model coordinates) and the set-point input start the first solve,
    /// `y_window` holds the NN's past outputs (the plant's steady-state outputs).
    pub fn new(
        model: &crate::nlp::horizon::PredictionModel,
        objective: &crate::nlp::controller::Objective,
        u_bounds: &(Vec<f64>, Vec<f64>),
        x_start: &[f64],
        y_window: &[f64],
    ) -> Result<Self> {
        use crate::nlp::controller::Objective;
        let Objective::Tracking {
            outputs,
            r,
            y_s,
            u_s,
            y_norm,
            u_norm,
            ..
        } = objective
        else {
            bail!("the target problem belongs to tracking MPC");
        };
        let nu = u_s.len();
        let SteadyMap {
            z,
            z0,
            zlo,
            zhi,
            h,
            y,
            u,
            ut,
            u_scale,
        } = SteadyMap::of(model, u_bounds, x_start, Some(y_window))?;
        let nz = z0.len();
        let nt = outputs.len();
        let ep = Sx::sym("e_plus", nt, 1)?;
        let em = Sx::sym("e_minus", nt, 1)?;
        let dp = Sx::sym("d", y.rows(), 1)?;
        let ye = y.elements()?;
        let (ue, de, epe, eme) = (
            u.elements()?,
            dp.elements()?,
            ep.elements()?,
            em.elements()?,
        );
        let mut f = Sx::constant(0.0);
        for m in 0..nu {
            f = f + ((ue[m].clone() - u_s[m]) / u_norm[m]).sq() * r[m];
        }
        let mut sp = Vec::with_capacity(nt);
        for (k, &i) in outputs.iter().enumerate() {
            if i >= ye.len() {
                bail!(
                    "tracked output {i} does not exist (the model has {} outputs)",
                    ye.len()
                );
            }
            f = f + (epe[k].clone() + eme[k].clone()) * TARGET_PENALTY;
            sp.push(
                (ye[i].clone() + de[i].clone() - y_s[k]) / y_norm[k] - epe[k].clone()
                    + eme[k].clone(),
            );
        }
        let w = Sx::vertcat(&[z, ut, ep, em])?;
        let g = Sx::vertcat(&[h.clone(), Sx::vertcat(&sp)?])?;
        let solver = NlpSolver::new(
            "target",
            "ipopt",
            &Nlp {
                x: &w,
                f: &f,
                g: Some(&g),
                p: Some(&dp),
            },
            &ipopt_quiet_options()
                .set("ipopt.tol", 1e-10)
                .set("ipopt.max_iter", 300),
        )?;
        let mut lbx = zlo;
        let mut ubx = zhi;
        lbx.extend((0..nu).map(|m| u_bounds.0[m] / u_scale[m]));
        ubx.extend((0..nu).map(|m| u_bounds.1[m] / u_scale[m]));
        lbx.extend(vec![0.0; 2 * nt]);
        ubx.extend(vec![f64::INFINITY; 2 * nt]);
        let ng = h.rows() + nt;
        let mut start = z0;
        start.extend((0..nu).map(|m| u_s[m] / u_scale[m]));
        start.extend(vec![0.0; 2 * nt]);
        Ok(TargetProblem {
            solver,
            lbx,
            ubx,
            lbg: vec![0.0; ng],
            ubg: vec![0.0; ng],
            start,
            nz,
            nu,
            ny: ye.len(),
            u_scale,
            last: u_s.clone(),
        })
    }

    /// The input target u_s for the disturbance estimate `d` (physical, one per model output;
    /// of a per-step disturbance d_1, d_2, ... the first block d_1, which pairs with the NN's
    /// one-step steady map). A failed solve returns the previous target (at first the
    /// set-point input).
    pub fn solve(&mut self, d: &[f64]) -> Result<Vec<f64>> {
        if d.len() < self.ny {
            bail!(
                "the target problem needs {} disturbance values, got {}",
                self.ny,
                d.len()
            );
        }
        let sol = self.solver.solve(&NlpInput {
            x0: self.start.clone(),
            p: d[..self.ny].to_vec(),
            lbx: self.lbx.clone(),
            ubx: self.ubx.clone(),
            lbg: self.lbg.clone(),
            ubg: self.ubg.clone(),
            ..Default::default()
        })?;
        if sol.status.is_success() && sol.x.iter().all(|v| v.is_finite()) {
            self.last = (0..self.nu)
                .map(|m| sol.x[self.nz + m] * self.u_scale[m])
                .collect();
            self.start = sol.x;
        }
        Ok(self.last.clone())
    }
}

/// A model's steady state as CasADi expressions: variables z (model steady-state variables)
/// and the scaled input u~ (u = u_scale .* u~), equations h(z, u) = 0 and outputs y(z, u).
/// Continuous models: z = x / s (s the state scale), h = f(x, u) / s, bounds x >= 0 for
/// `bounded` models; the subspace model: z = x, h = A x + B u - x (its scaled coordinates);
/// the NN: with `nn_window`, no z and y = NN_1 of the window held at (u, nn_window); without,
/// z = y the fixed point h = NN_1(window held at (u, z)) - z (started mid-range).
pub struct SteadyMap {
    pub z: Sx,
    pub z0: Vec<f64>,
    pub zlo: Vec<f64>,
    pub zhi: Vec<f64>,
    pub h: Sx,
    pub y: Sx,
    pub u: Sx,
    pub ut: Sx,
    pub u_scale: Vec<f64>,
}

impl SteadyMap {
    /// The steady-state map of `model`; `x_start` (model coordinates) starts z.
    pub fn of(
        model: &crate::nlp::horizon::PredictionModel,
        u_bounds: &(Vec<f64>, Vec<f64>),
        x_start: &[f64],
        nn_window: Option<&[f64]>,
    ) -> Result<Self> {
        use crate::nlp::horizon::PredictionModel;
        let nu = u_bounds.0.len();
        let u_scale: Vec<f64> = u_bounds
            .0
            .iter()
            .zip(&u_bounds.1)
            .map(|(l, h)| l.abs().max(h.abs()).max(1e-9))
            .collect();
        let ut = Sx::sym("u", nu, 1)?;
        let u = ut.clone() * Sx::column(&u_scale);
        // (z, its start and bounds, h(z, u), y(z, u))
        let (z, z0, zlo, zhi, h, y) = match model {
            PredictionModel::Continuous { model, bounded } => {
                let nx = model.nx();
                let op = model.nominal();
                let scale = state_scale(&op.x);
                let fun = PlantFunctions::new(model.as_ref())?;
                let z = Sx::sym("x", nx, 1)?;
                let x = z.clone() * Sx::column(&scale);
                let d = Sx::column(&op.d);
                let xdot = fun.f.call(&[&x, &u, &d])?.remove(0);
                let y = fun.g.call(&[&x, &u, &d])?.remove(0);
                let inv: Vec<f64> = scale.iter().map(|s| 1.0 / s).collect();
                let (mut lo, mut hi) = (vec![f64::NEG_INFINITY; nx], vec![f64::INFINITY; nx]);
                if *bounded {
                    for i in 0..nx {
                        if op.x[i] < 0.0 {
                            hi[i] = 0.0;
                        } else {
                            lo[i] = 0.0;
                        }
                    }
                }
                let z0 = (0..nx).map(|i| x_start[i] / scale[i]).collect();
                (z, z0, lo, hi, xdot * Sx::column(&inv), y)
            }
            PredictionModel::Lti(m) => {
                let inf = m.influent.clone();
                let m = &m.model;
                let n = m.lti.order();
                let z = Sx::sym("x", n, 1)?;
                let du: Vec<f64> = m.u_scale.iter().map(|s| 1.0 / s).collect();
                // Influent inputs at the nominal influent.
                let u_in = match &inf {
                    Some(i) => Sx::vertcat(&[u.clone(), Sx::column(&i.select(&i.d_nominal))])?,
                    None => u.clone(),
                };
                let us = (u_in - Sx::column(&m.u_ref)) * Sx::column(&du);
                let mat = |a: &crate::surrogate::linalg::Mat| {
                    Sx::from_dense(a.nrows(), a.ncols(), a.as_slice())
                };
                let (a, b, c, dd) = (
                    mat(&m.lti.a)?,
                    mat(&m.lti.b)?,
                    mat(&m.lti.c)?,
                    mat(&m.lti.d)?,
                );
                let h = a.mtimes(&z)? + b.mtimes(&us)? - z.clone();
                let y = (c.mtimes(&z)? + dd.mtimes(&us)?) * Sx::column(&m.y_scale)
                    + Sx::column(&m.y_ref);
                let z0 = if x_start.len() == n {
                    x_start.to_vec()
                } else {
                    vec![0.0; n]
                };
                (
                    z,
                    z0,
                    vec![f64::NEG_INFINITY; n],
                    vec![f64::INFINITY; n],
                    h,
                    y,
                )
            }
            PredictionModel::Nn(m) => {
                let w = m.model.window;
                let (z, z0, yw) = match nn_window {
                    Some(yw) => {
                        if yw.len() != w.ny {
                            bail!(
                                "the NN steady state needs {} window outputs, {} given",
                                w.ny,
                                yw.len()
                            );
                        }
                        (Sx::sym("z", 0, 1)?, vec![], Sx::column(yw))
                    }
                    None => {
                        let z = Sx::sym("y", w.ny, 1)?;
                        let mid = (0..w.ny)
                            .map(|i| 0.5 * (m.model.out_min[i] + m.model.out_max[i]))
                            .collect();
                        (z.clone(), mid, z)
                    }
                };
                // Influent inputs at the nominal influent.
                let u_in = match &m.influent {
                    Some(i) => Sx::vertcat(&[u.clone(), Sx::column(&i.select(&i.d_nominal))])?,
                    None => u.clone(),
                };
                let mut parts = Vec::new();
                for _ in 0..w.n_past {
                    parts.push(u_in.clone());
                    parts.push(yw.clone());
                }
                for _ in 1..w.n_future {
                    parts.push(u_in.clone());
                }
                let out = m.model.predict_expr(&Sx::vertcat(&parts)?)?;
                let y1 = out.rows_range(0..w.ny)?;
                let nz = z0.len();
                let (h, y) = if nz == 0 {
                    (Sx::sym("h", 0, 1)?, y1)
                } else {
                    (y1 - z.clone(), z.clone())
                };
                (
                    z,
                    z0,
                    vec![f64::NEG_INFINITY; nz],
                    vec![f64::INFINITY; nz],
                    h,
                    y,
                )
            }
        };
        Ok(SteadyMap {
            z,
            z0,
            zlo,
            zhi,
            h,
            y,
            u,
            ut,
            u_scale,
        })
    }
}
