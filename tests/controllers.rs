//! Controllers on the alkylation plant: the study's steady state, offset-free tracking with
//! the original model, EMPC no worse than holding u_s, warm start cutting iterations, the
//! fallback on forced IPOPT failures, and a regression against stored closed-loop steps.
use std::path::PathBuf;

use models::integrator::OdeOptions;
use models::simulate::{ConstantDisturbance, Simulator};
use models::{Alkylation, DynPlant, PlantInfo};
use mpc_compare::nlp::controller::Objective;
use mpc_compare::sim::closed_loop::{self, ClosedLoopSetup};
use mpc_compare::study;

fn setup<'a>(
    plant: &'a Alkylation,
    dist: &'a ConstantDisturbance,
    ctrl: &str,
    steps: usize,
    horizon: usize,
) -> ClosedLoopSetup<'a> {
    let ss = study::steady_state("alkylation").unwrap();
    let mut s = study::setup(
        plant,
        dist,
        "original",
        ctrl,
        Some(steps),
        &ss,
        None,
        &std::env::temp_dir(),
    )
    .unwrap();
    s.options.horizon = horizon;
    s
}

/// The study's alkylation training data, generated into `dir` (the surrogates are fitted on it).
fn study_training_data(
    plant: &Alkylation,
    dist: &ConstantDisturbance,
    dir: &std::path::Path,
) -> mpc_compare::data::DataSet {
    let spec = mpc_compare::data::DataSpec::study(plant, false).unwrap();
    let (train, _) =
        mpc_compare::pipeline::ensure_data(plant, dist, &spec, dir, false, |_, _| {}).unwrap();
    train
}

/// A short closed loop (3 steps, horizon 5) of `model` under `ctrl`, fitted on `train`.
fn short_loop<'a>(
    plant: &'a Alkylation,
    dist: &'a ConstantDisturbance,
    model: &str,
    ctrl: &str,
    ss: &mpc_compare::nlp::steady_state::SteadyState,
    train: &mpc_compare::data::DataSet,
    cache: &std::path::Path,
) -> ClosedLoopSetup<'a> {
    let mut s = study::setup(plant, dist, model, ctrl, Some(3), ss, Some(train), cache).unwrap();
    s.options.horizon = 5;
    s
}

/// Two closed loops of the same NLP in different transcriptions: no failures, the same
/// accumulated objective and the same inputs, both to 1e-6 relative.
fn assert_same_closed_loop(a: &closed_loop::ClosedLoopResult, b: &closed_loop::ClosedLoopResult) {
    assert_eq!(a.failures + b.failures, 0);
    let rel = |x: f64, y: f64| (x - y).abs() / y.abs().max(1.0);
    assert!(
        rel(b.accumulated_objective, a.accumulated_objective) < 1e-6,
        "{} vs {}",
        b.accumulated_objective,
        a.accumulated_objective
    );
    for (x, y) in a.steps.iter().zip(&b.steps) {
        for (p, q) in x.u.iter().zip(&y.u) {
            assert!(rel(*q, *p) < 1e-6, "inputs {:?} vs {:?}", y.u, x.u);
        }
    }
}

/// STUDY.md: u_s = (1, 1, 1, -1, -0.86, 1, 1) and y_s = 5526 (within 0.01 and 1, the issue's
/// tolerances; the spec's independent optimum is u_Q5 = -0.8624, C_C4 = 5526.00).
#[test]
fn economic_steady_state_matches_the_study() {
    let ss = study::steady_state("alkylation").unwrap();
    let want = [1.0, 1.0, 1.0, -1.0, -0.86, 1.0, 1.0];
    for (a, b) in ss.u.iter().zip(want) {
        assert!((a - b).abs() <= 0.01, "u_s = {:?}", ss.u);
    }
    assert!((ss.y[0] - 5526.0).abs() <= 1.0, "y_s = {}", ss.y[0]);
    assert!(
        (ss.u[4] + 0.8624).abs() < 1e-3,
        "interior optimum uQ5 = {}",
        ss.u[4]
    );
}

#[test]
fn tracking_mpc_with_the_original_model_has_no_offset() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let res = closed_loop::run(setup(&plant, &dist, "mpc", 8, 15), |_, _, _| {}).unwrap();
    assert_eq!(res.failures, 0);
    let last = res.steps.last().unwrap();
    let ss = study::steady_state("alkylation").unwrap();
    // From InitPoint (C_C4 = 5446.18, 80 below y_s) to within 0.05 mol/m^3 in 8 steps.
    assert!((res.steps[0].y[0] - 5446.18).abs() < 0.01);
    assert!(
        (last.y[0] - ss.y[0]).abs() < 0.05,
        "y after 8 steps = {}, y_s = {}",
        last.y[0],
        ss.y[0]
    );
}

#[test]
fn empc_is_no_worse_than_holding_the_optimal_steady_input() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    // Over the default closed-loop length (20 steps): EMPC first invests in heat (uQ5 > 0 for
    // the endothermic transalkylation) and is behind a constant u_s for the first ~6 steps.
    let steps = 20;
    let res = closed_loop::run(setup(&plant, &dist, "empc", steps, 15), |_, _, _| {}).unwrap();
    assert_eq!(res.failures, 0);
    // Baseline: hold u_s from the same start for the same number of steps.
    let ss = study::steady_state("alkylation").unwrap();
    let mut sim = Simulator::new(&plant, OdeOptions::default()).unwrap();
    let mut x = Alkylation::initial_state_code();
    let mut hold = 0.0;
    for k in 0..steps {
        let y = plant.output_f64(&x, &ss.u, &[]).unwrap();
        hold += Objective::Economic.stage_cost(&plant, &y, &ss.u).unwrap();
        sim.advance(
            &mut x,
            &ss.u,
            120.0 * k as f64,
            120.0 * (k + 1) as f64,
            &dist,
        )
        .unwrap();
    }
    eprintln!(
        "EMPC {} vs holding u_s {} over {steps} steps",
        res.accumulated_objective, hold
    );
    assert!(
        res.accumulated_objective <= hold + 1e-6,
        "EMPC {} vs holding u_s {}",
        res.accumulated_objective,
        hold
    );
}

/// The bench's floor re-solves the last step's NLP from its own solution: it must find that
/// same optimum (objective and first input to 1e-6) in a few iterations (the bench measures
/// 1-4 on every row), and is not measured unless asked for.
#[test]
fn floor_resolves_the_last_step_at_its_optimum() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let plain = closed_loop::run(setup(&plant, &dist, "mpc", 2, 5), |_, _, _| {}).unwrap();
    assert!(plain.floor.is_none());
    let mut s = setup(&plant, &dist, "mpc", 2, 5);
    s.floor = true;
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    let floor = res.floor.as_ref().expect("floor measured");
    let last = &res.steps.last().unwrap().outcome;
    assert!(floor.status.is_success(), "{}", floor.status);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
    assert!(
        rel(floor.objective, last.objective) < 1e-6,
        "floor objective {} vs the step's {}",
        floor.objective,
        last.objective
    );
    for (a, b) in floor.u.iter().zip(&last.u) {
        assert!(
            (a - b).abs() < 1e-6,
            "first input {:?} vs {:?}",
            floor.u,
            last.u
        );
    }
    assert!(
        floor.iterations <= 5,
        "{} iterations from the solution",
        floor.iterations
    );
}

/// Applied inputs of two closed loops of the same NLP from different starting points, step by
/// step: IPOPT stops at a scaled KKT error below tol = 1e-8, and on these (locally unique)
/// optima that moves the first input by far less than 1e-6 of its range (inputs are scaled to
/// [-1, 1]); the largest difference is printed.
fn assert_same_inputs(
    what: &str,
    a: &closed_loop::ClosedLoopResult,
    b: &closed_loop::ClosedLoopResult,
) {
    assert_eq!(a.steps.len(), b.steps.len());
    let mut worst: f64 = 0.0;
    for (k, (x, y)) in a.steps.iter().zip(&b.steps).enumerate() {
        assert_eq!(x.u.len(), y.u.len());
        for (p, q) in x.u.iter().zip(&y.u) {
            let d = (p - q).abs();
            worst = worst.max(d);
            assert!(d < 1e-6, "{what}, step {k}: inputs {:?} vs {:?}", x.u, y.u);
        }
    }
    eprintln!(
        "{what}: max |u_a - u_b| over {} steps = {worst:.1e}",
        a.steps.len()
    );
}

#[test]
fn warm_start_cuts_iterations() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let warm = closed_loop::run(setup(&plant, &dist, "empc", 4, 15), |_, _, _| {}).unwrap();
    let mut cold_setup = setup(&plant, &dist, "empc", 4, 15);
    cold_setup.options.warm_start = false;
    let cold = closed_loop::run(cold_setup, |_, _, _| {}).unwrap();
    assert_eq!(warm.failures + cold.failures, 0);
    let warm_iters: i64 = warm.steps[1..].iter().map(|s| s.outcome.iterations).sum();
    let cold_iters: i64 = cold.steps[1..].iter().map(|s| s.outcome.iterations).sum();
    assert!(
        warm_iters < cold_iters,
        "steps 2-4: warm-started {warm_iters} iterations, cold {cold_iters}"
    );
    // Both reach the same closed loop: the same applied input at every step.
    assert_same_inputs("EMPC warm vs cold", &warm, &cold);
}

/// `--warm primal` (warm_start with warm_duals off): steps after the first start from the
/// shifted primal solution with IPOPT's default dual initialisation and the cold solver's
/// options. Checked on the exported step-1 instance (its x0 is the shift of step 0's
/// solution, it carries no multipliers and no warm-start options) and on the applied inputs,
/// which must equal a cold closed loop's.
#[test]
fn warm_primal_starts_from_the_shifted_primal_only() {
    use mpc_compare::nlp::horizon::Horizon;
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let dir = tempfile::tempdir().unwrap();
    let primal = |export_at: usize| {
        let mut s = setup(&plant, &dist, "empc", 3, 5);
        s.options.warm_duals = false;
        s.export = Some((dir.path().join(format!("at{export_at}")), export_at));
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    let (first, second) = (primal(0), primal(1));
    assert_same_inputs("EMPC warm primal, two runs", &first, &second);
    let s = setup(&plant, &dist, "empc", 1, 5);
    let h = Horizon::build(&s.model, 5, s.ts, s.options.degree, &plant.input_bounds()).unwrap();
    let read = |p: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let numbers = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let sol0 = numbers(&read(dir.path().join("at0/step0.result.json"))["x"]);
    let inst1 = read(dir.path().join("at1/step1.json"));
    let x0 = numbers(&inst1["x0"]);
    assert_eq!(
        &x0[..h.nw],
        &h.shift(&sol0[..h.nw])[..],
        "x0 = shifted plan"
    );
    assert!(
        inst1["lam_x0"].is_null() && inst1["lam_g0"].is_null(),
        "no duals"
    );
    let options = inst1["options"].to_string();
    assert!(!options.contains("warm_start_init_point"), "{options}");
    let mut cold = setup(&plant, &dist, "empc", 3, 5);
    cold.options.warm_start = false;
    let cold = closed_loop::run(cold, |_, _, _| {}).unwrap();
    assert_eq!(first.failures + cold.failures + first.retries, 0);
    assert_same_inputs("EMPC warm primal vs cold", &first, &cold);
}

#[test]
fn forced_solver_failures_apply_the_fallback_and_the_run_continues() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let mut s = setup(&plant, &dist, "mpc", 3, 5);
    s.options.ipopt.insert("ipopt.max_iter", 1i64);
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    assert_eq!(res.steps.len(), 3);
    assert_eq!(res.failures, 3, "every step hits the iteration limit");
    for st in &res.steps {
        assert_eq!(st.outcome.status.as_str(), "Maximum_Iterations_Exceeded");
        assert!(st.outcome.fallback);
    }
    // The first fallback holds the steady-state input (no previous plan).
    let ss = study::steady_state("alkylation").unwrap();
    assert_eq!(res.steps[0].u, ss.u);
}

/// A failure after a successful step applies the shifted plan: step 0 (cold) succeeds, every
/// warm solve and its retry hit a CPU-time limit of 1e-9 s (set on warm solves only), so step
/// 1 applies the second input block of step 0's solution and step 2 (whose warm start is the
/// shifted plan kept after the failure) the third.
#[test]
fn failure_after_a_solved_step_applies_the_shifted_plan() {
    use mpc_compare::nlp::horizon::Horizon;
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let dir = tempfile::tempdir().unwrap();
    let mut s = setup(&plant, &dist, "mpc", 3, 5);
    s.options.ipopt_warm.insert("ipopt.max_cpu_time", 1e-9);
    s.export = Some((dir.path().to_path_buf(), 0));
    let h = Horizon::build(&s.model, 5, s.ts, s.options.degree, &plant.input_bounds()).unwrap();
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    assert!(res.steps[0].outcome.status.is_success() && !res.steps[0].outcome.fallback);
    assert_eq!(res.failures, 2);
    let plan: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("step0.result.json")).unwrap(),
    )
    .unwrap();
    let x: Vec<f64> = serde_json::from_value(plan["x"].clone()).unwrap();
    let nu = h.u_scale.len();
    assert_eq!(nu, 7);
    // Block k of the plan starts at k * block with the scaled input u~_k = u_k / u_scale.
    let block_input =
        |k: usize| -> Vec<f64> { (0..nu).map(|j| x[k * h.block + j] * h.u_scale[j]).collect() };
    assert_eq!(res.steps[0].u, block_input(0));
    for k in 1..3 {
        let st = &res.steps[k];
        assert!(st.outcome.fallback, "step {k}");
        assert_eq!(
            st.outcome.status.as_str(),
            "Maximum_CpuTime_Exceeded",
            "step {k}"
        );
        assert_eq!(
            st.outcome.retried_after.as_ref().map(|s| s.as_str()),
            Some("Maximum_CpuTime_Exceeded".to_string()),
            "step {k}: the warm solve failed and so did its retry"
        );
        assert_eq!(st.u, block_input(k), "step {k} applies plan block {k}");
        assert_ne!(st.u, res.steps[k - 1].u, "step {k}: not a held input");
    }
}

/// The shifts of the warm start on a known vector w_i = i: the primal shift drops block 0 and
/// repeats block n-1 (so entry i of the first n-1 blocks becomes i + block, the last block and
/// the tail after n blocks keep their values); the multiplier shift does the same on a head of
/// n blocks and leaves a head that is not a multiple of n unchanged.
#[test]
fn warm_start_shifts_move_whole_blocks() {
    use mpc_compare::nlp::controller::shift_multipliers;
    use mpc_compare::nlp::horizon::Horizon;
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let s = setup(&plant, &dist, "mpc", 1, 3);
    let h = Horizon::build(&s.model, 3, s.ts, 3, &plant.input_bounds()).unwrap();
    // Collocation blocks [u~_k (7), three collocation states (3 x 25)].
    assert_eq!((h.n, h.block), (3, 7 + 3 * 25));
    let w: Vec<f64> = (0..h.nw).map(|i| i as f64).collect();
    let shifted = h.shift(&w);
    assert_eq!(shifted.len(), h.nw);
    for (i, v) in shifted.iter().enumerate() {
        let want = if i < (h.n - 1) * h.block {
            i + h.block
        } else {
            i
        };
        assert_eq!(*v, want as f64, "entry {i}");
    }
    // Multipliers: 3 blocks of 4 in a head of 12, then 3 trailing entries.
    let lam: Vec<f64> = (0..15).map(|i| i as f64).collect();
    let want: Vec<f64> = [4, 5, 6, 7, 8, 9, 10, 11, 8, 9, 10, 11, 12, 13, 14]
        .iter()
        .map(|&v| v as f64)
        .collect();
    assert_eq!(shift_multipliers(&lam, 12, 3), want);
    assert_eq!(shift_multipliers(&lam, 13, 3), lam, "13 is not 3 blocks");
    assert_eq!(shift_multipliers(&lam, 0, 3), lam);
}

/// A warm solve that fails (here: an iteration limit of 1 on warm solves only) is re-solved
/// from the same warm start with the monotone strategy and the cold limit; the step then
/// succeeds, counts as a retry, not a failure, and reports the iterations of both attempts.
#[test]
fn failed_warm_solves_are_retried() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let mut s = setup(&plant, &dist, "empc", 3, 5);
    s.options.ipopt_warm.insert("ipopt.max_iter", 1i64);
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    assert_eq!(res.failures, 0);
    assert_eq!(res.retries, 2, "steps 1 and 2 start warm and hit the limit");
    assert!(res.steps[0].outcome.retried_after.is_none());
    for st in &res.steps[1..] {
        assert_eq!(
            st.outcome.retried_after.as_ref().map(|s| s.as_str()),
            Some("Maximum_Iterations_Exceeded".to_string())
        );
        assert!(st.outcome.status.is_success() && !st.outcome.fallback);
        assert!(st.outcome.iterations > 1);
    }
}

/// Regression: the first three closed-loop steps of tracking and economic MPC (horizon 5) with
/// the original model and three surrogates (pod-tpwl-3, subspace, nn; fitted on the study's
/// training data) against tests/data/regression_alkylation.json (generated by this code and
/// checked independently, see tests/data/SOURCES.md; regenerate deliberately with
/// MPC_COMPARE_BLESS=1 after an intended change).
#[test]
fn closed_loop_steps_match_stored_reference() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/regression_alkylation.json");
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let ss = study::steady_state("alkylation").unwrap();
    let mut got = serde_json::Map::new();
    for model in ["original", "pod-tpwl-3", "subspace", "nn"] {
        for ctrl in ["mpc", "empc"] {
            let s = short_loop(&plant, &dist, model, ctrl, &ss, &train, cache.path());
            let res = closed_loop::run(s, |_, _, _| {}).unwrap();
            assert_eq!(res.failures, 0, "{model} {ctrl}");
            let u: Vec<Vec<f64>> = res.steps.iter().map(|s| s.u.clone()).collect();
            let obj: Vec<f64> = res.steps.iter().map(|s| s.outcome.objective).collect();
            got.insert(format!("{model}/{ctrl}"), serde_json::json!({ "u": u, "objective": obj, "accumulated": res.accumulated_objective }));
        }
    }
    // Blessing takes an explicit MPC_COMPARE_BLESS=1 (any other value checks), never passes
    // (the blessed run prints what it wrote and fails, so it cannot be mistaken for a check),
    // and is refused under CI. See tests/data/SOURCES.md for the independent check a blessed
    // file must pass.
    let bless = std::env::var("MPC_COMPARE_BLESS").ok();
    if bless.as_deref() == Some("1") {
        assert!(
            std::env::var_os("CI").is_none(),
            "MPC_COMPARE_BLESS=1 refused: CI is set; bless locally and commit the file"
        );
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap()).unwrap();
        panic!(
            "blessed: wrote {} ({} closed loops); check it independently (tests/data/SOURCES.md) \
             and rerun without MPC_COMPARE_BLESS",
            path.display(),
            got.len()
        );
    }
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for (key, g) in &got {
        let w = &want[key];
        let close = |a: f64, b: f64, what: &str| {
            assert!(
                (a - b).abs() <= 1e-6 * b.abs().max(1.0),
                "{key} {what}: {a} vs stored {b}"
            )
        };
        close(
            g["accumulated"].as_f64().unwrap(),
            w["accumulated"].as_f64().unwrap(),
            "accumulated objective",
        );
        for k in 0..3 {
            close(
                g["objective"][k].as_f64().unwrap(),
                w["objective"][k].as_f64().unwrap(),
                "NLP objective",
            );
            for j in 0..7 {
                close(
                    g["u"][k][j].as_f64().unwrap(),
                    w["u"][k][j].as_f64().unwrap(),
                    "input",
                );
            }
        }
    }
}

/// BSM1's economic steady state (smooth NLP variant, alpha = beta = 1) converges and is a steady
/// state of the exact plant to the smoothing's accuracy.
#[test]
fn bsm1_economic_steady_state_converges() {
    let ss = study::steady_state("bsm1").unwrap();
    assert!(ss.status.is_success(), "{}", ss.status);
    assert!(
        ss.u[0] > 0.0 && ss.u[0] < 240.0 && ss.u[1] >= 0.0 && ss.u[1] <= 92230.0,
        "u_s = {:?}",
        ss.u
    );
    let plant = models::Bsm1::exact();
    let d = models::bsm1::CONSTANT_INFLUENT;
    let f = plant.rhs_f64(&ss.x, &ss.u, &d).unwrap();
    let worst = f
        .iter()
        .zip(&ss.x)
        .map(|(fi, xi)| fi.abs() / xi.abs().max(1.0))
        .fold(0.0, f64::max);
    // The smooth settler differs from the exact one by at most a few g/(m^2 d) in the fluxes.
    assert!(
        worst < 1.0,
        "exact-model residual at the smooth optimum: {worst}"
    );
}

/// The condensed and the sparse transcription of the subspace LTI model are the same tracking
/// QP (convex, one minimiser): three closed-loop steps apply the same inputs (1e-6 relative)
/// and reach the same accumulated objective. The LTI horizon claims constant derivatives
/// (jac_c/jac_d/hessian_constant), and the claim is checked on the expressions: the Jacobian
/// of [g; y] in w does not depend on w; the original model's horizon claims nothing.
#[test]
fn lti_forms_agree_and_constant_derivatives_hold() {
    use casadi_ffi::{Expr, Sx};
    use mpc_compare::nlp::controller::constant_derivative_options;
    use mpc_compare::nlp::horizon::{Forms, Horizon, LtiForm};
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let ss = study::steady_state("alkylation").unwrap();
    let run = |form: LtiForm| {
        let mut s = short_loop(&plant, &dist, "subspace", "mpc", &ss, &train, cache.path());
        s.options.lti_form = form;
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    assert_same_closed_loop(&run(LtiForm::Sparse), &run(LtiForm::Condensed));
    // The constant-derivative claim, per form, checked on the horizon's expressions.
    let s = study::setup(
        &plant,
        &dist,
        "subspace",
        "mpc",
        Some(1),
        &ss,
        Some(&train),
        cache.path(),
    )
    .unwrap();
    let bounds = plant.input_bounds();
    for form in [LtiForm::Condensed, LtiForm::Sparse] {
        let forms = Forms {
            lti: form,
            ..Forms::default()
        };
        let h = Horizon::build_with(&s.model, 5, 120.0, 3, &bounds, forms).unwrap();
        let o = constant_derivative_options(&h, &s.objective, &plant).unwrap();
        for key in [
            "ipopt.jac_c_constant",
            "ipopt.jac_d_constant",
            "ipopt.hessian_constant",
        ] {
            assert!(o.get(key).is_some(), "{form:?}: {key} not set");
        }
        let fun = h.expr.function().unwrap();
        let (w, p) = (
            Sx::sym("w", h.nw, 1).unwrap(),
            Sx::sym("p", h.np, 1).unwrap(),
        );
        let out = fun.call(&[&w, &p]).unwrap();
        let gy = Sx::vertcat(&out).unwrap();
        assert!(
            !gy.jacobian(&w).unwrap().depends_on(&w).unwrap(),
            "{form:?}"
        );
    }
    let original = study::setup(
        &plant,
        &dist,
        "original",
        "mpc",
        Some(1),
        &ss,
        None,
        cache.path(),
    )
    .unwrap();
    let h = Horizon::build(&original.model, 2, 120.0, 3, &bounds).unwrap();
    let o = constant_derivative_options(&h, &original.objective, &plant).unwrap();
    assert!(o.get("ipopt.jac_c_constant").is_none());
}

/// A single-piece TPWL/POD-TPWL model condensed (each interval's collocation equations solved
/// in closed form, the states substituted: docs/performance.md P69) is the collocation NLP
/// with its states eliminated: three closed-loop steps of the tracking and the economic MPC
/// apply the same inputs and reach the same accumulated objective as the sparse form (1e-6
/// relative, both solved to IPOPT's tol 1e-11); the condensed horizon has no states and claims
/// constant constraint derivatives; and the other methods refuse the condensed form.
#[test]
fn single_piece_forms_agree() {
    use mpc_compare::nlp::backend::Method;
    use mpc_compare::nlp::controller::constant_derivative_options;
    use mpc_compare::nlp::horizon::{Forms, Horizon, LtiForm};
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let ss = study::steady_state("alkylation").unwrap();
    for (model, ctrl) in [("tpwl-1", "mpc"), ("pod-tpwl-1", "empc")] {
        let run = |form: LtiForm| {
            let mut s = short_loop(&plant, &dist, model, ctrl, &ss, &train, cache.path());
            s.options.single_piece = form;
            // A flat tracking optimum: at IPOPT's 1e-8 the two forms' inputs differ by up to
            // 1.1e-5 (`solve --plant alkylation --model tpwl-1 --horizon 5 --steps 3`), at
            // 1e-11 by 7e-8.
            s.options.ipopt = s.options.ipopt.clone().set("ipopt.tol", 1e-11);
            closed_loop::run(s, |_, _, _| {}).unwrap()
        };
        assert_same_closed_loop(&run(LtiForm::Sparse), &run(LtiForm::Condensed));
        let s = short_loop(&plant, &dist, model, ctrl, &ss, &train, cache.path());
        let forms = |single_piece| Forms {
            single_piece,
            ..Forms::default()
        };
        let bounds = plant.input_bounds();
        let h =
            Horizon::build_with(&s.model, 5, 120.0, 2, &bounds, forms(LtiForm::Condensed)).unwrap();
        assert_eq!((h.nw, h.ng, h.states_per_block), (5 * 7, 0, 0), "{model}");
        let o = constant_derivative_options(&h, &s.objective, &plant).unwrap();
        assert!(o.get("ipopt.jac_d_constant").is_some(), "{model}");
        let sparse =
            Horizon::build_with(&s.model, 5, 120.0, 2, &bounds, forms(LtiForm::Sparse)).unwrap();
        assert!(sparse.states_per_block > 0 && sparse.ng > 0, "{model}");
    }
    let mut s = short_loop(&plant, &dist, "tpwl-1", "mpc", &ss, &train, cache.path());
    s.options.single_piece = LtiForm::Condensed;
    s.options.solver = Method::Rti;
    let Err(e) = closed_loop::run(s, |_, _, _| {}) else {
        panic!("RTI ran a condensed single-piece horizon")
    };
    assert!(
        e.to_string()
            .contains("--single-piece condensed applies to --solver ipopt"),
        "{e}"
    );
}

/// Warm starts whose states are simulated from the new initial condition (P70) start the same
/// NLPs from another point: three closed-loop steps of the alkylation original MPC and EMPC
/// apply the same inputs and reach the same accumulated objective as with the shifted states
/// (1e-6 relative, IPOPT's tol 1e-11); every warm step records a converged simulation and the
/// cold step none; the shifted form, and `auto` on these horizons without a disturbance
/// forecast, record none; and RTI refuses the simulated form.
#[test]
fn simulated_warm_states_reach_the_shifted_optimum() {
    use mpc_compare::nlp::backend::Method;
    use mpc_compare::nlp::horizon::{WarmStates, NEWTON_TOL};
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let ss = study::steady_state("alkylation").unwrap();
    for (model, ctrl) in [("original", "mpc"), ("original", "empc")] {
        let run = |form: WarmStates| {
            let mut s = short_loop(&plant, &dist, model, ctrl, &ss, &train, cache.path());
            s.options.warm_states = form;
            s.options.ipopt = s.options.ipopt.clone().set("ipopt.tol", 1e-11);
            closed_loop::run(s, |_, _, _| {}).unwrap()
        };
        let (shifted, simulated) = (run(WarmStates::Shifted), run(WarmStates::Simulated));
        assert_same_closed_loop(&shifted, &simulated);
        assert!(shifted
            .steps
            .iter()
            .all(|s| s.outcome.warm_simulation.is_none()));
        if ctrl == "mpc" {
            let auto = run(WarmStates::Auto);
            assert!(auto
                .steps
                .iter()
                .all(|s| s.outcome.warm_simulation.is_none()));
        }
        assert!(simulated.steps[0].outcome.warm_simulation.is_none());
        for s in &simulated.steps[1..] {
            let ws = s.outcome.warm_simulation.expect("a warm step's simulation");
            assert!(ws.converged && ws.residual <= NEWTON_TOL, "{model}: {ws:?}");
            assert!(
                ws.newton_iterations >= 1,
                "{model}: the shifted start is not the trajectory"
            );
        }
    }
    let mut s = short_loop(&plant, &dist, "original", "mpc", &ss, &train, cache.path());
    s.options.warm_states = WarmStates::Simulated;
    s.options.solver = Method::Rti;
    let Err(e) = closed_loop::run(s, |_, _, _| {}) else {
        panic!("RTI ran simulated warm states")
    };
    assert!(
        e.to_string()
            .contains("--warm-states simulated applies to --solver ipopt"),
        "{e}"
    );
}

/// The lifted NN transcription is the inline one with the hidden pre-activations as variables:
/// at random inputs and past windows the completed lifted w satisfies its defining constraints
/// and gives the inline outputs (to 1e-12 relative), a wrong lifted value violates them, and
/// both closed loops apply the same inputs (3 steps, horizon 5, to 1e-6 relative; IPOPT's
/// tolerance is 1e-8).
#[test]
fn nn_forms_agree() {
    use mpc_compare::data::rng::Stream;
    use mpc_compare::nlp::horizon::{Forms, Horizon, HorizonExpr, NnForm, Transcription};
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let ss = study::steady_state("alkylation").unwrap();
    let setup = |form: NnForm, graph: Transcription| {
        let mut s = short_loop(&plant, &dist, "nn", "empc", &ss, &train, cache.path());
        s.options.nn = form;
        s.options.graph = graph;
        s
    };
    let bounds = plant.input_bounds();
    let s = setup(NnForm::Inline, Transcription::Auto);
    let build_in = |nn, transcription| {
        let forms = Forms {
            nn,
            transcription,
            ..Forms::default()
        };
        Horizon::build_with(&s.model, 5, 120.0, 3, &bounds, forms)
    };
    let build = |nn| build_in(nn, Transcription::Auto).unwrap();
    let (inline, lifted) = (build(NnForm::Inline), build(NnForm::Lifted));
    // The same network as one MX graph of matrix products (auto keeps this small one in SX).
    let inline_mx = build_in(NnForm::Inline, Transcription::Mx).unwrap();
    assert!(
        matches!(inline.expr, HorizonExpr::Sx(_)),
        "3,455 weights stay SX"
    );
    assert!(matches!(inline_mx.expr, HorizonExpr::Mx(_)));
    assert_eq!(
        (inline_mx.nw, inline_mx.ng, inline_mx.np),
        (inline.nw, 0, inline.np)
    );
    let err = build_in(NnForm::Lifted, Transcription::Mx).err().unwrap();
    assert!(err.to_string().contains("SX only"), "{err}");
    assert_eq!(inline.nw, 5 * 7);
    assert_eq!(lifted.nw, 5 * 7 + 10 + 3, "hidden layers 10 and 3 lifted");
    assert_eq!((inline.ng, lifted.ng), (0, 13));
    assert_eq!(lifted.blocked_lengths(), (35, 0));
    assert!(
        Horizon::build_with(&s.model, 5, 120.0, 3, &bounds, Forms::default())
            .unwrap()
            .nn_lift
            .is_some(),
        "auto lifts a last hidden layer of 3 units under 35 inputs"
    );
    let (fi, fl, fm) = (
        inline.expr.function().unwrap(),
        lifted.expr.function().unwrap(),
        inline_mx.expr.function().unwrap(),
    );
    let mut rng = Stream::new(5);
    for _ in 0..5 {
        let u: Vec<f64> = (0..inline.nw)
            .map(|j| {
                let (lo, hi) = (inline.lbw[j], inline.ubw[j]);
                lo + (hi - lo) * rng.uniform()
            })
            .collect();
        // A past window around the steady output: inputs in their bounds, outputs near y_s.
        let p: Vec<f64> = (0..inline.np)
            .map(|j| {
                if (j + 1) % 8 == 0 || j + 1 == inline.np {
                    ss.y[0] * (0.9 + 0.2 * rng.uniform())
                } else {
                    let (lo, hi) = (bounds.0[j % 8], bounds.1[j % 8]);
                    lo + (hi - lo) * rng.uniform()
                }
            })
            .collect();
        let yi = fi.eval(&[&u, &p]).unwrap().remove(1);
        let ym = fm.eval(&[&u, &p]).unwrap().remove(1);
        assert_eq!(ym.len(), yi.len());
        for (a, b) in ym.iter().zip(&yi) {
            assert!(
                (a - b).abs() <= 1e-12 * b.abs().max(1.0),
                "MX {a} vs SX {b}"
            );
        }
        let mut w = u.clone();
        w.resize(lifted.nw, 0.0);
        lifted.complete(&mut w, &p).unwrap();
        let out = fl.eval(&[&w, &p]).unwrap();
        let scale = yi.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (a, b) in out[1].iter().zip(&yi) {
            assert!((a - b).abs() <= 1e-12 * scale, "outputs {a} vs inline {b}");
        }
        assert!(
            out[0].iter().all(|r| r.abs() < 1e-12),
            "residuals {:?}",
            out[0]
        );
        w[35] += 0.1;
        let g = fl.eval(&[&w, &p]).unwrap().remove(0);
        assert!(
            (g[0] - 0.1).abs() < 1e-12,
            "a lifted value off by 0.1: {g:?}"
        );
    }
    let inline_loop = closed_loop::run(setup(NnForm::Inline, Transcription::Auto), |_, _, _| {});
    let inline_loop = inline_loop.unwrap();
    assert_same_closed_loop(
        &inline_loop,
        &closed_loop::run(setup(NnForm::Lifted, Transcription::Auto), |_, _, _| {}).unwrap(),
    );
    assert_same_closed_loop(
        &inline_loop,
        &closed_loop::run(setup(NnForm::Inline, Transcription::Mx), |_, _, _| {}).unwrap(),
    );
}

/// The tracked outputs lifted (a variable per tracked output and step, the cost on it) and
/// inline give the same closed loop: alkylation POD-TPWL-3 tracking MPC in SX (auto keeps it
/// inline) and in MX (auto lifts it), each against the other form; lifted with another method
/// than IPOPT is refused.
#[test]
fn tracked_output_forms_agree() {
    use mpc_compare::nlp::backend::Method;
    use mpc_compare::nlp::horizon::{TrackedForm, Transcription};
    let plant = Alkylation;
    let dist = ConstantDisturbance(vec![]);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let ss = study::steady_state("alkylation").unwrap();
    let setup = |graph: Transcription, tracked: TrackedForm| {
        let mut s = short_loop(
            &plant,
            &dist,
            "pod-tpwl-3",
            "mpc",
            &ss,
            &train,
            cache.path(),
        );
        s.options.graph = graph;
        s.options.tracked = tracked;
        s
    };
    let run = |graph, tracked| closed_loop::run(setup(graph, tracked), |_, _, _| {}).unwrap();
    let sx_inline = run(Transcription::Sx, TrackedForm::Auto);
    assert_same_closed_loop(&sx_inline, &run(Transcription::Sx, TrackedForm::Lifted));
    let mx_lifted = run(Transcription::Mx, TrackedForm::Auto);
    assert_same_closed_loop(&mx_lifted, &run(Transcription::Mx, TrackedForm::Inline));
    assert_same_closed_loop(&sx_inline, &mx_lifted);
    let mut s = setup(Transcription::Sx, TrackedForm::Lifted);
    s.options.solver = Method::Rti;
    let e = closed_loop::run(s, |_, _, _| {}).err().unwrap().to_string();
    assert!(e.contains("--solver ipopt only"), "{e}");
}
