//! Multi-step-ahead neural-network predictor (fully connected), trained in Rust and written out
//! as explicit equations for the NLP.
//!
//! At time k the input vector is
//! `[u_{k-Np+1}, y_{k-Np+1}, ..., u_k, y_k, u_{k+1}, ..., u_{k+Nf-1}]`
//! (N_past (r + l) + (N_future - 1) r values) and the output is `[y_{k+1}, ..., y_{k+Nf}]`.
//! Alkylation: N_past = 30, N_future = 15, r = 7, l = 1 gives 338 inputs (the study's general
//! formula; its "359" is inconsistent, see STUDY.md), hidden layers 10 and 3, 15 outputs.
//! BSM1: 20 past samples of 43 values + 9 future inputs of 2 = 878 -> 40 -> 40 -> 410.
//!
//! Every input and output channel is scaled to [-1, 1] by its training min/max. Hidden layers
//! use sigmoid or swish (z sigmoid(z)), with sigmoid evaluated as (1 + tanh(z/2)) / 2; the
//! output layer is linear. Training: Adam on the mean
//! squared scaled error, mini-batches, seeded (ChaCha) initialisation and shuffling, early
//! stopping on the last 20 % of the samples (held out, in time order).
use anyhow::{bail, Result};
use casadi_ffi::Expr;
use models::Scalar;
use serde::{Deserialize, Serialize};

use super::linalg::{self, Mat};
use crate::data::rng::Stream;

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Sigmoid,
    Swish,
}

impl Activation {
    pub const NAMES: [&'static str; 2] = ["sigmoid", "swish"];

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "sigmoid" => Ok(Activation::Sigmoid),
            "swish" => Ok(Activation::Swish),
            other => bail!(
                "unknown activation '{other}'; valid activations: {}",
                Self::NAMES.join(", ")
            ),
        }
    }
    /// sigmoid(z) = (1 + tanh(z/2)) / 2: the same function as 1 / (1 + exp(-z)), but its
    /// derivatives never form inf/inf (exp(-z) overflows for z < -709, which made CasADi's
    /// gradients NaN when a closed loop left the training range).
    fn f64(self, z: f64) -> f64 {
        let s = 0.5 * (1.0 + (0.5 * z).tanh());
        match self {
            Activation::Sigmoid => s,
            Activation::Swish => z * s,
        }
    }
    fn deriv(self, z: f64) -> f64 {
        let s = 0.5 * (1.0 + (0.5 * z).tanh());
        match self {
            Activation::Sigmoid => s * (1.0 - s),
            Activation::Swish => s + z * s * (1.0 - s),
        }
    }
    fn scalar<S: Scalar>(self, z: &S) -> S {
        let s = ((z.clone() * 0.5).tanh() + 1.0) * 0.5;
        match self {
            Activation::Sigmoid => s,
            Activation::Swish => z.clone() * s,
        }
    }
    /// [`Activation::scalar`] elementwise on a CasADi matrix expression (same operations).
    fn expr<E: Expr>(self, z: &E) -> E {
        let s = ((z.clone() * 0.5).tanh() + 1.0) * 0.5;
        match self {
            Activation::Sigmoid => s,
            Activation::Swish => z.clone() * s,
        }
    }
}

/// Window sizes of the predictor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    pub n_past: usize,
    pub n_future: usize,
    pub nu: usize,
    pub ny: usize,
}

impl Window {
    pub fn n_inputs(&self) -> usize {
        self.n_past * (self.nu + self.ny) + (self.n_future - 1) * self.nu
    }
    pub fn n_outputs(&self) -> usize {
        self.n_future * self.ny
    }
    /// The network input at time k from input/output sequences (k >= n_past - 1).
    pub fn features(&self, u: &[Vec<f64>], y: &[Vec<f64>], k: usize) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.n_inputs());
        for t in k + 1 - self.n_past..=k {
            v.extend_from_slice(&u[t]);
            v.extend_from_slice(&y[t]);
        }
        for t in k + 1..k + self.n_future {
            v.extend_from_slice(&u[t]);
        }
        v
    }
    /// The target at time k: y_{k+1..k+Nf}.
    pub fn targets(&self, y: &[Vec<f64>], k: usize) -> Vec<f64> {
        (k + 1..=k + self.n_future)
            .flat_map(|t| y[t].iter().copied())
            .collect()
    }
}

/// Training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    pub hidden: Vec<usize>,
    pub activation: Activation,
    pub seed: u64,
    pub max_epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub patience: usize,
    /// Fraction of samples (the last ones) held out for early stopping.
    pub holdout: f64,
}

/// A dense layer: z = W x + b (W out x in; serialised as its rows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    #[serde(with = "linalg::rows")]
    pub w: Mat,
    pub b: Vec<f64>,
}

/// The trained network with its scalings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NnPredictor {
    pub window: Window,
    pub activation: Activation,
    pub layers: Vec<Layer>,
    pub in_min: Vec<f64>,
    pub in_max: Vec<f64>,
    pub out_min: Vec<f64>,
    pub out_max: Vec<f64>,
    pub train_loss: f64,
    pub holdout_loss: f64,
    pub epochs: usize,
    pub options: TrainOptions,
}

fn to_unit(v: f64, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        2.0 * (v - lo) / (hi - lo) - 1.0
    } else {
        0.0
    }
}

/// Every row scaled to [-1, 1] channel by channel.
fn scale_rows(rows: &[Vec<f64>], lo: &[f64], hi: &[f64]) -> Vec<Vec<f64>> {
    rows.iter()
        .map(|r| (0..r.len()).map(|j| to_unit(r[j], lo[j], hi[j])).collect())
        .collect()
}

fn minmax(rows: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let n = rows[0].len();
    let mut lo = vec![f64::INFINITY; n];
    let mut hi = vec![f64::NEG_INFINITY; n];
    for r in rows {
        for j in 0..n {
            lo[j] = lo[j].min(r[j]);
            hi[j] = hi[j].max(r[j]);
        }
    }
    (lo, hi)
}

/// Each layer's weights row by row (W^T in column-major order), so the training loops read
/// contiguous rows.
fn weight_rows(layers: &[Layer]) -> Vec<Vec<f64>> {
    layers
        .iter()
        .map(|l| l.w.transpose().as_slice().to_vec())
        .collect()
}

/// Forward pass of one scaled sample, keeping pre-activations (for backprop); `w_rows` from
/// [`weight_rows`].
fn forward_cache(
    layers: &[Layer],
    w_rows: &[Vec<f64>],
    act: Activation,
    x: &[f64],
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut acts = vec![x.to_vec()];
    let mut pre = Vec::with_capacity(layers.len());
    for (li, layer) in layers.iter().enumerate() {
        let a = acts.last().expect("input");
        let cols = layer.w.ncols();
        let z: Vec<f64> = (0..layer.w.nrows())
            .map(|o| {
                layer.b[o]
                    + w_rows[li][o * cols..(o + 1) * cols]
                        .iter()
                        .zip(a)
                        .map(|(w, v)| w * v)
                        .sum::<f64>()
            })
            .collect();
        let out = if li + 1 == layers.len() {
            z.clone()
        } else {
            z.iter().map(|&v| act.f64(v)).collect()
        };
        pre.push(z);
        acts.push(out);
    }
    (pre, acts)
}

impl NnPredictor {
    /// Train on input/output sequences (training data); `window` fixes the shapes.
    pub fn train(
        u: &[Vec<f64>],
        y: &[Vec<f64>],
        window: Window,
        opts: &TrainOptions,
        mut progress: impl FnMut(usize, f64, f64),
    ) -> Result<Self> {
        if u.len() != y.len() {
            bail!("NN training needs equally long u and y");
        }
        if window.n_past == 0 || window.n_future == 0 {
            bail!("NN window needs n_past >= 1 and n_future >= 1");
        }
        let first = window.n_past - 1;
        if u.len() < first + window.n_future + 10 {
            bail!(
                "NN training needs more than {} samples, got {}",
                first + window.n_future + 10,
                u.len()
            );
        }
        let ks: Vec<usize> = (first..u.len() - window.n_future).collect();
        let xs: Vec<Vec<f64>> = ks.iter().map(|&k| window.features(u, y, k)).collect();
        let ts: Vec<Vec<f64>> = ks.iter().map(|&k| window.targets(y, k)).collect();
        let (in_min, in_max) = minmax(&xs);
        let (out_min, out_max) = minmax(&ts);
        let xs = scale_rows(&xs, &in_min, &in_max);
        let ts = scale_rows(&ts, &out_min, &out_max);
        let n_hold = ((ks.len() as f64) * opts.holdout).round() as usize;
        let n_train = ks.len() - n_hold;
        if n_train < opts.batch.max(1) || (opts.holdout > 0.0 && n_hold == 0) {
            bail!(
                "NN training: {} samples are too few for batch {} and hold-out {}",
                ks.len(),
                opts.batch,
                opts.holdout
            );
        }

        let mut rng = Stream::new(opts.seed);
        let mut sizes = vec![window.n_inputs()];
        sizes.extend(&opts.hidden);
        sizes.push(window.n_outputs());
        let mut layers: Vec<Layer> = sizes
            .windows(2)
            .map(|w| {
                // Xavier/Glorot uniform initialisation.
                let lim = (6.0 / (w[0] + w[1]) as f64).sqrt();
                Layer {
                    w: Mat::from_fn(w[1], w[0], |_, _| 0.0),
                    b: vec![0.0; w[1]],
                }
                .with_weights(|| (2.0 * rng.uniform() - 1.0) * lim)
            })
            .collect();
        // Adam state.
        let mut m: Vec<(Vec<f64>, Vec<f64>)> = layers
            .iter()
            .map(|l| (vec![0.0; l.w.len()], vec![0.0; l.b.len()]))
            .collect();
        let mut v = m.clone();
        let (b1, b2, eps): (f64, f64, f64) = (0.9, 0.999, 1e-8);
        let mut step = 0i32;
        let loss = |layers: &[Layer], range: std::ops::Range<usize>| -> f64 {
            let w_rows = weight_rows(layers);
            let n = range.len().max(1) as f64;
            range
                .map(|s| {
                    let (_, acts) = forward_cache(layers, &w_rows, opts.activation, &xs[s]);
                    let out = acts.last().expect("output");
                    out.iter()
                        .zip(&ts[s])
                        .map(|(a, b)| (a - b).powi(2))
                        .sum::<f64>()
                        / out.len() as f64
                })
                .sum::<f64>()
                / n
        };
        let mut best = (f64::INFINITY, layers.clone(), 0usize);
        let mut order: Vec<usize> = (0..n_train).collect();
        let mut epochs = 0;
        for epoch in 0..opts.max_epochs {
            epochs = epoch + 1;
            // Fisher-Yates shuffle with the seeded stream.
            for i in (1..order.len()).rev() {
                let j = rng.int(0, i);
                order.swap(i, j);
            }
            for batch in order.chunks(opts.batch.max(1)) {
                let mut gw: Vec<(Vec<f64>, Vec<f64>)> = layers
                    .iter()
                    .map(|l| (vec![0.0; l.w.len()], vec![0.0; l.b.len()]))
                    .collect();
                let w_rows = weight_rows(&layers);
                for &s in batch {
                    let (pre, acts) = forward_cache(&layers, &w_rows, opts.activation, &xs[s]);
                    let nl = layers.len();
                    let out = &acts[nl];
                    let scale = 2.0 / (out.len() as f64 * batch.len() as f64);
                    let mut delta: Vec<f64> = out
                        .iter()
                        .zip(&ts[s])
                        .map(|(a, b)| scale * (a - b))
                        .collect();
                    for li in (0..nl).rev() {
                        let a_in = &acts[li];
                        let layer = &layers[li];
                        let (gwl, gbl) = &mut gw[li];
                        // gwl row by row, like w_rows.
                        let cols = layer.w.ncols();
                        for o in 0..layer.w.nrows() {
                            let d = delta[o];
                            if d != 0.0 {
                                gbl[o] += d;
                                let row = &mut gwl[o * cols..(o + 1) * cols];
                                for (g, a) in row.iter_mut().zip(a_in) {
                                    *g += d * a;
                                }
                            }
                        }
                        if li > 0 {
                            let mut next = vec![0.0; layer.w.ncols()];
                            for o in 0..layer.w.nrows() {
                                let d = delta[o];
                                if d != 0.0 {
                                    let w_row = &w_rows[li][o * cols..(o + 1) * cols];
                                    for (nv, w) in next.iter_mut().zip(w_row) {
                                        *nv += d * w;
                                    }
                                }
                            }
                            for (j, nv) in next.iter_mut().enumerate() {
                                *nv *= opts.activation.deriv(pre[li - 1][j]);
                            }
                            delta = next;
                        }
                    }
                }
                step += 1;
                let (c1, c2) = (1.0 - b1.powi(step), 1.0 - b2.powi(step));
                for li in 0..layers.len() {
                    let (gwl, gbl) = &gw[li];
                    let update = |p: &mut [f64], g: &[f64], m: &mut [f64], v: &mut [f64]| {
                        for k in 0..p.len() {
                            m[k] = b1 * m[k] + (1.0 - b1) * g[k];
                            v[k] = b2 * v[k] + (1.0 - b2) * g[k] * g[k];
                            p[k] -= opts.learning_rate * (m[k] / c1) / ((v[k] / c2).sqrt() + eps);
                        }
                    };
                    let (mw, mb) = &mut m[li];
                    let (vw, vb) = &mut v[li];
                    // The gradient in W's (column-major) layout, as the Adam state.
                    let rows = layers[li].w.nrows();
                    let cols = layers[li].w.ncols();
                    let g_cols: Vec<f64> = (0..rows * cols)
                        .map(|z| gwl[(z % rows) * cols + z / rows])
                        .collect();
                    update(layers[li].w.as_mut_slice(), &g_cols, mw, vw);
                    update(&mut layers[li].b, gbl, mb, vb);
                }
            }
            let hold = if n_hold > 0 {
                loss(&layers, n_train..ks.len())
            } else {
                loss(&layers, 0..n_train)
            };
            if hold < best.0 {
                best = (hold, layers.clone(), epoch);
            }
            progress(epoch + 1, hold, best.0);
            if epoch - best.2 >= opts.patience {
                break;
            }
        }
        let layers = best.1;
        let train_loss = loss(&layers, 0..n_train);
        Ok(NnPredictor {
            window,
            activation: opts.activation,
            layers,
            in_min,
            in_max,
            out_min,
            out_max,
            train_loss,
            holdout_loss: best.0,
            epochs,
            options: opts.clone(),
        })
    }

    /// Physical prediction y_{k+1..k+Nf} (flattened) from a physical feature vector, on f64.
    pub fn predict(&self, features: &[f64]) -> Vec<f64> {
        let x: Vec<f64> = (0..features.len())
            .map(|j| to_unit(features[j], self.in_min[j], self.in_max[j]))
            .collect();
        let (_, acts) = forward_cache(
            &self.layers,
            &weight_rows(&self.layers),
            self.activation,
            &x,
        );
        let out = acts.last().expect("output");
        (0..out.len())
            .map(|j| self.unscale_out(j, out[j]))
            .collect()
    }

    fn unscale_out(&self, j: usize, v: f64) -> f64 {
        self.out_min[j] + (v + 1.0) * 0.5 * (self.out_max[j] - self.out_min[j])
    }

    /// The same network as explicit equations on a generic scalar (f64 or CasADi `Sx`):
    /// y = unscale(W_L s(... s(W_1 scale(x) + b_1) ...) + b_L).
    pub fn predict_scalar<S: Scalar>(&self, features: &[S]) -> Vec<S> {
        let mut a = self.scale_features(features);
        for li in 0..self.layers.len() - 1 {
            a = self.activate(&self.pre_activation(li, &a));
        }
        self.output_layer(&a)
    }

    /// [`NnPredictor::predict_scalar`] as matrix expressions on a feature column: every layer
    /// one product with its constant weight matrix, so an MX graph keeps the network's dense
    /// products as such instead of one scalar node per multiply-add (BSM1's network is about
    /// 1.1 million SX instructions with its Jacobian and Hessian). The same operations in the
    /// same order per element, so SX and MX agree to rounding.
    pub fn predict_expr<E: Expr>(&self, features: &E) -> Result<E> {
        let n = self.in_min.len();
        if features.rows() != n || features.cols() != 1 {
            bail!(
                "the NN takes a column of {n} features, got {}x{}",
                features.rows(),
                features.cols()
            );
        }
        // (f - lo) * 2 / (hi - lo) - 1, and 0 for a channel that was constant in training.
        let (mut k, mut m) = (vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            let (lo, hi) = (self.in_min[j], self.in_max[j]);
            if hi > lo {
                k[j] = 2.0 / (hi - lo);
                m[j] = -1.0;
            }
        }
        let mut a = (features.clone() - E::column(&self.in_min)) * E::column(&k) + E::column(&m);
        for (li, layer) in self.layers.iter().enumerate() {
            let w = E::from_dense(layer.w.nrows(), layer.w.ncols(), layer.w.as_slice())?;
            let z = w.mtimes(&a)? + E::column(&layer.b);
            a = if li + 1 < self.layers.len() {
                self.activation.expr(&z)
            } else {
                z
            };
        }
        let half: Vec<f64> = (0..self.out_min.len())
            .map(|j| 0.5 * (self.out_max[j] - self.out_min[j]))
            .collect();
        Ok((a + 1.0) * E::column(&half) + E::column(&self.out_min))
    }

    /// The hidden layers' pre-activations z_l = W_l a_{l-1} + b_l of the network at
    /// `features` (a_0 the scaled features, a_l = s(z_l)): the values of the lifted variables
    /// of [`NnPredictor::predict_lifted`].
    pub fn hidden_scalar<S: Scalar>(&self, features: &[S]) -> Vec<Vec<S>> {
        let mut a = self.scale_features(features);
        let mut zs = Vec::with_capacity(self.layers.len() - 1);
        for li in 0..self.layers.len() - 1 {
            let z = self.pre_activation(li, &a);
            a = self.activate(&z);
            zs.push(z);
        }
        zs
    }

    /// The network with its hidden pre-activations lifted: `hidden` holds one variable vector
    /// per hidden layer. Returns the residuals z_l - (W_l s(z_{l-1}) + b_l) of their defining
    /// equations (z_0 replaced by the scaled features, without activation), layer after layer,
    /// and the physical outputs from the last hidden layer's variables. Each residual and each
    /// output involves one layer's activations only, so the second derivatives of the whole
    /// network are diagonal in the lifted variables.
    pub fn predict_lifted<S: Scalar>(
        &self,
        features: &[S],
        hidden: &[Vec<S>],
    ) -> Result<(Vec<S>, Vec<S>)> {
        let nh = self.layers.len() - 1;
        if hidden.len() != nh || (0..nh).any(|l| hidden[l].len() != self.layers[l].b.len()) {
            bail!(
                "lifted NN: {} hidden layers of sizes {:?} expected, got {:?}",
                nh,
                self.options.hidden,
                hidden.iter().map(Vec::len).collect::<Vec<_>>()
            );
        }
        let mut residuals = Vec::new();
        let mut a = self.scale_features(features);
        for (li, z) in hidden.iter().enumerate() {
            let def = self.pre_activation(li, &a);
            residuals.extend(z.iter().zip(def).map(|(v, d)| v.clone() - d));
            a = self.activate(z);
        }
        Ok((residuals, self.output_layer(&a)))
    }

    fn scale_features<S: Scalar>(&self, features: &[S]) -> Vec<S> {
        (0..features.len())
            .map(|j| {
                let (lo, hi) = (self.in_min[j], self.in_max[j]);
                if hi > lo {
                    (features[j].clone() - lo) * (2.0 / (hi - lo)) - 1.0
                } else {
                    S::c(0.0)
                }
            })
            .collect()
    }

    /// W_l a + b_l of layer `li`.
    fn pre_activation<S: Scalar>(&self, li: usize, a: &[S]) -> Vec<S> {
        let layer = &self.layers[li];
        super::tpwl::mat_vec(&layer.w, a)
            .into_iter()
            .zip(&layer.b)
            .map(|(z, &b)| z + b)
            .collect()
    }

    fn activate<S: Scalar>(&self, z: &[S]) -> Vec<S> {
        z.iter().map(|v| self.activation.scalar(v)).collect()
    }

    /// The linear output layer on the last hidden activations, unscaled to physical outputs.
    fn output_layer<S: Scalar>(&self, a: &[S]) -> Vec<S> {
        self.pre_activation(self.layers.len() - 1, a)
            .into_iter()
            .enumerate()
            .map(|(j, v)| (v + 1.0) * (0.5 * (self.out_max[j] - self.out_min[j])) + self.out_min[j])
            .collect()
    }

    /// Open-loop roll-out over a whole input signal: the first `n_past` outputs are taken from
    /// `y_init`, then each block of `n_future` predictions feeds the next window.
    pub fn rollout(&self, u: &[Vec<f64>], y_init: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let w = self.window;
        let mut y: Vec<Vec<f64>> = y_init[..w.n_past].to_vec();
        let mut k = w.n_past - 1;
        while k + w.n_future < u.len() {
            let p = self.predict(&w.features(u, &y, k));
            for step in 0..w.n_future {
                y.push(p[step * w.ny..(step + 1) * w.ny].to_vec());
            }
            k += w.n_future;
        }
        y
    }
}

impl Layer {
    fn with_weights(mut self, mut draw: impl FnMut() -> f64) -> Self {
        // Drawn row by row.
        for i in 0..self.w.nrows() {
            for j in 0..self.w.ncols() {
                self.w[(i, j)] = draw();
            }
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use casadi_ffi::{Expr, Function, Sx};

    fn toy() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        // y_{k+1} = 0.8 y_k + 0.5 tanh(u_k): a small nonlinear system.
        let mut rng = Stream::new(9);
        let mut u = vec![];
        let mut y = vec![vec![0.0]];
        for k in 0..600 {
            u.push(vec![if (k / 7) % 2 == 0 {
                rng.uniform()
            } else {
                -rng.uniform()
            }]);
            let next = 0.8 * y[k][0] + 0.5 * u[k][0].tanh();
            y.push(vec![next]);
        }
        y.pop();
        (u, y)
    }

    fn opts(act: Activation) -> TrainOptions {
        TrainOptions {
            hidden: vec![8, 4],
            activation: act,
            seed: 5,
            max_epochs: 60,
            batch: 32,
            learning_rate: 3e-3,
            patience: 20,
            holdout: 0.2,
        }
    }

    #[test]
    fn learns_a_toy_system_and_is_reproducible() {
        let (u, y) = toy();
        let w = Window {
            n_past: 3,
            n_future: 4,
            nu: 1,
            ny: 1,
        };
        let a = NnPredictor::train(&u, &y, w, &opts(Activation::Swish), |_, _, _| {}).unwrap();
        let b = NnPredictor::train(&u, &y, w, &opts(Activation::Swish), |_, _, _| {}).unwrap();
        assert!(a == b, "same seed, same network");
        // Scaled MSE well below the variance of a [-1, 1]-scaled signal (~0.3).
        assert!(a.holdout_loss < 0.02, "hold-out loss {}", a.holdout_loss);
    }

    #[test]
    fn explicit_casadi_expression_equals_rust_forward_pass() {
        let (u, y) = toy();
        let w = Window {
            n_past: 3,
            n_future: 4,
            nu: 1,
            ny: 1,
        };
        for act in [Activation::Sigmoid, Activation::Swish] {
            let nn = NnPredictor::train(
                &u,
                &y,
                w,
                &TrainOptions {
                    max_epochs: 5,
                    ..opts(act)
                },
                |_, _, _| {},
            )
            .unwrap();
            let xs = Sx::sym("x", w.n_inputs(), 1).unwrap();
            let out = Sx::vertcat(&nn.predict_scalar(&xs.elements().unwrap())).unwrap();
            let f = Function::new("nn", &[("x", &xs)], &[("y", &out)]).unwrap();
            for k in [10usize, 200, 450] {
                let feat = w.features(&u, &y, k);
                let rust = nn.predict(&feat);
                let cas = f.eval(&[&feat]).unwrap().remove(0);
                for j in 0..rust.len() {
                    assert!(
                        (rust[j] - cas[j]).abs() <= 1e-10 * rust[j].abs().max(1.0),
                        "{act:?} k {k} out {j}: {} vs {}",
                        rust[j],
                        cas[j]
                    );
                }
            }
        }
    }
}
