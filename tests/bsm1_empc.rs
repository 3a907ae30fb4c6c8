//! Sanity of the BSM1 economic MPC with the IWA effluent limits (original model, constant
//! influent, the paper's N = 10 and 30-min steps): where the limits bind, aeration is not
//! switched off and S_NH,e stays within its limit or violates less than the default PI strategy
//! over the same window from the same state.
//!
//! The window starts where the limits bind within the horizon: from the study's start state
//! (nominal + 5 %) the plant runs 6 h with aeration and internal recycle off (KLa5 = Qa = 0, what
//! the EMPC without limits applies throughout; measured with `mpc-compare solve --plant bsm1
//! --controller empc --limits off`, S_NH,e then crosses 4 g N/m3 about 3.5 h later).
use models::bsm1::assessment::{Assessment, Quantity};
use models::bsm1::influent::Influent;
use models::bsm1::pi::{Bsm1Pi, PiParams, PiSimulation};
use models::bsm1::CONSTANT_INFLUENT;
use models::integrator::OdeOptions;
use models::simulate::Simulator;
use models::Bsm1;
use mpc_compare::sim::closed_loop::{self, ClosedLoopResult};
use mpc_compare::study;

const STEPS: usize = 8;
const TS: f64 = 1.0 / 48.0;

/// The state after 6 h with KLa5 = Qa = 0 from the study's start.
fn binding_start(plant: &Bsm1) -> Vec<f64> {
    let dist = Influent::default();
    let mut sim = Simulator::new(plant, OdeOptions::default()).unwrap();
    let mut x = study::closed_loop_start(plant);
    for k in 0..12 {
        let t = k as f64 * TS;
        sim.advance(&mut x, &[0.0, 0.0], t, t + TS, &dist).unwrap();
    }
    x
}

fn empc(plant: &Bsm1, x0: &[f64], limits: bool) -> (ClosedLoopResult, Assessment) {
    let dist = Influent::default();
    let ss = study::steady_state("bsm1").unwrap();
    let dir = std::env::temp_dir().join("mpc-compare-bsm1-empc-test");
    let mut s = study::setup(
        plant,
        &dist,
        "original",
        "empc",
        Some(STEPS),
        &ss,
        None,
        &dir,
    )
    .unwrap();
    assert_eq!(s.options.horizon, 10, "the paper's horizon");
    assert_eq!(s.options.limit_penalty, Some(study::LIMIT_PENALTY));
    if !limits {
        s.options.limit_penalty = None;
    }
    s.x0 = x0.to_vec();
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    let window = (0.0, STEPS as f64 * TS);
    let a = study::assessment(plant, &res, &dist, window)
        .unwrap()
        .expect("bsm1");
    (res, a)
}

fn mean_kla5(res: &ClosedLoopResult) -> f64 {
    res.steps.iter().map(|r| r.u[0]).sum::<f64>() / res.steps.len() as f64
}

#[test]
fn empc_with_limits_keeps_aeration_on_and_ammonia_within_pi_baseline() {
    let plant = Bsm1::exact();
    let x0 = binding_start(&plant);
    let (on, a_on) = empc(&plant, &x0, true);
    let (off, a_off) = empc(&plant, &x0, false);
    assert_eq!(on.failures, 0);
    // The default PI strategy (study box KLa5 <= 240) from the same state, same window.
    let pi = Bsm1Pi::new(PiParams::study_box());
    let mut sim = PiSimulation::new(&pi, OdeOptions::default()).unwrap();
    let z0 = pi.extend_state(&x0, [0.0, 0.0]);
    let traj = sim
        .run(
            &z0,
            &Influent::Constant(CONSTANT_INFLUENT),
            0.0,
            STEPS as f64 * TS,
            TS,
        )
        .unwrap();
    let a_pi = Assessment::evaluate(&traj.samples(), 0.0, STEPS as f64 * TS).unwrap();
    fn nh(a: &Assessment) -> &models::bsm1::assessment::Violation {
        a.violation(Quantity::SNh)
    }
    eprintln!(
        "mean KLa5: limits {:.1}, no limits {:.1}; S_NH,e max / time above 4: limits {:.2} / {:.1} %, no limits {:.2} / {:.1} %, PI {:.2} / {:.1} %",
        mean_kla5(&on),
        mean_kla5(&off),
        nh(&a_on).max,
        nh(&a_on).time_percent,
        nh(&a_off).max,
        nh(&a_off).time_percent,
        nh(&a_pi).max,
        nh(&a_pi).time_percent
    );
    // Without the limits aeration stays off (the degenerate optimum the limits exist for) and
    // ammonia rises above its limit: the window is one where the limits bind.
    assert!(
        mean_kla5(&off) < 1.0,
        "mean KLa5 without limits {}",
        mean_kla5(&off)
    );
    assert!(
        nh(&a_off).max > 4.0,
        "S_NH,e max without limits {}",
        nh(&a_off).max
    );
    // With the limits aeration is on: above the ME threshold (20 1/d) on average.
    assert!(
        mean_kla5(&on) > 20.0,
        "mean KLa5 with limits {}",
        mean_kla5(&on)
    );
    // S_NH,e within its limit (0.05 g N/m3 for the sampled check), or violating no longer
    // than the PI baseline.
    assert!(
        nh(&a_on).max <= 4.05 || nh(&a_on).time_percent <= nh(&a_pi).time_percent,
        "S_NH,e with limits: max {}, {} % above 4; PI {} %",
        nh(&a_on).max,
        nh(&a_on).time_percent,
        nh(&a_pi).time_percent
    );
}

/// Bad economic options: a one-line error and a non-zero exit before anything is solved.
#[test]
fn bad_economic_options_are_one_line_errors() {
    let cases: [(&[&str], &str); 4] = [
        (
            &["--controller", "empc", "--limits", "maybe"],
            "unknown --limits 'maybe'",
        ),
        (
            &["--controller", "empc", "--limit-penalty=-1"],
            "--limit-penalty must be positive",
        ),
        (
            &["--controller", "mpc", "--limit-penalty", "1e4"],
            "apply to --controller empc only",
        ),
        (
            &["--controller", "empc", "--alpha", "nan"],
            "--alpha and --beta must be finite",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (args, want) in cases {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
            .args(["solve", "--plant", "bsm1", "--out-dir"])
            .arg(dir.path())
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}

/// The limits the NLP sees are the assessment's effluent quantities (second route:
/// `Effluent::from_outputs`) with the IWA limits, at the reference steady state.
#[test]
fn output_limits_match_the_assessment_quantities() {
    use models::bsm1::assessment::{Effluent, LIMITS};
    use models::{DynPlant, PlantInfo};
    let plant = Bsm1::exact();
    let nominal = plant.nominal();
    let y = plant
        .output_f64(
            &models::bsm1::REFERENCE_STEADY_STATE,
            &nominal.u,
            &nominal.d,
        )
        .unwrap();
    let got = plant.output_limits_f64(&y).unwrap();
    let eff = Effluent::from_outputs(&y);
    assert_eq!(got.len(), LIMITS.len());
    for ((q, b), (quantity, limit)) in got.iter().zip(LIMITS) {
        assert_eq!(*b, limit);
        assert!((q - eff.get(quantity)).abs() <= 1e-12 * eff.get(quantity).abs().max(1.0));
    }
    // BSM1 open-loop steady state (bsm1.md): S_NH,e about 1.7 g N/m3, within its limit.
    assert!(eff.s_nh > 1.0 && eff.s_nh < 4.0, "S_NH,e {}", eff.s_nh);
}
