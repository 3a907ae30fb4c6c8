//! The multi-step NN's horizon: inline (explicit equations, SX or MX) or lifted (SX).
use anyhow::{bail, Result};
use casadi_ffi::{Expr, Mx, Sx};

use super::{Forms, Horizon, HorizonExpr, Symbolic, Transcription, NN_MX_MIN_WEIGHTS};
use crate::surrogate::NnSurrogate;

/// The horizon of `n` steps of the NN `m`, inputs scaled by `u_scale` with scaled bounds `u_lo`,
/// `u_hi` (see `Horizon::build_with`).
pub(super) fn horizon(
    m: &NnSurrogate,
    n: usize,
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
    // p = [u_{-Np+1}, y_{-Np+1}, ..., u_{-1}, y_{-1}, y_0]
    let np = (win.n_past - 1) * (nu_w + ny_w) + ny_w;
    let (expr, nn_lift) = if mx {
        let w = Mx::sym("w", n * block, 1)?;
        let p = Mx::sym("past", np, 1)?;
        let (u, feat) = nn_features(&w, &p, n, &u_scale, win)?;
        let y = nn_outputs(&p, &m.model.predict_expr(&feat)?, n, win)?;
        let g = Mx::zeros(0, 1)?;
        (HorizonExpr::Mx(Symbolic { w, p, u, y, g }), None)
    } else {
        let w = Sx::sym("w", n * block + nz, 1)?;
        let p = Sx::sym("past", np, 1)?;
        let (u, feat) = nn_features(&w, &p, n, &u_scale, win)?;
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
        let y = nn_outputs(&p, &Sx::vertcat(&out)?, n, win)?;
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
        disturbance: None,
    })
}

/// The NN's physical inputs u_0..u_{N-1} from w, and its feature column [past window without
/// u_0 and y_0, u_0, y_0, u_1, ..., u_{Nf-1}] (inputs beyond the horizon repeat its last one).
fn nn_features<E: Expr>(
    w: &E,
    p: &E,
    n: usize,
    u_scale: &[f64],
    win: crate::surrogate::nn::Window,
) -> Result<(Vec<E>, E)> {
    let nu = u_scale.len();
    let usc = E::column(u_scale);
    let u: Vec<E> = (0..n)
        .map(|k| Ok(w.rows_range(k * nu..(k + 1) * nu)? * usc.clone()))
        .collect::<Result<_>>()?;
    let split = (win.n_past - 1) * (win.nu + win.ny);
    let mut parts = vec![
        p.rows_range(0..split)?,
        u[0].clone(),
        p.rows_range(split..p.rows())?,
    ];
    for t in 1..win.n_future {
        parts.push(u[t.min(n - 1)].clone());
    }
    Ok((u, E::vertcat(&parts)?))
}

/// y_0 (the last measured output, the end of p) and y_1..y_N from the NN's output column.
fn nn_outputs<E: Expr>(
    p: &E,
    out: &E,
    n: usize,
    win: crate::surrogate::nn::Window,
) -> Result<Vec<E>> {
    let ny = win.ny;
    let mut y = vec![p.rows_range(p.rows() - ny..p.rows())?];
    for t in 0..n {
        y.push(out.rows_range(t * ny..(t + 1) * ny)?);
    }
    Ok(y)
}
