//! BSM1 tracking offsets where the set-point change's transient is not the question: the plant
//! starts at rest at its own steady state at the set-point input u* (docs/performance.md P53).
//! The original model holds it with and without the output-disturbance estimator, a
//! mismatched surrogate without the estimator drifts off by more than the 1e-3 bound, and
//! with the output-disturbance filter started at its fixed point for the plant at rest each
//! surrogate family stays within it (the NN with its per-step disturbance, P61).
use models::simulate::ConstantDisturbance;
use models::{Bsm1, DynPlant, PlantInfo};
use mpc_compare::nlp::horizon::TrackedForm;
use mpc_compare::nlp::steady_state::SteadyState;
use mpc_compare::sim::closed_loop;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::{at_rest_for_model, EstimatorKind};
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

/// The loop of [`at_rest`] with `--estimator output-disturbance --estimator-start rest`, as
/// `mpc-compare solve` builds it: the filter at its fixed point for the plant at rest at u*
/// (`disturbance::at_rest_for_model`: the model's steady state at u*, d = the plant's output
/// minus the model's there) and, with `warm_first`, the first NLP started from that rest
/// trajectory with the warm-start options (the cold iteration limit kept).
fn at_rest_loop(
    f: &AtRest,
    model: &str,
    steps: usize,
    warm_first: bool,
    tracked: TrackedForm,
) -> closed_loop::ClosedLoopResult {
    let (ts, _, _) = study::timing("bsm1").unwrap();
    let mut s = study::setup_from(
        &f.plant,
        &f.dist,
        model,
        "mpc",
        Some(steps),
        &f.held,
        Some(&f.train),
        f.cache.path(),
        f.held.x.clone(),
        EstimatorKind::OutputDisturbance,
        &f.settings,
    )
    .unwrap();
    let (sur, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
        &f.plant,
        &f.train,
        model,
        &f.settings,
        f.cache.path(),
        false,
        |_| {},
    )
    .unwrap();
    s.init = at_rest_for_model(
        Some(&sur),
        || unreachable!("a surrogate"),
        ts,
        &sur.state_guess(&f.held.x),
        &f.held.u,
        &f.held.y,
    )
    .unwrap();
    if warm_first {
        start_first_solve_warm(&mut s);
    }
    s.options.tracked = tracked;
    closed_loop::run(s, |_, _, _| {}).unwrap()
}

/// The first NLP solved with the warm-start options, the cold iteration limit kept (as
/// `solve --estimator-start rest` does).
fn start_first_solve_warm(s: &mut closed_loop::ClosedLoopSetup<'_>) {
    let max_iter = s.options.ipopt.get("ipopt.max_iter").cloned().unwrap();
    s.options.ipopt = s.options.ipopt.clone().merged(&s.options.ipopt_warm);
    s.options.ipopt.insert("ipopt.max_iter", max_iter);
}

/// 10 steps with the filter started at rest and the first solve from the rest trajectory
/// (`--estimator-start rest`). Measured 2026-12-17 (`cargo run --release --example
/// bsm1_offset -- CACHE --settle-tol 1e-7 --estimators at-rest --warm-first --models M`, the
/// worst deviation over steps 1-10): TPWL-1 3.8e-8 (P53), POD-TPWL-1 2.3e-10 (P53),
/// POD-TPWL-4 3.1e-10, POD-TPWL-5 6.4e-10, the subspace model 4.4e-7 with its filter's q_d =
/// 1e-4 (2.5e-3 at step 10 with the former q_d = 1, P61), against 6.9e-3 / 2.7e-3 at step 10 without the
/// estimator (P53) and 2.9e-3 / 6.4e-3 with the filter at rest but the first solve cold
/// (docs/performance.md P55). Bound: the 1e-3 at every step, and the target u_s at
/// step 10 within 1e-4 (relative) of u*.
#[test]
fn bsm1_at_rest_output_disturbance_from_its_fixed_point_is_offset_free() {
    let f = at_rest();
    let mut failures = vec![];
    for model in MODELS_AT_REST {
        let res = at_rest_loop(&f, model, 10, true, TrackedForm::Auto);
        assert_eq!(res.failures, 0, "{model}");
        let dev = deviations(&f.plant, &res, &f.held);
        let worst = dev.iter().fold(0.0f64, |a, &b| a.max(b));
        let us = res.steps.last().unwrap().target.clone().unwrap();
        let target_off = us
            .iter()
            .zip(&f.held.u)
            .map(|(a, b)| ((a - b) / b).abs())
            .fold(0.0, f64::max);
        eprintln!("{model}: worst deviation {worst:.2e}, target off u* by {target_off:.1e}");
        if worst >= 1e-3 || target_off > 1e-4 {
            failures.push(format!("{model}: {worst:.2e}, u_s {us:?}"));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

/// The state-space surrogate families of the test above (the subspace model with its filter's
/// q_d = 1e-4, docs/performance.md P61; the NN in its own test below, its fit being slow).
const MODELS_AT_REST: [&str; 5] = [
    "tpwl-1",
    "pod-tpwl-1",
    "pod-tpwl-4",
    "pod-tpwl-5",
    "subspace",
];

/// Training epochs of the NN in the test below: the study's BSM1 NN (150 epochs) takes about
/// 4 min to fit, beyond a short test; the per-step disturbance makes the rest a fixed point
/// for any NN, so a briefly trained one (a larger mismatch) is the harder case.
const NN_TEST_EPOCHS: usize = 8;

/// The NN from rest with its per-step output disturbance (`--estimator output-disturbance
/// --estimator-start rest`, `disturbance::PerStepDisturbanceFilter`): (1) step 0's recorded
/// d_j equal the plant's output at rest minus the NN's j-step prediction from the rest
/// window with u* held, computed independently (the training features,
/// `Window::features`, on constant sequences, and `NnPredictor::predict`), to 1e-9
/// relative; (2) every step of 10 within 1e-3 of the set-points and u_s at step 10 within
/// 1e-3 of u*. Measured 2026-12-18 with this test's 8-epoch NN: step 10 4.7e-6, u_s 5.1e-5
/// off u*; with the study's NN (`cargo run --release --example offset_rows -- CACHE --plant
/// bsm1 --models nn --rows rest`, P61): step 10 1.1e-6, against 7.2e-2 with one d over the
/// horizon (P55).
#[test]
fn bsm1_nn_at_rest_per_step_disturbance_is_offset_free() {
    let mut f = at_rest();
    f.settings.nn_max_epochs = NN_TEST_EPOCHS;
    let res = at_rest_loop(&f, "nn", 10, true, TrackedForm::Auto);
    assert_eq!(res.failures, 0);
    let (sur, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
        &f.plant,
        &f.train,
        "nn",
        &f.settings,
        f.cache.path(),
        false,
        |_| {},
    )
    .unwrap();
    let mpc_compare::surrogate::Surrogate::Nn(m) = &sur else {
        unreachable!("the NN")
    };
    let w = m.model.window;
    let u0 = sur.nominal_input(&f.held.u);
    let n = w.n_past + w.n_future;
    let feat = w.features(&vec![u0; n], &vec![f.held.y.clone(); n], w.n_past - 1);
    let pred = m.model.predict(&feat);
    let d0 = res.steps[0].disturbance.clone().unwrap();
    assert_eq!(d0.len(), w.ny * w.n_future);
    for (i, (d, p)) in d0.iter().zip(&pred).enumerate() {
        let y = f.held.y[i % w.ny];
        assert!(
            (d - (y - p)).abs() <= 1e-9 * y.abs().max(1.0),
            "d_{} of output {}: {d} vs {}",
            i / w.ny + 1,
            i % w.ny,
            y - p
        );
    }
    let dev = deviations(&f.plant, &res, &f.held);
    let us = res.steps.last().unwrap().target.clone().unwrap();
    let target_off = us
        .iter()
        .zip(&f.held.u)
        .map(|(a, b)| ((a - b) / b).abs())
        .fold(0.0, f64::max);
    eprintln!("nn: deviations {dev:?}, target off u* by {target_off:.1e}");
    assert!(dev.iter().all(|v| *v < 1e-3), "{dev:?}");
    assert!(target_off < 1e-3, "u_s {us:?}");
}

/// Why the first solve of the at-rest start is warm: on POD-TPWL-4 the rest trajectory is the
/// optimum of step 0 (objective 4e-23 there, evaluated on the exported NLP, P55), but IPOPT
/// started cold from it (its barrier pushes the start off the bounds) ends in another local
/// optimum (objective 1.136, KLa5 98.15 instead of u*'s 90.86, measured 2026-12-17 with
/// `--estimators at-rest --steps 1`, the distance rule's points); started with the warm-start
/// options it stays (3 iterations, KLa5 90.86005). With BSM1's stable point rule (P56) the
/// cold first input is 4.6e-2 off u* (this test, 2026-12-17). That is the NLP with the tracked
/// outputs inline; with them lifted (the default on this MX horizon, docs/performance.md P65)
/// the cold solve stays too (9.2e-8 off u*, 2026-12-18), so the warm first solve is kept for the
/// inline form and the other families. Bounds: the cold inline first input more than 1 % off
/// u*, the cold lifted and the warm ones within 1e-6 (relative).
#[test]
fn bsm1_pod_tpwl_4_cold_first_solve_leaves_the_rest_optimum() {
    let f = at_rest();
    let off = |warm: bool, tracked: TrackedForm| {
        let res = at_rest_loop(&f, "pod-tpwl-4", 1, warm, tracked);
        res.steps[0]
            .u
            .iter()
            .zip(&f.held.u)
            .map(|(a, b)| ((a - b) / b).abs())
            .fold(0.0, f64::max)
    };
    let cold = off(false, TrackedForm::Inline);
    assert!(
        cold > 0.01,
        "cold first solve (inline): u off u* by {cold:e}"
    );
    let lifted = off(false, TrackedForm::Auto);
    assert!(
        lifted < 1e-6,
        "cold first solve (lifted): u off u* by {lifted:e}"
    );
    let warm = off(true, TrackedForm::Auto);
    assert!(warm < 1e-6, "warm first solve: u off u* by {warm:e}");
}

/// The measured reason the subspace filter's q_d is 1e-4 (P55, P61): with q_d = 1 (its former
/// default, disturbance gain near 1) the disturbance/target loop from rest oscillates and
/// grows (the model's steady-state gains 2.3-6x smaller than the plant's make its loop gain
/// above 2); with the default q_d = 1e-4 it holds. Measured 2026-12-18 (`cargo run --release
/// --example offset_rows -- CACHE --plant bsm1 --models subspace --qd 1,1e-4 --rows rest`):
/// step 10 2.5e-3 against 3.2e-7. Bounds: above 1e-3 at step 10 with q_d = 1, below 1e-5 at
/// every step with the default.
#[test]
fn bsm1_subspace_at_rest_holds_only_with_a_small_disturbance_gain() {
    use mpc_compare::surrogate::disturbance::{DisturbanceTuning, LtiDisturbanceFilter};
    assert_eq!(LtiDisturbanceFilter::TUNING.q_d, 1e-4);
    let f = at_rest();
    let run = |q_d: f64| {
        let mut s = study::setup_from(
            &f.plant,
            &f.dist,
            "subspace",
            "mpc",
            Some(10),
            &f.held,
            Some(&f.train),
            f.cache.path(),
            f.held.x.clone(),
            EstimatorKind::OutputDisturbance,
            &f.settings,
        )
        .unwrap();
        let (sur, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
            &f.plant,
            &f.train,
            "subspace",
            &f.settings,
            f.cache.path(),
            false,
            |_| {},
        )
        .unwrap();
        let mpc_compare::surrogate::Surrogate::Subspace(m) = &sur else {
            unreachable!("the subspace model")
        };
        let tuning = DisturbanceTuning {
            q_d,
            ..LtiDisturbanceFilter::TUNING
        };
        s.init = Box::new(
            LtiDisturbanceFilter::with_tuning(&m.model, &f.held.u, tuning)
                .unwrap()
                .at_rest(&f.held.u, &f.held.y)
                .unwrap(),
        );
        start_first_solve_warm(&mut s);
        let res = closed_loop::run(s, |_, _, _| {}).unwrap();
        assert_eq!(res.failures, 0, "q_d {q_d}");
        deviations(&f.plant, &res, &f.held)
    };
    let former = run(1.0);
    assert!(former[9] > 1e-3, "q_d = 1: {former:?}");
    let default = run(LtiDisturbanceFilter::TUNING.q_d);
    assert!(default.iter().all(|v| *v < 1e-5), "q_d = 1e-4: {default:?}");
}
