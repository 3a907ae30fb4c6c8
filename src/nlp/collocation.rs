//! Direct collocation with Radau IIA points: on each sampling interval [t_k, t_k + h] the state
//! is a polynomial through x_k = Z_0 and the stage values Z_1..Z_d at tau_j h; the collocation
//! equations are
//!
//! ```text
//! sum_{r=0..d} C[r][j] Z_r = h f(Z_j, u_k),   j = 1..d,   and x_{k+1} = Z_d (tau_d = 1),
//! ```
//!
//! with `C[r][j]` = dL_r/dtau(tau_j) for the Lagrange basis L_r on (0, tau_1, ..., tau_d). Radau
//! IIA is L-stable and stiffly accurate (order 2d - 1), which suits the stiff BSM1.

/// Radau IIA collocation points on (0, 1] for degree 1..=4.
pub fn radau_points(degree: usize) -> Vec<f64> {
    let s6 = 6f64.sqrt();
    match degree {
        1 => vec![1.0],
        2 => vec![1.0 / 3.0, 1.0],
        3 => vec![(4.0 - s6) / 10.0, (4.0 + s6) / 10.0, 1.0],
        4 => vec![0.088587959512704, 0.409466864440735, 0.787659461760847, 1.0],
        _ => vec![],
    }
}

/// The derivative matrix `C[r][j]` (r = 0..=d, j = 1..=d stored at index j-1).
pub fn derivative_matrix(degree: usize) -> Vec<Vec<f64>> {
    let mut tau = vec![0.0];
    tau.extend(radau_points(degree));
    let d = degree;
    let mut c = vec![vec![0.0; d]; d + 1];
    for r in 0..=d {
        // L_r(t) = prod_{m != r} (t - tau_m) / (tau_r - tau_m); derivative at tau_j.
        for j in 1..=d {
            let mut deriv = 0.0;
            for k in 0..=d {
                if k == r {
                    continue;
                }
                let mut term = 1.0 / (tau[r] - tau[k]);
                for m in 0..=d {
                    if m != r && m != k {
                        term *= (tau[j] - tau[m]) / (tau[r] - tau[m]);
                    }
                }
                deriv += term;
            }
            c[r][j - 1] = deriv;
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Collocating y' = lambda y over one interval reproduces the Radau IIA stability function
    /// R(z) = (1 + z/3) / (1 - 2z/3 + z^2/6) for degree 2 (Hairer & Wanner II, Table 5.5).
    #[test]
    fn radau2_matches_stability_function() {
        let c = derivative_matrix(2);
        let z: f64 = -0.7;
        // Unknowns Z1, Z2 with Z0 = 1: sum_r C[r][j] Z_r = z Z_j.
        let (a11, a12, b1) = (c[1][0] - z, c[2][0], -c[0][0]);
        let (a21, a22, b2) = (c[1][1], c[2][1] - z, -c[0][1]);
        let det = a11 * a22 - a12 * a21;
        let z2 = (a11 * b2 - a21 * b1) / det;
        let r = (1.0 + z / 3.0) / (1.0 - 2.0 * z / 3.0 + z * z / 6.0);
        assert!((z2 - r).abs() < 1e-14, "{z2} vs {r}");
    }

    /// Each column of C sums to zero (constants have zero derivative) and C integrates
    /// polynomials of degree d exactly.
    #[test]
    fn derivative_matrix_is_exact_on_polynomials() {
        for d in 1..=4 {
            let c = derivative_matrix(d);
            let mut tau = vec![0.0];
            tau.extend(radau_points(d));
            for j in 0..d {
                let s: f64 = (0..=d).map(|r| c[r][j]).sum();
                assert!(s.abs() < 1e-10);
                let deriv: f64 = (0..=d).map(|r| c[r][j] * tau[r].powi(d as i32)).sum();
                let want = d as f64 * tau[j + 1].powi(d as i32 - 1);
                assert!((deriv - want).abs() < 1e-9, "d = {d}");
            }
        }
    }
}
