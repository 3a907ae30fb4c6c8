//! Offset-free estimation: every prediction model augmented with an integrating output
//! disturbance d (one value per output),
//!
//! ```text
//! x+ = F(x, u),  d+ = d,  y = g(x, u) + d,
//! ```
//!
//! estimated from the plant's measured outputs by a steady-state Kalman filter whose gain comes
//! from the filter DARE of the augmented linear(ised) model ([`super::kalman::filter_dare`]):
//!
//! ```text
//! A_aug = [A 0; 0 I],  C_aug = [C I],  Q = diag(q_x I, q_d I),  R = r I   (scaled coordinates)
//! e_k = y_k - g(x^-_k, u_{k-1}) - d^-_k,   [x_k; d_k] = [x^-_k; d^-_k] + K e_k,
//! x^-_{k+1} = F(x_k, u_k),  d^-_{k+1} = d_k.
//! ```
//!
//! - continuous models (original, TPWL, POD-TPWL): F is the model simulated over one sampling
//!   time (the nonlinear model, TPWL's blend), the gain is that of the model linearised at the
//!   target steady state and discretised exactly (A = exp(A_c ts)); the measured plant state
//!   initialises x^- at the first step (its POD projection for POD-TPWL), after which only the
//!   measured outputs correct the estimate. This is the standard offset-free design
//!   (Muske & Badgwell 2002, Pannocchia & Rawlings 2003: as many disturbances as measured
//!   outputs); a model state reset to the measured plant state at every step would leave the
//!   dynamic mismatch uncorrected and keep an offset;
//! - the subspace LTI model: A, C themselves (the model's scaled coordinates);
//! - the NN predictor: its state is the measured past window, so only d is estimated, one
//!   d_j per predicted step j from the j-step prediction errors y_k - NN_j(window at k - j)
//!   (A = C = I for each, [`PerStepDisturbanceFilter`]): one d over the horizon cannot make a
//!   multi-step predictor offset-free.
//!
//! At a steady state of the closed loop the innovation is zero, so the prediction g(x, u) + d
//! equals the plant's output: targets computed with d ([`crate::nlp::steady_state::TargetProblem`])
//! are reached without offset.
use anyhow::{bail, Result};
use models::integrator::OdeOptions;
use models::simulate::{ConstantDisturbance, Simulator};
use models::DynPlant;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::estimator::Estimator;
use super::kalman::{filter_dare, kalman_gain, DARE_TOL};
use super::linalg::Mat;
use super::linearize::Linearizer;
use super::nn::NnPredictor;
use super::pod::PodBasis;
use super::subspace::SubspaceModel;

/// Which estimator a closed loop uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// The model's own initial-condition map (full state, projection, Kalman filter, window).
    #[default]
    None,
    /// The model augmented with an integrating output disturbance (this module).
    OutputDisturbance,
}

impl EstimatorKind {
    pub const NAMES: [&'static str; 2] = ["none", "output-disturbance"];

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(EstimatorKind::None),
            "output-disturbance" => Ok(EstimatorKind::OutputDisturbance),
            other => bail!(
                "unknown estimator '{other}'; valid estimators: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::None => "none",
            EstimatorKind::OutputDisturbance => "output-disturbance",
        }
    }
}

/// Where the output-disturbance filter starts (`--estimator-start`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorStart {
    /// The model's own start: the measured plant state (its POD projection), the subspace
    /// model's origin, the NN window at rest; d = 0 ([`estimator_for`]).
    #[default]
    Model,
    /// The filter's fixed point for the plant at rest at the closed loop's start with the input
    /// held before it: the model's steady state there and d = the measured output minus the
    /// model's ([`estimator_at_rest_for`]), so the first innovation is zero.
    Rest,
}

impl EstimatorStart {
    pub const NAMES: [&'static str; 2] = ["model", "rest"];

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "model" => Ok(EstimatorStart::Model),
            "rest" => Ok(EstimatorStart::Rest),
            other => bail!(
                "unknown estimator start '{other}'; valid estimator starts: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            EstimatorStart::Model => "model",
            EstimatorStart::Rest => "rest",
        }
    }
}

/// Noise covariances of the augmented filter, in scaled coordinates (states by
/// [`crate::nlp::state_scale`] or the model's own scaling, outputs by their nominal magnitude).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DisturbanceTuning {
    /// Process noise of the model states (small: trust the model's dynamics).
    pub q_x: f64,
    /// Random-walk intensity of the disturbance.
    pub q_d: f64,
    /// Measurement noise.
    pub r: f64,
}

impl Default for DisturbanceTuning {
    /// q_x = q_d = r = 1e-4: scalar A = C = 1 gives the disturbance gain 0.62. Chosen on the
    /// alkylation tracking loops (`mpc-compare solve --plant alkylation --controller mpc
    /// --estimator output-disturbance --steps 14`, TPWL-3 / NN relative output error at steps
    /// 8..13): q_d = 1e-2 (gain 0.99) keeps them oscillating at up to 2.2e-3 / 1e-3, q_d =
    /// 1e-4 within 8.5e-4 / 4.6e-4, q_d = 1e-5 (gain 0.27) settles TPWL-3 more slowly (8.9e-4
    /// at step 9, 5.6e-4 at 13).
    fn default() -> Self {
        DisturbanceTuning {
            q_x: 1e-4,
            q_d: 1e-4,
            r: 1e-4,
        }
    }
}

/// The steady-state filter gain K ((n + l) x l) of [A 0; 0 I], [C I] with Q = diag(q_x I,
/// q_d I), R = r I. Needs (I - A) nonsingular (a model without an integrator) for the
/// disturbance to be observable.
pub fn augmented_gain(a: &Mat, c: &Mat, t: DisturbanceTuning) -> Result<Mat> {
    let (n, l) = (a.nrows(), c.nrows());
    if a.ncols() != n || c.ncols() != n {
        bail!(
            "disturbance filter: inconsistent shapes A {:?}, C {:?}",
            a.shape(),
            c.shape()
        );
    }
    if !(t.q_x > 0.0 && t.q_d > 0.0 && t.r > 0.0) {
        bail!("disturbance filter: the covariances must be positive");
    }
    let m = n + l;
    let mut aa = Mat::zeros(m, m);
    aa.view_mut((0, 0), (n, n)).copy_from(a);
    aa.view_mut((n, n), (l, l)).fill_with_identity();
    let mut ca = Mat::zeros(l, m);
    ca.view_mut((0, 0), (l, n)).copy_from(c);
    ca.view_mut((0, n), (l, l)).fill_with_identity();
    let mut q = Mat::zeros(m, m);
    for i in 0..m {
        q[(i, i)] = if i < n { t.q_x } else { t.q_d };
    }
    let r = Mat::identity(l, l) * t.r;
    let p = filter_dare(&aa, &ca, &q, &r, DARE_TOL)
        .map_err(|e| anyhow::anyhow!("disturbance filter: {e}"))?;
    kalman_gain(&ca, &r, &p)
}

/// Output scale: the magnitude of each nominal output, floored like the state scale.
fn output_scale(y: &[f64]) -> Vec<f64> {
    crate::nlp::state_scale(y)
}

/// How the measured plant state initialises a continuous model's state.
#[derive(Debug, Clone)]
pub enum StateMap {
    /// The model's state is the plant's (original, TPWL).
    Identity,
    /// The POD projection (POD-TPWL).
    Pod(PodBasis),
}

impl StateMap {
    fn map(&self, x: &[f64]) -> Vec<f64> {
        match self {
            StateMap::Identity => x.to_vec(),
            StateMap::Pod(b) => b.project(x),
        }
    }
}

/// The augmented filter of a continuous-time model (original, TPWL, POD-TPWL).
pub struct ContinuousDisturbanceFilter {
    model: Box<dyn DynPlant>,
    ts: f64,
    map: StateMap,
    x_scale: Vec<f64>,
    y_scale: Vec<f64>,
    gain: Mat,
    prior: Option<(Vec<f64>, Vec<f64>)>,
    u_prev: Vec<f64>,
}

impl ContinuousDisturbanceFilter {
    /// The filter of `model` (model coordinates), gain from its linearisation at
    /// (`x_lin`, `u_lin`) discretised over `ts`; `u0` the input applied before the start.
    pub fn new(
        model: Box<dyn DynPlant>,
        map: StateMap,
        ts: f64,
        x_lin: &[f64],
        u_lin: &[f64],
        u0: &[f64],
        tuning: DisturbanceTuning,
    ) -> Result<Self> {
        let op = model.nominal();
        let lin = Linearizer::new(model.as_ref())?.at(x_lin, u_lin, &op.d)?;
        let x_scale = crate::nlp::state_scale(&op.x);
        let y_nom = model.output_f64(x_lin, u_lin, &op.d)?;
        let y_scale = output_scale(&y_nom);
        let ad = (&lin.a * ts).exp();
        if ad.iter().any(|v| !v.is_finite()) {
            bail!("disturbance filter: exp(A ts) of the linearised model is not finite");
        }
        let (n, l) = (x_scale.len(), y_scale.len());
        let a = Mat::from_fn(n, n, |i, j| ad[(i, j)] * x_scale[j] / x_scale[i]);
        let c = Mat::from_fn(l, n, |i, j| lin.c[(i, j)] * x_scale[j] / y_scale[i]);
        Ok(ContinuousDisturbanceFilter {
            gain: augmented_gain(&a, &c, tuning)?,
            model,
            ts,
            map,
            x_scale,
            y_scale,
            prior: None,
            u_prev: u0.to_vec(),
        })
    }
}

impl ContinuousDisturbanceFilter {
    /// Start at the filter's fixed point for a plant at rest with input `u0` and output `y0`:
    /// the model's steady state x_r at u0 (Newton on f(x, u0) = 0 from `x_start`, model
    /// coordinates, the step solved with the model's Jacobian, at most 30 steps, to a residual
    /// |f / s|_inf <= 1e-10 with s the state scale) and d = y0 - g(x_r, u0), so the first
    /// innovation is zero and a target computed with that d returns u0 when the set-point is
    /// y0.
    pub fn at_rest(mut self, x_start: &[f64], u0: &[f64], y0: &[f64]) -> Result<Self> {
        let d_nom = self.model.nominal().d;
        let lin = Linearizer::new(self.model.as_ref())?;
        let mut x = x_start.to_vec();
        let mut res = f64::INFINITY;
        for _ in 0..30 {
            let f = self.model.rhs_f64(&x, u0, &d_nom)?;
            res = f
                .iter()
                .zip(&self.x_scale)
                .map(|(v, s)| (v / s).abs())
                .fold(0.0, f64::max);
            if res <= 1e-10 {
                break;
            }
            let a = lin.at(&x, u0, &d_nom)?.a;
            let Some(dx) = a.lu().solve(&DVector::from_vec(f)) else {
                bail!("disturbance filter at rest: the model's Jacobian is singular");
            };
            for (xi, di) in x.iter_mut().zip(dx.iter()) {
                *xi -= di;
            }
        }
        if res.is_nan() || res > 1e-8 {
            bail!("disturbance filter at rest: no steady state of the model at u0 (residual {res:.1e})");
        }
        let g = self.model.output_f64(&x, u0, &d_nom)?;
        let d = y0.iter().zip(&g).map(|(a, b)| a - b).collect();
        self.prior = Some((x, d));
        self.u_prev = u0.to_vec();
        Ok(self)
    }
}

impl Estimator for ContinuousDisturbanceFilter {
    fn estimate(&mut self, x: &[f64], y: &[f64]) -> Vec<f64> {
        let (n, l) = (self.x_scale.len(), self.y_scale.len());
        let (xp, dp) = self
            .prior
            .clone()
            .unwrap_or_else(|| (self.map.map(x), vec![0.0; l]));
        let d_nom = self.model.nominal().d;
        // A model output that cannot be evaluated leaves the prior as the estimate.
        let Ok(g) = self.model.output_f64(&xp, &self.u_prev, &d_nom) else {
            return [xp, dp].concat();
        };
        let e = DVector::from_fn(l, |i, _| (y[i] - g[i] - dp[i]) / self.y_scale[i]);
        let corr = &self.gain * e;
        let mut out: Vec<f64> = (0..n).map(|i| xp[i] + self.x_scale[i] * corr[i]).collect();
        out.extend((0..l).map(|i| dp[i] + self.y_scale[i] * corr[n + i]));
        out
    }

    fn advance(&mut self, estimate: &[f64], _y: &[f64], u: &[f64]) {
        let n = self.x_scale.len();
        let mut x = estimate[..n].to_vec();
        let d = ConstantDisturbance(self.model.nominal().d);
        let ok = Simulator::new(self.model.as_ref(), OdeOptions::default())
            .map_err(anyhow::Error::from)
            .and_then(|mut sim| Ok(sim.advance(&mut x, u, 0.0, self.ts, &d)?));
        if ok.is_err() {
            // Keep the filtered state when the model cannot be simulated from it.
            x = estimate[..n].to_vec();
        }
        self.prior = Some((x, estimate[n..].to_vec()));
        self.u_prev = u.to_vec();
    }
}

/// The augmented filter of the subspace LTI model (its scaled coordinates; d physical).
pub struct LtiDisturbanceFilter {
    model: SubspaceModel,
    gain: Mat,
    x_pred: DVector<f64>,
    d_pred: Vec<f64>,
    u_prev: Vec<f64>,
}

impl LtiDisturbanceFilter {
    /// Started at the model's origin (its nominal steady state), d = 0, input `u0` before the
    /// start. Q_x = I, R = 0.01 I as [`super::kalman::SteadyKalmanFilter`], q_d = 1e-4
    /// ([`LtiDisturbanceFilter::TUNING`]).
    pub fn new(model: &SubspaceModel, u0: &[f64]) -> Result<Self> {
        Self::with_tuning(model, u0, Self::TUNING)
    }

    /// Q_x = I, q_d = 1e-4, R = 0.01 I (scaled coordinates). q_d measured on both plants
    /// (docs/performance.md P61, `cargo run --release --example offset_rows -- CACHE --plant
    /// P --models subspace --qd 1,1e-2,1e-4`, step-10 tracking offsets): q_d = 1 (disturbance
    /// gain near 1) makes the BSM1 loop from rest oscillate and grow (2.5e-3, the model's
    /// steady-state gains 3.3x too small, loop gain 1 - 3.3); 1e-2 holds it within 5.8e-5,
    /// 1e-4 within 3.2e-7; alkylation from its default start 4.9e-4 / 7.0e-4 / 8.4e-4, from
    /// rest below 3e-7 with each; the EMPC rows within 0.6 % of each other.
    pub const TUNING: DisturbanceTuning = DisturbanceTuning {
        q_x: 1.0,
        q_d: 1e-4,
        r: 1e-2,
    };

    /// [`LtiDisturbanceFilter::new`] with other covariances.
    pub fn with_tuning(
        model: &SubspaceModel,
        u0: &[f64],
        tuning: DisturbanceTuning,
    ) -> Result<Self> {
        Ok(LtiDisturbanceFilter {
            gain: augmented_gain(&model.lti.a, &model.lti.c, tuning)?,
            x_pred: DVector::zeros(model.lti.order()),
            d_pred: vec![0.0; model.y_ref.len()],
            u_prev: u0.to_vec(),
            model: model.clone(),
        })
    }

    fn scaled_u(&self, u: &[f64]) -> DVector<f64> {
        let m = &self.model;
        DVector::from_fn(u.len(), |j, _| (u[j] - m.u_ref[j]) / m.u_scale[j])
    }
}

impl LtiDisturbanceFilter {
    /// Start at the filter's fixed point for a plant at rest with input `u0` and output `y0`:
    /// x_r = (I - A)^-1 B u0 (scaled) and d = y0 - y_ref - y_scale (C x_r + D u0).
    pub fn at_rest(mut self, u0: &[f64], y0: &[f64]) -> Result<Self> {
        let m = &self.model;
        let n = m.lti.order();
        let us = self.scaled_u(u0);
        let Some(x) = (Mat::identity(n, n) - &m.lti.a)
            .lu()
            .solve(&(&m.lti.b * &us))
        else {
            bail!("disturbance filter at rest: I - A of the subspace model is singular");
        };
        let y = &m.lti.c * &x + &m.lti.d * &us;
        self.d_pred = (0..y0.len())
            .map(|i| y0[i] - m.y_ref[i] - m.y_scale[i] * y[i])
            .collect();
        self.x_pred = x;
        self.u_prev = u0.to_vec();
        Ok(self)
    }
}

impl Estimator for LtiDisturbanceFilter {
    fn estimate(&mut self, _x: &[f64], y: &[f64]) -> Vec<f64> {
        let m = &self.model;
        let (n, l) = (m.lti.order(), y.len());
        let yhat = &m.lti.c * &self.x_pred + &m.lti.d * self.scaled_u(&self.u_prev);
        let e = DVector::from_fn(l, |i, _| {
            (y[i] - m.y_ref[i] - self.d_pred[i]) / m.y_scale[i] - yhat[i]
        });
        let corr = &self.gain * e;
        let mut out: Vec<f64> = (0..n).map(|i| self.x_pred[i] + corr[i]).collect();
        out.extend((0..l).map(|i| self.d_pred[i] + m.y_scale[i] * corr[n + i]));
        out
    }

    fn advance(&mut self, estimate: &[f64], _y: &[f64], u: &[f64]) {
        let n = self.model.lti.order();
        let us = self.scaled_u(u);
        self.x_pred =
            &self.model.lti.a * DVector::from_column_slice(&estimate[..n]) + &self.model.lti.b * us;
        self.d_pred = estimate[n..].to_vec();
        self.u_prev = u.to_vec();
    }
}

/// The NN predictor's past window with one output disturbance per predicted step.
///
/// One d constant over the horizon cannot make a multi-step predictor offset-free: its own
/// j-step predictions from a window at rest differ per j (docs/performance.md P55). So d_j
/// is estimated from the j-step prediction errors, j = 1..N_f:
///
/// ```text
/// yhat_j(k) = NN_j(window at k - j, the inputs applied at k - j..k - 1, u_{k-1} held after)
/// e_j(k)    = y_k - yhat_j(k) - d_j(k-1),   d_j(k) = d_j(k-1) + K e_j(k)   (scaled outputs)
/// ```
///
/// with K the steady-state gain of the pure random-walk filter (A = C = I, n = 0) of the
/// other families' tuning ([`DisturbanceTuning::default`]: 0.62), the same gain for every j.
/// Prediction j at time k is then NN_j(window at k, planned inputs) + d_j(k). With the input
/// held and the plant at rest every window is the same, so each d_j settles at y - NN_j(rest)
/// and every predicted step equals the measurement: the rest is a fixed point of the closed
/// loop with the input held, whatever the NN's own drift at rest.
///
/// History: before the start the plant is taken to have been at rest at (`u0`, `y0`), as
/// [`super::estimator::PastWindow`] does. From the model's start ([`PerStepDisturbanceFilter::new`], d = 0)
/// the j-step prediction error exists once j samples were measured (k >= j); until then d_j
/// takes the error of the largest available j (d_k's, k >= 1) and at k = 0 no error is used
/// (d stays 0). From rest ([`PerStepDisturbanceFilter::at_rest`]) the rest before the start
/// is the plant's history, so every j is available from k = 0 and d_j starts at its fixed
/// point.
pub struct PerStepDisturbanceFilter {
    model: NnPredictor,
    gain: Mat,
    /// Applied inputs and measured outputs, oldest first; the first `pad` samples are the rest
    /// before the start.
    u_hist: Vec<Vec<f64>>,
    y_hist: Vec<Vec<f64>>,
    pad: usize,
    /// Whether the rest before the start counts as measured history (the at-rest start).
    rest_history: bool,
    /// d_1..d_Nf of the last step (the prior of this one), Nf blocks of ny.
    d_pred: Vec<f64>,
}

impl PerStepDisturbanceFilter {
    /// The window at rest at (`u0`, `y0`) before the start, d = 0.
    pub fn new(
        model: &NnPredictor,
        u0: &[f64],
        y0: &[f64],
        tuning: DisturbanceTuning,
    ) -> Result<Self> {
        let w = model.window;
        if u0.len() != w.nu || y0.len() != w.ny {
            bail!(
                "per-step disturbance filter: the NN takes {} inputs and {} outputs, got {} and {}",
                w.nu,
                w.ny,
                u0.len(),
                y0.len()
            );
        }
        let l = y0.len();
        let pad = w.n_past + w.n_future;
        Ok(PerStepDisturbanceFilter {
            model: model.clone(),
            gain: augmented_gain(&Mat::zeros(0, 0), &Mat::zeros(l, 0), tuning)?,
            u_hist: vec![u0.to_vec(); pad],
            y_hist: vec![y0.to_vec(); pad],
            pad,
            rest_history: false,
            d_pred: vec![0.0; l * w.n_future],
        })
    }

    /// Start at the filter's fixed point for a plant at rest with input `u0` and output `y0`
    /// (the window of [`PerStepDisturbanceFilter::new`] with the same values): d_j = y0 -
    /// NN_j(rest window, u0 held) for every j, and the rest counts as history, so the first
    /// innovations are zero.
    pub fn at_rest(mut self, u0: &[f64], y0: &[f64]) -> Self {
        let w = self.model.window;
        let mut f = Vec::with_capacity(w.n_inputs());
        for _ in 0..w.n_past {
            f.extend_from_slice(u0);
            f.extend_from_slice(y0);
        }
        for _ in 1..w.n_future {
            f.extend_from_slice(u0);
        }
        let pred = self.model.predict(&f);
        self.d_pred = (0..pred.len()).map(|i| y0[i % w.ny] - pred[i]).collect();
        self.rest_history = true;
        self
    }

    /// The j-step prediction (j >= 1) of the output at the current time k = (samples
    /// recorded) from the window at k - j with the recorded inputs, the last one held after
    /// k - 1.
    pub fn j_step_prediction(&self, j: usize) -> Vec<f64> {
        let w = self.model.window;
        let k = self.u_hist.len();
        let m = k - j;
        let mut f = Vec::with_capacity(w.n_inputs());
        for t in m + 1 - w.n_past..=m {
            f.extend_from_slice(&self.u_hist[t]);
            f.extend_from_slice(&self.y_hist[t]);
        }
        for t in m + 1..m + w.n_future {
            f.extend_from_slice(&self.u_hist[t.min(k - 1)]);
        }
        let pred = self.model.predict(&f);
        pred[(j - 1) * w.ny..j * w.ny].to_vec()
    }

    /// The raw per-step disturbances y - yhat_j at the current time for the j available
    /// (module rule above), Nf blocks; None when no j is available.
    pub fn raw_disturbances(&self, y: &[f64]) -> Option<Vec<f64>> {
        let w = self.model.window;
        let measured = self.u_hist.len() - self.pad;
        let avail = if self.rest_history {
            w.n_future
        } else {
            measured.min(w.n_future)
        };
        if avail == 0 {
            return None;
        }
        let mut raw = Vec::with_capacity(w.ny * w.n_future);
        let mut last = vec![];
        for j in 1..=w.n_future {
            if j <= avail {
                last = self
                    .j_step_prediction(j)
                    .iter()
                    .zip(y)
                    .map(|(p, v)| v - p)
                    .collect();
            }
            raw.extend_from_slice(&last);
        }
        Some(raw)
    }
}

impl Estimator for PerStepDisturbanceFilter {
    /// [window at k; d_1(k); ...; d_Nf(k)].
    fn estimate(&mut self, _x: &[f64], y: &[f64]) -> Vec<f64> {
        let w = self.model.window;
        let l = y.len();
        let k = self.u_hist.len();
        let mut p = Vec::with_capacity(w.n_past * (w.nu + l) + l * (w.n_future + 1));
        for t in k + 1 - w.n_past..k {
            p.extend_from_slice(&self.u_hist[t]);
            p.extend_from_slice(&self.y_hist[t]);
        }
        p.extend_from_slice(y);
        match self.raw_disturbances(y) {
            None => p.extend_from_slice(&self.d_pred),
            Some(raw) => {
                let scale = output_scale(y);
                for (b, chunk) in raw.chunks(l).enumerate() {
                    let dp = &self.d_pred[b * l..(b + 1) * l];
                    let e = DVector::from_fn(l, |i, _| (chunk[i] - dp[i]) / scale[i]);
                    let corr = &self.gain * e;
                    p.extend((0..l).map(|i| dp[i] + scale[i] * corr[i]));
                }
            }
        }
        p
    }

    fn advance(&mut self, estimate: &[f64], y: &[f64], u: &[f64]) {
        let nd = self.d_pred.len();
        self.d_pred = estimate[estimate.len() - nd..].to_vec();
        self.u_hist.push(u.to_vec());
        self.y_hist.push(y.to_vec());
    }
}

/// How the output disturbance enters a model's prediction, as the results record it
/// (`estimator_detail`): "per-step" for the NN (d_1..d_Nf, [`PerStepDisturbanceFilter`]),
/// "constant" (one d over the horizon) for the other models; None without the estimator.
pub fn estimator_detail(
    kind: EstimatorKind,
    surrogate: Option<&super::Surrogate>,
) -> Option<&'static str> {
    match (kind, surrogate) {
        (EstimatorKind::None, _) => None,
        (EstimatorKind::OutputDisturbance, Some(super::Surrogate::Nn(_))) => Some("per-step"),
        (EstimatorKind::OutputDisturbance, _) => Some("constant"),
    }
}

/// The disturbance-augmented filter of a fitted surrogate: TPWL and POD-TPWL linearised at
/// (`x_lin` in model coordinates, `u_lin`), the subspace model, the NN's window (at rest with
/// `u0`, `y0` before the start); `u0` is the input applied before the start.
pub fn estimator_for(
    s: &super::Surrogate,
    ts: f64,
    x_lin: &[f64],
    u_lin: &[f64],
    u0: &[f64],
    y0: &[f64],
) -> Result<Box<dyn Estimator>> {
    filter_for(s, ts, x_lin, u_lin, u0, y0, false)
}

/// [`estimator_for`] started at the filter's fixed point for a plant at rest with input `u0`
/// (the model's input, as the closed loop holds it before its first step) and output `y0`;
/// `x_lin` also starts the search for the TPWL/POD-TPWL steady state.
pub fn estimator_at_rest_for(
    s: &super::Surrogate,
    ts: f64,
    x_lin: &[f64],
    u_lin: &[f64],
    u0: &[f64],
    y0: &[f64],
) -> Result<Box<dyn Estimator>> {
    filter_for(s, ts, x_lin, u_lin, u0, y0, true)
}

/// The filter at its fixed point for the plant at rest with input `u0` and output `y0` for
/// either kind of prediction model: a fitted surrogate ([`estimator_at_rest_for`], `x_lin` its
/// state guess in model coordinates) or, with `surrogate` None, the continuous model
/// `original` (the plant's NLP variant; the steady-state search starts at `x_lin`, the plant
/// state).
pub fn at_rest_for_model(
    surrogate: Option<&super::Surrogate>,
    original: impl FnOnce() -> Result<Box<dyn DynPlant>>,
    ts: f64,
    x_lin: &[f64],
    u0: &[f64],
    y0: &[f64],
) -> Result<Box<dyn Estimator>> {
    match surrogate {
        Some(s) => estimator_at_rest_for(s, ts, x_lin, u0, u0, y0),
        None => Ok(Box::new(
            ContinuousDisturbanceFilter::new(
                original()?,
                StateMap::Identity,
                ts,
                x_lin,
                u0,
                u0,
                DisturbanceTuning::default(),
            )?
            .at_rest(x_lin, u0, y0)?,
        )),
    }
}

/// Both starts of [`estimator_for`] and [`estimator_at_rest_for`].
fn filter_for(
    s: &super::Surrogate,
    ts: f64,
    x_lin: &[f64],
    u_lin: &[f64],
    u0: &[f64],
    y0: &[f64],
    at_rest: bool,
) -> Result<Box<dyn Estimator>> {
    use super::Surrogate;
    let t = DisturbanceTuning::default();
    let continuous = |model: Box<dyn DynPlant>, map: StateMap| -> Result<Box<dyn Estimator>> {
        let f = ContinuousDisturbanceFilter::new(model, map, ts, x_lin, u_lin, u0, t)?;
        Ok(Box::new(if at_rest {
            f.at_rest(x_lin, u0, y0)?
        } else {
            f
        }))
    };
    Ok(match s {
        Surrogate::Tpwl(m) => continuous(Box::new(m.clone()), StateMap::Identity)?,
        Surrogate::PodTpwl(m) => continuous(Box::new(m.clone()), StateMap::Pod(m.basis.clone()))?,
        Surrogate::Subspace(m) => {
            let f = LtiDisturbanceFilter::new(&m.model, &s.nominal_input(u0))?;
            Box::new(if at_rest {
                f.at_rest(&s.nominal_input(u0), y0)?
            } else {
                f
            })
        }
        Surrogate::Nn(m) => {
            let f = PerStepDisturbanceFilter::new(&m.model, &s.nominal_input(u0), y0, t)?;
            Box::new(if at_rest {
                f.at_rest(&s.nominal_input(u0), y0)
            } else {
                f
            })
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surrogate::linalg::from_rows;

    /// Scalar pure disturbance (n = 0, A = C = 1): P solves P^2 / (P + r) = q_d, so
    /// P = (q_d + sqrt(q_d^2 + 4 q_d r)) / 2 and K = P / (P + r) (hand computation).
    #[test]
    fn pure_disturbance_gain_matches_the_closed_form() {
        let t = DisturbanceTuning::default();
        let k = augmented_gain(&Mat::zeros(0, 0), &Mat::zeros(1, 0), t).unwrap();
        let p = (t.q_d + (t.q_d * t.q_d + 4.0 * t.q_d * t.r).sqrt()) / 2.0;
        assert!((k[(0, 0)] - p / (p + t.r)).abs() < 1e-12, "{k}");
    }

    /// The filter on a known stable LTI model fed by that model plus a constant output offset
    /// converges: d^ -> the offset and the output error -> 0 (independent route: the plant).
    #[test]
    fn augmented_filter_recovers_a_constant_output_offset() {
        let a = from_rows(&[vec![0.8, 0.1], vec![0.0, 0.5]]).unwrap();
        let c = from_rows(&[vec![1.0, 0.0]]).unwrap();
        let k = augmented_gain(&a, &c, DisturbanceTuning::default()).unwrap();
        // Plant: same model, true output offset 0.3; filter started at zero.
        let (mut x, offset) = (DVector::from_vec(vec![0.4, -0.2]), 0.3);
        let mut xa = DVector::zeros(3);
        for _ in 0..200 {
            let y = (&c * &x)[0] + offset;
            let e = y - (c[(0, 0)] * xa[0] + c[(0, 1)] * xa[1] + xa[2]);
            xa += &k * DVector::from_element(1, e);
            // time update
            let xf = DVector::from_vec(vec![xa[0], xa[1]]);
            let xn = &a * xf;
            xa = DVector::from_vec(vec![xn[0], xn[1], xa[2]]);
            x = &a * x;
        }
        assert!((xa[2] - offset).abs() < 1e-9, "d^ = {}", xa[2]);
    }

    /// The LTI filter started at rest at u0: x_r = (I - A)^-1 B u0 and d = y0 - y(x_r, u0), so
    /// its first estimate is (x_r, d) unchanged (zero innovation). Hand computation for
    /// A = diag(0.5, 0.8), B = (1, 2)^T, C = (1, 1), D = 0.1, u0 scaled 1: x_r = (2, 10),
    /// y = 12.1 scaled; y_ref 5, y_scale 2, y0 = 30: d = 30 - 5 - 24.2 = 0.8.
    #[test]
    fn lti_filter_at_rest_starts_at_its_fixed_point() {
        use crate::surrogate::subspace::{IdOptions, Lti, SubspaceModel};
        let model = SubspaceModel {
            lti: Lti {
                a: from_rows(&[vec![0.5, 0.0], vec![0.0, 0.8]]).unwrap(),
                b: from_rows(&[vec![1.0], vec![2.0]]).unwrap(),
                c: from_rows(&[vec![1.0, 1.0]]).unwrap(),
                d: from_rows(&[vec![0.1]]).unwrap(),
                singular_values: vec![],
                stabilized: false,
            },
            block_rows: 2,
            u_ref: vec![3.0],
            u_scale: vec![0.5],
            y_ref: vec![5.0],
            y_scale: vec![2.0],
            id_options: IdOptions::default(),
        };
        let mut f = LtiDisturbanceFilter::new(&model, &[3.0])
            .unwrap()
            .at_rest(&[3.5], &[30.0])
            .unwrap();
        let est = f.estimate(&[], &[30.0]);
        let want = [2.0, 10.0, 0.8];
        for (g, w) in est.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{est:?}");
        }
    }

    /// A linear "network" (one output layer, unit scalings) whose predictions are hand
    /// computable: window n_past = 2, n_future = 3, one input, one output, features
    /// [u_{m-1}, y_{m-1}, u_m, y_m, u_{m+1}, u_{m+2}], output j = W_j . f + b_j.
    fn linear_nn() -> NnPredictor {
        use crate::surrogate::nn::{Activation, Layer, TrainOptions, Window};
        let w = from_rows(&[
            vec![0.1, 0.2, 0.3, 0.5, -0.1, 0.05],
            vec![0.05, 0.1, 0.4, 0.6, 0.2, -0.1],
            vec![-0.2, 0.3, 0.1, 0.9, 0.3, 0.2],
        ])
        .unwrap();
        NnPredictor {
            window: Window {
                n_past: 2,
                n_future: 3,
                nu: 1,
                ny: 1,
            },
            activation: Activation::Sigmoid,
            layers: vec![Layer {
                w,
                b: vec![0.5, -0.3, 1.1],
            }],
            in_min: vec![-1.0; 6],
            in_max: vec![1.0; 6],
            out_min: vec![-1.0; 3],
            out_max: vec![1.0; 3],
            train_loss: 0.0,
            holdout_loss: 0.0,
            epochs: 0,
            options: TrainOptions {
                hidden: vec![],
                activation: Activation::Sigmoid,
                seed: 0,
                max_epochs: 0,
                batch: 1,
                learning_rate: 0.0,
                patience: 0,
                holdout: 0.0,
            },
        }
    }

    /// Hand computation of the linear NN's output j (1-based) on features f.
    fn hand(j: usize, f: [f64; 6]) -> f64 {
        let nn = linear_nn();
        let l = &nn.layers[0];
        (0..6).map(|i| l.w[(j - 1, i)] * f[i]).sum::<f64>() + l.b[j - 1]
    }

    /// At rest at (u0, y0) = (0.4, 2.0) every d_j is y0 minus the j-step prediction of the
    /// rest window with u0 held: hand computation with f = (0.4, 2, 0.4, 2, 0.4, 0.4); the
    /// first estimate (the same measurement) keeps them (zero innovation) and the window part
    /// is [u0, y0, y0].
    #[test]
    fn per_step_filter_at_rest_takes_the_measurement_minus_each_j_step_prediction() {
        let (u0, y0) = (0.4, 2.0);
        let mut f =
            PerStepDisturbanceFilter::new(&linear_nn(), &[u0], &[y0], DisturbanceTuning::default())
                .unwrap()
                .at_rest(&[u0], &[y0]);
        let est = f.estimate(&[], &[y0]);
        assert_eq!(est.len(), 3 + 3);
        assert_eq!(&est[..3], &[u0, y0, y0]);
        for j in 1..=3 {
            let want = y0 - hand(j, [u0, y0, u0, y0, u0, u0]);
            assert!((est[2 + j] - want).abs() < 1e-12, "d_{j}: {est:?}");
        }
        // Prediction j + d_j at the rest window with u0 held equals the measurement.
        let feat = [u0, y0, u0, y0, u0, u0];
        let pred = linear_nn().predict(&feat);
        for j in 0..3 {
            assert!((pred[j] + est[3 + j] - y0).abs() < 1e-12);
        }
    }

    /// From the model's start (d = 0) with inputs 0.4 (before), 1.0, -0.5, 0.3 applied at
    /// steps 0, 1, 2 and outputs 2.0, 2.2, 1.7, 2.5 measured at steps 0..3: each step's
    /// estimate is d_j(k) = d_j(k-1) + K (y_k - yhat_j(k) - d_j(k-1)) with K = P / (P + r),
    /// P = (q_d + sqrt(q_d^2 + 4 q_d r)) / 2 (the scalar pure-disturbance filter), yhat_j(k)
    /// the hand-computed j-step prediction from the window at k - j (the rest before the
    /// start, the applied inputs, the last input held after k - 1), the largest available j
    /// for j > k, and no correction at k = 0.
    #[test]
    fn per_step_filter_follows_the_j_step_prediction_errors() {
        let t = DisturbanceTuning::default();
        let p = (t.q_d + (t.q_d * t.q_d + 4.0 * t.q_d * t.r).sqrt()) / 2.0;
        let gain = p / (p + t.r);
        let u = [0.4, 1.0, -0.5, 0.3];
        let y = [2.0, 2.2, 1.7, 2.5];
        // Time index t >= -2: u(t) = u[t + 1] for t <= 2 (u(-1) and earlier 0.4), y(t) = y[t]
        // for t >= 0 (y0 before); inputs after k - 1 held at u(k - 1).
        let uu = |t: i64, k: i64| -> f64 {
            let t = t.min(k - 1);
            if t < 0 {
                u[0]
            } else {
                u[t as usize + 1]
            }
        };
        let yy = |t: i64| -> f64 {
            if t < 0 {
                y[0]
            } else {
                y[t as usize]
            }
        };
        let mut f = PerStepDisturbanceFilter::new(&linear_nn(), &[u[0]], &[y[0]], t).unwrap();
        let mut d_prev = [0.0; 3];
        for k in 0..4i64 {
            let est = f.estimate(&[], &[y[k as usize]]);
            let mut raw_last = None;
            for j in 1..=3i64 {
                let want = if k == 0 {
                    0.0
                } else {
                    let jj = j.min(k);
                    let m = k - jj;
                    let feat = [
                        uu(m - 1, k),
                        yy(m - 1),
                        uu(m, k),
                        yy(m),
                        uu(m + 1, k),
                        uu(m + 2, k),
                    ];
                    let raw = y[k as usize] - hand(jj as usize, feat);
                    raw_last = Some(raw);
                    d_prev[j as usize - 1] + gain * (raw - d_prev[j as usize - 1])
                };
                let got = est[2 + j as usize];
                assert!((got - want).abs() < 1e-12, "k {k} d_{j}: {got} vs {want}");
            }
            if k >= 1 {
                assert!(raw_last.is_some());
            }
            d_prev = [est[3], est[4], est[5]];
            if k < 3 {
                f.advance(&est, &[y[k as usize]], &[u[k as usize + 1]]);
            }
        }
    }

    #[test]
    fn unknown_estimator_start_is_a_one_line_error() {
        let e = EstimatorStart::parse("settled").unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown estimator start 'settled'; valid estimator starts: model, rest"
        );
        assert_eq!(EstimatorStart::parse("rest").unwrap(), EstimatorStart::Rest);
        assert_eq!(EstimatorStart::default().name(), "model");
    }

    #[test]
    fn unknown_estimator_is_a_one_line_error() {
        let e = EstimatorKind::parse("kalman").unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown estimator 'kalman'; valid estimators: none, output-disturbance"
        );
        assert_eq!(
            EstimatorKind::parse("output-disturbance").unwrap(),
            EstimatorKind::OutputDisturbance
        );
    }
}
