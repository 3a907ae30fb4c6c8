//! Radau collocation horizons of continuous models: scalar (SX or MX graphs of the model's
//! equations) and blended-affine (TPWL, POD-TPWL as dense MX products per piece).
use anyhow::Result;
use casadi_ffi::{Expr, Mx};

use super::{Horizon, HorizonExpr, Lift, NlpModel, Symbolic};
use crate::nlp::collocation::derivative_matrix;
use crate::nlp::state_scale;
use crate::surrogate::linalg::Mat;
use crate::surrogate::tpwl::AffinePieces;

/// Pieces stacked vertically as one dense MX constant.
pub(super) fn stacked(ms: &[Mat]) -> Result<Mx> {
    let (r, c) = (ms[0].nrows(), ms[0].ncols());
    let m = Mat::from_fn(ms.len() * r, c, |i, j| ms[i / r][(i % r, j)]);
    Ok(Mx::from_dense(m.nrows(), m.ncols(), m.as_slice())?)
}

/// Softmax weights w = exp(-c (l - min l)) / sum(...) in MX.
pub(super) fn softmax_mx(l: &Mx, c: f64) -> Result<Mx> {
    let el = l.elements()?;
    let m = el.iter().skip(1).fold(el[0].clone(), |a, b| a.fmin(b));
    let e = ((l - &m) * -c).exp();
    let total = e.sum();
    Ok(e / total)
}

/// Lower bounds of the predicted states: 0 for states that are non-negative at the nominal
/// point when `bounded` (the original plants' concentrations), none otherwise.
pub(super) fn state_lower_bounds(x_nominal: &[f64], bounded: bool) -> Vec<f64> {
    x_nominal
        .iter()
        .map(|&v| {
            if bounded && v >= 0.0 {
                0.0
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect()
}

/// The horizon of a blended-affine model (TPWL, POD-TPWL) in MX, with the same layout and
/// constraints as the SX collocation of [`Horizon::build`].
#[allow(clippy::too_many_arguments)]
pub(super) fn affine_horizon(
    model: &dyn NlpModel,
    pc: &AffinePieces,
    lift: Option<Lift>,
    bounded: bool,
    (n, ts, degree): (usize, f64, usize),
    disturbance: bool,
    u_scale: Vec<f64>,
    (u_lo, u_hi): (&[f64], &[f64]),
) -> Result<Horizon> {
    let nx = model.nx();
    // An influent-input model's pieces take [u; d]: d from p's slots with `disturbance` (a
    // forecast), the nominal disturbance otherwise.
    let nd = if disturbance { pc.nd } else { 0 };
    let nominal = Mx::column(&pc.d_nominal);
    let ext = |u: &Mx, d: &Mx| -> Result<Mx> {
        Ok(match (pc.nd, nd) {
            (0, _) => u.clone(),
            (_, 0) => Mx::vertcat(&[u.clone(), nominal.clone()])?,
            _ => Mx::vertcat(&[u.clone(), d.clone()])?,
        })
    };
    let s = pc.len();
    let (a, b) = (stacked(&pc.a)?, stacked(&pc.b)?);
    let (cm, dm) = (stacked(&pc.c)?, stacked(&pc.d)?);
    let e = Mx::column(&pc.e.concat());
    let h = Mx::column(&pc.h.concat());
    let ny = pc.c[0].nrows();
    // (L, l0) for the inline weights; the lifted form has them already.
    let inline_lift;
    let distances = match &lift {
        Some(l) => l,
        None => {
            inline_lift = Lift::of(pc, false);
            &inline_lift
        }
    };
    let (rho_l, rho_0) = distances.constants::<Mx>()?;
    // sum_i w_i v_i for v stacked as [v_1; ..; v_s] (one piece: v itself), the weights lifted
    // (`lifted` holds them), from the lifted distances (`lifted` holds rho) or, inline, from x.
    let blend = |v: Mx, rows: usize, x: &Mx, lifted: &Mx| -> Result<Mx> {
        if s == 1 {
            return Ok(v);
        }
        let w = match &lift {
            Some(l) if l.weights => lifted.clone(),
            Some(_) => softmax_mx(lifted, pc.sharpness)?,
            None => softmax_mx(&(rho_l.mtimes(x)? + &rho_0), pc.sharpness)?,
        };
        Ok(v.reshape(rows, s)?.mtimes(&w)?)
    };
    let rhs = |x: &Mx, u: &Mx, rho: &Mx, d: &Mx| -> Result<Mx> {
        blend(a.mtimes(x)? + b.mtimes(&ext(u, d)?)? + &e, nx, x, rho)
    };
    let out = |x: &Mx, u: &Mx, rho: &Mx, d: &Mx| -> Result<Mx> {
        blend(cm.mtimes(x)? + dm.mtimes(&ext(u, d)?)? + &h, ny, x, rho)
    };
    let op = model.nominal();
    let sx_scale = state_scale(&op.x);
    let sym = collocation_symbolic::<Mx>(
        nx,
        n,
        ts,
        degree,
        (&sx_scale, &u_scale),
        lift.as_ref(),
        nd,
        rhs,
        out,
        |rho| softmax_mx(rho, pc.sharpness),
    )?;
    Ok(Horizon {
        disturbance: (nd > 0).then(|| super::DisturbanceSlots {
            nd,
            times: disturbance_slot_times(n, ts, degree),
        }),
        ..collocation_horizon(
            HorizonExpr::Mx(sym),
            sx_scale,
            u_scale,
            (u_lo, u_hi),
            state_lower_bounds(&op.x, bounded),
            lift,
            n,
            degree,
        )
    })
}

/// Radau collocation over `n` intervals of a continuous model given as dx/dt = f(x, u, v) and
/// y = g(x, u, v) in the expression type `E`: w blocks [u~_k, P_k1..P_kd] (inputs scaled by
/// `u_scale`), each collocation point P = [Z~, V] its state scaled by `state_scale` and, with a
/// `lift`, V = sharpness * rho, the lifted relative distances, constrained to
/// rho = L Z + l0, followed with lifted weights by W = softmax(rho) (`softmax`); v is W when
/// the weights are lifted, rho otherwise, empty without a lift. p = x_0 (v at x_0 computed
/// from it), x_{k+1} = Z_kd; g: the scaled collocation residuals of every point, then the lift
/// residuals sharpness * (rho - L Z - l0) and W - softmax(rho), interval by interval.
///
/// With `nd > 0` the disturbance is a parameter too (the BSM1 influent over the horizon):
/// p = [x_0; D_0; ..; D_{n degree}], `nd` values per slot, slot 0 at t_0 and slot
/// 1 + k degree + j at collocation point j of interval k ([`disturbance_slot_times`]); f gets
/// its point's slot, g at stage k slot k degree (Radau's last point is the next stage's time).
/// With `nd = 0`, f and g get an empty d and p = x_0.
#[allow(clippy::too_many_arguments)]
pub(super) fn collocation_symbolic<E: Expr>(
    nx: usize,
    n: usize,
    ts: f64,
    degree: usize,
    (state_scale, u_scale): (&[f64], &[f64]),
    lift: Option<&Lift>,
    nd: usize,
    f: impl Fn(&E, &E, &E, &E) -> Result<E>,
    g: impl Fn(&E, &E, &E, &E) -> Result<E>,
    softmax: impl Fn(&E) -> Result<E>,
) -> Result<Symbolic<E>> {
    let nu = u_scale.len();
    let nl = lift.map_or(0, Lift::len);
    let pieces = lift.map_or(0, Lift::pieces);
    let weights = lift.is_some_and(|l| l.weights);
    let point = nx + nl;
    let block = nu + degree * point;
    let inv: Vec<f64> = state_scale.iter().map(|v| 1.0 / v).collect();
    let w = E::sym("w", n * block, 1)?;
    let slots = if nd > 0 { 1 + n * degree } else { 0 };
    let p = E::sym("x0", nx + nd * slots, 1)?;
    let x0 = if nd > 0 {
        p.rows_range(0..nx)?
    } else {
        p.clone()
    };
    let empty = E::zeros(0, 1)?;
    let slot = |i: usize| -> Result<E> {
        if nd == 0 {
            Ok(empty.clone())
        } else {
            Ok(p.rows_range(nx + i * nd..nx + (i + 1) * nd)?)
        }
    };
    let c = derivative_matrix(degree);
    let scale_col = E::column(state_scale);
    let inv_col = E::column(&inv);
    let usc = E::column(u_scale);
    let consts = lift.map(Lift::constants::<E>).transpose()?;
    let sharpness = lift.map_or(1.0, |l| l.sharpness);
    // rho as an expression of a state (the initial state, a parameter).
    let rho_of = |x: &E| -> Result<E> {
        match &consts {
            Some((l, l0)) => Ok(l.mtimes(x)? + l0.clone()),
            None => Ok(E::zeros(0, 1)?),
        }
    };
    let mut u = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n + 1);
    let mut res = Vec::with_capacity(n * degree * 2);
    let mut xk = x0.clone();
    let mut rk = if weights {
        softmax(&rho_of(&x0)?)?
    } else {
        rho_of(&x0)?
    };
    for k in 0..n {
        let base = k * block;
        let uk = w.rows_range(base..base + nu)? * usc.clone();
        y.push(g(&xk, &uk, &rk, &slot(k * degree)?)?);
        let mut z = Vec::with_capacity(degree);
        let mut rho = Vec::with_capacity(degree);
        let mut v = Vec::with_capacity(degree);
        for j in 0..degree {
            let at = base + nu + j * point;
            z.push(w.rows_range(at..at + nx)? * scale_col.clone());
            if nl == 0 {
                rho.push(E::zeros(0, 1)?);
            } else {
                rho.push(w.rows_range(at + nx..at + nx + pieces)? / sharpness);
            }
            v.push(if weights {
                w.rows_range(at + nx + pieces..at + point)?
            } else {
                rho[j].clone()
            });
        }
        let mut dynamics = Vec::with_capacity(degree);
        for j in 0..degree {
            let mut lhs = xk.clone() * c[0][j];
            for r in 1..=degree {
                lhs = lhs + z[r - 1].clone() * c[r][j];
            }
            let d = slot(1 + k * degree + j)?;
            dynamics.push((lhs - f(&z[j], &uk, &v[j], &d)? * ts) * inv_col.clone());
        }
        res.extend(dynamics);
        if let Some((l, l0)) = &consts {
            for j in 0..degree {
                res.push((rho[j].clone() - l.mtimes(&z[j])? - l0.clone()) * sharpness);
            }
            if weights {
                for j in 0..degree {
                    res.push(v[j].clone() - softmax(&rho[j])?);
                }
            }
        }
        xk = z[degree - 1].clone();
        rk = v[degree - 1].clone();
        u.push(uk);
    }
    y.push(g(&xk, &u[n - 1], &rk, &slot(n * degree)?)?);
    let g = E::vertcat(&res)?;
    Ok(Symbolic { w, p, u, y, g })
}

/// The times of the disturbance slots of [`collocation_symbolic`] relative to the horizon's
/// start: t_0, then every collocation point interval by interval.
pub fn disturbance_slot_times(n: usize, ts: f64, degree: usize) -> Vec<f64> {
    let taus = crate::nlp::collocation::radau_points(degree);
    let mut t = vec![0.0];
    for k in 0..n {
        t.extend(taus.iter().map(|tau| (k as f64 + tau) * ts));
    }
    t
}

/// `u_bounds` (scaled), states above `x_lower` (physical; scaled here).
pub(super) fn collocation_horizon(
    expr: HorizonExpr,
    state_scale: Vec<f64>,
    u_scale: Vec<f64>,
    (u_lo, u_hi): (&[f64], &[f64]),
    x_lower: Vec<f64>,
    lift: Option<Lift>,
    n: usize,
    degree: usize,
) -> Horizon {
    let (nx, nu) = (state_scale.len(), u_scale.len());
    let nl = lift.as_ref().map_or(0, Lift::len);
    let block = nu + degree * (nx + nl);
    let (mut lbw, mut ubw) = (Vec::with_capacity(n * block), Vec::with_capacity(n * block));
    for _ in 0..n {
        lbw.extend(u_lo);
        ubw.extend(u_hi);
        for _ in 0..degree {
            lbw.extend(&x_lower);
            ubw.extend(vec![f64::INFINITY; nx]);
            lbw.extend(vec![f64::NEG_INFINITY; nl]);
            ubw.extend(vec![f64::INFINITY; nl]);
        }
    }
    let (ng, ny, np) = match &expr {
        HorizonExpr::Sx(s) => (s.g.rows(), s.y[0].rows(), s.p.rows()),
        HorizonExpr::Mx(s) => (s.g.rows(), s.y[0].rows(), s.p.rows()),
    };
    Horizon {
        nw: n * block,
        ng,
        ny,
        expr,
        lbw,
        ubw,
        block,
        n,
        u_scale,
        state_scale,
        states_per_block: degree * (nx + nl),
        np,
        affine: false,
        lift,
        nn_lift: None,
        disturbance: None,
    }
}
