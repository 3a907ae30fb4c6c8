//! Subspace identification (PO-MOESP; Verhaegen 1994, Verhaegen & Verdult 2007 ch. 9) of a
//! discrete LTI model x+ = A x + B u, y = C x + D u from input/output data.
//!
//! 1. Block Hankel matrices with `i` block rows of past/future inputs and outputs,
//!    W_p = [U_p; Y_p], stacked H = [U_f; W_p; Y_f].
//! 2. LQ factorisation H = L Q^T computed as the QR factorisation of H^T (no normal equations).
//! 3. The oblique-projection column space: SVD of L32 (the Y_f-rows, W_p-columns block);
//!    the order n from the singular values (given or at the largest relative gap);
//!    Gamma_i = U_1 S_1^{1/2}, C = first l rows of Gamma_i.
//! 4. A from the shift invariance Gamma_up A = Gamma_down (least squares by QR); if that A is
//!    unstable, Maciejowski's (1995) stabilised variant Gamma_i A = [Gamma_down; 0].
//! 5. B and D by least squares from Gamma^perp H_i(B, D) = Gamma^perp L31 L11^{-1}, where H_i is
//!    the block-Toeplitz matrix of Markov parameters (D, CB, CAB, ...), linear in (B, D);
//!    L11^{-1} is applied by a triangular solve.
//!
//! Data are centred at the nominal operating point and scaled per channel, so x = 0 is the
//! nominal steady state and the model is written for physical inputs/outputs around it.
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

use super::linalg::{self, lstsq, mul_vec, thin_svd, Mat};

/// Identified (A, B, C, D) and the singular values that chose the order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lti {
    #[serde(with = "linalg::rows")]
    pub a: Mat,
    #[serde(with = "linalg::rows")]
    pub b: Mat,
    #[serde(with = "linalg::rows")]
    pub c: Mat,
    #[serde(with = "linalg::rows")]
    pub d: Mat,
    pub singular_values: Vec<f64>,
    /// True when A came from Maciejowski's stabilised shift equation (the plain one was unstable).
    pub stabilized: bool,
}

impl Lti {
    pub fn order(&self) -> usize {
        self.a.nrows()
    }
    /// Markov parameters D, CB, CAB, ..., CA^{k-2}B (k matrices).
    pub fn markov(&self, k: usize) -> Vec<Mat> {
        let mut out = vec![self.d.clone()];
        let mut ab = self.b.clone();
        for _ in 1..k {
            out.push(&self.c * &ab);
            ab = &self.a * &ab;
        }
        out
    }
    /// Simulate from x0 with inputs u_k (rows), returning y_k.
    pub fn simulate(&self, x0: &[f64], u: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let mut x = x0.to_vec();
        let mut ys = Vec::with_capacity(u.len());
        for uk in u {
            let cx = mul_vec(&self.c, &x);
            let du = mul_vec(&self.d, uk);
            ys.push(cx.iter().zip(&du).map(|(a, b)| a + b).collect());
            let ax = mul_vec(&self.a, &x);
            let bu = mul_vec(&self.b, uk);
            x = ax.iter().zip(&bu).map(|(a, b)| a + b).collect();
        }
        ys
    }
    /// Spectral radius estimate |A^(2^8)|_F^(1/2^8) by repeated, normalised squaring
    /// (a stability indicator: < 1 for a stable model).
    pub fn spectral_radius_estimate(&self) -> f64 {
        let mut p = self.a.clone();
        let mut log_c = 0.0;
        for _ in 0..8 {
            p = &p * &p;
            let nu = p.iter().map(|v| v * v).sum::<f64>().sqrt();
            if nu == 0.0 || !nu.is_finite() {
                return if nu == 0.0 { 0.0 } else { f64::INFINITY };
            }
            p /= nu;
            log_c = 2.0 * log_c + nu.ln();
        }
        (log_c / 256.0).exp()
    }
}

/// Block Hankel matrix of `rows` block rows starting at sample `start`, `cols` columns,
/// from the signal w (samples x channels): block (r, j) = w[start + r + j].
fn hankel(w: &[Vec<f64>], start: usize, rows: usize, cols: usize) -> Mat {
    let ch = w[0].len();
    Mat::from_fn(rows * ch, cols, |r, j| w[start + r / ch + j][r % ch])
}

/// Identify an LTI model of order `order` (or chosen at the largest gap of the singular values
/// when `None`, up to `max_order`) with `i` block rows.
pub fn identify(
    u: &[Vec<f64>],
    y: &[Vec<f64>],
    i: usize,
    order: Option<usize>,
    max_order: usize,
) -> Result<Lti> {
    let n_samples = u.len();
    if y.len() != n_samples || n_samples == 0 {
        bail!(
            "subspace ID needs equally long, non-empty u and y ({} vs {})",
            n_samples,
            y.len()
        );
    }
    let m = u[0].len();
    let l = y[0].len();
    if i < 2 {
        bail!("subspace ID needs at least 2 block rows");
    }
    let rows = 2 * i * (m + l);
    if n_samples < 2 * i + rows {
        bail!(
            "subspace ID with {i} block rows needs more than {} samples, got {n_samples}",
            2 * i + rows
        );
    }
    let j = n_samples - 2 * i + 1;
    let up = hankel(u, 0, i, j);
    let uf = hankel(u, i, i, j);
    let yp = hankel(y, 0, i, j);
    let yf = hankel(y, i, i, j);
    // H^T = [U_f; U_p; Y_p; Y_f]^T (j x rows); QR gives H = R^T Q^T, L = R^T.
    let (rm, rw, ry) = (i * m, i * (m + l), i * l);
    let ht = Mat::from_fn(j, rows, |c, r| {
        let s = 1.0 / (j as f64).sqrt();
        if r < rm {
            uf[(r, c)] * s
        } else if r < rm + i * m {
            up[(r - rm, c)] * s
        } else if r < rm + rw {
            yp[(r - rm - i * m, c)] * s
        } else {
            yf[(r - rm - rw, c)] * s
        }
    });
    let r_upper = linalg::qr_r(ht);
    let lmat = Mat::from_fn(rows, rows, |a, b| {
        if b < r_upper.nrows() && a < r_upper.ncols() {
            r_upper[(b, a)]
        } else {
            0.0
        }
    });
    let l11 = Mat::from_fn(rm, rm, |a, b| lmat[(a, b)]);
    let l31 = Mat::from_fn(ry, rm, |a, b| lmat[(rm + rw + a, b)]);
    let l32 = Mat::from_fn(ry, rw, |a, b| lmat[(rm + rw + a, rm + b)]);

    // Full left singular basis of L32 (ry x ry) for Gamma and Gamma^perp.
    let (u32_thin, s32, _) = thin_svd(&l32)?;
    if u32_thin.ncols() < ry {
        bail!(
            "subspace ID: L32 has rank-deficient shape {}x{}",
            l32.nrows(),
            l32.ncols()
        );
    }
    let n = match order {
        Some(n) => n,
        None => {
            let top = max_order.min(s32.len() - 1).max(1);
            // Values below 1e-12 of the largest are numerical zeros.
            let floor = 1e-12 * s32[0];
            (1..=top)
                .max_by(|&a, &b| {
                    let ga = s32[a - 1].max(floor) / s32[a].max(floor);
                    let gb = s32[b - 1].max(floor) / s32[b].max(floor);
                    ga.partial_cmp(&gb).unwrap_or(std::cmp::Ordering::Equal)
                })
                .unwrap_or(1)
        }
    };
    if n == 0 || n >= ry {
        bail!(
            "subspace ID order must be in 1..{} for {i} block rows and {l} outputs, got {n}",
            ry
        );
    }
    let gamma = Mat::from_fn(ry, n, |a, b| u32_thin[(a, b)] * s32[b].sqrt());
    let c = gamma.rows(0, l).into_owned();
    let mut a = lstsq(
        &gamma.rows(0, ry - l).into_owned(),
        &gamma.rows(l, ry - l).into_owned(),
    )?;
    let mut stabilized = false;
    if (Lti {
        a: a.clone(),
        b: Mat::zeros(n, m),
        c: c.clone(),
        d: Mat::zeros(l, m),
        singular_values: vec![],
        stabilized: false,
    })
    .spectral_radius_estimate()
        >= 1.0
    {
        // Maciejowski (1995): solve Gamma_i A = [Gamma_down; 0] instead, which guarantees
        // |eig(A)| < 1 at the price of a small bias. Used only when the plain estimate is unstable.
        let target = Mat::from_fn(
            ry,
            n,
            |r, k| if r < ry - l { gamma[(l + r, k)] } else { 0.0 },
        );
        a = lstsq(&gamma, &target)?;
        stabilized = true;
    }
    // Gamma^perp = U_2^T ((ry - n) x ry).
    let p = ry - n;
    let gperp = Mat::from_fn(p, ry, |a_, b_| u32_thin[(b_, n + a_)]);
    // M = Gamma^perp L31 L11^{-1}: solve L11^T M^T = (Gamma^perp L31)^T (L11 lower triangular).
    let gl31 = &gperp * &l31;
    let mt = {
        match l11.transpose().solve_upper_triangular(&gl31.transpose()) {
            Some(mt) => mt,
            None => bail!("subspace ID: the input block L11 is singular (inputs not exciting)"),
        }
    };
    let mmat = mt.transpose(); // p x (i m)
                               // Unknown X = [D; B] ((l + n) x m). Column block c of Gamma^perp H_i: G_c D + K_c B = M_c,
                               // K_c = sum_{r > c} G_r C A^{r-c-1}.
    let g_blocks: Vec<Mat> = (0..i)
        .map(|r| Mat::from_fn(p, l, |a_, b_| gperp[(a_, r * l + b_)]))
        .collect();
    let mut ca_pows = vec![c.clone()];
    for k in 1..i {
        let next = &ca_pows[k - 1] * &a;
        ca_pows.push(next);
    }
    let mut coef = Mat::zeros(i * p, l + n);
    let mut rhs = Mat::zeros(i * p, m);
    for cb in 0..i {
        let mut k_c = Mat::zeros(p, n);
        for r in cb + 1..i {
            let t = &g_blocks[r] * &ca_pows[r - cb - 1];
            k_c += t;
        }
        for row in 0..p {
            for col in 0..l {
                coef[(cb * p + row, col)] = g_blocks[cb][(row, col)];
            }
            for col in 0..n {
                coef[(cb * p + row, l + col)] = k_c[(row, col)];
            }
            for col in 0..m {
                rhs[(cb * p + row, col)] = mmat[(row, cb * m + col)];
            }
        }
    }
    let x = lstsq(&coef, &rhs)?;
    let d = x.rows(0, l).into_owned();
    let b = x.rows(l, n).into_owned();
    Ok(Lti {
        a,
        b,
        c,
        d,
        singular_values: s32,
        stabilized,
    })
}

/// The `subspace` surrogate: an identified LTI model for physical inputs/outputs around the
/// nominal operating point (u_ref, y_ref), with per-channel scales:
/// u_s = (u - u_ref) / u_scale, y = y_ref + y_scale (C x + D u_s), x+ = A x + B u_s, x0 = 0 at the
/// nominal steady state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubspaceModel {
    pub lti: Lti,
    pub block_rows: usize,
    pub u_ref: Vec<f64>,
    pub u_scale: Vec<f64>,
    pub y_ref: Vec<f64>,
    pub y_scale: Vec<f64>,
}

fn channel_scale(rows: &[Vec<f64>], reference: &[f64]) -> Vec<f64> {
    let n = rows.len() as f64;
    (0..reference.len())
        .map(|j| {
            let mean = rows.iter().map(|r| r[j]).sum::<f64>() / n;
            let var = rows.iter().map(|r| (r[j] - mean).powi(2)).sum::<f64>() / n;
            var.sqrt().max(1e-6 * reference[j].abs().max(1.0))
        })
        .collect()
}

impl SubspaceModel {
    /// Identify from training data. `order`: fixed order, or `None` for the singular-value gap.
    pub fn fit(
        u: &[Vec<f64>],
        y: &[Vec<f64>],
        u_ref: &[f64],
        y_ref: &[f64],
        order: Option<usize>,
        block_rows: Option<usize>,
    ) -> Result<Self> {
        let l = y_ref.len();
        let i = block_rows.unwrap_or_else(|| {
            let n = order.unwrap_or(10);
            (n.div_ceil(l) + 1).max(10)
        });
        let u_scale = channel_scale(u, u_ref);
        let y_scale = channel_scale(y, y_ref);
        let us: Vec<Vec<f64>> = u
            .iter()
            .map(|r| {
                (0..r.len())
                    .map(|j| (r[j] - u_ref[j]) / u_scale[j])
                    .collect()
            })
            .collect();
        let ys: Vec<Vec<f64>> = y
            .iter()
            .map(|r| (0..l).map(|j| (r[j] - y_ref[j]) / y_scale[j]).collect())
            .collect();
        let lti = identify(&us, &ys, i, order, 30)?;
        Ok(SubspaceModel {
            lti,
            block_rows: i,
            u_ref: u_ref.to_vec(),
            u_scale,
            y_ref: y_ref.to_vec(),
            y_scale,
        })
    }

    /// Outputs for physical inputs from the (scaled) state x0.
    pub fn simulate(&self, x0: &[f64], u: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let us: Vec<Vec<f64>> = u
            .iter()
            .map(|r| {
                (0..r.len())
                    .map(|j| (r[j] - self.u_ref[j]) / self.u_scale[j])
                    .collect()
            })
            .collect();
        self.lti
            .simulate(x0, &us)
            .into_iter()
            .map(|r| {
                (0..r.len())
                    .map(|j| self.y_ref[j] + self.y_scale[j] * r[j])
                    .collect()
            })
            .collect()
    }
}
