//! BSM1 tracking offsets where the set-point change's transient is not the question: the plant
//! starts at rest at its own steady state at the set-point input u* (docs/performance.md P53).
//! The original model holds it with and without the output-disturbance estimator, and a
//! mismatched surrogate without the estimator drifts off by more than the 1e-3 bound.
use models::simulate::ConstantDisturbance;
use models::{Bsm1, DynPlant, PlantInfo};
use mpc_compare::nlp::steady_state::SteadyState;
use mpc_compare::sim::closed_loop;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::EstimatorKind;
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
