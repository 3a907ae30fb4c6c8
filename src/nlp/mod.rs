//! NLPs of the study, built symbolically with CasADi (SX) and solved by IPOPT with the exact
//! Hessian: the economic steady-state optimisation ([`steady_state`]), the prediction over a
//! horizon for every model family ([`horizon`]), and the tracking and economic MPC controllers
//! ([`controller`]), on either IPOPT backend ([`backend`]: CasADi's nlpsol, or Debian's Ipopt
//! driven from Rust, [`casadi_ffi::debian_ipopt`]).
pub mod backend;
pub mod blas;
pub mod collocation;
pub mod compiled;
pub mod condense;
pub mod controller;
pub mod horizon;
pub mod ocp_qp;
pub mod rti;
pub mod setup_dir;
pub mod stagewise;
pub mod steady_state;

/// Variable scale of a state: |x_nominal| floored at 1e-3 of the largest magnitude of its kind
/// and at 1e-6. Decision variables are x / scale, and dynamics residuals are divided by it.
///
/// A nominal state of zeros carries no magnitude: the scale is then 1. That is the POD-TPWL
/// model, whose coordinates z = U^T S^-1 (x - x_ref) are already scaled deviations (O(1) over
/// the training data) and zero at the nominal point. Measured before this rule, when every z
/// got the 1e-6 floor (scaled variables of 1e6, residuals multiplied by 1e6): alkylation
/// POD-TPWL-5 tracking MPC started at a primal infeasibility of 2e5 and hit the iteration limit
/// on some linear-solver settings.
pub fn state_scale(x_nominal: &[f64]) -> Vec<f64> {
    let top = x_nominal.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if top == 0.0 {
        return vec![1.0; x_nominal.len()];
    }
    x_nominal
        .iter()
        .map(|v| v.abs().max(1e-3 * top).max(1e-6))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::state_scale;

    /// The floors of `state_scale`, and unit scale for a nominal state of zeros (POD-TPWL's
    /// coordinates), which used to get 1e-6 for every coordinate.
    #[test]
    fn state_scale_floors_and_zero_nominal() {
        let s = state_scale(&[200.0, -0.05, 0.0]);
        assert_eq!(s, vec![200.0, 0.2, 0.2]);
        let s = state_scale(&[1e-12, 0.0]);
        assert_eq!(s, vec![1e-6, 1e-6]);
        assert_eq!(state_scale(&[0.0; 4]), vec![1.0; 4]);
    }
}
