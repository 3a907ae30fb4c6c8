//! Golden tests for the alkylation plant against shared/models/alkylation.json (copied to
//! tests/data): the published steady state, a 60-minute hold, and f64 vs symbolic agreement.
mod common;
use common::*;
use models::integrator::OdeOptions;
use models::simulate::{ConstantDisturbance, Simulator};
use models::{Alkylation, DynPlant, PlantFunctions, PlantInfo};

#[test]
fn published_steady_state_is_a_root() {
    let d = data("alkylation.json");
    let xs = vec_f64(&d["steady_state"]["x_s"]);
    let f = Alkylation.rhs_f64(&xs, &[0.0; 7], &[]).unwrap();
    let worst = f
        .iter()
        .zip(&xs)
        .map(|(fi, xi)| (fi / xi).abs())
        .fold(0.0, f64::max);
    // Spec §7: max |f_i/x_i| = 1.6e-16 in an independent implementation; the issue asks < 1e-10.
    assert!(worst < 1e-10, "max |f_i/x_i| = {worst:e}");
    // C_C4 = 5473.14 at the steady state (spec §4, SetPoint.txt).
    let y = Alkylation.output_f64(&xs, &[0.0; 7], &[]).unwrap();
    assert!((y[0] - 5473.14).abs() < 0.005, "C_C4 = {}", y[0]);
    // Nominal economic cost l_e = +1243.55 (spec §6).
    let l = Alkylation.stage_cost_f64(&y, &[0.0; 7]).unwrap();
    assert!((l - 1243.55).abs() < 0.01, "l_e = {l}");
}

#[test]
fn economic_optimum_state_is_a_root_at_published_inputs() {
    // Spec §6: the flow-consistent optimum u* = [1,1,1,-1,-0.8624,1,1] with C_C4 = 5526.00; its
    // state is in the JSON. The residual there is small only relative to the printed u* digits.
    let d = data("alkylation.json");
    let x = vec_f64(&d["economic"]["x_at_optimum_flow_consistent"]);
    let u = [1.0, 1.0, 1.0, -1.0, -0.8624, 1.0, 1.0];
    let f = Alkylation.rhs_f64(&x, &u, &[]).unwrap();
    // d T / dt scaled by the slowest time constant (318 s) must be far below 1 K.
    let worst_t = [4, 9, 14, 19, 24]
        .iter()
        .map(|&i| (f[i] * 318.0).abs())
        .fold(0.0, f64::max);
    assert!(
        worst_t < 0.05,
        "temperature drift {worst_t} K over one time constant"
    );
    assert!((x[17] - 5526.0).abs() < 0.01);
}

#[test]
fn sixty_minutes_from_steady_state_stay_put() {
    let xs = Alkylation.nominal().x;
    let plant = Alkylation;
    let mut sim = Simulator::new(
        &plant,
        OdeOptions {
            rtol: 1e-10,
            atol: 1e-8,
            ..Default::default()
        },
    )
    .unwrap();
    let mut x = xs.clone();
    let nod = ConstantDisturbance(vec![]);
    let mut worst: f64 = 0.0;
    for k in 0..30 {
        sim.advance(
            &mut x,
            &[0.0; 7],
            120.0 * k as f64,
            120.0 * (k + 1) as f64,
            &nod,
        )
        .unwrap();
        worst = worst.max(
            x.iter()
                .zip(&xs)
                .map(|(a, b)| rel(*a, *b))
                .fold(0.0, f64::max),
        );
    }
    eprintln!("60 min hold: max relative deviation {worst:e}");
    // Spec §7: an independent LSODA run (rtol 1e-10) stays within 5.1e-11 of x_s over 60 min;
    // ours runs at rtol 1e-10 too, so its own error budget adds up to 1e-10.
    assert!(
        worst < 5.1e-11 + 1e-10,
        "max relative deviation over 60 min: {worst:e} (spec: 5.1e-11)"
    );
}

#[test]
fn init_point_converges_to_steady_state() {
    // Spec §7: from the code's InitPoint (8 % away) the open loop is within 3.0e-7 after 3600 s.
    let plant = Alkylation;
    let xs = plant.nominal().x;
    let mut x = Alkylation::initial_state_code();
    let mut sim = Simulator::new(
        &plant,
        OdeOptions {
            rtol: 1e-9,
            atol: 1e-9,
            ..Default::default()
        },
    )
    .unwrap();
    sim.advance(&mut x, &[0.0; 7], 0.0, 3600.0, &ConstantDisturbance(vec![]))
        .unwrap();
    let worst = x
        .iter()
        .zip(&xs)
        .map(|(a, b)| rel(*a, *b))
        .fold(0.0, f64::max);
    eprintln!("InitPoint after 1 h: max relative deviation {worst:e}");
    // The spec prints 3.0e-7 (two digits: +-0.05e-7); our rtol 1e-9 and the spec run's
    // integrator each add at most about 1e-9 relative to the states.
    assert!(
        (worst - 3.0e-7).abs() <= 0.05e-7 + 2e-9,
        "max relative deviation after 1 h: {worst:e} (spec: 3.0e-7)"
    );
}

#[test]
fn f64_and_symbolic_agree_at_random_points() {
    let plant = Alkylation;
    let fun = PlantFunctions::new(&plant).unwrap();
    let xs = plant.nominal().x;
    let mut rng = Rng(7);
    for _ in 0..20 {
        let x: Vec<f64> = xs.iter().map(|v| v * (0.9 + 0.2 * rng.next())).collect();
        let u: Vec<f64> = (0..7).map(|_| 2.0 * rng.next() - 1.0).collect();
        let num = plant.rhs_f64(&x, &u, &[]).unwrap();
        let sym = fun.f.eval(&[&x, &u, &[]]).unwrap().remove(0);
        for i in 0..25 {
            let scale = num[i].abs().max(1e-9 * x[i].abs());
            assert!(
                (num[i] - sym[i]).abs() <= 1e-12 * scale,
                "state {i}: {} vs {}",
                num[i],
                sym[i]
            );
        }
        let y = plant.output_f64(&x, &u, &[]).unwrap();
        let l_num = plant.stage_cost_f64(&y, &u).unwrap();
        let l_sym = fun.l.eval(&[&y, &u]).unwrap()[0][0];
        assert!(rel(l_num, l_sym) < 1e-13);
    }
}

#[test]
fn bad_dimensions_are_clear_errors() {
    let err = Alkylation.rhs_f64(&[1.0; 24], &[0.0; 7], &[]).unwrap_err();
    assert_eq!(err.to_string(), "alkylation: x has length 24, expected 25");
    let err = Alkylation.rhs_f64(&[1.0; 25], &[0.0; 6], &[]).unwrap_err();
    assert_eq!(err.to_string(), "alkylation: u has length 6, expected 7");
}

/// The integrator's failures are errors naming the plant, the interval and the cause, and a
/// step budget bounds the work (no hang): too few steps, a NaN state, an overflowing state.
#[test]
fn integrator_failures_are_errors_with_context() {
    let plant = Alkylation;
    let nod = ConstantDisturbance(vec![]);
    let xs = plant.nominal().x;
    let budget = OdeOptions {
        max_steps: 3,
        h0: Some(1e-3),
        ..Default::default()
    };
    let mut sim = Simulator::new(&plant, budget).unwrap();
    let mut x = xs.clone();
    let err = sim
        .advance(&mut x, &[0.5; 7], 0.0, 120.0, &nod)
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("alkylation simulation from t = 0 to 120 s: integrator: more than 3 steps"),
        "{msg}"
    );
    let mut sim = Simulator::new(&plant, OdeOptions::default()).unwrap();
    let mut x = xs.clone();
    x[3] = f64::NAN;
    let msg = sim
        .advance(&mut x, &[0.0; 7], 0.0, 120.0, &nod)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("non-finite state or derivative at t = 0"),
        "{msg}"
    );
    let mut x = vec![1e300; 25];
    let msg = sim
        .advance(&mut x, &[0.0; 7], 0.0, 120.0, &nod)
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("alkylation simulation from t = 0 to 120 s: integrator:"),
        "{msg}"
    );
}
