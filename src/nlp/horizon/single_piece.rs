//! The condensed horizon of a single-piece affine model (TPWL-1, POD-TPWL-1: one linearisation
//! point, dx/dt = A x + B [u; d] + e, y = C x + D [u; d] + h).
//!
//! The sparse form ([`super::continuous::affine_horizon`]) carries every collocation point's
//! state in w and the collocation equations in g. For one piece those equations are linear
//! in the interval's points, so they are solved here once, in closed form: with Radau's
//! derivative matrix c, the equations of interval k,
//!
//! ```text
//! c_0j x_k + sum_r c_rj Z_r - ts (A Z_j + B [u_k; d_kj] + e) = 0,   j = 1..d,
//! ```
//!
//! give Z = M^-1 rhs with M's block (j, r) = c_rj I - [j = r] ts A, and the next state
//! x_{k+1} = Z_d = Phi x_k + sum_j G_j [u_k; d_kj] + g0 (R_j the last block row of M^-1:
//! Phi = -sum_j c_0j R_j, G_j = ts R_j B, g0 = ts sum_j R_j e). The states are then
//! expressions of x_0, the inputs and the disturbance slots, and w holds the inputs only:
//! the same optimum as the sparse form, whose collocation states are the same linear
//! function of (x_k, u_k, d) at any feasible point, with the states and the equality rows
//! gone from IPOPT's KKT system (docs/performance.md P69).
use anyhow::{bail, Result};
use casadi_ffi::Expr;

use super::Symbolic;
use crate::nlp::collocation::derivative_matrix;
use crate::surrogate::linalg::Mat;
use crate::surrogate::tpwl::AffinePieces;

/// One interval's exact collocation map of a single-piece model: x_{k+1} = Phi x_k +
/// sum_j G_j [u_k; d_kj] + g0.
#[derive(Debug, Clone)]
pub struct IntervalMap {
    pub phi: Mat,
    /// Per collocation point j, the map of that point's input [u; d].
    pub g: Vec<Mat>,
    pub g0: Vec<f64>,
}

impl IntervalMap {
    /// The map of `pc`'s single piece over an interval of length `ts` with Radau degree
    /// `degree`.
    pub fn of(pc: &AffinePieces, ts: f64, degree: usize) -> Result<Self> {
        if pc.len() != 1 {
            bail!(
                "the condensed transcription needs a single-piece model, this one has {} pieces",
                pc.len()
            );
        }
        let (a, b, e) = (&pc.a[0], &pc.b[0], &pc.e[0]);
        let nx = a.nrows();
        let c = derivative_matrix(degree);
        let dim = degree * nx;
        let m = Mat::from_fn(dim, dim, |row, col| {
            let (j, r) = (row / nx, col / nx);
            let (i, l) = (row % nx, col % nx);
            let identity = if i == l { c[r + 1][j] } else { 0.0 };
            identity - if j == r { ts * a[(i, l)] } else { 0.0 }
        });
        // The last block row of M^-1: solve M' Y = E_d (E_d the last nx unit columns).
        let last = Mat::from_fn(
            dim,
            nx,
            |i, l| {
                if i == (degree - 1) * nx + l {
                    1.0
                } else {
                    0.0
                }
            },
        );
        let Some(inv_last_t) = m.transpose().lu().solve(&last) else {
            bail!(
                "the collocation equations of the single-piece model are singular at ts = {ts} \
                 (degree {degree}): an interval has no unique collocation solution"
            );
        };
        // R = Y' (nx x dim): R_j its j-th nx-column block.
        let r = inv_last_t.transpose();
        let block = |j: usize| r.columns(j * nx, nx).into_owned();
        let mut phi = Mat::zeros(nx, nx);
        let mut g = Vec::with_capacity(degree);
        let mut g0 = vec![0.0; nx];
        for j in 0..degree {
            let rj = block(j);
            phi -= &rj * c[0][j];
            g.push(&rj * b * ts);
            let re = &rj * nalgebra::DVector::from_column_slice(e);
            for (acc, v) in g0.iter_mut().zip(re.iter()) {
                *acc += ts * v;
            }
        }
        if !phi
            .iter()
            .chain(g.iter().flat_map(|m| m.iter()))
            .all(|v| v.is_finite())
        {
            bail!("the condensed map of the single-piece model is not finite at ts = {ts}");
        }
        Ok(IntervalMap { phi, g, g0 })
    }
}

/// The condensed symbolic horizon: w blocks [u~_k], p = [x_0; D_0; ..; D_{n degree}] as in the
/// sparse form (`nd > 0`: the disturbance from p's slots, slot 0 at t_0 and slot
/// 1 + k degree + j at collocation point j of interval k; otherwise the nominal one),
/// y_k = C x_k + D [u_k; d at slot k degree] + h, no constraints.
pub(super) fn condensed_symbolic<E: Expr>(
    pc: &AffinePieces,
    map: &IntervalMap,
    (n, degree): (usize, usize),
    nd: usize,
    u_scale: &[f64],
) -> Result<Symbolic<E>> {
    let nx = map.phi.nrows();
    let nu = u_scale.len();
    let w = E::sym("w", n * nu, 1)?;
    let slots = if nd > 0 { 1 + n * degree } else { 0 };
    let p = E::sym("x0", nx + nd * slots, 1)?;
    let nominal = E::column(&pc.d_nominal);
    // The pieces' input [u; d] at slot i.
    let ext = |u: &E, i: usize| -> Result<E> {
        Ok(match (pc.nd, nd) {
            (0, _) => u.clone(),
            (_, 0) => E::vertcat(&[u.clone(), nominal.clone()])?,
            _ => E::vertcat(&[u.clone(), p.rows_range(nx + i * nd..nx + (i + 1) * nd)?])?,
        })
    };
    let constant =
        |m: &Mat| -> Result<E> { Ok(E::from_dense_sparse(m.nrows(), m.ncols(), m.as_slice())?) };
    let phi = constant(&map.phi)?;
    let g: Vec<E> = map.g.iter().map(constant).collect::<Result<_>>()?;
    let g0 = E::column(&map.g0);
    let (cm, dm, h) = (
        constant(&pc.c[0])?,
        constant(&pc.d[0])?,
        E::column(&pc.h[0]),
    );
    let output = |x: &E, u: &E, i: usize| -> Result<E> {
        Ok(cm.mtimes(x)? + dm.mtimes(&ext(u, i)?)? + h.clone())
    };
    let usc = E::column(u_scale);
    let mut xk = if nd > 0 {
        p.rows_range(0..nx)?
    } else {
        p.clone()
    };
    let (mut u, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n + 1));
    for k in 0..n {
        let uk = w.rows_range(k * nu..(k + 1) * nu)? * usc.clone();
        y.push(output(&xk, &uk, k * degree)?);
        let mut next = phi.mtimes(&xk)? + g0.clone();
        for (j, gj) in g.iter().enumerate() {
            next = next + gj.mtimes(&ext(&uk, 1 + k * degree + j)?)?;
        }
        xk = next;
        u.push(uk);
    }
    y.push(output(&xk, &u[n - 1], n * degree)?);
    Ok(Symbolic {
        w,
        p,
        u,
        y,
        g: E::zeros(0, 1)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scalar single piece dx/dt = a x + b u + e.
    fn scalar_piece(a: f64, b: f64, e: f64) -> AffinePieces {
        let mut pc = AffinePieces::new(vec![1.0], 1.0, 1.0);
        pc.a.push(Mat::from_element(1, 1, a));
        pc.b.push(Mat::from_element(1, 1, b));
        pc.e.push(vec![e]);
        pc
    }

    /// One piece dx/dt = a x + b u + e (scalar): implicit Euler (degree 1) gives
    /// x+ = (x + ts (b u + e)) / (1 - ts a) by hand.
    #[test]
    fn implicit_euler_map_by_hand() {
        let pc = scalar_piece(-3.0, 2.0, 0.5);
        let map = IntervalMap::of(&pc, 0.25, 1).unwrap();
        let den = 1.0 + 0.75;
        assert!((map.phi[(0, 0)] - 1.0 / den).abs() < 1e-15);
        assert!((map.g[0][(0, 0)] - 0.25 * 2.0 / den).abs() < 1e-15);
        assert!((map.g0[0] - 0.25 * 0.5 / den).abs() < 1e-15);
    }

    /// Degree 3 on dx/dt = a x: Radau IIA's stability function R(z) = (1 + 2z/5 + z^2/20) /
    /// (1 - 3z/5 + 3z^2/20 - z^3/60), z = ts a (Hairer & Wanner, Solving ODEs II, IV.5).
    #[test]
    fn radau_iia_degree_three_stability_function() {
        let pc = scalar_piece(-2.0, 0.0, 0.0);
        let z: f64 = 0.7 * -2.0;
        let r = (1.0 + 2.0 * z / 5.0 + z * z / 20.0)
            / (1.0 - 3.0 * z / 5.0 + 3.0 * z * z / 20.0 - z * z * z / 60.0);
        let map = IntervalMap::of(&pc, 0.7, 3).unwrap();
        assert!(
            (map.phi[(0, 0)] - r).abs() < 1e-13,
            "{} vs {r}",
            map.phi[(0, 0)]
        );
    }
}
