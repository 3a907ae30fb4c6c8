//! Proper orthogonal decomposition and the POD-projected TPWL model.
//!
//! Snapshots are scaled deviations from the nominal state, X = [S^-1 (x_k - x_ref)]_k with
//! S = diag(s) the TPWL state scale; X = U Sigma V^T (thin SVD), x ~ x_ref + S U_k z.
//! The reduced model precomputes, for every TPWL point i (a_i = S^-1 (x_ref - x_i)):
//!
//! ```text
//! dz/dt = sum_i w_i [ Ahat_i z + Bhat_i (u - u_i) + chat_i ],   Ahat_i = U^T S^-1 A_i S U,
//!         Bhat_i = U^T S^-1 B_i,  chat_i = U^T S^-1 (f_i + A_i S a_i)
//! y     = sum_i w_i [ Chat_i z + D_i (u - u_i) + ghat_i ],      Chat_i = C_i S U,
//!         ghat_i = g_i + C_i S a_i
//! delta_i(z) = (|z + p_i|^2 + r_i) / n,  p_i = U^T a_i,  r_i = |a_i|^2 - |p_i|^2
//! ```
//!
//! With the influent as an input (nd > 0) each point adds Bwhat_i (d - d_i), Bwhat_i =
//! U^T S^-1 B_w,i, to dz/dt and D_w,i (d - d_i) to y.
//!
//! so the reduced model never forms n-dimensional vectors: delta_i equals the TPWL distance of
//! x(z) exactly, because U has orthonormal columns. As in the TPWL model the weights use the
//! relative distances rho_i(z) = delta_i(z) - |z|^2 / n = (2 p_i . z + |p_i|^2 + r_i) / n,
//! affine in z, which give the same softmax.
//!
//! ## Projections ([`PodProjection`])
//!
//! The formulas above are the Galerkin projection (test basis = trial basis U). It does not
//! preserve stability: a stable S^-1 A_i S can give an unstable U^T S^-1 A_i S U (BSM1 at
//! order 47 on small-excitation or varying-influent data). The `lyapunov` projection keeps the
//! trial basis U, the coordinates z and the distances delta_i(z), and replaces the left factor
//! U^T by a point's own test basis: with Atil_i = S^-1 A_i S (the Jacobian in the scaled
//! coordinates), P_i > 0 the solution of
//!
//! ```text
//! Atil_i^T P_i + P_i Atil_i = -I,      M_i = U^T P_i U,      L_i = M_i^-1 U^T P_i
//! Ahat_i = L_i Atil_i U,  Bhat_i = L_i S^-1 B_i,  chat_i = L_i S^-1 (f_i + A_i S a_i),
//! Bwhat_i = L_i S^-1 B_w,i                                    (Chat_i, ghat_i as above)
//! ```
//!
//! (test basis W_i = P_i U M_i^-1, W_i^T U = I). Then Ahat_i is stable whenever A_i is:
//! M_i is symmetric positive definite (U has full column rank, P_i > 0) and
//! Ahat_i^T M_i + M_i Ahat_i = U^T (Atil_i^T P_i + P_i Atil_i) U = -U^T U = -I, so M_i is a
//! Lyapunov matrix of Ahat_i (V(z) = z^T M_i z decreases along dz/dt = Ahat_i z). Q = I in the
//! scaled coordinates weighs every scaled state equally, as the POD snapshots do. With k = n
//! (U square, orthogonal) L_i = U^T: both projections are the full model.
//!
//! A TPWL point whose own Jacobian is unstable (largest real part alpha_i >= 0 of the
//! eigenvalues; BSM1 has such a point at `paper:0.1` with 4 points, 678 1/d, from one settler
//! layer) has no P_i; there P_i solves the shifted equation (Atil_i - sigma_i I)^T P_i +
//! P_i (Atil_i - sigma_i I) = -I with sigma_i = 2 alpha_i ([`lyapunov_shift`]), and the same
//! argument gives (Ahat_i - sigma_i I)^T M_i + M_i (Ahat_i - sigma_i I) = -I: every eigenvalue
//! of Ahat_i has real part below sigma_i. The projection bounds the reduced growth rate by the
//! point's own; it cannot make stable what the full piece is not.
use anyhow::{bail, Result};
use models::{OperatingPoint, Plant, PlantInfo, Scalar};
use serde::{Deserialize, Serialize};

use super::estimator::Estimator;
use super::linalg::{self, lyapunov, mul_vec, thin_svd, Mat};
use super::tpwl::{hcat, mat_vec, weighted_sum, weights_of, AffinePieces, Signature, Tpwl, BETA};
use crate::data::DataSet;

/// A POD basis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PodBasis {
    /// n x k, orthonormal columns.
    #[serde(with = "linalg::rows")]
    pub u: Mat,
    pub singular_values: Vec<f64>,
    pub x_ref: Vec<f64>,
    pub scale: Vec<f64>,
}

/// The left (test) factor of the POD-TPWL projection (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PodProjection {
    /// Ahat_i = U^T S^-1 A_i S U (the study's; surrogate files without the field).
    #[default]
    Galerkin,
    /// Ahat_i = (U^T P_i U)^-1 U^T P_i S^-1 A_i S U with the Lyapunov matrix P_i of each point:
    /// stable wherever A_i is.
    Lyapunov,
}

impl PodProjection {
    /// The names [`PodProjection::parse`] accepts.
    pub const NAMES: [&'static str; 2] = ["galerkin", "lyapunov"];

    /// The projection of a name (`galerkin`, `lyapunov`); the error lists the valid names.
    ///
    /// ```
    /// use mpc_compare::surrogate::pod::PodProjection;
    /// assert_eq!(PodProjection::parse("lyapunov").unwrap(), PodProjection::Lyapunov);
    /// assert!(PodProjection::parse("petrov").is_err());
    /// ```
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "galerkin" => Ok(PodProjection::Galerkin),
            "lyapunov" => Ok(PodProjection::Lyapunov),
            other => bail!(
                "unknown POD projection '{other}'; valid projections: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            PodProjection::Galerkin => "galerkin",
            PodProjection::Lyapunov => "lyapunov",
        }
    }

    /// Whether Galerkin (serde `skip_serializing_if`: settings keep their earlier cache keys).
    pub fn is_galerkin(&self) -> bool {
        *self == PodProjection::Galerkin
    }

    /// The left factor L (k x n) for the scaled Jacobian `a_scaled` = S^-1 A S and the basis
    /// `u` (n x k, orthonormal columns): U^T (Galerkin) or (U^T P U)^-1 U^T P with
    /// a_scaled^T P + P a_scaled = -I (Lyapunov).
    pub fn left_factor(&self, a_scaled: &Mat, u: &Mat) -> Result<Mat> {
        match self {
            PodProjection::Galerkin => Ok(u.transpose()),
            PodProjection::Lyapunov => {
                let n = a_scaled.nrows();
                let alpha = linalg::max_real_eigenvalue(a_scaled);
                if !alpha.is_finite() {
                    bail!("the eigenvalues of the Jacobian did not converge");
                }
                let sigma = lyapunov_shift(alpha, a_scaled.norm());
                let shifted = a_scaled - Mat::identity(n, n) * sigma;
                let p = lyapunov(&shifted, &Mat::identity(n, n))?;
                let utp = u.transpose() * p;
                let m = &utp * u;
                let Some(chol) = m.cholesky() else {
                    bail!("the reduced Lyapunov matrix U^T P U is not positive definite (the Lyapunov equation is too badly conditioned)");
                };
                Ok(chol.solve(&utp))
            }
        }
    }
}

/// The shift sigma of the Lyapunov projection for a Jacobian whose eigenvalues have real parts
/// up to `alpha` (`norm`: its Frobenius norm): 0 for a stable Jacobian, else 2 alpha (plus
/// 1e-8 norm, so a zero eigenvalue is shifted too), which puts the shifted matrix's rightmost
/// eigenvalue at -alpha.
pub fn lyapunov_shift(alpha: f64, norm: f64) -> f64 {
    if alpha < 0.0 {
        0.0
    } else {
        2.0 * alpha + 1e-8 * norm.max(1.0)
    }
}

/// How to choose the POD order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PodOrder {
    Fixed(usize),
    /// Smallest k whose singular values hold this fraction of the energy (sum sigma^2).
    Energy(f64),
}

impl PodBasis {
    pub fn fit(data: &DataSet, x_ref: &[f64], scale: &[f64], order: PodOrder) -> Result<Self> {
        let n = x_ref.len();
        let snaps = Mat::from_fn(n, data.len(), |i, k| (data.x[k][i] - x_ref[i]) / scale[i]);
        let (u, s, _) = thin_svd(&snaps)?;
        let k = match order {
            PodOrder::Fixed(k) => k,
            PodOrder::Energy(frac) => {
                let total: f64 = s.iter().map(|v| v * v).sum();
                let mut acc = 0.0;
                let mut k = s.len();
                for (i, v) in s.iter().enumerate() {
                    acc += v * v;
                    if acc >= frac * total {
                        k = i + 1;
                        break;
                    }
                }
                k
            }
        };
        if k == 0 || k > n {
            bail!("POD order must be in 1..={n}, got {k}");
        }
        Ok(PodBasis {
            u: u.columns(0, k).into_owned(),
            singular_values: s,
            x_ref: x_ref.to_vec(),
            scale: scale.to_vec(),
        })
    }

    pub fn order(&self) -> usize {
        self.u.ncols()
    }

    /// z = U^T S^-1 (x - x_ref).
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        let e: Vec<f64> = (0..x.len())
            .map(|i| (x[i] - self.x_ref[i]) / self.scale[i])
            .collect();
        mul_vec(&self.u.transpose(), &e)
    }

    /// x = x_ref + S U z.
    pub fn lift(&self, z: &[f64]) -> Vec<f64> {
        let v = mul_vec(&self.u, z);
        (0..v.len())
            .map(|i| self.x_ref[i] + self.scale[i] * v[i])
            .collect()
    }
}

/// The POD-TPWL model's initial condition: the projection of the measured state.
impl Estimator for PodBasis {
    fn estimate(&mut self, x: &[f64], _y: &[f64]) -> Vec<f64> {
        self.project(x)
    }
    fn advance(&mut self, _estimate: &[f64], _y: &[f64], _u: &[f64]) {}
}

/// The reduced matrices of one TPWL point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReducedPoint {
    #[serde(with = "linalg::rows")]
    pub a: Mat,
    #[serde(with = "linalg::rows")]
    pub b: Mat,
    pub c_vec: Vec<f64>,
    #[serde(with = "linalg::rows")]
    pub c: Mat,
    #[serde(with = "linalg::rows")]
    pub dm: Mat,
    pub g: Vec<f64>,
    pub u: Vec<f64>,
    pub p: Vec<f64>,
    pub r: f64,
    /// Bwhat_i, D_w,i and d_i with the influent as an input (0 x 0 and empty otherwise).
    #[serde(
        default = "linalg::empty",
        with = "linalg::rows",
        skip_serializing_if = "linalg::is_empty"
    )]
    pub bw: Mat,
    #[serde(
        default = "linalg::empty",
        with = "linalg::rows",
        skip_serializing_if = "linalg::is_empty"
    )]
    pub dw: Mat,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub d: Vec<f64>,
}

/// POD-TPWL: the TPWL model projected on a POD basis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PodTpwl {
    pub name: String,
    pub signature: Signature,
    pub nx_full: usize,
    pub basis: PodBasis,
    pub points: Vec<ReducedPoint>,
    pub spacing: f64,
    pub point_samples: Vec<usize>,
    /// Length of the disturbance input (the TPWL model's).
    #[serde(default)]
    pub nd: usize,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub d_nominal: Vec<f64>,
    /// The projection the reduced matrices were computed with (files without it: Galerkin).
    #[serde(default)]
    pub projection: PodProjection,
}

impl PodTpwl {
    /// Project `tpwl` on a basis fitted to the same training data (Galerkin).
    pub fn fit(tpwl: &Tpwl, data: &DataSet, order: PodOrder) -> Result<Self> {
        Self::fit_with(tpwl, data, order, PodProjection::Galerkin)
    }

    /// Project `tpwl` on a basis fitted to the same training data with `projection`.
    pub fn fit_with(
        tpwl: &Tpwl,
        data: &DataSet,
        order: PodOrder,
        projection: PodProjection,
    ) -> Result<Self> {
        let basis = PodBasis::fit(data, &tpwl.x_nominal, &tpwl.scale, order)?;
        let n = tpwl.nx;
        let k = basis.order();
        let s = &tpwl.scale;
        let su = Mat::from_fn(n, k, |i, j| s[i] * basis.u[(i, j)]);
        let ut = basis.u.transpose();
        let points = tpwl
            .points
            .iter()
            .enumerate()
            .map(|(idx, p)| {
                let a_scaled = Mat::from_fn(n, n, |i, j| p.a[(i, j)] * s[j] / s[i]);
                let left = projection
                    .left_factor(&a_scaled, &basis.u)
                    .map_err(|e| anyhow::anyhow!("POD-TPWL point {}: {e}", idx + 1))?;
                let ut_sinv = Mat::from_fn(k, n, |i, j| left[(i, j)] / s[j]);
                let a_i: Vec<f64> = (0..n)
                    .map(|j| (tpwl.x_nominal[j] - p.x[j]) / s[j])
                    .collect();
                let s_a: Vec<f64> = (0..n).map(|j| s[j] * a_i[j]).collect();
                let a_sa = mul_vec(&p.a, &s_a);
                let fc: Vec<f64> = (0..n).map(|j| p.f[j] + a_sa[j]).collect();
                let pp = mul_vec(&ut, &a_i);
                let r =
                    a_i.iter().map(|v| v * v).sum::<f64>() - pp.iter().map(|v| v * v).sum::<f64>();
                let c_sa = mul_vec(&p.c, &s_a);
                Ok(ReducedPoint {
                    a: &ut_sinv * &p.a * &su,
                    b: &ut_sinv * &p.b,
                    c_vec: mul_vec(&ut_sinv, &fc),
                    c: &p.c * &su,
                    dm: p.dm.clone(),
                    g: (0..p.g.len()).map(|j| p.g[j] + c_sa[j]).collect(),
                    u: p.u.clone(),
                    p: pp,
                    r: r.max(0.0),
                    bw: if tpwl.nd > 0 {
                        &ut_sinv * &p.bw
                    } else {
                        linalg::empty()
                    },
                    dw: p.dw.clone(),
                    d: if tpwl.nd > 0 { p.d.clone() } else { vec![] },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(PodTpwl {
            name: format!("pod-{}", tpwl.name),
            signature: tpwl.signature.clone(),
            nx_full: n,
            basis,
            points,
            spacing: tpwl.spacing,
            point_samples: tpwl.point_samples.clone(),
            nd: tpwl.nd,
            d_nominal: tpwl.d_nominal.clone(),
            projection,
        })
    }

    /// The largest real part of the eigenvalues of Ahat_i at every point (1 / the model's time
    /// unit; negative: the point's reduced Jacobian is stable).
    pub fn largest_real_eigenvalues(&self) -> Vec<f64> {
        self.points
            .iter()
            .map(|p| linalg::max_real_eigenvalue(&p.a))
            .collect()
    }

    /// The relative distances of the lifted state to every point, in reduced coordinates:
    /// |U z + a_i|^2 - |z|^2 = 2 p_i . z + |p_i|^2 + r_i (U orthonormal), divided by n.
    pub fn relative_deltas<S: Scalar>(&self, z: &[S]) -> Vec<S> {
        let n = self.nx_full as f64;
        self.points
            .iter()
            .map(|p| {
                let mut acc = S::c(p.r + p.p.iter().map(|v| v * v).sum::<f64>());
                for j in 0..z.len() {
                    if p.p[j] != 0.0 {
                        acc = acc + z[j].clone() * (2.0 * p.p[j]);
                    }
                }
                acc / n
            })
            .collect()
    }

    /// The model as affine pieces (see [`AffinePieces`]).
    pub fn affine_pieces(&self) -> AffinePieces {
        let k = self.nx();
        let mut out = AffinePieces::new(vec![1.0; k], self.nx_full as f64, BETA / self.spacing);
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
            let bu = mul_vec(&b, &ud);
            let du = mul_vec(&dm, &ud);
            out.push(
                (&p.a, &b, (0..k).map(|j| p.c_vec[j] - bu[j]).collect()),
                (&p.c, &dm, (0..p.g.len()).map(|j| p.g[j] - du[j]).collect()),
                p.p.clone(),
                p.r,
            );
        }
        out
    }

    fn weights_given<S: Scalar>(&self, deltas: &[S]) -> Vec<S> {
        weights_of(deltas, self.points.len(), BETA / self.spacing)
    }

    fn combine<S: Scalar>(
        &self,
        z: &[S],
        u: &[S],
        d: &[S],
        deltas: &[S],
        term: impl Fn(&ReducedPoint, &[S], &[S], &[S]) -> Vec<S>,
    ) -> Vec<S> {
        let terms = self.points.iter().map(|p| {
            let du: Vec<S> = (0..u.len()).map(|k| u[k].clone() - p.u[k]).collect();
            let dd: Vec<S> = (0..self.nd).map(|k| d[k].clone() - p.d[k]).collect();
            term(p, z, &du, &dd)
        });
        weighted_sum(self.weights_given(deltas), terms)
    }

    /// dz/dt with the weights computed from given (relative) distances (d: the disturbance,
    /// read with nd > 0 only).
    pub fn rhs_given<S: Scalar>(&self, z: &[S], u: &[S], d: &[S], deltas: &[S]) -> Vec<S> {
        let k = self.nx();
        let nd = self.nd;
        self.combine(z, u, d, deltas, |p, z, du, dd| {
            let az = mat_vec(&p.a, z);
            let bu = mat_vec(&p.b, du);
            let bw = if nd > 0 { mat_vec(&p.bw, dd) } else { vec![] };
            (0..k)
                .map(|j| {
                    let v = az[j].clone() + bu[j].clone() + p.c_vec[j];
                    if nd > 0 {
                        v + bw[j].clone()
                    } else {
                        v
                    }
                })
                .collect()
        })
    }

    /// y with the weights computed from given distances.
    pub fn output_given<S: Scalar>(&self, z: &[S], u: &[S], d: &[S], deltas: &[S]) -> Vec<S> {
        let ny = self.ny();
        let nd = self.nd;
        self.combine(z, u, d, deltas, |p, z, du, dd| {
            let cz = mat_vec(&p.c, z);
            let dy = mat_vec(&p.dm, du);
            let dw = if nd > 0 { mat_vec(&p.dw, dd) } else { vec![] };
            (0..ny)
                .map(|j| {
                    let v = cz[j].clone() + dy[j].clone() + p.g[j];
                    if nd > 0 {
                        v + dw[j].clone()
                    } else {
                        v
                    }
                })
                .collect()
        })
    }

    fn deltas_if_weighted<S: Scalar>(&self, z: &[S]) -> Vec<S> {
        if self.points.len() == 1 {
            vec![]
        } else {
            self.relative_deltas(z)
        }
    }
}

impl PlantInfo for PodTpwl {
    fn name(&self) -> &str {
        &self.name
    }
    fn nx(&self) -> usize {
        self.basis.order()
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
        (1..=self.nx()).map(|i| format!("z{i}")).collect()
    }
    fn input_names(&self) -> Vec<String> {
        self.signature.input_names.clone()
    }
    fn output_names(&self) -> Vec<String> {
        self.signature.output_names.clone()
    }
    fn nominal(&self) -> OperatingPoint {
        OperatingPoint {
            x: vec![0.0; self.nx()],
            u: self.signature.u_nominal.clone(),
            d: self.d_nominal.clone(),
        }
    }
    fn input_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.signature.u_lo.clone(), self.signature.u_hi.clone())
    }
}

impl Plant for PodTpwl {
    fn rhs<S: Scalar>(&self, z: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let deltas = self.deltas_if_weighted(z);
        self.rhs_given(z, u, d, &deltas)
    }
    fn output<S: Scalar>(&self, z: &[S], u: &[S], d: &[S]) -> Vec<S> {
        let deltas = self.deltas_if_weighted(z);
        self.output_given(z, u, d, &deltas)
    }
    fn stage_cost<S: Scalar>(&self, y: &[S], u: &[S]) -> S {
        models::economic_cost(&self.signature.plant, y, u)
            .expect("a surrogate is fitted on a known plant")
    }
}
