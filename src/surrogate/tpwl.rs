//! Trajectory piecewise-linear models (Rewienski & White 2003) with smooth weights:
//!
//! ```text
//! dx/dt = sum_i w_i(x) [ f_i + A_i (x - x_i) + B_i (u - u_i) ]
//! y     = sum_i w_i(x) [ g_i + C_i (x - x_i) + D_i (u - u_i) ]
//! ```
//!
//! Weights (C-infinity, normalised, 1 at a point when the others are far):
//!
//! ```text
//! delta_i(x) = (1/n) sum_k ((x_k - x_i,k) / s_k)^2        (scaled squared distance)
//! w_i(x)     = exp(-beta (delta_i - m) / D) / sum_j exp(-beta (delta_j - m) / D)
//! ```
//!
//! with s the state scale (training-data standard deviation, floored), D the smallest scaled
//! squared distance between two linearisation points, beta = 25 (Rewienski & White's value) and
//! m = min_j delta_j, a shift that leaves w unchanged and only prevents underflow.
//!
//! The softmax is invariant to a term common to every delta_i, and delta_i contains the common
//! term |x / s|^2 / n. The models therefore blend with the relative distances
//!
//! ```text
//! rho_i(x) = delta_i(x) - |x / s|^2 / n = (|x_i / s|^2 - 2 (x_i / s^2) . x) / n
//! ```
//!
//! which give the same weights and are affine in x: the weights are a softmax of affine
//! functions, and the quadratic part drops out of the NLP's derivatives.
//!
//! With the influent as an input (training data with a varying disturbance, the `-influent`
//! models) each piece gains B_w,i (d - d_i) in dx/dt and D_w,i (d - d_i) in y, the exact
//! Jacobians in the disturbance at the point's (x_i, u_i, d_i); the weights stay functions of x.
//!
//! Points are chosen along the training trajectory by the distance rule: the first state is a
//! point, and a state becomes a new point when its scaled distance to every existing point
//! exceeds a threshold; the threshold is bisected until exactly `s` points are chosen.
//!
//! With the `stable` rule ([`PointRule::Stable`]) only states whose linearisation A_i is stable
//! (every eigenvalue with a negative real part) can become points: a state where BSM1's
//! settler flux min(J_j, J_j+1) switches branch gives a piece with an eigenvalue of 678 1/d
//! although the plant is stable there, and one such piece makes the 4- and 5-point models
//! diverge within a day (performance.md P56).
use std::collections::HashMap;

use anyhow::{bail, Result};
use models::{OperatingPoint, Plant, PlantInfo, Scalar};
use serde::{Deserialize, Serialize};

use super::linalg::{mul_vec, Mat};
use super::linearize::{LinPoint, Linearizer};
use crate::data::DataSet;

/// Weight sharpness (Rewienski & White use 25).
pub const BETA: f64 = 25.0;

/// Which training states the distance rule may take as linearisation points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointRule {
    /// Every state (Rewienski & White's rule, the study's; files without the field).
    #[default]
    Distance,
    /// Only states whose Jacobian A_i = df/dx has every eigenvalue in the open left half-plane.
    Stable,
}

impl PointRule {
    /// The names [`PointRule::parse`] accepts.
    pub const NAMES: [&'static str; 2] = ["distance", "stable"];

    /// The rule of a name (`distance`, `stable`); the error lists the valid names.
    ///
    /// ```
    /// use mpc_compare::surrogate::tpwl::PointRule;
    /// assert_eq!(PointRule::parse("stable").unwrap(), PointRule::Stable);
    /// assert!(PointRule::parse("nearest").is_err());
    /// ```
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "distance" => Ok(PointRule::Distance),
            "stable" => Ok(PointRule::Stable),
            other => bail!(
                "unknown TPWL point rule '{other}'; valid rules: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            PointRule::Distance => "distance",
            PointRule::Stable => "stable",
        }
    }

    /// Whether the study's rule (serde `skip_serializing_if`: settings keep their cache keys).
    pub fn is_distance(&self) -> bool {
        *self == PointRule::Distance
    }
}

/// Names and dimensions shared by the TPWL family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signature {
    pub plant: String,
    pub time_unit: String,
    pub input_names: Vec<String>,
    pub output_names: Vec<String>,
    pub u_lo: Vec<f64>,
    pub u_hi: Vec<f64>,
    pub u_nominal: Vec<f64>,
}

impl Signature {
    /// The plant's model time unit as the static string `PlantInfo` returns (the plants use
    /// seconds and days only).
    pub fn time_unit(&self) -> &'static str {
        match self.time_unit.as_str() {
            "d" => "d",
            _ => "s",
        }
    }

    pub fn of(plant: &dyn models::DynPlant) -> Self {
        let (u_lo, u_hi) = plant.input_bounds();
        Signature {
            plant: plant.name().to_string(),
            time_unit: plant.time_unit().to_string(),
            input_names: plant.input_names(),
            output_names: plant.output_names(),
            u_lo,
            u_hi,
            u_nominal: plant.nominal().u,
        }
    }
}

/// A fitted TPWL model (full state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tpwl {
    pub name: String,
    pub signature: Signature,
    pub nx: usize,
    pub points: Vec<LinPoint>,
    /// State scale s (distances and POD).
    pub scale: Vec<f64>,
    /// Smallest scaled squared distance between two points (1 for a single point).
    pub spacing: f64,
    pub x_nominal: Vec<f64>,
    /// Indices of the chosen points in the training data.
    pub point_samples: Vec<usize>,
    /// Length of the disturbance input (the plant's nd with the influent as an input, else 0).
    #[serde(default)]
    pub nd: usize,
    /// The plant's nominal disturbance (with nd > 0).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub d_nominal: Vec<f64>,
    /// The rule the points were chosen with (files without it: the distance rule).
    #[serde(default, skip_serializing_if = "PointRule::is_distance")]
    pub point_rule: PointRule,
}

/// State scale s_k = max(|x_nominal,k|, std_k over the data, 1e-9): relative deviations for
/// states that stay near their nominal magnitude, standard deviations for states that swing
/// through zero (e.g. dissolved oxygen in the anoxic reactors).
pub fn state_scale(data: &DataSet, x_nominal: &[f64]) -> Vec<f64> {
    let n = data.x[0].len();
    let len = data.len() as f64;
    (0..n)
        .map(|k| {
            let mean = data.x.iter().map(|x| x[k]).sum::<f64>() / len;
            let var = data.x.iter().map(|x| (x[k] - mean).powi(2)).sum::<f64>() / len;
            x_nominal[k].abs().max(var.sqrt()).max(1e-9)
        })
        .collect()
}

/// The scaled mean squared distance delta(a, b) = |(a - b) / s|^2 / n of the point rule and the
/// weights.
pub fn scaled_dist2(a: &[f64], b: &[f64], s: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(s)
        .map(|((x, y), s)| ((x - y) / s).powi(2))
        .sum::<f64>()
        / a.len() as f64
}

/// Indices of the points the distance rule picks with threshold `delta` (scaled squared
/// distance) among the samples `admissible` accepts (the first admissible sample is a point).
fn pick(
    data: &DataSet,
    scale: &[f64],
    delta: f64,
    admissible: &mut dyn FnMut(usize) -> Result<bool>,
) -> Result<Vec<usize>> {
    let mut pts: Vec<usize> = vec![];
    for k in 0..data.len() {
        let near = pts
            .iter()
            .map(|&p| scaled_dist2(&data.x[k], &data.x[p], scale))
            .fold(f64::INFINITY, f64::min);
        if near > delta && admissible(k)? {
            pts.push(k);
        }
    }
    Ok(pts)
}

/// Choose exactly `s` points by bisection on the threshold (every sample admissible).
pub fn choose_points(data: &DataSet, scale: &[f64], s: usize) -> Result<Vec<usize>> {
    choose_points_among(data, scale, s, &mut |_| Ok(true))
}

/// [`choose_points`] among the samples `admissible` accepts.
pub fn choose_points_among(
    data: &DataSet,
    scale: &[f64],
    s: usize,
    admissible: &mut dyn FnMut(usize) -> Result<bool>,
) -> Result<Vec<usize>> {
    if s == 0 {
        bail!("TPWL needs at least one linearisation point");
    }
    let mut first = None;
    for k in 0..data.len() {
        if admissible(k)? {
            first = Some(k);
            break;
        }
    }
    let Some(first) = first else {
        bail!("no training state is admissible as a TPWL point");
    };
    if s == 1 {
        return Ok(vec![first]);
    }
    let max_d = data
        .x
        .iter()
        .map(|x| scaled_dist2(x, &data.x[first], scale))
        .fold(0.0, f64::max);
    let (mut lo, mut hi) = (0.0, max_d * 4.0 + 1e-12);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        let pts = pick(data, scale, mid, admissible)?;
        let n = pts.len();
        if n == s {
            return Ok(pts);
        }
        if n > s {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    bail!("the distance rule cannot select exactly {s} points on this trajectory")
}

impl Tpwl {
    /// Fit on the training data with `s` points; each point is linearised at (x_k, u_k) and
    /// the nominal disturbance, or, when the data carry their disturbance (`data.d`), at
    /// (x_k, u_k, d_k) and in d too.
    pub fn fit(plant: &dyn models::DynPlant, data: &DataSet, s: usize) -> Result<Self> {
        Self::fit_with(plant, data, s, PointRule::Distance)
    }

    /// [`Tpwl::fit`] with the points chosen by `rule`.
    pub fn fit_with(
        plant: &dyn models::DynPlant,
        data: &DataSet,
        s: usize,
        rule: PointRule,
    ) -> Result<Self> {
        data.validate(plant)?;
        let scale = state_scale(data, &plant.nominal().x);
        let influent = !data.d.is_empty();
        let lin = if influent {
            Linearizer::with_disturbance(plant)?
        } else {
            Linearizer::new(plant)?
        };
        let d = plant.nominal().d;
        let idx = match rule {
            PointRule::Distance => choose_points(data, &scale, s)?,
            PointRule::Stable => {
                // The bisection revisits the same candidates: linearise each once.
                let mut seen: HashMap<usize, bool> = HashMap::new();
                let mut stable = |k: usize| -> Result<bool> {
                    if let Some(&ok) = seen.get(&k) {
                        return Ok(ok);
                    }
                    let p = lin.at(&data.x[k], &data.u[k], data.d.get(k).unwrap_or(&d))?;
                    let ok = super::linalg::max_real_eigenvalue(&p.a) < 0.0;
                    seen.insert(k, ok);
                    Ok(ok)
                };
                choose_points_among(data, &scale, s, &mut stable)?
            }
        };
        let points: Vec<LinPoint> = idx
            .iter()
            .map(|&k| lin.at(&data.x[k], &data.u[k], data.d.get(k).unwrap_or(&d)))
            .collect::<Result<_>>()?;
        let mut spacing = f64::INFINITY;
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                spacing = spacing.min(scaled_dist2(&points[i].x, &points[j].x, &scale));
            }
        }
        if !spacing.is_finite() {
            spacing = 1.0;
        }
        if spacing <= 0.0 {
            bail!("two TPWL points coincide; the training data do not excite the plant enough");
        }
        let suffix = if influent { super::INFLUENT_SUFFIX } else { "" };
        Ok(Tpwl {
            name: format!("tpwl-{s}{suffix}"),
            signature: Signature::of(plant),
            nx: plant.nx(),
            points,
            scale,
            spacing,
            x_nominal: plant.nominal().x,
            point_samples: idx,
            nd: if influent { plant.nd() } else { 0 },
            d_nominal: if influent { d } else { vec![] },
            point_rule: rule,
        })
    }

    /// B_w,i (d - d_i) (or D_w,i (d - d_i) with `output`), zeros without disturbance input.
    fn disturbance_term<S: Scalar>(&self, p: &LinPoint, d: &[S], output: bool) -> Option<Vec<S>> {
        if self.nd == 0 {
            return None;
        }
        let dd: Vec<S> = (0..self.nd).map(|k| d[k].clone() - p.d[k]).collect();
        Some(mat_vec(if output { &p.dw } else { &p.bw }, &dd))
    }

    /// (x - x_i, u - u_i) for linearisation point `p`.
    fn deviations<S: Scalar>(&self, p: &LinPoint, x: &[S], u: &[S]) -> (Vec<S>, Vec<S>) {
        let dx = (0..self.nx).map(|k| x[k].clone() - p.x[k]).collect();
        let du = (0..u.len()).map(|k| u[k].clone() - p.u[k]).collect();
        (dx, du)
    }

    /// The relative distances rho_i(x) to every point (affine in x; see the module docs).
    pub fn relative_deltas<S: Scalar>(&self, x: &[S]) -> Vec<S> {
        let n = self.nx as f64;
        self.points
            .iter()
            .map(|p| {
                let mut acc = S::c((0..self.nx).map(|k| (p.x[k] / self.scale[k]).powi(2)).sum());
                for k in 0..self.nx {
                    let g = -2.0 * p.x[k] / (self.scale[k] * self.scale[k]);
                    if g != 0.0 {
                        acc = acc + x[k].clone() * g;
                    }
                }
                acc / n
            })
            .collect()
    }

    /// Normalised weights at x (generic scalar).
    pub fn weights<S: Scalar>(&self, x: &[S]) -> Vec<S> {
        if self.points.len() == 1 {
            return vec![S::c(1.0)];
        }
        softmax_weights(&self.relative_deltas(x), BETA / self.spacing)
    }

    /// dx/dt with the weights computed from given (relative) distances `deltas` (d: the
    /// disturbance, read with nd > 0 only).
    pub fn rhs_given<S: Scalar>(&self, x: &[S], u: &[S], d: &[S], deltas: &[S]) -> Vec<S> {
        let terms = self.points.iter().map(|p| {
            let (dx, du) = self.deviations(p, x, u);
            let (ax, bu) = (mat_vec(&p.a, &dx), mat_vec(&p.b, &du));
            let mut v: Vec<S> = (0..self.nx)
                .map(|k| ax[k].clone() + bu[k].clone() + p.f[k])
                .collect();
            if let Some(bw) = self.disturbance_term(p, d, false) {
                v = v.into_iter().zip(bw).map(|(a, b)| a + b).collect();
            }
            v
        });
        weighted_sum(self.weights_given(deltas), terms)
    }

    /// y with the weights computed from given (relative) distances `deltas`.
    pub fn output_given<S: Scalar>(&self, x: &[S], u: &[S], d: &[S], deltas: &[S]) -> Vec<S> {
        let terms = self.points.iter().map(|p| {
            let (dx, du) = self.deviations(p, x, u);
            let (cx, dy) = (mat_vec(&p.c, &dx), mat_vec(&p.dm, &du));
            let mut v: Vec<S> = (0..p.g.len())
                .map(|k| cx[k].clone() + dy[k].clone() + p.g[k])
                .collect();
            if let Some(dw) = self.disturbance_term(p, d, true) {
                v = v.into_iter().zip(dw).map(|(a, b)| a + b).collect();
            }
            v
        });
        weighted_sum(self.weights_given(deltas), terms)
    }

    fn deltas_if_weighted<S: Scalar>(&self, x: &[S]) -> Vec<S> {
        if self.points.len() == 1 {
            vec![]
        } else {
            self.relative_deltas(x)
        }
    }

    fn weights_given<S: Scalar>(&self, deltas: &[S]) -> Vec<S> {
        weights_of(deltas, self.points.len(), BETA / self.spacing)
    }
}

/// The weights of `n_points` points from their distances: 1 for a single point, otherwise the
/// softmax with sharpness c (BETA / spacing).
pub fn weights_of<S: Scalar>(deltas: &[S], n_points: usize, c: f64) -> Vec<S> {
    if n_points == 1 {
        vec![S::c(1.0)]
    } else {
        softmax_weights(deltas, c)
    }
}

/// w_i = exp(-c (delta_i - m)) / sum_j exp(-c (delta_j - m)), m = min_j delta_j.
pub fn softmax_weights<S: Scalar>(deltas: &[S], c: f64) -> Vec<S> {
    let m = deltas
        .iter()
        .skip(1)
        .fold(deltas[0].clone(), |a, b| a.min(b));
    let e: Vec<S> = deltas
        .iter()
        .map(|d| ((d.clone() - m.clone()) * -c).exp())
        .collect();
    let total = e.iter().skip(1).fold(e[0].clone(), |a, b| a + b.clone());
    e.into_iter().map(|v| v / total.clone()).collect()
}

/// sum_i w_i v_i for the per-point vectors v_i.
pub fn weighted_sum<S: Scalar>(weights: Vec<S>, terms: impl Iterator<Item = Vec<S>>) -> Vec<S> {
    let mut out: Option<Vec<S>> = None;
    for (wi, v) in weights.into_iter().zip(terms) {
        let v: Vec<S> = v.into_iter().map(|t| t * wi.clone()).collect();
        out = Some(match out {
            None => v,
            Some(acc) => acc.into_iter().zip(v).map(|(a, b)| a + b).collect(),
        });
    }
    out.expect("at least one point")
}

/// A x + B u + e (generic scalar, skipping structural zeros).
fn affine<S: Scalar>(a: &Mat, b: &Mat, e: &[f64], x: &[S], u: &[S]) -> Vec<S> {
    let (ax, bu) = (mat_vec(a, x), mat_vec(b, u));
    (0..a.nrows())
        .map(|k| ax[k].clone() + bu[k].clone() + e[k])
        .collect()
}

/// sum_j M_ij v_j skipping structural zeros, each row summed in j order (M is read column by
/// column, its storage order).
pub fn mat_vec<S: Scalar>(m: &Mat, v: &[S]) -> Vec<S> {
    let rows = m.nrows();
    let mut acc: Vec<Option<S>> = (0..rows).map(|_| None).collect();
    for (j, col) in m.as_slice().chunks_exact(rows.max(1)).enumerate() {
        for (slot, &a) in acc.iter_mut().zip(col) {
            if a != 0.0 {
                let t = v[j].clone() * a;
                *slot = Some(match slot.take() {
                    None => t,
                    Some(s) => s + t,
                });
            }
        }
    }
    acc.into_iter()
        .map(|s| s.unwrap_or_else(|| S::c(0.0)))
        .collect()
}

impl PlantInfo for Tpwl {
    fn name(&self) -> &str {
        &self.name
    }
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.signature.u_lo.len()
    }
    fn ny(&self) -> usize {
        self.signature.output_names.len()
    }
    fn nd(&self) -> usize {
        self.nd
    }
    fn time_unit(&self) -> &'static str {
        self.signature.time_unit()
    }
    fn state_names(&self) -> Vec<String> {
        (1..=self.nx).map(|i| format!("x{i}")).collect()
    }
    fn input_names(&self) -> Vec<String> {
        self.signature.input_names.clone()
    }
    fn output_names(&self) -> Vec<String> {
        self.signature.output_names.clone()
    }
    fn nominal(&self) -> OperatingPoint {
        OperatingPoint {
            x: self.x_nominal.clone(),
            u: self.signature.u_nominal.clone(),
            d: self.d_nominal.clone(),
        }
    }
    fn input_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.signature.u_lo.clone(), self.signature.u_hi.clone())
    }
}

impl Plant for Tpwl {
    fn rhs<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let deltas = self.deltas_if_weighted(x);
        self.rhs_given(x, u, d, &deltas)
    }

    fn output<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let deltas = self.deltas_if_weighted(x);
        self.output_given(x, u, d, &deltas)
    }

    /// The original plant's l_e(y, u) on the surrogate's outputs.
    fn stage_cost<S: Scalar>(&self, y: &[S], u: &[S]) -> S {
        models::economic_cost(&self.signature.plant, y, u)
            .expect("a surrogate is fitted on a known plant")
    }
}

/// A TPWL-type model as affine pieces blended by softmax weights of distances:
///
/// ```text
/// dx/dt = sum_i w_i(delta) (A_i x + B_i u + e_i),   y = sum_i w_i(delta) (C_i x + D_i u + h_i)
/// delta_i(x) = (r_i + |q .* x + o_i|^2) / n,        w = softmax(-c delta)
/// ```
///
/// (the NLP blends with the relative distances delta_i - |q .* x|^2 / n, affine in x, which give
/// the same weights).
///
/// The NLP transcribes dense pieces (POD-TPWL) with matrix-valued (MX) operations: one dense
/// product per piece instead of a scalar graph of nx^2 nodes, which is what makes CasADi's
/// derivatives of those horizons cheap to build and evaluate.
#[derive(Debug, Clone)]
pub struct AffinePieces {
    pub a: Vec<Mat>,
    pub b: Vec<Mat>,
    pub e: Vec<Vec<f64>>,
    pub c: Vec<Mat>,
    pub d: Vec<Mat>,
    pub h: Vec<Vec<f64>>,
    pub q: Vec<f64>,
    pub o: Vec<Vec<f64>>,
    pub r: Vec<f64>,
    pub n: f64,
    /// Softmax sharpness c = beta / spacing.
    pub sharpness: f64,
    /// The last `nd` columns of B_i and D_i act on the disturbance: the pieces' input is
    /// [u; d] (influent-input models; 0 otherwise).
    pub nd: usize,
    /// The nominal disturbance (the input's last nd entries when no forecast is given).
    pub d_nominal: Vec<f64>,
}

impl AffinePieces {
    pub fn len(&self) -> usize {
        self.a.len()
    }
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }
    /// No pieces yet: distances with weights `q`, divided by `n`, softmax sharpness c.
    pub fn new(q: Vec<f64>, n: f64, sharpness: f64) -> Self {
        AffinePieces {
            a: vec![],
            b: vec![],
            e: vec![],
            c: vec![],
            d: vec![],
            h: vec![],
            q,
            o: vec![],
            r: vec![],
            n,
            sharpness,
            nd: 0,
            d_nominal: vec![],
        }
    }

    /// Add the piece A x + B u + e, C x + D u + h with distance offset o and constant r.
    pub fn push(
        &mut self,
        (a, b, e): (&Mat, &Mat, Vec<f64>),
        (c, d, h): (&Mat, &Mat, Vec<f64>),
        o: Vec<f64>,
        r: f64,
    ) {
        self.a.push(a.clone());
        self.b.push(b.clone());
        self.e.push(e);
        self.c.push(c.clone());
        self.d.push(d.clone());
        self.h.push(h);
        self.o.push(o);
        self.r.push(r);
    }

    /// The relative distances rho(x) = L x + l0: delta_i(x) without the term |q .* x|^2 / n
    /// common to every piece, which the softmax ignores; row i of L is 2 o_i .* q / n and
    /// l0_i = (|o_i|^2 + r_i) / n.
    pub fn relative_distances(&self) -> (Mat, Vec<f64>) {
        let l = Mat::from_fn(self.len(), self.q.len(), |i, k| {
            2.0 * self.o[i][k] * self.q[k] / self.n
        });
        let l0 = (0..self.len())
            .map(|i| (self.o[i].iter().map(|v| v * v).sum::<f64>() + self.r[i]) / self.n)
            .collect();
        (l, l0)
    }

    /// sum_i w_i(rho) (A_i x + B_i u + e_i) for given relative distances rho (u: the pieces'
    /// input, [u; d] with nd > 0).
    pub fn blend_rhs<S: Scalar>(&self, x: &[S], u: &[S], rho: &[S]) -> Vec<S> {
        self.blend_rhs_weighted(x, u, self.weights_from(rho))
    }

    /// sum_i w_i(rho) (C_i x + D_i u + h_i) for given relative distances rho.
    pub fn blend_output<S: Scalar>(&self, x: &[S], u: &[S], rho: &[S]) -> Vec<S> {
        self.blend_output_weighted(x, u, self.weights_from(rho))
    }

    /// sum_i w_i (A_i x + B_i u + e_i) for given weights w.
    pub fn blend_rhs_weighted<S: Scalar>(&self, x: &[S], u: &[S], w: Vec<S>) -> Vec<S> {
        let terms = (0..self.len()).map(|i| affine(&self.a[i], &self.b[i], &self.e[i], x, u));
        weighted_sum(w, terms)
    }

    /// sum_i w_i (C_i x + D_i u + h_i) for given weights w.
    pub fn blend_output_weighted<S: Scalar>(&self, x: &[S], u: &[S], w: Vec<S>) -> Vec<S> {
        let terms = (0..self.len()).map(|i| affine(&self.c[i], &self.d[i], &self.h[i], x, u));
        weighted_sum(w, terms)
    }

    fn weights_from<S: Scalar>(&self, rho: &[S]) -> Vec<S> {
        weights_of(rho, self.len(), self.sharpness)
    }

    /// Fraction of non-zero entries in the state matrices A_i.
    pub fn density(&self) -> f64 {
        let (nnz, total) = self.a.iter().fold((0usize, 0usize), |(z, t), m| {
            (z + m.iter().filter(|v| **v != 0.0).count(), t + m.len())
        });
        nnz as f64 / total.max(1) as f64
    }
}

impl Tpwl {
    /// The model as affine pieces (see [`AffinePieces`]); with nd > 0 the pieces' input is
    /// [u; d], B_i = [B_u,i B_w,i], D_i = [D_u,i D_w,i].
    pub fn affine_pieces(&self) -> AffinePieces {
        let n = self.nx;
        let q: Vec<f64> = self.scale.iter().map(|s| 1.0 / s).collect();
        let mut out = AffinePieces::new(q.clone(), n as f64, BETA / self.spacing);
        out.nd = self.nd;
        out.d_nominal = self.d_nominal.clone();
        for p in &self.points {
            let (b, dm, ud) = if self.nd > 0 {
                let mut ud = p.u.clone();
                ud.extend(&p.d);
                (hcat(&p.b, &p.bw), hcat(&p.dm, &p.dw), ud)
            } else {
                (p.b.clone(), p.dm.clone(), p.u.clone())
            };
            let ax = mul_vec(&p.a, &p.x);
            let bu = mul_vec(&b, &ud);
            let cx = mul_vec(&p.c, &p.x);
            let du = mul_vec(&dm, &ud);
            out.push(
                (&p.a, &b, (0..n).map(|k| p.f[k] - ax[k] - bu[k]).collect()),
                (
                    &p.c,
                    &dm,
                    (0..p.g.len()).map(|k| p.g[k] - cx[k] - du[k]).collect(),
                ),
                (0..n).map(|k| -p.x[k] * q[k]).collect(),
                0.0,
            );
        }
        out
    }
}

/// [a b] (equal row counts).
pub fn hcat(a: &Mat, b: &Mat) -> Mat {
    let ca = a.ncols();
    Mat::from_fn(a.nrows(), ca + b.ncols(), |i, j| {
        if j < ca {
            a[(i, j)]
        } else {
            b[(i, j - ca)]
        }
    })
}
