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

/// How B and D are estimated once (A, C) are known.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BdEstimate {
    /// PO-MOESP's projection: Gamma^perp H_i(B, D) = Gamma^perp L31 L11^{-1} (the default).
    #[default]
    Projection,
    /// Least squares on the simulated output (output error): y_k = C A^k x_0 +
    /// sum_{j<k} C A^{k-1-j} B u_j + D u_k is linear in (x_0, B, D) for fixed (A, C); its
    /// regressors are the responses of the model to unit entries of B, D and x_0.
    OutputError,
}

/// Row weighting of the projection whose SVD gives the extended observability matrix.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SvdWeighting {
    /// PO-MOESP: the SVD of L32 as it is (the default).
    #[default]
    Moesp,
    /// Canonical variate analysis: L32 weighted by W^{-1/2}, W = L32 L32^T + L33 L33^T the
    /// covariance of Y_f with U_f projected out; Gamma = W^{1/2} U_1 S_1^{1/2},
    /// Gamma^perp = U_2^T W^{-1/2}.
    Cva,
}

/// The identification choices of [`identify_with`]; the default is PO-MOESP as described in
/// the module documentation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IdOptions {
    pub bd: BdEstimate,
    /// Identify without a direct feedthrough (D = 0).
    pub zero_d: bool,
    pub weighting: SvdWeighting,
}

impl IdOptions {
    /// Whether these are PO-MOESP's choices (the default, left out of the files).
    pub fn is_default(&self) -> bool {
        *self == IdOptions::default()
    }
}

impl BdEstimate {
    pub const NAMES: [&'static str; 2] = ["projection", "output-error"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "projection" => Ok(BdEstimate::Projection),
            "output-error" => Ok(BdEstimate::OutputError),
            other => bail!(
                "unknown B/D estimate '{other}'; valid: {}",
                Self::NAMES.join(", ")
            ),
        }
    }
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
    identify_with(u, y, i, order, max_order, &IdOptions::default())
}

/// [`identify`] with the identification choices `opts`.
pub fn identify_with(
    u: &[Vec<f64>],
    y: &[Vec<f64>],
    i: usize,
    order: Option<usize>,
    max_order: usize,
    opts: &IdOptions,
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

    // CVA: W^{-1/2} and W^{1/2} of W = L32 L32^T + L33 L33^T (symmetric eigendecomposition).
    let weights = match opts.weighting {
        SvdWeighting::Moesp => None,
        SvdWeighting::Cva => {
            let l33 = Mat::from_fn(ry, ry, |a, b| lmat[(rm + rw + a, rm + rw + b)]);
            let w = &l32 * l32.transpose() + &l33 * l33.transpose();
            let eig = nalgebra::SymmetricEigen::new(w);
            let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
            if eig.eigenvalues.iter().any(|&v| v <= 1e-14 * top) {
                bail!("subspace ID: the CVA weighting is singular (outputs not excited)");
            }
            let pow = |e: f64| {
                let d = Mat::from_diagonal(&eig.eigenvalues.map(|v| v.powf(e)));
                &eig.eigenvectors * d * eig.eigenvectors.transpose()
            };
            Some((pow(-0.5), pow(0.5)))
        }
    };
    // Full left singular basis of L32 (ry x ry) for Gamma and Gamma^perp.
    let (u32_thin, s32, _) = match &weights {
        None => thin_svd(&l32)?,
        Some((w_inv, _)) => thin_svd(&(w_inv * &l32))?,
    };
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
    let mut gamma = Mat::from_fn(ry, n, |a, b| u32_thin[(a, b)] * s32[b].sqrt());
    if let Some((_, w_half)) = &weights {
        gamma = w_half * gamma;
    }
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
    let mut gperp = Mat::from_fn(p, ry, |a_, b_| u32_thin[(b_, n + a_)]);
    if let Some((w_inv, _)) = &weights {
        gperp *= w_inv;
    }
    if opts.bd == BdEstimate::OutputError {
        let (b, d) = output_error_bd(u, y, &a, &c, opts.zero_d)?;
        return Ok(Lti {
            a,
            b,
            c,
            d,
            singular_values: s32,
            stabilized,
        });
    }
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
    let (b, d) = if opts.zero_d {
        let coef_b = coef.columns(l, n).into_owned();
        (lstsq(&coef_b, &rhs)?, Mat::zeros(l, m))
    } else {
        let x = lstsq(&coef, &rhs)?;
        (x.rows(l, n).into_owned(), x.rows(0, l).into_owned())
    };
    Ok(Lti {
        a,
        b,
        c,
        d,
        singular_values: s32,
        stabilized,
    })
}

/// Most regressor entries the output-error least squares builds (samples x outputs x unknowns).
const OUTPUT_ERROR_MAX_ENTRIES: usize = 40_000_000;

/// (B, D) by least squares on the simulated output for fixed (A, C), with the initial state
/// x_0 estimated too ([`BdEstimate::OutputError`]): the regressor of an unknown entry is the
/// output response of the model to that entry alone (B_ab: x+ = A x + e_a u_b; x0_a: the free
/// response from e_a; D_cb: u_b in output c).
fn output_error_bd(
    u: &[Vec<f64>],
    y: &[Vec<f64>],
    a: &Mat,
    c: &Mat,
    zero_d: bool,
) -> Result<(Mat, Mat)> {
    let (n, m, l, big_n) = (a.nrows(), u[0].len(), c.nrows(), u.len());
    let nd = if zero_d { 0 } else { l * m };
    let unknowns = n * m + nd + n;
    if big_n * l * unknowns > OUTPUT_ERROR_MAX_ENTRIES {
        bail!(
            "subspace ID: output-error least squares of {unknowns} unknowns over {big_n} samples x {l} outputs is too large (at most {OUTPUT_ERROR_MAX_ENTRIES} regressor entries)"
        );
    }
    let mut phi = Mat::zeros(big_n * l, unknowns);
    // Columns: B_ab at a * m + b, then D_cb at n m + c * m + b, then x0_a at n m + nd + a.
    let respond = |phi: &mut Mat, col: usize, mut x: Vec<f64>, input: Option<(usize, usize)>| {
        for k in 0..big_n {
            let yk = mul_vec(c, &x);
            for o in 0..l {
                phi[(k * l + o, col)] = yk[o];
            }
            let mut next = mul_vec(a, &x);
            if let Some((row, ch)) = input {
                next[row] += u[k][ch];
            }
            x = next;
        }
    };
    for ra in 0..n {
        for ch in 0..m {
            respond(&mut phi, ra * m + ch, vec![0.0; n], Some((ra, ch)));
        }
    }
    if !zero_d {
        for o in 0..l {
            for ch in 0..m {
                for k in 0..big_n {
                    phi[(k * l + o, n * m + o * m + ch)] = u[k][ch];
                }
            }
        }
    }
    for ra in 0..n {
        let mut e = vec![0.0; n];
        e[ra] = 1.0;
        respond(&mut phi, n * m + nd + ra, e, None);
    }
    let rhs = Mat::from_fn(big_n * l, 1, |r, _| y[r / l][r % l]);
    let theta = lstsq(&phi, &rhs)?;
    let b = Mat::from_fn(n, m, |ra, ch| theta[(ra * m + ch, 0)]);
    let d = if zero_d {
        Mat::zeros(l, m)
    } else {
        Mat::from_fn(l, m, |o, ch| theta[(n * m + o * m + ch, 0)])
    };
    Ok((b, d))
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
    /// The identification choices (absent from the file when PO-MOESP's defaults).
    #[serde(default, skip_serializing_if = "IdOptions::is_default")]
    pub id_options: IdOptions,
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
    /// The step response of output `output` to physical input `input`, per unit of that input:
    /// S_m = y_scale (D + sum_{i<m} C A^i B) / u_scale for m = 0..len, the change of y_m when
    /// the input steps at stage 0 (y_m = C x_m + D u_m). In a horizon of N stages whose cost is
    /// linear in y, an input move at stage j changes the predicted outputs by S_{N-1-j} in sum
    /// over the remaining stages; S_m tends to the steady-state gain as m grows.
    pub fn step_response(&self, input: usize, output: usize, len: usize) -> Vec<f64> {
        let lti = &self.lti;
        let scale = self.y_scale[output] / self.u_scale[input];
        let mut x = lti.b.column(input).into_owned();
        let mut sum = lti.d[(output, input)];
        let mut out = Vec::with_capacity(len);
        for _ in 0..len {
            out.push(sum * scale);
            sum += (lti.c.row(output) * &x)[(0, 0)];
            x = &lti.a * x;
        }
        out
    }

    /// Identify from training data. `order`: fixed order, or `None` for the singular-value gap.
    pub fn fit(
        u: &[Vec<f64>],
        y: &[Vec<f64>],
        u_ref: &[f64],
        y_ref: &[f64],
        order: Option<usize>,
        block_rows: Option<usize>,
    ) -> Result<Self> {
        Self::fit_with(u, y, u_ref, y_ref, order, block_rows, &IdOptions::default())
    }

    /// [`SubspaceModel::fit`] with the identification choices `opts`.
    pub fn fit_with(
        u: &[Vec<f64>],
        y: &[Vec<f64>],
        u_ref: &[f64],
        y_ref: &[f64],
        order: Option<usize>,
        block_rows: Option<usize>,
        opts: &IdOptions,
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
        let lti = identify_with(&us, &ys, i, order, 30, opts)?;
        Ok(SubspaceModel {
            lti,
            block_rows: i,
            u_ref: u_ref.to_vec(),
            u_scale,
            y_ref: y_ref.to_vec(),
            y_scale,
            id_options: *opts,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::rng::Stream;

    /// A known stable system: 2 states, 2 inputs, 1 output, with a direct feedthrough
    /// (eigenvalues 0.8 and 0.5).
    fn truth(d: f64) -> Lti {
        Lti {
            a: Mat::from_row_slice(2, 2, &[0.8, 0.2, 0.0, 0.5]),
            b: Mat::from_row_slice(2, 2, &[1.0, 0.0, 0.5, -1.0]),
            c: Mat::from_row_slice(1, 2, &[1.0, 1.0]),
            d: Mat::from_row_slice(1, 2, &[d, 0.0]),
            singular_values: vec![],
            stabilized: false,
        }
    }

    fn data(sys: &Lti) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let mut rng = Stream::new(5);
        let u: Vec<Vec<f64>> = (0..600).map(|_| vec![rng.normal(), rng.normal()]).collect();
        let y = sys.simulate(&[0.0, 0.0], &u);
        (u, y)
    }

    /// Noise-free data of a known LTI system: the projection and the output-error estimates of
    /// (B, D) recover its Markov parameters (similarity-invariant) to round-off, D = 0 when
    /// asked; the output-error least squares estimates the initial state too (here 0).
    #[test]
    fn every_identification_choice_recovers_a_known_system() {
        let choices = [
            IdOptions::default(),
            IdOptions {
                bd: BdEstimate::OutputError,
                ..Default::default()
            },
        ];
        let sys = truth(0.3);
        let (u, y) = data(&sys);
        let want = sys.markov(8);
        for opts in &choices {
            let id = identify_with(&u, &y, 5, Some(2), 10, opts).unwrap();
            for (k, (g, w)) in id.markov(8).iter().zip(&want).enumerate() {
                assert!(
                    (g - w).amax() < 1e-7,
                    "{opts:?}: Markov parameter {k}: {g} vs {w}"
                );
            }
        }
        // D = 0 on a system without feedthrough: recovered; on one with it, D is zero.
        let sys0 = truth(0.0);
        let (u0, y0) = data(&sys0);
        for bd in [BdEstimate::Projection, BdEstimate::OutputError] {
            let opts = IdOptions {
                bd,
                zero_d: true,
                ..Default::default()
            };
            let id = identify_with(&u0, &y0, 5, Some(2), 10, &opts).unwrap();
            for (g, w) in id.markov(8).iter().zip(&sys0.markov(8)) {
                assert!((g - w).amax() < 1e-7, "{bd:?}, D = 0: {g} vs {w}");
            }
            let forced = identify_with(&u, &y, 5, Some(2), 10, &opts).unwrap();
            assert_eq!(forced.d, Mat::zeros(1, 2));
        }
    }

    /// CVA needs a nonsingular output covariance: on noise-free data it is one line of error;
    /// with white output noise (standard deviation 1e-3, the outputs' scale about 1) both
    /// weightings recover the Markov parameters to 1e-2.
    #[test]
    fn cva_weighting_on_noisy_data() {
        let sys = truth(0.3);
        let (u, y) = data(&sys);
        let cva = IdOptions {
            weighting: SvdWeighting::Cva,
            ..Default::default()
        };
        let e = identify_with(&u, &y, 5, Some(2), 10, &cva).unwrap_err();
        assert!(e.to_string().contains("CVA weighting is singular"), "{e}");
        let mut rng = Stream::new(9);
        let noisy: Vec<Vec<f64>> = y.iter().map(|r| vec![r[0] + 1e-3 * rng.normal()]).collect();
        for opts in [
            cva,
            IdOptions {
                bd: BdEstimate::OutputError,
                ..cva
            },
        ] {
            let id = identify_with(&u, &noisy, 5, Some(2), 10, &opts).unwrap();
            for (k, (g, w)) in id.markov(8).iter().zip(&sys.markov(8)).enumerate() {
                assert!(
                    (g - w).amax() < 1e-2,
                    "{opts:?}: Markov parameter {k}: {g} vs {w}"
                );
            }
        }
    }
}
