//! The steady-state Kalman filter of the identified LTI model and the discrete algebraic
//! Riccati equation (DARE) behind its gain.
//!
//! Filter DARE for x+ = A x + w, y = C x + v (cov w = Q, cov v = R), P the a-priori covariance:
//!
//! ```text
//! P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q,   K = P C^T (C P C^T + R)^-1
//! ```
//!
//! solved by the structure-preserving doubling algorithm (Chu, Fan, Lin 2005) on the dual
//! (control-form) pencil, A_0 = A^T, G_0 = C^T R^-1 C, H_0 = Q, W_k = I + G_k H_k:
//!
//! ```text
//! A_k+1 = A_k W_k^-1 A_k,  G_k+1 = G_k + A_k W_k^-1 G_k A_k^T,  H_k+1 = H_k + A_k^T H_k W_k^-1 A_k
//! ```
//!
//! H_k converges quadratically to P; the iteration stops when the relative change of H falls
//! below `tol` and the DARE residual is then checked.
use anyhow::{bail, Result};
use nalgebra::DVector;

use super::estimator::Estimator;
use super::linalg::Mat;
use super::subspace::SubspaceModel;

/// Most doubling steps (each squares the convergence factor; 20 to 30 suffice in practice).
const MAX_DOUBLINGS: usize = 100;

/// The stabilising solution P of the filter DARE above, to relative change `tol`; errors when
/// the doubling does not converge or the DARE residual |P - rhs(P)|_F / max(1, |P|_F) exceeds
/// `1e3 tol`.
///
/// Scalar check (a = 1.2, c = 1, q = 1, r = 0.5): c^2 P^2 + (r (1 - a^2) - q c^2) P - q r = 0,
/// P = (1.22 + sqrt(1.22^2 + 2)) / 2.
///
/// ```
/// use mpc_compare::surrogate::{kalman::filter_dare, linalg::Mat};
/// let m = |v: f64| Mat::from_element(1, 1, v);
/// let p = filter_dare(&m(1.2), &m(1.0), &m(1.0), &m(0.5), 1e-13).unwrap();
/// assert!((p[(0, 0)] - (1.22 + (1.22f64.powi(2) + 2.0).sqrt()) / 2.0).abs() < 1e-12);
/// ```
pub fn filter_dare(a: &Mat, c: &Mat, q: &Mat, r: &Mat, tol: f64) -> Result<Mat> {
    let n = a.nrows();
    if a.ncols() != n || c.ncols() != n || q.shape() != (n, n) || !r.is_square() {
        bail!(
            "Riccati equation: inconsistent shapes A {:?}, C {:?}, Q {:?}, R {:?}",
            a.shape(),
            c.shape(),
            q.shape(),
            r.shape()
        );
    }
    let Some(r_chol) = r.clone().cholesky() else {
        bail!("Riccati equation: the measurement covariance R is not positive definite");
    };
    let mut ak = a.transpose();
    let mut gk = c.transpose() * r_chol.solve(c);
    let mut hk = q.clone();
    let eye = Mat::identity(n, n);
    for _ in 0..MAX_DOUBLINGS {
        let lu = (&eye + &gk * &hk).lu();
        let (Some(wa), Some(wg)) = (lu.solve(&ak), lu.solve(&gk)) else {
            bail!("Riccati equation: I + G H is singular in the doubling");
        };
        let h_next = &hk + ak.transpose() * &hk * &wa;
        let g_next = &gk + &ak * &wg * ak.transpose();
        let a_next = &ak * &wa;
        let change = (&h_next - &hk).norm() / h_next.norm().max(f64::MIN_POSITIVE);
        if !change.is_finite() {
            bail!("Riccati equation: the doubling diverged (is (A, C) detectable?)");
        }
        // Symmetrise against round-off drift.
        hk = (&h_next + h_next.transpose()) * 0.5;
        gk = (&g_next + g_next.transpose()) * 0.5;
        ak = a_next;
        if change <= tol {
            let res = dare_residual(a, c, q, r, &hk)?;
            if res > 1e3 * tol {
                bail!("Riccati equation: the doubling converged to a residual {res:.1e} (tolerance {:.0e})", 1e3 * tol);
            }
            return Ok(hk);
        }
    }
    bail!("Riccati equation: the doubling did not converge in {MAX_DOUBLINGS} steps")
}

/// |P - (A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q)|_F / max(1, |P|_F).
pub fn dare_residual(a: &Mat, c: &Mat, q: &Mat, r: &Mat, p: &Mat) -> Result<f64> {
    let apc = a * p * c.transpose();
    let s = c * p * c.transpose() + r;
    let Some(s_chol) = s.cholesky() else {
        bail!("Riccati equation: C P C^T + R is not positive definite");
    };
    let rhs = a * p * a.transpose() - &apc * s_chol.solve(&apc.transpose()) + q;
    Ok((p - rhs).norm() / p.norm().max(1.0))
}

/// Steady-state gain K = P C^T (C P C^T + R)^-1 for the DARE solution P.
pub fn kalman_gain(c: &Mat, r: &Mat, p: &Mat) -> Result<Mat> {
    let s = c * p * c.transpose() + r;
    let Some(s_chol) = s.cholesky() else {
        bail!("Kalman gain: C P C^T + R is not positive definite");
    };
    // K^T = S^-1 C P (P and S symmetric).
    Ok(s_chol.solve(&(c * p)).transpose())
}

/// Relative change at which the doubling stops.
pub const DARE_TOL: f64 = 1e-12;

/// Steady-state Kalman filter of a subspace model in its scaled coordinates (Q = I, R = 0.01 I,
/// started at x = 0): x_f = x_p + K (y_s - C x_p), x_p+ = A x_f + B u_s.
pub struct SteadyKalmanFilter {
    model: SubspaceModel,
    gain: Mat,
    x_pred: DVector<f64>,
}

impl SteadyKalmanFilter {
    pub fn new(model: &SubspaceModel) -> Result<Self> {
        let (a, c) = (&model.lti.a, &model.lti.c);
        let (n, l) = (a.nrows(), c.nrows());
        let q = Mat::identity(n, n);
        let r = Mat::identity(l, l) * 1e-2;
        let p = filter_dare(a, c, &q, &r, DARE_TOL)?;
        Ok(SteadyKalmanFilter {
            model: model.clone(),
            gain: kalman_gain(c, &r, &p)?,
            x_pred: DVector::zeros(n),
        })
    }

    /// The steady-state gain K (n x l).
    pub fn gain(&self) -> &Mat {
        &self.gain
    }
}

impl Estimator for SteadyKalmanFilter {
    /// Measurement update with the physical output y: the filtered state.
    fn estimate(&mut self, _x: &[f64], y: &[f64]) -> Vec<f64> {
        let m = &self.model;
        let ys = DVector::from_fn(y.len(), |j, _| (y[j] - m.y_ref[j]) / m.y_scale[j]);
        let innov = ys - &m.lti.c * &self.x_pred;
        (&self.x_pred + &self.gain * innov).data.into()
    }
    /// Time update with the filtered state and the applied physical input.
    fn advance(&mut self, estimate: &[f64], _y: &[f64], u: &[f64]) {
        let m = &self.model;
        let us = DVector::from_fn(u.len(), |j, _| (u[j] - m.u_ref[j]) / m.u_scale[j]);
        self.x_pred = &m.lti.a * DVector::from_column_slice(estimate) + &m.lti.b * us;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surrogate::linalg::from_rows;

    /// Scalar DARE, closed form (module docs): unstable a = 1.2 and stable a = 0.5.
    #[test]
    fn scalar_dare_matches_the_closed_form() {
        for (a, c, q, r) in [(1.2, 1.0, 1.0, 0.5), (0.5, 2.0, 0.3, 0.01)] {
            let m = |v: f64| Mat::from_element(1, 1, v);
            let p = filter_dare(&m(a), &m(c), &m(q), &m(r), DARE_TOL).unwrap();
            let b = r * (1.0 - a * a) - q * c * c;
            let want = (-b + (b * b + 4.0 * c * c * q * r).sqrt()) / (2.0 * c * c);
            assert!(
                (p[(0, 0)] - want).abs() < 1e-12 * want,
                "{} vs {want}",
                p[(0, 0)]
            );
            // K = P c / (c^2 P + r).
            let k = kalman_gain(&m(c), &m(r), &p).unwrap();
            assert!((k[(0, 0)] - want * c / (c * c * want + r)).abs() < 1e-12);
        }
    }

    /// A 3-state, 2-output system (A with an unstable mode): the DARE residual is at round-off
    /// and the solution equals the plain Riccati recursion P+ = A (P - K C P) A^T + Q iterated
    /// to convergence from P = I (an independent route), and A - A K C is stable.
    #[test]
    fn three_state_dare_residual_and_recursion_agree() {
        let a = from_rows(&[
            vec![1.05, 0.2, 0.0],
            vec![-0.1, 0.6, 0.15],
            vec![0.05, 0.0, 0.5],
        ])
        .unwrap();
        let c = from_rows(&[vec![1.0, 0.5, -0.2], vec![0.0, 1.0, 0.8]]).unwrap();
        let q = Mat::identity(3, 3);
        let r = Mat::identity(2, 2) * 1e-2;
        let p = filter_dare(&a, &c, &q, &r, DARE_TOL).unwrap();
        let res = dare_residual(&a, &c, &q, &r, &p).unwrap();
        assert!(res < 1e-12, "residual {res:e}");
        let mut pi = Mat::identity(3, 3);
        for _ in 0..2000 {
            let k = kalman_gain(&c, &r, &pi).unwrap();
            pi = &a * (&pi - &k * &c * &pi) * a.transpose() + &q;
        }
        assert!((&pi - &p).amax() < 1e-10 * p.amax(), "{pi} vs {p}");
        let k = kalman_gain(&c, &r, &p).unwrap();
        let closed = &a - &a * &k * &c;
        let rho = closed
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max);
        assert!(rho < 1.0, "spectral radius of A - A K C: {rho}");
    }

    /// (A, C) not detectable (an unstable mode C cannot see): a clear error, no panic.
    #[test]
    fn undetectable_pair_is_an_error() {
        let a = from_rows(&[vec![1.5, 0.0], vec![0.0, 0.5]]).unwrap();
        let c = from_rows(&[vec![0.0, 1.0]]).unwrap();
        let err = filter_dare(&a, &c, &Mat::identity(2, 2), &Mat::identity(1, 1), DARE_TOL)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("Riccati equation:"), "{err}");
    }
}
