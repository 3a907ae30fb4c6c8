//! The subspace LTI model's horizon, condensed or sparse (see [`super::LtiForm`]).
use anyhow::Result;
use casadi_ffi::Expr;

use super::Symbolic;

/// The LTI horizon, y_k = y_ref + y_scale .* (C x_k + D us_k), us = (u - u_ref) / u_scale:
/// sparse, w blocks [u~_k, x_{k+1}] with x_{k+1} = A x_k + B us_k as constraints; condensed,
/// w blocks [u~_k] and x_{k+1} = A x_k + B us_k substituted (no constraints).
///
/// With influent inputs the model's input is [u_k; d_c,k]: with `nd > 0` d_k comes from p =
/// [x_0; D_0; ..; D_{n-1}] (`nd` values per slot, slot k at t_k), without from the nominal
/// influent.
pub(super) fn lti_symbolic<E: Expr>(
    model: &crate::surrogate::subspace::SubspaceModel,
    influent: Option<&crate::surrogate::InfluentInputs>,
    nd: usize,
    n: usize,
    u_scale: &[f64],
    condensed: bool,
) -> Result<Symbolic<E>> {
    let lti = &model.lti;
    let nx = lti.order();
    let nu = u_scale.len();
    let nb = lti.b.ncols();
    let block = if condensed { nu } else { nu + nx };
    let w = E::sym("w", n * block, 1)?;
    let nd = if influent.is_some() { nd } else { 0 };
    let p = E::sym("x0", nx + nd * n, 1)?;
    let x0 = if nd > 0 {
        p.rows_range(0..nx)?
    } else {
        p.clone()
    };
    // The model's input at step k from the physical input u_k.
    let input = |k: usize, uk: &E| -> Result<E> {
        let Some(inf) = influent else {
            return Ok(uk.clone());
        };
        let mut parts = vec![uk.clone()];
        if nd > 0 {
            for &j in &inf.channels {
                let at = nx + k * nd + j;
                parts.push(p.rows_range(at..at + 1)?);
            }
        } else {
            parts.push(E::column(&inf.select(&inf.d_nominal)));
        }
        Ok(E::vertcat(&parts)?)
    };
    let usc = E::column(u_scale);
    let a = E::from_dense(nx, nx, lti.a.as_slice())?;
    let b = E::from_dense(nx, nb, lti.b.as_slice())?;
    let cm = E::from_dense(lti.c.nrows(), nx, lti.c.as_slice())?;
    let dm = E::from_dense(lti.d.nrows(), nb, lti.d.as_slice())?;
    let uref = E::column(&model.u_ref);
    let uinv = E::column(&model.u_scale.iter().map(|v| 1.0 / v).collect::<Vec<_>>());
    let yref = E::column(&model.y_ref);
    let ysc = E::column(&model.y_scale);
    let mut xk = x0;
    let (mut u, mut y, mut g) = (vec![], vec![], vec![]);
    let mut us_last = None;
    for k in 0..n {
        let base = k * block;
        let uk = w.rows_range(base..base + nu)? * usc.clone();
        let us = (input(k, &uk)? - uref.clone()) * uinv.clone();
        y.push(yref.clone() + (cm.mtimes(&xk)? + dm.mtimes(&us)?) * ysc.clone());
        let dynamics = a.mtimes(&xk)? + b.mtimes(&us)?;
        xk = if condensed {
            dynamics
        } else {
            let next = w.rows_range(base + nu..base + block)?;
            g.push(next.clone() - dynamics);
            next
        };
        us_last = Some(us);
        u.push(uk);
    }
    let us = us_last.expect("n >= 1");
    y.push(yref + (cm.mtimes(&xk)? + dm.mtimes(&us)?) * ysc);
    let g = if g.is_empty() {
        E::zeros(0, 1)?
    } else {
        E::vertcat(&g)?
    };
    Ok(Symbolic { w, p, u, y, g })
}
