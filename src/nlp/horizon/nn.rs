//! The multi-step NN's horizon: inline (explicit equations, SX or MX) or lifted (SX).
use anyhow::{bail, Result};
use casadi_ffi::{Expr, Mx, Sx};

use super::{Forms, Horizon, HorizonExpr, Symbolic, Transcription, NN_MX_MIN_WEIGHTS};
use crate::surrogate::NnSurrogate;

/// The horizon of `n` steps of the NN `m`, inputs scaled by `u_scale` with scaled bounds `u_lo`,
/// `u_hi` (see `Horizon::build_with`).
///
/// With influent inputs the window's inputs are [u; d_c]: with a forecast (`forms.disturbance`)
/// p ends with the disturbance slots D_0..D_{n-1} (slot k at t_k, every channel), without it
/// the nominal influent is built in; beyond the horizon the last slot repeats like the input.
pub(super) fn horizon(
    m: &NnSurrogate,
    n: usize,
    ts: f64,
    u_scale: Vec<f64>,
    (u_lo, u_hi): (Vec<f64>, Vec<f64>),
    forms: Forms,
) -> Result<Horizon> {
    let nu = u_scale.len();
    let win = m.model.window;
    if n > win.n_future {
        bail!(
            "the NN predicts {} steps; the horizon of {n} is longer",
            win.n_future
        );
    }
    let (nu_w, ny_w) = (win.nu, win.ny);
    let block = nu;
    let hidden: Vec<usize> = m.model.layers[..m.model.layers.len() - 1]
        .iter()
        .map(|l| l.b.len())
        .collect();
    let lifted = !hidden.is_empty() && forms.nn.lifts(hidden[hidden.len() - 1], n * block);
    let weights: usize = m.model.layers.iter().map(|l| l.w.len()).sum();
    let mx = match forms.transcription {
        Transcription::Auto => !lifted && weights >= NN_MX_MIN_WEIGHTS,
        Transcription::Sx => false,
        Transcription::Mx if lifted => {
            bail!(
                "the lifted NN is transcribed in SX only (the inline form, --nn inline, can be MX)"
            )
        }
        Transcription::Mx => true,
    };
    let nz = if lifted { hidden.iter().sum() } else { 0 };
    // p = [u_{-Np+1}, y_{-Np+1}, ..., u_{-1}, y_{-1}, y_0] (then the disturbance slots)
    let np_own = (win.n_past - 1) * (nu_w + ny_w) + ny_w;
    let inf = m.influent.as_ref();
    let nd = match inf {
        Some(i) if forms.disturbance => i.d_nominal.len(),
        _ => 0,
    };
    let np = np_own + nd * n;
    let ext = Extension { inf, nd, np_own };
    let (expr, nn_lift) = if mx {
        let w = Mx::sym("w", n * block, 1)?;
        let p = Mx::sym("past", np, 1)?;
        let (u, feat) = nn_features(&w, &p, n, &u_scale, win, &ext)?;
        let y = nn_outputs(&p, &m.model.predict_expr(&feat)?, n, win, np_own)?;
        let g = Mx::zeros(0, 1)?;
        (HorizonExpr::Mx(Symbolic { w, p, u, y, g }), None)
    } else {
        let w = Sx::sym("w", n * block + nz, 1)?;
        let p = Sx::sym("past", np, 1)?;
        let (u, feat) = nn_features(&w, &p, n, &u_scale, win, &ext)?;
        let feat = feat.elements()?;
        let (out, g, nn_lift) = if lifted {
            let we = w.elements()?;
            let mut at = n * block;
            let zs: Vec<Vec<Sx>> = hidden
                .iter()
                .map(|&h| {
                    at += h;
                    we[at - h..at].to_vec()
                })
                .collect();
            let (residuals, out) = m.model.predict_lifted(&feat, &zs)?;
            let values = Sx::vertcat(
                &m.model
                    .hidden_scalar(&feat)
                    .into_iter()
                    .flatten()
                    .collect::<Vec<_>>(),
            )?;
            let f =
                casadi_ffi::Function::new("nn_lift", &[("w", &w), ("p", &p)], &[("z", &values)])?;
            (out, Sx::vertcat(&residuals)?, Some(f))
        } else {
            (m.model.predict_scalar(&feat), Sx::zeros(0, 1)?, None)
        };
        let y = nn_outputs(&p, &Sx::vertcat(&out)?, n, win, np_own)?;
        (HorizonExpr::Sx(Symbolic { w, p, u, y, g }), nn_lift)
    };
    let mut lbw: Vec<f64> = (0..n).flat_map(|_| u_lo.clone()).collect();
    let mut ubw: Vec<f64> = (0..n).flat_map(|_| u_hi.clone()).collect();
    lbw.resize(n * block + nz, f64::NEG_INFINITY);
    ubw.resize(n * block + nz, f64::INFINITY);
    Ok(Horizon {
        nw: n * block + nz,
        ng: nz,
        ny: ny_w,
        expr,
        lbw,
        ubw,
        block,
        n,
        u_scale,
        state_scale: vec![],
        states_per_block: 0,
        np,
        affine: false,
        lift: None,
        nn_lift,
        disturbance: (nd > 0).then(|| super::DisturbanceSlots {
            nd,
            times: (0..n).map(|k| k as f64 * ts).collect(),
        }),
    })
}

/// Where an influent-input NN's disturbance comes from: `nd` values per slot after the first
/// `np_own` entries of p, or the nominal influent (nd = 0).
struct Extension<'a> {
    inf: Option<&'a crate::surrogate::InfluentInputs>,
    nd: usize,
    np_own: usize,
}

impl Extension<'_> {
    /// The window's input at horizon step k: [u_k; d_c,k] or u_k.
    fn input<E: Expr>(&self, p: &E, k: usize, uk: &E) -> Result<E> {
        let Some(inf) = self.inf else {
            return Ok(uk.clone());
        };
        let mut parts = vec![uk.clone()];
        if self.nd > 0 {
            for &j in &inf.channels {
                let at = self.np_own + k * self.nd + j;
                parts.push(p.rows_range(at..at + 1)?);
            }
        } else {
            parts.push(E::column(&inf.select(&inf.d_nominal)));
        }
        Ok(E::vertcat(&parts)?)
    }
}

/// The NN's physical inputs u_0..u_{N-1} from w, and its feature column [past window without
/// u_0 and y_0, u_0, y_0, u_1, ..., u_{Nf-1}] (inputs beyond the horizon repeat its last one).
fn nn_features<E: Expr>(
    w: &E,
    p: &E,
    n: usize,
    u_scale: &[f64],
    win: crate::surrogate::nn::Window,
    ext: &Extension<'_>,
) -> Result<(Vec<E>, E)> {
    let nu = u_scale.len();
    let usc = E::column(u_scale);
    let u: Vec<E> = (0..n)
        .map(|k| Ok(w.rows_range(k * nu..(k + 1) * nu)? * usc.clone()))
        .collect::<Result<_>>()?;
    let split = (win.n_past - 1) * (win.nu + win.ny);
    let mut parts = vec![
        p.rows_range(0..split)?,
        ext.input(p, 0, &u[0])?,
        p.rows_range(split..ext.np_own)?,
    ];
    for t in 1..win.n_future {
        let k = t.min(n - 1);
        parts.push(ext.input(p, k, &u[k])?);
    }
    Ok((u, E::vertcat(&parts)?))
}

/// y_0 (the last measured output, the end of p) and y_1..y_N from the NN's output column.
fn nn_outputs<E: Expr>(
    p: &E,
    out: &E,
    n: usize,
    win: crate::surrogate::nn::Window,
    np_own: usize,
) -> Result<Vec<E>> {
    let ny = win.ny;
    let mut y = vec![p.rows_range(np_own - ny..np_own)?];
    for t in 0..n {
        y.push(out.rows_range(t * ny..(t + 1) * ny)?);
    }
    Ok(y)
}
