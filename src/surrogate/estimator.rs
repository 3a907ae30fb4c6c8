//! State estimation for the closed loop, behind one trait: each prediction model comes with the
//! map from the plant's measurement to its own initial condition (the controller's parameters).
//!
//! - [`FullState`]: the measured plant state itself (original model, TPWL);
//! - the POD projection z = U^T S^-1 (x - x_ref) ([`PodBasis`](super::pod::PodBasis));
//! - a steady-state Kalman filter on the identified LTI model driven by the measured outputs
//!   and the applied inputs ([`SteadyKalmanFilter`](super::kalman::SteadyKalmanFilter));
//! - the last N_past measured input/output samples ([`PastWindow`], NN predictor).
//!
//! The closed loop calls `estimate` at each sampling time and `advance` after applying the input.

/// A model's initial-condition map / state estimator.
pub trait Estimator {
    /// The model's initial condition at a sampling time from the plant's measured state `x` and
    /// output `y`.
    fn estimate(&mut self, x: &[f64], y: &[f64]) -> Vec<f64>;
    /// Record the step: this step's estimate, measured output `y` and the applied input `u`.
    fn advance(&mut self, estimate: &[f64], y: &[f64], u: &[f64]);
}

/// The measured state is the model's state.
#[derive(Debug, Clone, Copy, Default)]
pub struct FullState;

impl Estimator for FullState {
    fn estimate(&mut self, x: &[f64], _y: &[f64]) -> Vec<f64> {
        x.to_vec()
    }
    fn advance(&mut self, _estimate: &[f64], _y: &[f64], _u: &[f64]) {}
}

/// The last `n_past - 1` applied inputs and measured outputs, then the current output:
/// [u_{k-n+1}, y_{k-n+1}, ..., u_{k-1}, y_{k-1}, y_k]. Before the start the plant is taken to
/// have been at rest with input `u0` and output `y0`.
#[derive(Debug, Clone)]
pub struct PastWindow {
    n_past: usize,
    u_hist: Vec<Vec<f64>>,
    y_hist: Vec<Vec<f64>>,
}

impl PastWindow {
    pub fn new(n_past: usize, u0: Vec<f64>, y0: Vec<f64>) -> Self {
        let n = n_past.max(1);
        PastWindow {
            n_past: n,
            u_hist: vec![u0; n],
            y_hist: vec![y0; n],
        }
    }
}

impl Estimator for PastWindow {
    fn estimate(&mut self, _x: &[f64], y: &[f64]) -> Vec<f64> {
        let len = self.u_hist.len();
        let mut p = Vec::new();
        for t in len + 1 - self.n_past..len {
            p.extend(&self.u_hist[t]);
            p.extend(&self.y_hist[t]);
        }
        p.extend(y);
        p
    }
    fn advance(&mut self, _estimate: &[f64], y: &[f64], u: &[f64]) {
        self.u_hist.push(u.to_vec());
        self.y_hist.push(y.to_vec());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-built window: n_past = 3, one input and one output channel.
    #[test]
    fn past_window_orders_inputs_and_outputs() {
        let mut w = PastWindow::new(3, vec![0.5], vec![10.0]);
        assert_eq!(w.estimate(&[], &[11.0]), vec![0.5, 10.0, 0.5, 10.0, 11.0]);
        w.advance(&[], &[11.0], &[1.5]);
        assert_eq!(w.estimate(&[], &[12.0]), vec![0.5, 10.0, 1.5, 11.0, 12.0]);
        w.advance(&[], &[12.0], &[2.5]);
        assert_eq!(w.estimate(&[], &[13.0]), vec![1.5, 11.0, 2.5, 12.0, 13.0]);
    }
}
