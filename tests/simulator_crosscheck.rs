//! Our stiff integrator (TR-BDF2, `models::simulate`) against CasADi's CVODES on the same
//! symbolic plant: a varying piecewise-constant input over a few sampling intervals, both at
//! tight tolerances; every state agrees to 1e-6 relative (floor 1 on the scale).
use casadi_ffi::{Expr, Function, Options, Sx};
use models::integrator::OdeOptions;
use models::simulate::{ConstantDisturbance, Simulator};
use models::{Alkylation, Bsm1, DynPlant, PlantInfo};

/// Max over intervals and states of |ours - cvodes| / max(|cvodes|, 1).
fn max_relative_difference(plant: &dyn DynPlant, x0: &[f64], inputs: &[Vec<f64>], ts: f64) -> f64 {
    let (nx, nu) = (plant.nx(), plant.nu());
    let d = plant.nominal().d;
    let x = Sx::sym("x", nx, 1).unwrap();
    let p = Sx::sym("p", nu + d.len(), 1).unwrap();
    let pe = p.elements().unwrap();
    let u = Sx::vertcat(&pe[..nu]).unwrap();
    let dd = if d.is_empty() {
        Sx::zeros(0, 1).unwrap()
    } else {
        Sx::vertcat(&pe[nu..]).unwrap()
    };
    let ode = plant.rhs_sx(&x, &u, &dd).unwrap();
    let opts = Options::new()
        .set("abstol", 1e-12)
        .set("reltol", 1e-11)
        .set("max_num_steps", 200000);
    let cv = Function::integrator("cv", "cvodes", &x, &p, &ode, 0.0, &[ts], &opts).unwrap();
    let dist = ConstantDisturbance(d.clone());
    let mut sim = Simulator::new(
        plant,
        OdeOptions {
            rtol: 1e-10,
            atol: 1e-10,
            ..OdeOptions::default()
        },
    )
    .unwrap();
    let (mut xa, mut xb) = (x0.to_vec(), x0.to_vec());
    let mut worst: f64 = 0.0;
    for (k, uk) in inputs.iter().enumerate() {
        let t0 = k as f64 * ts;
        sim.advance(&mut xa, uk, t0, t0 + ts, &dist).unwrap();
        let mut pv = uk.clone();
        pv.extend(&d);
        // Inputs by name (x0, p); the others (algebraic, controls, adjoint seeds) are zeros.
        let args: Vec<Vec<f64>> = (0..cv.n_in())
            .map(|i| match cv.name_in(i).unwrap().as_str() {
                "x0" => xb.clone(),
                "p" => pv.clone(),
                _ => vec![0.0; cv.nnz_in(i)],
            })
            .collect();
        let refs: Vec<&[f64]> = args.iter().map(|a| a.as_slice()).collect();
        let xf = cv.index_out("xf").unwrap();
        xb = cv.eval(&refs).unwrap().remove(xf);
        for i in 0..nx {
            worst = worst.max((xa[i] - xb[i]).abs() / xb[i].abs().max(1.0));
        }
    }
    worst
}

#[test]
fn alkylation_matches_cvodes() {
    let plant = Alkylation;
    let inputs: Vec<Vec<f64>> = (0..5)
        .map(|k| (0..7).map(|j| (0.3 * (k + j) as f64).sin()).collect())
        .collect();
    let diff = max_relative_difference(&plant, &Alkylation::initial_state_code(), &inputs, 120.0);
    eprintln!("alkylation vs CVODES over 5 x 120 s: max relative difference {diff:.2e}");
    assert!(diff < 1e-6, "{diff}");
}

#[test]
fn bsm1_matches_cvodes() {
    let plant = Bsm1::exact();
    let nominal = plant.nominal();
    let inputs: Vec<Vec<f64>> = [
        (84.0, 55338.0),
        (150.0, 30000.0),
        (40.0, 80000.0),
        (200.0, 10000.0),
    ]
    .iter()
    .map(|&(k, q)| vec![k, q])
    .collect();
    let diff = max_relative_difference(&plant, &nominal.x, &inputs, 1.0 / 48.0);
    eprintln!("BSM1 vs CVODES over 4 x 30 min: max relative difference {diff:.2e}");
    assert!(diff < 1e-6, "{diff}");
}
