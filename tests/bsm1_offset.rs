//! BSM1 tracking offsets where the set-point change's transient is not the question: the plant
//! starts at rest at its own steady state at the set-point input u* (docs/performance.md P53).
//! The original model holds it with and without the output-disturbance estimator, a
//! mismatched surrogate without the estimator drifts off by more than the 1e-3 bound, and
//! with the output-disturbance filter started at its fixed point for the plant at rest each
//! surrogate family stays within it.
use models::simulate::ConstantDisturbance;
use models::{Bsm1, DynPlant, PlantInfo};
use mpc_compare::nlp::steady_state::SteadyState;
use mpc_compare::sim::closed_loop;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::{estimator_at_rest_for, EstimatorKind};
use mpc_compare::surrogate::StudySettings;

/// Relative deviation of XS_1, XS_2 (the worse one) from the held state's after each step.
fn deviations(
    plant: &dyn DynPlant,
    res: &closed_loop::ClosedLoopResult,
    held: &SteadyState,
) -> Vec<f64> {
    let tracked = [
        models::bsm1::out::REACTOR_XS,
        models::bsm1::out::REACTOR_XS + 1,
    ];
    res.steps
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let y = plant
                .output_f64(&res.x[k + 1], &r.u, &plant.nominal().d)
                .unwrap();
            tracked
                .iter()
                .map(|&i| ((y[i] - held.y[i]) / held.y[i]).abs())
                .fold(0.0, f64::max)
        })
        .collect()
}

/// The study's BSM1 training data (in a fresh cache) and the plant at rest at u*: simulated
/// at u* from the NLP's economic steady state until no state changes by 1e-7 of its scale
/// over a day (asserted).
struct AtRest {
    plant: Bsm1,
    dist: ConstantDisturbance,
    cache: tempfile::TempDir,
    train: mpc_compare::data::DataSet,
    held: SteadyState,
    settings: StudySettings,
}

fn at_rest() -> AtRest {
    let plant = Bsm1::exact();
    let dist = ConstantDisturbance(plant.nominal().d);
    let cache = tempfile::tempdir().unwrap();
    let spec = mpc_compare::data::DataSpec::study(&plant, false).unwrap();
    let (train, _) =
        mpc_compare::pipeline::ensure_data(&plant, &dist, &spec, cache.path(), false, |_, _| {})
            .unwrap();
    let ss = study::steady_state("bsm1").unwrap();
    let (held, _, change) = study::settled_state(&plant, &dist, &ss, 1e-7).unwrap();
    assert!(change < 1e-7, "the plant did not settle: {change:e}");
    let settings = StudySettings::for_plant(&plant).unwrap();
    AtRest {
        plant,
        dist,
        cache,
        train,
        held,
        settings,
    }
}

/// 10 steps (5 h) of the study's BSM1 tracking MPC from the plant at rest at u* (the plant
/// simulated at u* from the NLP's economic steady state until no state changes by 1e-7 of its
/// scale over a day), the set-points the plant's outputs there. Measured 2026-12-17
/// (`cargo run --release --example bsm1_offset`, settled to 1e-9): the original model stays
/// within 9.2e-8 without the estimator and 2.4e-7 with it (bound 1e-5: the 1e-7 settling
/// leaves a drift of that order over 5 h); TPWL-1 (linearised at the nominal point, 0.28 of the
/// Qa range above u*) without the estimator drifts to 8.6e-3 at step 10 (bound: above 1e-3),
/// because its prediction from the measured state moves the inputs off u* (89.06, 28477 at
/// step 10).
#[test]
fn bsm1_at_rest_original_holds_and_mismatched_tpwl_drifts_without_the_estimator() {
    let AtRest {
        plant,
        dist,
        cache,
        train,
        held,
        settings,
    } = at_rest();
    let run = |model: &str, kind: EstimatorKind| {
        let s = study::setup_from(
            &plant,
            &dist,
            model,
            "mpc",
            Some(10),
            &held,
            Some(&train),
            cache.path(),
            held.x.clone(),
            kind,
            &settings,
        )
        .unwrap();
        let res = closed_loop::run(s, |_, _, _| {}).unwrap();
        assert_eq!(res.failures, 0, "{model} {}", kind.name());
        deviations(&plant, &res, &held)
    };
    for kind in [EstimatorKind::None, EstimatorKind::OutputDisturbance] {
        let dev = run("original", kind);
        let worst = dev.iter().fold(0.0f64, |a, &b| a.max(b));
        assert!(worst < 1e-5, "original, {}: {dev:?}", kind.name());
    }
    let dev = run("tpwl-1", EstimatorKind::None);
    assert!(dev[9] > 1e-3, "tpwl-1 without the estimator: {dev:?}");
}

/// The same start and loop with `--estimator output-disturbance` whose filter starts at its
/// fixed point for the plant at rest at u* (`disturbance::estimator_at_rest_for`: the model's
/// steady state at u*, d = the plant's output minus the model's there). Measured 2026-12-17
/// (`cargo run --release --example bsm1_offset -- CACHE --settle-tol 1e-7`, the worst
/// deviation over steps 1-10): TPWL-1 3.8e-8, POD-TPWL-1 8.6e-9, against 8.6e-3 / 8.7e-3 at
/// step 10 without the estimator and 1.6e-2 / 1.4e-2 with the filter started from the
/// measured state (d = 0). Bound: the 1e-3 at every step, and the target u_s at step
/// 10 within 1e-4 (relative) of u*.
#[test]
fn bsm1_at_rest_output_disturbance_from_its_fixed_point_is_offset_free() {
    let AtRest {
        plant,
        dist,
        cache,
        train,
        held,
        settings,
    } = at_rest();
    let (ts, _, _) = study::timing("bsm1").unwrap();
    let mut failures = vec![];
    for model in MODELS_AT_REST {
        let mut s = study::setup_from(
            &plant,
            &dist,
            model,
            "mpc",
            Some(10),
            &held,
            Some(&train),
            cache.path(),
            held.x.clone(),
            EstimatorKind::OutputDisturbance,
            &settings,
        )
        .unwrap();
        let (sur, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
            &plant,
            &train,
            model,
            &settings,
            cache.path(),
            false,
            |_| {},
        )
        .unwrap();
        s.init = estimator_at_rest_for(&sur, ts, &s.x_guess, &held.u, &held.u, &held.y).unwrap();
        let res = closed_loop::run(s, |_, _, _| {}).unwrap();
        assert_eq!(res.failures, 0, "{model}");
        let dev = deviations(&plant, &res, &held);
        let worst = dev.iter().fold(0.0f64, |a, &b| a.max(b));
        let us = res.steps.last().unwrap().target.clone().unwrap();
        let target_off = us
            .iter()
            .zip(&held.u)
            .map(|(a, b)| ((a - b) / b).abs())
            .fold(0.0, f64::max);
        eprintln!("{model}: worst deviation {worst:.2e}, target off u* by {target_off:.1e}");
        if worst >= 1e-3 || target_off > 1e-4 {
            failures.push(format!("{model}: {worst:.2e}, u_s {us:?}"));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

/// The surrogate families of the test above.
const MODELS_AT_REST: [&str; 2] = ["tpwl-1", "pod-tpwl-1"];
