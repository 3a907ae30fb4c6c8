//! 10-layer Takács secondary settler, non-reactive, solubles carried in every layer
//! (bsm1.md §4-5). Layers are numbered top (effluent, index 0) to bottom (underflow, index 9);
//! the feed enters layer 5 from the top (index 4).
use crate::scalar::{smooth, Scalar};

pub const LAYERS: usize = 10;
/// 0-based index of the feed layer.
pub const FEED: usize = 4;
pub const AREA: f64 = 1500.0;
pub const LAYER_HEIGHT: f64 = 0.4;
const V0_PRIME: f64 = 250.0;
const V0: f64 = 474.0;
const R_H: f64 = 0.000576;
const R_P: f64 = 0.00286;
pub const F_NS: f64 = 0.00228;
const X_T: f64 = 3000.0;

/// Widths of the smooth settler variant (m/d, g/(m^2 d), g/m^3). Documented defaults: the
/// smooth steady state differs from the exact one by < 1e-3 relative in every state.
/// [`SettlerSmoothing::forecast`] widens the flux width for NLPs on a dynamic influent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SettlerSmoothing {
    /// Width of max(0, v) and min(v0', v) in the settling velocity.
    pub velocity: f64,
    /// Width of min(J_i, J_{i+1}) in the gravity flux.
    pub flux: f64,
    /// Width of the X <= X_t switch above the feed layer.
    pub threshold: f64,
}

impl Default for SettlerSmoothing {
    fn default() -> Self {
        SettlerSmoothing {
            velocity: 0.1,
            flux: 1.0,
            threshold: 10.0,
        }
    }
}

/// Flux width (g/(m^2 d)) of [`SettlerSmoothing::forecast`].
pub const FORECAST_FLUX_WIDTH: f64 = 1000.0;

impl SettlerSmoothing {
    /// The widths for NLPs that take a dynamic influent over their horizon: the flux width
    /// [`FORECAST_FLUX_WIDTH`], the others the defaults.
    ///
    /// The layers below the feed sit on the kink of min(J_i, J_{i+1}): at the BSM1 steady state
    /// layers 5-9 hold the same TSS (356 g/m^3), their gravity fluxes J = v_s X are about
    /// 6.4e4 g/(m^2 d) and dJ/dX about 300 m/d, so the smooth min switches over about
    /// width / 300 g/m^3 of two layers' difference: 0.003 g/m^3 with the default 1 g/(m^2 d).
    /// Once a dynamic influent moves these layers across each other, the implicit-Euler
    /// collocation equations at that width have no Newton-reachable solution (IPOPT stalled at
    /// 7.7e-3 in the TSS balance of layers 7-8 even with the inputs fixed; the original model's
    /// dry-weather MPC and EMPC fell back on 9-13 of 24 steps); at 1000 g/(m^2 d) (3 g/m^3)
    /// every step converges (docs/performance.md P32). The cost: where J_i = J_{i+1} the smooth
    /// min is J - width / 2, which shifts the steady-state TSS of layers 5-9 by up to 0.63 % and
    /// l_e by 1e-5 relative. Constant-influent NLPs keep the default, so their closed loops do
    /// not move.
    pub fn forecast() -> Self {
        SettlerSmoothing {
            flux: FORECAST_FLUX_WIDTH,
            ..SettlerSmoothing::default()
        }
    }
}

/// Settler velocities (m/d): feed v_in = Qf/A, upward v_up = Qe/A, downward v_dn = Qu/A.
pub struct Velocities<S> {
    pub v_in: S,
    pub v_up: S,
    pub v_dn: f64,
}

/// d(TSS)/dt of the 10 layers for layer TSS `x`, feed TSS `x_f` (bsm1.md §4).
pub fn tss_rhs<S: Scalar>(
    x: &[S],
    x_f: &S,
    v: &Velocities<S>,
    smoothing: Option<SettlerSmoothing>,
) -> Vec<S> {
    let (v_in, v_up, v_dn) = (&v.v_in, &v.v_up, v.v_dn);
    let x_min = x_f.clone() * F_NS;
    let vs: Vec<S> = x
        .iter()
        .map(|xi| {
            let dx = xi.clone() - x_min.clone();
            let raw = ((dx.clone() * -R_H).exp() - (dx * -R_P).exp()) * V0;
            match smoothing {
                None => raw.max(&S::c(0.0)).min(&S::c(V0_PRIME)),
                Some(s) => {
                    let lo = smooth::max(&raw, &S::c(0.0), s.velocity);
                    smooth::min(&lo, &S::c(V0_PRIME), s.velocity)
                }
            }
        })
        .collect();
    let j: Vec<S> = (0..LAYERS).map(|i| vs[i].clone() * x[i].clone()).collect();
    let fmin = |a: &S, b: &S| match smoothing {
        None => a.min(b),
        Some(s) => smooth::min(a, b, s.flux),
    };
    // js[i] = gravity flux from layer i down into layer i+1, i = 0..8.
    let js: Vec<S> = (0..LAYERS - 1)
        .map(|i| {
            let m = fmin(&j[i], &j[i + 1]);
            if i < FEED {
                match smoothing {
                    None => S::if_le(&x[i + 1], &S::c(X_T), j[i].clone(), m),
                    Some(s) => {
                        let w = smooth::le_weight(&x[i + 1], &S::c(X_T), s.threshold);
                        w.clone() * j[i].clone() + (-w + 1.0) * m
                    }
                }
            } else {
                m
            }
        })
        .collect();
    let zero = S::c(0.0);
    let js_in = |i: usize| {
        if i == 0 {
            zero.clone()
        } else {
            js[i - 1].clone()
        }
    };
    let js_out = |i: usize| {
        if i == LAYERS - 1 {
            zero.clone()
        } else {
            js[i].clone()
        }
    };
    (0..LAYERS)
        .map(|i| {
            let flux = if i < FEED {
                (x[i + 1].clone() - x[i].clone()) * v_up.clone()
            } else if i == FEED {
                x_f.clone() * v_in.clone() - x[i].clone() * (v_up.clone() + v_dn)
            } else {
                (x[i - 1].clone() - x[i].clone()) * v_dn
            };
            (flux + js_in(i) - js_out(i)) / LAYER_HEIGHT
        })
        .collect()
}

/// d(S)/dt of one soluble component in the 10 layers, feed concentration `s_f`.
pub fn soluble_rhs<S: Scalar>(s: &[S], s_f: &S, v: &Velocities<S>) -> Vec<S> {
    let (v_in, v_up, v_dn) = (&v.v_in, &v.v_up, v.v_dn);
    (0..LAYERS)
        .map(|i| {
            let flux = if i < FEED {
                (s[i + 1].clone() - s[i].clone()) * v_up.clone()
            } else if i == FEED {
                s_f.clone() * v_in.clone() - s[i].clone() * (v_up.clone() + v_dn)
            } else {
                (s[i - 1].clone() - s[i].clone()) * v_dn
            };
            flux / LAYER_HEIGHT
        })
        .collect()
}
