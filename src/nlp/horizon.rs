//! The prediction over a horizon of N sampling intervals, for every model family, as CasADi SX
//! expressions of one decision vector w and one parameter vector p:
//!
//! - continuous models (original plants in their smooth NLP variant, TPWL, POD-TPWL): Radau
//!   collocation ([`super::collocation`]), w blocks [u~_k, Z~_k1..Z~_kd], x_{k+1} = Z_kd, p = x_0;
//! - the subspace LTI model: w blocks [u~_k, x_{k+1}], p = the state estimate x_0;
//! - the multi-step NN: w blocks [u~_k], y_1..y_N = NN(past window, u_0..u_{N-1}) in one call,
//!   p = the past window (u and y of the last N_past samples, without u_0) and y_0.
//!
//! Inputs are scaled u = u_scale .* u~ (u_scale = largest |bound|); states by
//! [`super::state_scale`]. Every w has the same block structure (a block per interval), which
//! the closed loop uses to shift the previous solution for the warm start.
use anyhow::{bail, Result};
use casadi_ffi::{Expr, Sx};
use models::{DynPlant, PlantFunctions};

use super::collocation::derivative_matrix;
use super::state_scale;
use crate::surrogate::{NnSurrogate, SubspaceSurrogate};

/// The model a controller predicts with.
pub enum PredictionModel {
    /// A continuous-time model; `bounded` adds x >= 0 bounds (original plants).
    Continuous {
        model: Box<dyn DynPlant>,
        bounded: bool,
    },
    Lti(SubspaceSurrogate),
    Nn(NnSurrogate),
}

impl PredictionModel {
    pub fn name(&self) -> String {
        match self {
            PredictionModel::Continuous { model, .. } => model.name().to_string(),
            PredictionModel::Lti(m) => m.name.clone(),
            PredictionModel::Nn(m) => m.name.clone(),
        }
    }
}

/// The symbolic horizon and its numeric bounds.
pub struct Horizon {
    pub w: Sx,
    pub p: Sx,
    /// Physical inputs u_0..u_{N-1}.
    pub u: Vec<Sx>,
    /// Physical outputs y_0..y_N.
    pub y: Vec<Sx>,
    /// Dynamics residuals (= 0), already scaled.
    pub g: Sx,
    pub lbw: Vec<f64>,
    pub ubw: Vec<f64>,
    /// Length of one interval's block in w (the blocks are contiguous, interval 0 first).
    pub block: usize,
    pub n: usize,
    pub u_scale: Vec<f64>,
    /// Scale of the predicted states inside each block after the input (for initial guesses).
    pub state_scale: Vec<f64>,
    /// Length of the per-interval state part of a block (0 for the NN).
    pub states_per_block: usize,
    pub np: usize,
}

fn input_scale(lo: &[f64], hi: &[f64]) -> Vec<f64> {
    lo.iter()
        .zip(hi)
        .map(|(l, h)| l.abs().max(h.abs()).max(1e-9))
        .collect()
}

impl Horizon {
    /// Build the horizon of `n` intervals of length `ts` (model time units), Radau degree `degree`.
    pub fn build(
        model: &PredictionModel,
        n: usize,
        ts: f64,
        degree: usize,
        u_bounds: &(Vec<f64>, Vec<f64>),
    ) -> Result<Self> {
        if n == 0 {
            bail!("the horizon must have at least one interval");
        }
        if ts <= 0.0 || !ts.is_finite() {
            bail!("the sampling time must be positive, got {ts}");
        }
        let nu = u_bounds.0.len();
        let u_scale = input_scale(&u_bounds.0, &u_bounds.1);
        let u_lo: Vec<f64> = (0..nu).map(|j| u_bounds.0[j] / u_scale[j]).collect();
        let u_hi: Vec<f64> = (0..nu).map(|j| u_bounds.1[j] / u_scale[j]).collect();
        match model {
            PredictionModel::Continuous { model, bounded } => {
                let nx = model.nx();
                if degree == 0 || degree > 4 {
                    bail!("Radau degree must be in 1..=4, got {degree}");
                }
                let fun = PlantFunctions::new(model.as_ref())?;
                let op = model.nominal();
                let sx_scale = state_scale(&op.x);
                let inv: Vec<f64> = sx_scale.iter().map(|s| 1.0 / s).collect();
                let block = nu + degree * nx;
                let w = Sx::sym("w", n * block, 1)?;
                let p = Sx::sym("x0", nx, 1)?;
                let d = Sx::column(&op.d);
                let c = derivative_matrix(degree);
                let scale_col = Sx::column(&sx_scale);
                let inv_col = Sx::column(&inv);
                let usc = Sx::column(&u_scale);
                let mut u = Vec::with_capacity(n);
                let mut y = Vec::with_capacity(n + 1);
                let mut g = Vec::with_capacity(n * degree);
                let mut xk = p.clone();
                let (mut lbw, mut ubw) =
                    (Vec::with_capacity(n * block), Vec::with_capacity(n * block));
                for k in 0..n {
                    let base = k * block;
                    let uk = w.rows_range(base..base + nu)? * &usc;
                    y.push(fun.g.call(&[&xk, &uk, &d])?.remove(0));
                    let z: Vec<Sx> = (0..degree)
                        .map(|j| {
                            Ok(w.rows_range(base + nu + j * nx..base + nu + (j + 1) * nx)?
                                * &scale_col)
                        })
                        .collect::<Result<_>>()?;
                    for j in 0..degree {
                        let mut lhs = &xk * c[0][j];
                        for r in 1..=degree {
                            lhs = lhs + &z[r - 1] * c[r][j];
                        }
                        let fj = fun.f.call(&[&z[j], &uk, &d])?.remove(0);
                        g.push((lhs - fj * ts) * &inv_col);
                    }
                    lbw.extend(&u_lo);
                    ubw.extend(&u_hi);
                    for _ in 0..degree {
                        for i in 0..nx {
                            if *bounded && op.x[i] >= 0.0 {
                                lbw.push(0.0);
                            } else {
                                lbw.push(f64::NEG_INFINITY);
                            }
                            ubw.push(f64::INFINITY);
                        }
                    }
                    xk = z[degree - 1].clone();
                    u.push(uk);
                }
                let ulast = u[n - 1].clone();
                y.push(fun.g.call(&[&xk, &ulast, &d])?.remove(0));
                Ok(Horizon {
                    w,
                    p,
                    u,
                    y,
                    g: Sx::vertcat(&g)?,
                    lbw,
                    ubw,
                    block,
                    n,
                    u_scale,
                    state_scale: sx_scale,
                    states_per_block: degree * nx,
                    np: nx,
                })
            }
            PredictionModel::Lti(m) => {
                let lti = &m.model.lti;
                let nx = lti.order();
                let block = nu + nx;
                let w = Sx::sym("w", n * block, 1)?;
                let p = Sx::sym("x0", nx, 1)?;
                let usc = Sx::column(&u_scale);
                let model = &m.model;
                let a = Sx::from_dense(nx, nx, &col_major(&lti.a))?;
                let b = Sx::from_dense(nx, nu, &col_major(&lti.b))?;
                let cm = Sx::from_dense(lti.c.rows, nx, &col_major(&lti.c))?;
                let dm = Sx::from_dense(lti.d.rows, nu, &col_major(&lti.d))?;
                let uref = Sx::column(&model.u_ref);
                let uinv = Sx::column(&model.u_scale.iter().map(|v| 1.0 / v).collect::<Vec<_>>());
                let yref = Sx::column(&model.y_ref);
                let ysc = Sx::column(&model.y_scale);
                let mut xk = p.clone();
                let (mut u, mut y, mut g) = (vec![], vec![], vec![]);
                let (mut lbw, mut ubw) = (vec![], vec![]);
                let mut us_last = None;
                for k in 0..n {
                    let base = k * block;
                    let uk = w.rows_range(base..base + nu)? * &usc;
                    let us = (&uk - &uref) * &uinv;
                    y.push(&yref + (cm.mtimes(&xk)? + dm.mtimes(&us)?) * &ysc);
                    let next = w.rows_range(base + nu..base + block)?;
                    g.push(&next - (a.mtimes(&xk)? + b.mtimes(&us)?));
                    lbw.extend(&u_lo);
                    ubw.extend(&u_hi);
                    lbw.extend(vec![f64::NEG_INFINITY; nx]);
                    ubw.extend(vec![f64::INFINITY; nx]);
                    xk = next;
                    us_last = Some(us);
                    u.push(uk);
                }
                let us = us_last.expect("n >= 1");
                y.push(&yref + (cm.mtimes(&xk)? + dm.mtimes(&us)?) * &ysc);
                Ok(Horizon {
                    w,
                    p,
                    u,
                    y,
                    g: Sx::vertcat(&g)?,
                    lbw,
                    ubw,
                    block,
                    n,
                    u_scale,
                    state_scale: vec![1.0; nx],
                    states_per_block: nx,
                    np: nx,
                })
            }
            PredictionModel::Nn(m) => {
                let win = m.model.window;
                if n > win.n_future {
                    bail!(
                        "the NN predicts {} steps; the horizon of {n} is longer",
                        win.n_future
                    );
                }
                let (nu_w, ny_w) = (win.nu, win.ny);
                let block = nu;
                let w = Sx::sym("w", n * block, 1)?;
                // p = [u_{-Np+1}, y_{-Np+1}, ..., u_{-1}, y_{-1}, y_0]
                let np = (win.n_past - 1) * (nu_w + ny_w) + ny_w;
                let p = Sx::sym("past", np, 1)?;
                let usc = Sx::column(&u_scale);
                let u: Vec<Sx> = (0..n)
                    .map(|k| Ok(w.rows_range(k * nu..(k + 1) * nu)? * &usc))
                    .collect::<Result<_>>()?;
                let pe = p.elements()?;
                let mut feat: Vec<Sx> = pe[..(win.n_past - 1) * (nu_w + ny_w)].to_vec();
                feat.extend(u[0].elements()?);
                feat.extend(pe[(win.n_past - 1) * (nu_w + ny_w)..].iter().cloned());
                for t in 1..win.n_future {
                    let uk = &u[t.min(n - 1)];
                    feat.extend(uk.elements()?);
                }
                let out = m.model.predict_scalar(&feat);
                let mut y = vec![Sx::vertcat(&pe[(win.n_past - 1) * (nu_w + ny_w)..])?];
                for t in 0..n {
                    y.push(Sx::vertcat(&out[t * ny_w..(t + 1) * ny_w])?);
                }
                let lbw = (0..n).flat_map(|_| u_lo.clone()).collect();
                let ubw = (0..n).flat_map(|_| u_hi.clone()).collect();
                Ok(Horizon {
                    w,
                    p,
                    u,
                    y,
                    g: Sx::zeros(0, 1)?,
                    lbw,
                    ubw,
                    block,
                    n,
                    u_scale,
                    state_scale: vec![],
                    states_per_block: 0,
                    np,
                })
            }
        }
    }

    /// An initial guess: every interval's input u (physical) and, for state blocks, the scaled
    /// state `x_guess` (model coordinates) repeated.
    pub fn guess(&self, u: &[f64], x_guess: &[f64]) -> Vec<f64> {
        let nu = u.len();
        let mut w = Vec::with_capacity(self.n * self.block);
        for _ in 0..self.n {
            w.extend((0..nu).map(|j| u[j] / self.u_scale[j]));
            let reps = if x_guess.is_empty() {
                0
            } else {
                self.states_per_block / x_guess.len()
            };
            for _ in 0..reps {
                w.extend(x_guess.iter().zip(&self.state_scale).map(|(x, s)| x / s));
            }
        }
        w
    }

    /// An initial guess for a continuous model: the model simulated from `x0` (model
    /// coordinates) with the constant input `u`, sampled at every collocation point.
    pub fn simulated_guess(
        &self,
        model: &dyn DynPlant,
        x0: &[f64],
        u: &[f64],
        ts: f64,
        degree: usize,
    ) -> Result<Vec<f64>> {
        use models::integrator::OdeOptions;
        use models::simulate::{ConstantDisturbance, Simulator};
        let d = ConstantDisturbance(model.nominal().d);
        let mut sim = Simulator::new(model, OdeOptions::default())?;
        let taus = super::collocation::radau_points(degree);
        let mut z = x0.to_vec();
        let mut w = Vec::with_capacity(self.n * self.block);
        for k in 0..self.n {
            w.extend((0..u.len()).map(|j| u[j] / self.u_scale[j]));
            let t0 = k as f64 * ts;
            let mut t = t0;
            for tau in &taus {
                let t1 = t0 + tau * ts;
                sim.advance(&mut z, u, t, t1, &d)?;
                w.extend(z.iter().zip(&self.state_scale).map(|(v, s)| v / s));
                t = t1;
            }
        }
        Ok(w)
    }

    /// Shift a solution by one interval (drop interval 0, repeat the last block).
    pub fn shift(&self, w: &[f64]) -> Vec<f64> {
        let mut out = w[self.block..self.n * self.block].to_vec();
        out.extend_from_slice(&w[(self.n - 1) * self.block..self.n * self.block]);
        out.extend_from_slice(&w[self.n * self.block..]);
        out
    }

    /// The first input of a solution (physical).
    pub fn first_input(&self, w: &[f64]) -> Vec<f64> {
        (0..self.u_scale.len())
            .map(|j| w[j] * self.u_scale[j])
            .collect()
    }
}

/// Column-major data of a row-major matrix (CasADi's dense layout).
fn col_major(m: &crate::surrogate::linalg::Matrix) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.data.len());
    for j in 0..m.cols {
        for i in 0..m.rows {
            v.push(m.get(i, j));
        }
    }
    v
}
