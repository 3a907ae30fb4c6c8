//! Economic steady-state optimisation:
//! (x_s, u_s) = argmin l_e(g(x, u), u)  s.t.  0 = f(x, u, d),  u in U,  y = g(x, u, d) >= 0.
//! Variables are scaled (x = s .* x~), the steady-state equations divided by s.
use anyhow::{bail, Result};
use casadi_ffi::{ipopt_quiet_options, Expr, Nlp, NlpInput, NlpSolver, SolveStatus, Sx};
use models::{DynPlant, PlantFunctions};
use serde::{Deserialize, Serialize};

use super::state_scale;

/// The optimum and IPOPT's verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteadyState {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub y: Vec<f64>,
    pub cost: f64,
    pub status: SolveStatus,
    pub iterations: i64,
}

/// Solve from the nominal operating point. `plant` supplies f, g (its smooth NLP variant where
/// it has one) and `cost` the economic stage cost l_e(y, u).
pub fn economic_steady_state(plant: &dyn DynPlant, cost: &dyn DynPlant) -> Result<SteadyState> {
    let op = plant.nominal();
    let (nx, nu) = (plant.nx(), plant.nu());
    let scale = state_scale(&op.x);
    let fun = PlantFunctions::new(plant)?;
    let w = Sx::sym("w", nx + nu, 1)?;
    let xs = w.rows_range(0..nx)?;
    let u = w.rows_range(nx..nx + nu)?;
    let x = xs * Sx::column(&scale);
    let d = Sx::column(&op.d);
    let xdot = fun.f.call(&[&x, &u, &d])?.remove(0);
    let y = fun.g.call(&[&x, &u, &d])?.remove(0);
    let f = cost.stage_cost_sx(&y, &u)?;
    let inv: Vec<f64> = scale.iter().map(|s| 1.0 / s).collect();
    let g = Sx::vertcat(&[xdot * Sx::column(&inv), y.clone()])?;
    let solver = NlpSolver::new(
        "steady_state",
        "ipopt",
        &Nlp {
            x: &w,
            f: &f,
            g: Some(&g),
            p: None,
        },
        &ipopt_quiet_options()
            .set("ipopt.tol", 1e-10)
            .set("ipopt.max_iter", 500),
    )?;
    let (ulo, uhi) = plant.input_bounds();
    let mut lbx = vec![0.0; nx];
    let mut ubx = vec![f64::INFINITY; nx];
    for i in 0..nx {
        if op.x[i] < 0.0 {
            lbx[i] = f64::NEG_INFINITY;
            ubx[i] = 0.0;
        }
    }
    lbx.extend(&ulo);
    ubx.extend(&uhi);
    let ny = plant.ny();
    let mut lbg = vec![0.0; nx];
    let mut ubg = vec![0.0; nx];
    lbg.extend(vec![0.0; ny]);
    ubg.extend(vec![f64::INFINITY; ny]);
    let mut x0: Vec<f64> = (0..nx).map(|i| op.x[i] / scale[i]).collect();
    x0.extend(&op.u);
    let sol = solver.solve(&NlpInput {
        x0,
        lbx,
        ubx,
        lbg,
        ubg,
        ..Default::default()
    })?;
    if sol.x.iter().any(|v| !v.is_finite()) {
        bail!(
            "steady-state optimisation returned non-finite values ({})",
            sol.status
        );
    }
    let x: Vec<f64> = (0..nx).map(|i| sol.x[i] * scale[i]).collect();
    let u = sol.x[nx..].to_vec();
    let y = plant.output_f64(&x, &u, &op.d)?;
    Ok(SteadyState {
        x,
        u,
        y,
        cost: sol.f,
        status: sol.status,
        iterations: sol.iterations,
    })
}
