//! The prediction over a horizon of N sampling intervals, for every model family, as CasADi SX
//! expressions of one decision vector w and one parameter vector p:
//!
//! - continuous models (original plants in their smooth NLP variant, TPWL, POD-TPWL): Radau
//!   collocation ([`super::collocation`]), w blocks [u~_k, Z~_k1..Z~_kd], x_{k+1} = Z_kd,
//!   p = x_0; scalar SX graphs, except for models made of dense blended affine pieces
//!   (POD-TPWL, see [`NlpModel::affine_pieces`]), transcribed with matrix-valued MX operations;
//!   the weights of several pieces lifted by default ([`WeightForm`]): every collocation point
//!   then carries its relative distances after its state, Z~_kj = [x~, c rho];
//! - the subspace LTI model, condensed by default ([`LtiForm`]): w blocks [u~_k], the states
//!   eliminated by x_{k+1} = A x_k + B u_k inside the expressions; or sparse: w blocks
//!   [u~_k, x_{k+1}] with the dynamics as equality constraints; p = the state estimate x_0;
//! - the multi-step NN: w blocks [u~_k], y_1..y_N = NN(past window, u_0..u_{N-1}) in one call,
//!   p = the past window (u and y of the last N_past samples, without u_0) and y_0; lifted
//!   ([`NnForm`]), w ends with the hidden layers' pre-activations after the blocks, defined by
//!   equality constraints; a large inline network is an MX graph of matrix products
//!   ([`Transcription`], [`NN_MX_MIN_WEIGHTS`]).
//!
//! Inputs are scaled u = u_scale .* u~ (u_scale = largest |bound|); states by
//! [`super::state_scale`]. Every w has the same block structure (a block per interval, then the
//! lifted NN's variables if any), which the closed loop uses to shift the previous solution for
//! the warm start ([`Horizon::blocked_lengths`], [`Horizon::complete`]).
//!
//! Layout: this file holds the [`Horizon`] and its assembly; `horizon/continuous.rs` the
//! collocation of continuous models (scalar and blended-affine), `horizon/lti.rs` the LTI
//! horizon, `horizon/nn.rs` the NN horizon, `horizon/forms.rs` the transcription choices.
use anyhow::{bail, Result};
use casadi_ffi::{Expr, Mx, Sx};
use models::{DynPlant, PlantFunctions};

use super::state_scale;
use crate::surrogate::linalg::{mul_vec, Mat};
use crate::surrogate::tpwl::AffinePieces;
use crate::surrogate::{NnSurrogate, SubspaceSurrogate};

mod continuous;
mod forms;
mod lti;
mod nn;
mod single_piece;
mod warm;
pub use continuous::disturbance_slot_times;
use continuous::{affine_horizon, collocation_horizon, collocation_symbolic, state_lower_bounds};
pub use forms::*;
use lti::lti_symbolic;
pub use single_piece::IntervalMap;
pub use warm::{WarmSimulation, WarmSimulator, WarmStates, MAX_NEWTON, NEWTON_TOL};

/// A continuous-time model as the NLP sees it.
pub trait NlpModel: DynPlant {
    /// The model as blended affine pieces, when it is one (TPWL, POD-TPWL).
    fn affine_pieces(&self) -> Option<AffinePieces> {
        None
    }
    /// The variant for NLPs that take a dynamic disturbance over the horizon as parameters,
    /// when it differs (BSM1's smooth settler: [`models::bsm1::SettlerSmoothing::forecast`]).
    fn for_forecast(&self) -> Option<Box<dyn NlpModel>> {
        None
    }
}

impl NlpModel for models::Alkylation {}
impl NlpModel for models::Bsm1 {
    fn for_forecast(&self) -> Option<Box<dyn NlpModel>> {
        self.smoothing.map(|_| -> Box<dyn NlpModel> {
            Box::new(models::Bsm1 {
                smoothing: Some(models::bsm1::SettlerSmoothing::forecast()),
                econ: self.econ,
            })
        })
    }
}

impl NlpModel for crate::surrogate::tpwl::Tpwl {
    fn affine_pieces(&self) -> Option<AffinePieces> {
        Some(self.affine_pieces())
    }
}

impl NlpModel for crate::surrogate::pod::PodTpwl {
    fn affine_pieces(&self) -> Option<AffinePieces> {
        Some(self.affine_pieces())
    }
}

/// Lifted relative distances of a blended-affine model: rho = L x + l0 at every collocation
/// point, carried in w as `sharpness * rho` after the point's scaled state, and with `weights`
/// the softmax weights of rho after them.
#[derive(Debug, Clone)]
pub struct Lift {
    pub l: Mat,
    pub l0: Vec<f64>,
    pub sharpness: f64,
    pub weights: bool,
}

impl Lift {
    fn of(pc: &AffinePieces, weights: bool) -> Self {
        let (l, l0) = pc.relative_distances();
        Lift {
            l,
            l0,
            sharpness: pc.sharpness,
            weights,
        }
    }

    /// The number of pieces.
    fn pieces(&self) -> usize {
        self.l0.len()
    }

    /// The lifted values per collocation point.
    fn len(&self) -> usize {
        self.pieces() * if self.weights { 2 } else { 1 }
    }

    /// The w entries of the lifted values at state x: sharpness * (L x + l0), then the weights.
    fn values(&self, x: &[f64]) -> Vec<f64> {
        let lx = mul_vec(&self.l, x);
        let rho: Vec<f64> = (0..self.pieces()).map(|i| lx[i] + self.l0[i]).collect();
        let mut v: Vec<f64> = rho.iter().map(|r| self.sharpness * r).collect();
        if self.weights {
            v.extend(crate::surrogate::tpwl::weights_of(
                &rho,
                self.pieces(),
                self.sharpness,
            ));
        }
        v
    }

    /// (L, l0) as constants of the expression type `E`.
    fn constants<E: Expr>(&self) -> Result<(E, E)> {
        Ok((
            E::from_dense(self.l.nrows(), self.l.ncols(), self.l.as_slice())?,
            E::column(&self.l0),
        ))
    }
}

/// The model a controller predicts with.
pub enum PredictionModel {
    /// A continuous-time model; `bounded` adds x >= 0 bounds (original plants).
    Continuous {
        model: Box<dyn NlpModel>,
        bounded: bool,
    },
    Lti(SubspaceSurrogate),
    Nn(NnSurrogate),
}

/// The prediction model of a fitted surrogate: TPWL and POD-TPWL continuous (unbounded
/// states), the subspace model LTI, the NN multi-step.
impl From<crate::surrogate::Surrogate> for PredictionModel {
    fn from(s: crate::surrogate::Surrogate) -> Self {
        use crate::surrogate::Surrogate;
        match s {
            Surrogate::Tpwl(t) => PredictionModel::Continuous {
                model: Box::new(t),
                bounded: false,
            },
            Surrogate::PodTpwl(p) => PredictionModel::Continuous {
                model: Box::new(p),
                bounded: false,
            },
            Surrogate::Subspace(m) => PredictionModel::Lti(m),
            Surrogate::Nn(m) => PredictionModel::Nn(m),
        }
    }
}

impl PredictionModel {
    /// The model's input for the estimator from the applied input `u` and the disturbance `d`
    /// at the step's start: [u; d_c] for a discrete-time influent-input model, u otherwise.
    pub fn estimator_input(&self, u: &[f64], d: &[f64]) -> Vec<f64> {
        let inf = match self {
            PredictionModel::Lti(m) => m.influent.as_ref(),
            PredictionModel::Nn(m) => m.influent.as_ref(),
            PredictionModel::Continuous { .. } => None,
        };
        match inf {
            Some(i) if d.len() == i.d_nominal.len() => i.extend(u, d),
            Some(i) => i.extend_nominal(u),
            None => u.to_vec(),
        }
    }

    pub fn name(&self) -> String {
        match self {
            PredictionModel::Continuous { model, .. } => model.name().to_string(),
            PredictionModel::Lti(m) => m.name.clone(),
            PredictionModel::Nn(m) => m.name.clone(),
        }
    }
}

/// The condensed horizon of a single-piece TPWL/POD-TPWL model ([`single_piece`]): w = the
/// scaled inputs, p laid out as in the sparse collocation form, no constraints; MX graphs from
/// [`LTI_MX_ORDER`] states (the condensed map is dense), SX below.
fn condensed_single_piece(
    pc: &AffinePieces,
    (n, ts, degree): (usize, f64, usize),
    disturbance: bool,
    u_scale: Vec<f64>,
    (u_lo, u_hi): (&[f64], &[f64]),
) -> Result<Horizon> {
    let map = IntervalMap::of(pc, ts, degree)?;
    let nx = map.phi.nrows();
    let nd = if disturbance { pc.nd } else { 0 };
    let dims = (n, degree);
    let (expr, ny, np) = if nx >= LTI_MX_ORDER {
        let s = single_piece::condensed_symbolic::<Mx>(pc, &map, dims, nd, &u_scale)?;
        let (ny, np) = (s.y[0].rows(), s.p.rows());
        (HorizonExpr::Mx(s), ny, np)
    } else {
        let s = single_piece::condensed_symbolic::<Sx>(pc, &map, dims, nd, &u_scale)?;
        let (ny, np) = (s.y[0].rows(), s.p.rows());
        (HorizonExpr::Sx(s), ny, np)
    };
    let nu = u_scale.len();
    Ok(Horizon {
        expr,
        nw: n * nu,
        ng: 0,
        ny,
        lbw: u_lo.repeat(n),
        ubw: u_hi.repeat(n),
        block: nu,
        n,
        u_scale,
        state_scale: vec![],
        states_per_block: 0,
        np,
        affine: true,
        lift: None,
        nn_lift: None,
        disturbance: (nd > 0).then(|| DisturbanceSlots {
            nd,
            times: disturbance_slot_times(n, ts, degree),
        }),
    })
}

/// The symbolic part of a horizon in one expression type.
pub struct Symbolic<E: Expr> {
    pub w: E,
    pub p: E,
    /// Physical inputs u_0..u_{N-1}.
    pub u: Vec<E>,
    /// Physical outputs y_0..y_N.
    pub y: Vec<E>,
    /// Dynamics residuals (= 0), already scaled.
    pub g: E,
}

/// SX (scalar graphs: the original plants, the subspace model, small or lifted NNs) or MX
/// (matrix-valued graphs: dense TPWL and POD-TPWL pieces, see [`AffinePieces`], and large
/// inline NNs; [`Transcription`]).
pub enum HorizonExpr {
    Sx(Symbolic<Sx>),
    Mx(Symbolic<Mx>),
}

impl HorizonExpr {
    /// `[w, p] -> [g, y_0..y_N stacked]` as one Function (tests and cross-checks).
    pub fn function(&self) -> Result<casadi_ffi::Function> {
        fn make<E: Expr>(s: &Symbolic<E>) -> Result<casadi_ffi::Function> {
            let y = E::vertcat(&s.y)?;
            Ok(casadi_ffi::Function::new(
                "horizon",
                &[("w", &s.w), ("p", &s.p)],
                &[("g", &s.g), ("y", &y)],
            )?)
        }
        match self {
            HorizonExpr::Sx(s) => make(s),
            HorizonExpr::Mx(s) => make(s),
        }
    }
}

/// The symbolic horizon and its numeric bounds.
pub struct Horizon {
    pub expr: HorizonExpr,
    /// Number of decision variables in w, of dynamics residuals in g, of outputs per step.
    pub nw: usize,
    pub ng: usize,
    pub ny: usize,
    pub lbw: Vec<f64>,
    pub ubw: Vec<f64>,
    /// Length of one interval's block in w (the blocks are contiguous, interval 0 first).
    pub block: usize,
    pub n: usize,
    pub u_scale: Vec<f64>,
    /// Scale of the predicted states inside each block after the input (for initial guesses).
    pub state_scale: Vec<f64>,
    /// Length of the per-interval state part of a block (0 for the NN and the condensed LTI).
    pub states_per_block: usize,
    pub np: usize,
    /// True when g and every y are affine in w (the LTI model): the constraint Jacobian is
    /// constant, and so is the Hessian of a quadratic objective.
    pub affine: bool,
    /// The lifted relative distances carried at every collocation point after its state
    /// ([`WeightForm::Lifted`]), if any.
    pub lift: Option<Lift>,
    /// The lifted NN ([`NnForm::Lifted`]): `[w, p] -> z`, the values of the hidden
    /// pre-activations carried in w after the input blocks, at the inputs of w and the past
    /// window p (see [`Horizon::complete`]).
    pub nn_lift: Option<casadi_ffi::Function>,
    /// The disturbance as parameters after the initial condition ([`Forms::disturbance`]):
    /// `nd` values per slot at `times` relative to the horizon's start, so
    /// np = nx + nd * times.len(); `None`: the model's nominal disturbance is built in.
    pub disturbance: Option<DisturbanceSlots>,
}

/// The disturbance slots of a horizon (see [`Horizon::disturbance`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DisturbanceSlots {
    pub nd: usize,
    pub times: Vec<f64>,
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
        Self::build_with(model, n, ts, degree, u_bounds, Forms::default())
    }

    /// [`Horizon::build`] with chosen transcriptions of blended-affine models, their weights and
    /// the LTI model.
    pub fn build_with(
        model: &PredictionModel,
        n: usize,
        ts: f64,
        degree: usize,
        u_bounds: &(Vec<f64>, Vec<f64>),
        forms: Forms,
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
                if degree == 0 || degree > 4 {
                    bail!("Radau degree must be in 1..=4, got {degree}");
                }
                let use_mx = |p: &AffinePieces| match forms.transcription {
                    Transcription::Auto => {
                        p.density() >= MX_DENSITY
                            && p.len() * p.a[0].nrows() * p.a[0].nrows() >= MX_MIN_ENTRIES
                    }
                    Transcription::Sx => false,
                    Transcription::Mx => true,
                };
                let pieces = model.affine_pieces();
                if let Some(pc) = pieces.as_ref().filter(|p| {
                    p.len() == 1 && !*bounded && forms.single_piece.condenses(model.nx(), nu)
                }) {
                    return condensed_single_piece(
                        pc,
                        (n, ts, degree),
                        forms.disturbance,
                        u_scale,
                        (&u_lo, &u_hi),
                    );
                }
                let lift = pieces
                    .as_ref()
                    .filter(|p| forms.weights.lifts(p.len()))
                    .map(|p| Lift::of(p, forms.weights.lifts_weights()));
                if let Some(pieces) = pieces.as_ref().filter(|p| use_mx(p)) {
                    return affine_horizon(
                        model.as_ref(),
                        pieces,
                        lift,
                        *bounded,
                        (n, ts, degree),
                        forms.disturbance,
                        u_scale,
                        (&u_lo, &u_hi),
                    );
                }
                let nx = model.nx();
                let op = model.nominal();
                let sx_scale = state_scale(&op.x);
                let mut disturbance = None;
                let sym = match (&lift, &pieces) {
                    (Some(lf), Some(pc)) => {
                        // The blend as functions of (x, u, v): v the lifted distances rho (the
                        // weights computed from them) or the lifted weights themselves.
                        // u: the pieces' input, [u; d] for an influent-input model.
                        let (x, u) = (Sx::sym("x", nx, 1)?, Sx::sym("u", nu + pc.nd, 1)?);
                        let v = Sx::sym("v", lf.pieces(), 1)?;
                        let (xe, ue, ve) = (x.elements()?, u.elements()?, v.elements()?);
                        let ins = [("x", &x), ("u", &u), ("v", &v)];
                        let (xdot, y) = if lf.weights {
                            (
                                pc.blend_rhs_weighted(&xe, &ue, ve.clone()),
                                pc.blend_output_weighted(&xe, &ue, ve),
                            )
                        } else {
                            (pc.blend_rhs(&xe, &ue, &ve), pc.blend_output(&xe, &ue, &ve))
                        };
                        let f = casadi_ffi::Function::new(
                            "blend_f",
                            &ins,
                            &[("xdot", &Sx::vertcat(&xdot)?)],
                        )?;
                        let g = casadi_ffi::Function::new(
                            "blend_g",
                            &ins,
                            &[("y", &Sx::vertcat(&y)?)],
                        )?;
                        let (pieces, c) = (lf.pieces(), lf.sharpness);
                        // The disturbance from p's slots (with a forecast) or the nominal one.
                        let nd = if forms.disturbance { pc.nd } else { 0 };
                        if nd > 0 {
                            disturbance = Some(DisturbanceSlots {
                                nd,
                                times: disturbance_slot_times(n, ts, degree),
                            });
                        }
                        let nominal = Sx::column(&pc.d_nominal);
                        let ext = |u: &Sx, d: &Sx| -> Result<Sx> {
                            Ok(match (pc.nd, nd) {
                                (0, _) => u.clone(),
                                (_, 0) => Sx::vertcat(&[u.clone(), nominal.clone()])?,
                                _ => Sx::vertcat(&[u.clone(), d.clone()])?,
                            })
                        };
                        collocation_symbolic::<Sx>(
                            nx,
                            n,
                            ts,
                            degree,
                            (&sx_scale, &u_scale),
                            Some(lf),
                            nd,
                            |x, u, v, d| Ok(f.call(&[x, &ext(u, d)?, v])?.remove(0)),
                            |x, u, v, d| Ok(g.call(&[x, &ext(u, d)?, v])?.remove(0)),
                            |rho| {
                                Ok(Sx::vertcat(&crate::surrogate::tpwl::weights_of(
                                    &rho.elements()?,
                                    pieces,
                                    c,
                                ))?)
                            },
                        )?
                    }
                    _ => {
                        let fun = PlantFunctions::new(model.as_ref())?;
                        let nominal = Sx::column(&op.d);
                        // The disturbance from p's slots, or the nominal one built in.
                        let nd = if forms.disturbance { op.d.len() } else { 0 };
                        let d_of = |d: &Sx| if nd > 0 { d.clone() } else { nominal.clone() };
                        if nd > 0 {
                            disturbance = Some(DisturbanceSlots {
                                nd,
                                times: disturbance_slot_times(n, ts, degree),
                            });
                        }
                        collocation_symbolic::<Sx>(
                            nx,
                            n,
                            ts,
                            degree,
                            (&sx_scale, &u_scale),
                            None,
                            nd,
                            |x, u, _, d| Ok(fun.f.call(&[x, u, &d_of(d)])?.remove(0)),
                            |x, u, _, d| Ok(fun.g.call(&[x, u, &d_of(d)])?.remove(0)),
                            |rho| Ok(rho.clone()),
                        )?
                    }
                };
                Ok(Horizon {
                    disturbance,
                    ..collocation_horizon(
                        HorizonExpr::Sx(sym),
                        sx_scale,
                        u_scale,
                        (&u_lo, &u_hi),
                        state_lower_bounds(&op.x, *bounded),
                        lift,
                        n,
                        degree,
                    )
                })
            }
            PredictionModel::Lti(m) => {
                let nx = m.model.lti.order();
                let condensed = forms.lti.condenses(nx, nu);
                let states_per_block = if condensed { 0 } else { nx };
                let block = nu + states_per_block;
                // Influent inputs with a forecast: the whole disturbance per step in p's slots.
                let inf = m.influent.as_ref();
                let nd = match inf {
                    Some(i) if forms.disturbance => i.d_nominal.len(),
                    _ => 0,
                };
                let (expr, ng, ny) = if nx >= LTI_MX_ORDER {
                    let s = lti_symbolic::<Mx>(&m.model, inf, nd, n, &u_scale, condensed)?;
                    let (ng, ny) = (s.g.rows(), s.y[0].rows());
                    (HorizonExpr::Mx(s), ng, ny)
                } else {
                    let s = lti_symbolic::<Sx>(&m.model, inf, nd, n, &u_scale, condensed)?;
                    let (ng, ny) = (s.g.rows(), s.y[0].rows());
                    (HorizonExpr::Sx(s), ng, ny)
                };
                let (mut lbw, mut ubw) = (vec![], vec![]);
                for _ in 0..n {
                    lbw.extend(&u_lo);
                    ubw.extend(&u_hi);
                    lbw.extend(vec![f64::NEG_INFINITY; states_per_block]);
                    ubw.extend(vec![f64::INFINITY; states_per_block]);
                }
                Ok(Horizon {
                    nw: n * block,
                    ng,
                    ny,
                    expr,
                    lbw,
                    ubw,
                    block,
                    n,
                    u_scale,
                    state_scale: vec![1.0; states_per_block],
                    states_per_block,
                    np: nx + nd * n,
                    affine: true,
                    lift: None,
                    nn_lift: None,
                    disturbance: (nd > 0).then(|| DisturbanceSlots {
                        nd,
                        times: (0..n).map(|k| k as f64 * ts).collect(),
                    }),
                })
            }
            PredictionModel::Nn(m) => nn::horizon(m, n, ts, u_scale, (u_lo, u_hi), forms),
        }
    }

    /// One collocation point's scaled variables for the state `x` (model coordinates), with the
    /// lifted distances at x when there are.
    fn point_values(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.state_scale.len() {
            bail!(
                "a state of {} values given, the horizon's model has {}",
                x.len(),
                self.state_scale.len()
            );
        }
        let mut v: Vec<f64> = x
            .iter()
            .zip(&self.state_scale)
            .map(|(x, s)| x / s)
            .collect();
        if let Some(lift) = &self.lift {
            v.extend(lift.values(x));
        }
        Ok(v)
    }

    /// w of a collocation horizon from every interval's input `u` (physical) and every
    /// collocation point's state `x` (model coordinates, interval by interval, `degree` points
    /// each), with the lifted distances computed from the states.
    pub fn from_trajectory(&self, u: &[Vec<f64>], x: &[Vec<f64>]) -> Result<Vec<f64>> {
        let point = self.state_scale.len() + self.lift.as_ref().map_or(0, Lift::len);
        if self.states_per_block == 0 || point == 0 {
            bail!("this horizon has no collocation states");
        }
        let degree = self.states_per_block / point;
        if u.len() != self.n || x.len() != self.n * degree {
            bail!(
                "a trajectory of {} inputs and {} states given, the horizon needs {} and {}",
                u.len(),
                x.len(),
                self.n,
                self.n * degree
            );
        }
        let mut w = Vec::with_capacity(self.nw);
        for (k, uk) in u.iter().enumerate() {
            if uk.len() != self.u_scale.len() {
                bail!(
                    "input {k}: {} values given, {} expected",
                    uk.len(),
                    self.u_scale.len()
                );
            }
            w.extend(uk.iter().zip(&self.u_scale).map(|(v, s)| v / s));
            for xj in &x[k * degree..(k + 1) * degree] {
                w.extend(self.point_values(xj)?);
            }
        }
        Ok(w)
    }

    /// An initial guess: every interval's input u (physical) and, for state blocks, the state
    /// `x_guess` (model coordinates) repeated.
    pub fn guess(&self, u: &[f64], x_guess: &[f64]) -> Result<Vec<f64>> {
        let nu = u.len();
        let point = if x_guess.is_empty() || self.states_per_block == 0 {
            vec![]
        } else {
            self.point_values(x_guess)?
        };
        let reps = if point.is_empty() {
            0
        } else {
            self.states_per_block / point.len()
        };
        let mut w = Vec::with_capacity(self.n * self.block);
        for _ in 0..self.n {
            w.extend((0..nu).map(|j| u[j] / self.u_scale[j]));
            for _ in 0..reps {
                w.extend_from_slice(&point);
            }
        }
        // The lifted NN's variables after the blocks: placeholders for [`Horizon::complete`].
        w.resize(w.len().max(self.nw), 0.0);
        Ok(w)
    }

    /// Set the variables of w that are functions of the others and of p (the lifted NN's
    /// hidden pre-activations, after the input blocks) to their defining values, so a start
    /// point (guess or shifted solution) satisfies their constraints exactly. Other horizons
    /// have none; w is left as it is.
    pub fn complete(&self, w: &mut [f64], p: &[f64]) -> Result<()> {
        let Some(f) = &self.nn_lift else {
            return Ok(());
        };
        if w.len() != self.nw {
            bail!(
                "a start point of {} values, the horizon has {}",
                w.len(),
                self.nw
            );
        }
        let z = f.eval(&[w, p])?.remove(0);
        w[self.n * self.block..].copy_from_slice(&z);
        Ok(())
    }

    /// The lengths of the block-structured heads of w and of g (one block per interval,
    /// shifted by one interval for warm starts); what follows is not tied to intervals.
    pub fn blocked_lengths(&self) -> (usize, usize) {
        let g = if self.nn_lift.is_some() { 0 } else { self.ng };
        (self.n * self.block, g)
    }

    /// The first (cold) solve's start point from the model's initial condition `x0` and the
    /// input `u`, with its description: a continuous model simulated ([`Self::simulated_guess`]),
    /// the LTI model's guess ([`Self::lti_guess`]); `None` (keep the steady guess) for the NN
    /// or when the simulation fails.
    pub fn cold_guess(
        &self,
        model: &PredictionModel,
        x0: &[f64],
        u: &[f64],
        ts: f64,
        degree: usize,
    ) -> (Option<Vec<f64>>, String) {
        match model {
            PredictionModel::Continuous { .. } if self.states_per_block == 0 => (
                self.guess(u, &[]).ok(),
                "steady input repeated (condensed single-piece model: no state variables)".into(),
            ),
            PredictionModel::Continuous { model: m, .. } => {
                match self.simulated_guess(m.as_ref(), x0, u, ts, degree) {
                    Ok(g) => (Some(g), "model simulated from x0".into()),
                    Err(e) => (
                        None,
                        format!("steady state repeated (simulating the model failed: {e})"),
                    ),
                }
            }
            PredictionModel::Lti(m) => {
                let kind = if self.states_per_block > 0 {
                    "model simulated from the state estimate"
                } else {
                    "steady input repeated (condensed LTI: no state variables)"
                };
                (Some(self.lti_guess(&m.model, x0, u)), kind.into())
            }
            PredictionModel::Nn(_) => (None, "steady state repeated".into()),
        }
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
                w.extend(self.point_values(&z)?);
                t = t1;
            }
        }
        Ok(w)
    }

    /// An initial guess for the subspace LTI model: the constant physical input `u` and, in the
    /// sparse form, the states simulated from `x0` with it, so the dynamics hold exactly at
    /// the start.
    pub fn lti_guess(
        &self,
        m: &crate::surrogate::subspace::SubspaceModel,
        x0: &[f64],
        u: &[f64],
    ) -> Vec<f64> {
        let lti = &m.lti;
        // Influent inputs (the columns of B beyond u) at their reference, the nominal influent.
        let us: Vec<f64> = (0..lti.b.ncols())
            .map(|j| u.get(j).map_or(0.0, |v| (v - m.u_ref[j]) / m.u_scale[j]))
            .collect();
        let mut x = x0.to_vec();
        let mut w = Vec::with_capacity(self.n * self.block);
        for _ in 0..self.n {
            w.extend((0..self.u_scale.len()).map(|j| u[j] / self.u_scale[j]));
            if self.states_per_block > 0 {
                let ax = mul_vec(&lti.a, &x);
                let bu = mul_vec(&lti.b, &us);
                x = ax.iter().zip(&bu).map(|(a, b)| a + b).collect();
                w.extend_from_slice(&x);
            }
        }
        w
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
