//! A stiff ODE integrator owned by Rust: TR-BDF2 (Bank et al. 1985; Hosea & Shampine 1996, the
//! method of MATLAB's ode23tb), an L-stable, stiffly accurate ESDIRK of order 2 with an embedded
//! order-3 error estimate and adaptive steps.
//!
//! With gamma = 2 - sqrt(2), d = gamma/2, w = sqrt(2)/4, one step from (t, y) of size h is
//!
//! ```text
//! Z1 = y
//! Z2 = y + d h (f(Z1) + f(Z2))                  (trapezoidal rule to t + gamma h)
//! Z3 = y + h (w f(Z1) + w f(Z2) + d f(Z3))      (BDF2 to t + h);  y_new = Z3
//! err = (I - d h J)^-1 h [(w - (1-w)/3) f1 + (w - (3w+1)/3) f2 + (d - d/3) f3]
//! ```
//!
//! Both implicit stages share the iteration matrix I - d h J, solved by a dense LU with partial
//! pivoting; J is the exact Jacobian supplied by the system (CasADi for the plants) and is
//! reused across steps until a Newton iteration converges slowly or fails. The error estimate is
//! filtered through the same LU (Shampine's device), which keeps it bounded on stiff components.
//! Steps are accepted when the weighted RMS of err with weights `atol + rtol |y|` is <= 1.
use serde::{Deserialize, Serialize};

/// The system dy/dt = f(t, y).
pub trait OdeSystem {
    fn dim(&self) -> usize;
    /// dy = f(t, y).
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), String>;
    /// Dense row-major Jacobian df/dy at (t, y), `jac[i * n + j] = d f_i / d y_j`.
    fn jacobian(&mut self, t: f64, y: &[f64], jac: &mut [f64]) -> Result<(), String>;
}

/// Tolerances and limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdeOptions {
    pub rtol: f64,
    pub atol: f64,
    /// Initial step (model time units); `None` picks one from the derivative norm.
    pub h0: Option<f64>,
    /// Largest step (model time units); `None` = unbounded.
    pub h_max: Option<f64>,
    /// Maximum steps per `integrate` call.
    pub max_steps: usize,
}

impl Default for OdeOptions {
    fn default() -> Self {
        OdeOptions {
            rtol: 1e-6,
            atol: 1e-6,
            h0: None,
            h_max: None,
            max_steps: 1_000_000,
        }
    }
}

/// Counters accumulated over the integrator's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OdeStats {
    pub steps: u64,
    pub rejected: u64,
    pub rhs_evals: u64,
    pub jac_evals: u64,
    pub lu_factorizations: u64,
    pub newton_iterations: u64,
    pub newton_failures: u64,
}

/// Integration failure with the time and step where it happened.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdeError {
    #[error("integrator: step size {h:.3e} underflow at t = {t} (stiffness or a discontinuity the step control cannot resolve)")]
    StepTooSmall { t: f64, h: f64 },
    #[error(
        "integrator: more than {max} steps between t = {t0} and t = {t1} (stopped at t = {t})"
    )]
    TooManySteps {
        max: usize,
        t0: f64,
        t1: f64,
        t: f64,
    },
    #[error("integrator: non-finite state or derivative at t = {t}")]
    NonFinite { t: f64 },
    #[error("integrator: singular iteration matrix at t = {t}, h = {h:.3e}")]
    Singular { t: f64, h: f64 },
    #[error("integrator: the system failed at t = {t}: {msg}")]
    System { t: f64, msg: String },
    #[error("integrator: invalid interval [{t0}, {t1}] or state of length {got} for a system of dimension {want}")]
    Invalid {
        t0: f64,
        t1: f64,
        got: usize,
        want: usize,
    },
}

const GAMMA: f64 = 2.0 - std::f64::consts::SQRT_2;
const D: f64 = GAMMA / 2.0;
const W: f64 = std::f64::consts::SQRT_2 / 4.0;
const E1: f64 = W - (1.0 - W) / 3.0;
const E2: f64 = W - (3.0 * W + 1.0) / 3.0;
const E3: f64 = D - D / 3.0;
const NEWTON_MAX: usize = 8;

/// Dense LU factorisation with partial pivoting (row-major, in place).
///
/// Kept in place of nalgebra's `LU` (the matrix type of the root crate): the elimination skips
/// rows whose multiplier is zero, and the plants' iteration matrices I - d h J are sparse, so on
/// BSM1 (145 states) this factorisation is far cheaper than a dense one. nalgebra's LU, which
/// always eliminates the full trailing block, made `simulate --plant bsm1 --days 200` 1.4-2.1x
/// slower with the same results (docs/performance.md, P23).
#[derive(Debug, Clone, Default)]
pub struct DenseLu {
    n: usize,
    a: Vec<f64>,
    piv: Vec<usize>,
}

impl DenseLu {
    /// Factor the n x n row-major matrix `m`; `false` if it is numerically singular.
    pub fn factor(&mut self, n: usize, m: &[f64]) -> bool {
        self.n = n;
        self.a.clear();
        self.a.extend_from_slice(m);
        self.piv.resize(n, 0);
        let a = &mut self.a;
        for k in 0..n {
            let mut p = k;
            let mut best = a[k * n + k].abs();
            for i in k + 1..n {
                let v = a[i * n + k].abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if best == 0.0 || !best.is_finite() {
                return false;
            }
            self.piv[k] = p;
            if p != k {
                for j in 0..n {
                    a.swap(k * n + j, p * n + j);
                }
            }
            let inv = 1.0 / a[k * n + k];
            for i in k + 1..n {
                let l = a[i * n + k] * inv;
                if l != 0.0 {
                    a[i * n + k] = l;
                    let (top, bottom) = a.split_at_mut(i * n);
                    let row_k = &top[k * n + k + 1..k * n + n];
                    let row_i = &mut bottom[k + 1..n];
                    for (x, y) in row_i.iter_mut().zip(row_k) {
                        *x -= l * y;
                    }
                } else {
                    a[i * n + k] = 0.0;
                }
            }
        }
        true
    }

    /// Solve A x = b in place.
    pub fn solve(&self, b: &mut [f64]) {
        let n = self.n;
        let a = &self.a;
        for k in 0..n {
            b.swap(k, self.piv[k]);
        }
        for i in 0..n {
            let mut s = b[i];
            for j in 0..i {
                s -= a[i * n + j] * b[j];
            }
            b[i] = s;
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for j in i + 1..n {
                s -= a[i * n + j] * b[j];
            }
            b[i] = s / a[i * n + i];
        }
    }
}

/// TR-BDF2 integrator; keeps its step size and Jacobian between calls (useful in closed loop).
#[derive(Debug, Clone)]
pub struct TrBdf2 {
    pub options: OdeOptions,
    pub stats: OdeStats,
    h: Option<f64>,
    n: usize,
    jac: Vec<f64>,
    jac_fresh: bool,
    jac_valid: bool,
    lu: DenseLu,
    lu_h: f64,
    lu_valid: bool,
    // work vectors
    f1: Vec<f64>,
    f2: Vec<f64>,
    f3: Vec<f64>,
    z2: Vec<f64>,
    z3: Vec<f64>,
    res: Vec<f64>,
    err: Vec<f64>,
    mat: Vec<f64>,
}

impl TrBdf2 {
    pub fn new(options: OdeOptions) -> Self {
        TrBdf2 {
            options,
            stats: OdeStats::default(),
            h: options.h0,
            n: 0,
            jac: vec![],
            jac_fresh: false,
            jac_valid: false,
            lu: DenseLu::default(),
            lu_h: 0.0,
            lu_valid: false,
            f1: vec![],
            f2: vec![],
            f3: vec![],
            z2: vec![],
            z3: vec![],
            res: vec![],
            err: vec![],
            mat: vec![],
        }
    }

    /// Forget the Jacobian and step size (e.g. after a jump in the inputs).
    pub fn reset(&mut self) {
        self.jac_valid = false;
        self.lu_valid = false;
        self.h = self.options.h0;
    }

    /// Invalidate only the Jacobian (the next step re-evaluates it), keeping the step size.
    pub fn invalidate_jacobian(&mut self) {
        self.jac_valid = false;
        self.lu_valid = false;
    }

    /// The last accepted step size.
    pub fn step_size(&self) -> Option<f64> {
        self.h
    }

    fn ensure_dim(&mut self, n: usize) {
        if self.n != n {
            self.n = n;
            for v in [
                &mut self.f1,
                &mut self.f2,
                &mut self.f3,
                &mut self.z2,
                &mut self.z3,
                &mut self.res,
                &mut self.err,
            ] {
                v.resize(n, 0.0);
            }
            self.jac.resize(n * n, 0.0);
            self.mat.resize(n * n, 0.0);
            self.jac_valid = false;
            self.lu_valid = false;
        }
    }

    fn wrms(&self, v: &[f64], y: &[f64], y2: &[f64]) -> f64 {
        let (rtol, atol) = (self.options.rtol, self.options.atol);
        let mut s = 0.0;
        for i in 0..v.len() {
            let sc = atol + rtol * y[i].abs().max(y2[i].abs());
            let r = v[i] / sc;
            s += r * r;
        }
        (s / v.len() as f64).sqrt()
    }

    fn refresh_jacobian<S: OdeSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        y: &[f64],
    ) -> Result<(), OdeError> {
        sys.jacobian(t, y, &mut self.jac)
            .map_err(|msg| OdeError::System { t, msg })?;
        self.stats.jac_evals += 1;
        if self.jac.iter().any(|v| !v.is_finite()) {
            return Err(OdeError::NonFinite { t });
        }
        self.jac_valid = true;
        self.jac_fresh = true;
        self.lu_valid = false;
        Ok(())
    }

    fn factor(&mut self, t: f64, h: f64) -> Result<(), OdeError> {
        let n = self.n;
        let dh = D * h;
        for i in 0..n {
            for j in 0..n {
                self.mat[i * n + j] = -dh * self.jac[i * n + j];
            }
            self.mat[i * n + i] += 1.0;
        }
        self.stats.lu_factorizations += 1;
        if !self.lu.factor(n, &self.mat) {
            return Err(OdeError::Singular { t, h });
        }
        self.lu_h = h;
        self.lu_valid = true;
        Ok(())
    }

    /// Solve z = base + d h f(t, z) by simplified Newton from the guess in `z`.
    /// Returns Ok(true) on convergence, Ok(false) on divergence/slow convergence.
    #[allow(clippy::too_many_arguments)]
    fn newton<S: OdeSystem>(
        &mut self,
        sys: &mut S,
        t: f64,
        h: f64,
        base: &[f64],
        z: &mut [f64],
        fz: &mut [f64],
        y: &[f64],
    ) -> Result<bool, OdeError> {
        let n = self.n;
        let dh = D * h;
        let mut prev_norm = f64::INFINITY;
        for it in 0..NEWTON_MAX {
            sys.rhs(t, z, fz)
                .map_err(|msg| OdeError::System { t, msg })?;
            self.stats.rhs_evals += 1;
            self.stats.newton_iterations += 1;
            for i in 0..n {
                self.res[i] = base[i] + dh * fz[i] - z[i];
            }
            if self.res.iter().any(|v| !v.is_finite()) {
                return Ok(false);
            }
            let mut delta = std::mem::take(&mut self.res);
            self.lu.solve(&mut delta);
            for i in 0..n {
                z[i] += delta[i];
            }
            let norm = self.wrms(&delta, y, z);
            self.res = delta;
            if norm <= 1e-3 || (it > 0 && norm * norm / (prev_norm - norm).max(1e-300) <= 0.02) {
                // The stage derivative from the stage equation itself, f = (z - base) / (d h):
                // consistent with z and not amplified by the stiff Jacobian.
                for i in 0..n {
                    fz[i] = (z[i] - base[i]) / dh;
                }
                return Ok(fz.iter().all(|v| v.is_finite()));
            }
            if it > 0 && norm > 0.9 * prev_norm {
                return Ok(false);
            }
            prev_norm = norm;
        }
        Ok(false)
    }

    /// Advance `y` from `t0` to `t1` (> t0).
    pub fn integrate<S: OdeSystem>(
        &mut self,
        sys: &mut S,
        t0: f64,
        t1: f64,
        y: &mut [f64],
    ) -> Result<(), OdeError> {
        let n = sys.dim();
        if y.len() != n || t1 <= t0 || !t0.is_finite() || !t1.is_finite() {
            return Err(OdeError::Invalid {
                t0,
                t1,
                got: y.len(),
                want: n,
            });
        }
        if y.iter().any(|v| !v.is_finite()) {
            return Err(OdeError::NonFinite { t: t0 });
        }
        self.ensure_dim(n);
        let mut t = t0;
        let mut f1 = std::mem::take(&mut self.f1);
        let mut f2 = std::mem::take(&mut self.f2);
        let mut f3 = std::mem::take(&mut self.f3);
        let mut z2 = std::mem::take(&mut self.z2);
        let mut z3 = std::mem::take(&mut self.z3);
        let result = (|| -> Result<(), OdeError> {
            sys.rhs(t, y, &mut f1)
                .map_err(|msg| OdeError::System { t, msg })?;
            self.stats.rhs_evals += 1;
            if f1.iter().any(|v| !v.is_finite()) {
                return Err(OdeError::NonFinite { t });
            }
            let span = t1 - t0;
            let mut h = match self.h {
                Some(h) => h,
                None => {
                    // Hairer-Norsett-Wanner's starting step: 0.01 ||y|| / ||f|| in the weighted norm.
                    let d0 = self.wrms(y, y, y);
                    let d1 = self.wrms(&f1, y, y);
                    if d0 < 1e-5 || d1 < 1e-5 {
                        (1e-6 * span).max(1e-10 * span)
                    } else {
                        (0.01 * d0 / d1).min(span)
                    }
                }
            }
            .min(self.options.h_max.unwrap_or(f64::INFINITY));
            let h_min = 1e-15 * t1.abs().max(span);
            let mut steps = 0usize;
            // Rounding can leave a remainder of a few ulps at the end of the interval; snap it.
            let snap = 64.0 * f64::EPSILON * t1.abs().max(span);
            while t1 - t > snap {
                if steps >= self.options.max_steps {
                    return Err(OdeError::TooManySteps {
                        max: self.options.max_steps,
                        t0,
                        t1,
                        t,
                    });
                }
                steps += 1;
                let remaining = t1 - t;
                let last = h >= remaining - snap;
                // Split the last two steps evenly rather than ending on a sliver.
                let hs = if last {
                    remaining
                } else if h > 0.5 * remaining {
                    0.5 * remaining
                } else {
                    h
                };
                if hs < h_min {
                    return Err(OdeError::StepTooSmall { t, h: hs });
                }
                if !self.jac_valid {
                    self.refresh_jacobian(sys, t, y)?;
                }
                // The iteration matrix only steers the simplified Newton iteration: keep the
                // factorisation while the step differs from the factored one by <= 10 %.
                if !self.lu_valid || (hs - self.lu_h).abs() > 0.1 * self.lu_h {
                    self.factor(t, hs)?;
                }
                // Stage 2 (trapezoid): guess by explicit Euler.
                for i in 0..n {
                    z2[i] = y[i] + GAMMA * hs * f1[i];
                }
                let base2: Vec<f64> = (0..n).map(|i| y[i] + D * hs * f1[i]).collect();
                let ok2 = self.newton(sys, t + GAMMA * hs, hs, &base2, &mut z2, &mut f2, y)?;
                let mut ok = ok2;
                if ok {
                    // Stage 3 (BDF2): guess by extrapolation through y and Z2.
                    for i in 0..n {
                        z3[i] = y[i] + (z2[i] - y[i]) / GAMMA;
                    }
                    let base3: Vec<f64> = (0..n).map(|i| y[i] + hs * W * (f1[i] + f2[i])).collect();
                    ok = self.newton(sys, t + hs, hs, &base3, &mut z3, &mut f3, y)?;
                }
                if !ok {
                    self.stats.newton_failures += 1;
                    if self.jac_fresh {
                        h = hs * 0.25;
                    } else {
                        h = hs;
                        self.jac_valid = false;
                    }
                    self.lu_valid = false;
                    continue;
                }
                // Error estimate, filtered through (I - d h J)^-1.
                let mut err = std::mem::take(&mut self.err);
                for i in 0..n {
                    err[i] = hs * (E1 * f1[i] + E2 * f2[i] + E3 * f3[i]);
                }
                self.lu.solve(&mut err);
                let en = self.wrms(&err, y, &z3);
                self.err = err;
                if !en.is_finite() {
                    return Err(OdeError::NonFinite { t });
                }
                let fac = if en == 0.0 {
                    5.0
                } else {
                    (0.9 * en.powf(-1.0 / 3.0)).clamp(0.2, 5.0)
                };
                if en <= 1.0 {
                    t = if last { t1 } else { t + hs };
                    y.copy_from_slice(&z3);
                    f1.copy_from_slice(&f3);
                    self.stats.steps += 1;
                    self.jac_fresh = false;
                    // Keep h (and the LU) when the proposed change is small.
                    let proposal = hs * fac;
                    if !last || proposal < h {
                        h = if (1.0..1.5).contains(&fac) {
                            hs
                        } else {
                            proposal
                        };
                    }
                    h = h.min(self.options.h_max.unwrap_or(f64::INFINITY));
                } else {
                    self.stats.rejected += 1;
                    h = hs * fac.min(0.9);
                    // A rejected step after a stale Jacobian: refresh it.
                    if !self.jac_fresh {
                        self.jac_valid = false;
                    }
                }
            }
            if t != t1 {
                // Advance the state over the snapped remainder with one explicit Euler step.
                let dt = t1 - t;
                for i in 0..n {
                    y[i] += dt * f1[i];
                }
            }
            self.h = Some(h);
            Ok(())
        })();
        self.f1 = f1;
        self.f2 = f2;
        self.f3 = f3;
        self.z2 = z2;
        self.z3 = z3;
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y' = lambda (y - cos t) - sin t, exact solution y = cos t for y(0) = 1; stiff for lambda << 0.
    struct Prothero {
        lambda: f64,
    }
    impl OdeSystem for Prothero {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), String> {
            dy[0] = self.lambda * (y[0] - t.cos()) - t.sin();
            Ok(())
        }
        fn jacobian(&mut self, _t: f64, _y: &[f64], j: &mut [f64]) -> Result<(), String> {
            j[0] = self.lambda;
            Ok(())
        }
    }

    /// Robertson's chemical kinetics (Hairer & Wanner II, §IV.1), the standard stiff test.
    struct Robertson;
    impl OdeSystem for Robertson {
        fn dim(&self) -> usize {
            3
        }
        fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), String> {
            dy[0] = -0.04 * y[0] + 1e4 * y[1] * y[2];
            dy[2] = 3e7 * y[1] * y[1];
            dy[1] = -dy[0] - dy[2];
            Ok(())
        }
        fn jacobian(&mut self, _t: f64, y: &[f64], j: &mut [f64]) -> Result<(), String> {
            j.copy_from_slice(&[
                -0.04,
                1e4 * y[2],
                1e4 * y[1],
                0.04,
                -1e4 * y[2] - 6e7 * y[1],
                -1e4 * y[1],
                0.0,
                6e7 * y[1],
                0.0,
            ]);
            Ok(())
        }
    }

    #[test]
    fn coefficients_satisfy_order_conditions() {
        // b = (w, w, d), c = (0, gamma, 1): sum b = 1, sum b c = 1/2.
        assert!((2.0 * W + D - 1.0).abs() < 1e-15);
        assert!((W * GAMMA + D - 0.5).abs() < 1e-15);
        // Embedded b^ = (1-w)/3, (3w+1)/3, d/3 is third order: sum b^ c^2 = 1/3, sum b^ A c = 1/6.
        let bh = [(1.0 - W) / 3.0, (3.0 * W + 1.0) / 3.0, D / 3.0];
        assert!((bh.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!((bh[1] * GAMMA * GAMMA + bh[2] - 1.0 / 3.0).abs() < 1e-15);
        let ac = [0.0, D * GAMMA, W * GAMMA + D];
        assert!((bh[1] * ac[1] + bh[2] * ac[2] - 1.0 / 6.0).abs() < 1e-15);
    }

    #[test]
    fn stiff_prothero_robinson_is_accurate() {
        let mut sys = Prothero { lambda: -1e6 };
        let mut y = [1.0];
        let mut ig = TrBdf2::new(OdeOptions {
            rtol: 1e-8,
            atol: 1e-10,
            ..Default::default()
        });
        ig.integrate(&mut sys, 0.0, 10.0, &mut y).unwrap();
        assert!((y[0] - 10f64.cos()).abs() < 1e-7, "y = {}", y[0]);
        assert!(ig.stats.steps < 20_000, "{:?}", ig.stats);
    }

    #[test]
    fn robertson_matches_reference() {
        // Reference at t = 40 (Hairer & Wanner; also SUNDIALS cvRoberts_dns):
        // y = (0.7158271, 9.185535e-6, 0.2841637).
        let mut y = [1.0, 0.0, 0.0];
        let mut ig = TrBdf2::new(OdeOptions {
            rtol: 1e-8,
            atol: 1e-12,
            ..Default::default()
        });
        ig.integrate(&mut Robertson, 0.0, 40.0, &mut y).unwrap();
        assert!((y[0] - 0.7158271).abs() < 2e-6, "{y:?}");
        assert!((y[1] - 9.185535e-6).abs() < 2e-10, "{y:?}");
        assert!((y[2] - 0.2841637).abs() < 2e-6, "{y:?}");
        assert!(
            (y.iter().sum::<f64>() - 1.0).abs() < 1e-10,
            "mass conservation"
        );
    }

    #[test]
    fn iteration_matrix_solve_matches_hand_computation() {
        // d h J with h = 1 / D (so d h = 1) and a non-symmetric row-major J: the iteration
        // matrix I - J = [[1, -2, 0], [0, 1, -1], [-3, 0, 1]] (determinant 1 - 6 = -5) has the
        // largest entry of its first column below the diagonal, which forces a row exchange.
        // x = (1, 2, 1) gives b = (1 - 4, 2 - 1, -3 + 1) = (-3, 1, -2).
        let mut ig = TrBdf2::new(OdeOptions::default());
        ig.ensure_dim(3);
        ig.jac = vec![0.0, 2.0, 0.0, 0.0, 0.0, 1.0, 3.0, 0.0, 0.0];
        ig.factor(0.0, 1.0 / D).unwrap();
        let mut b = [-3.0, 1.0, -2.0];
        ig.lu.solve(&mut b);
        for (got, want) in b.iter().zip([1.0, 2.0, 1.0]) {
            assert!((got - want).abs() < 1e-14, "{b:?}");
        }
        // J = 1 / (d h): I - d h J = 0 is singular.
        let mut ig = TrBdf2::new(OdeOptions::default());
        ig.ensure_dim(1);
        ig.jac = vec![1.0];
        assert!(matches!(
            ig.factor(0.0, 1.0 / D),
            Err(OdeError::Singular { .. })
        ));
    }

    #[test]
    fn lu_solves_pivoting_system() {
        let m = [0.0, 2.0, 1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.0];
        let mut lu = DenseLu::default();
        assert!(lu.factor(3, &m));
        let mut b = [5.0, 6.0, 13.0]; // x = (1, 2, 1)... check: 0+4+1=5, 1+2+1=4? use computed b
        let x = [1.0, 2.0, 1.0];
        for i in 0..3 {
            b[i] = (0..3).map(|j| m[i * 3 + j] * x[j]).sum();
        }
        lu.solve(&mut b);
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14);
        }
        assert!(!lu.factor(2, &[1.0, 2.0, 2.0, 4.0]));
    }
}
