//! The per-step methods of `--solver` against IPOPT on short alkylation closed loops (3 steps,
//! horizon 5, the surrogates fitted on the study's training data): `qp` on the subspace model
//! reaches IPOPT's closed loop to 1e-6 relative (both solve the same convex problem to
//! tolerance), so does `fatrop` on the original model's stage-wise NLP, `rti` stays within
//! 0.5 % and falls back on a QP failure like IPOPT on its failures, and a method that does not
//! apply is refused with a one-line error naming what
//! works.
use models::simulate::ConstantDisturbance;
use models::Alkylation;
use mpc_compare::nlp::backend::Method;
use mpc_compare::sim::closed_loop::{self, ClosedLoopResult, ClosedLoopSetup};
use mpc_compare::study;

fn training_data(dir: &std::path::Path) -> mpc_compare::data::DataSet {
    let spec = mpc_compare::data::DataSpec::study(&Alkylation, false).unwrap();
    let (train, _) = mpc_compare::pipeline::ensure_data(
        &Alkylation,
        &ConstantDisturbance(vec![]),
        &spec,
        dir,
        false,
        |_, _| {},
    )
    .unwrap();
    train
}

/// The study's loop of `model` under `ctrl`, shortened to `steps` steps and horizon 5, solved by
/// `method`.
fn short_loop<'a>(
    dist: &'a ConstantDisturbance,
    model: &str,
    ctrl: &str,
    steps: usize,
    train: &mpc_compare::data::DataSet,
    cache: &std::path::Path,
    method: Method,
) -> ClosedLoopSetup<'a> {
    let ss = study::steady_state("alkylation").unwrap();
    let mut s = study::setup(
        &Alkylation,
        dist,
        model,
        ctrl,
        Some(steps),
        &ss,
        Some(train),
        cache,
    )
    .unwrap();
    s.options.horizon = 5;
    s.options.solver = method;
    s
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1.0)
}

/// Accumulated objectives and applied inputs of two loops within `tol` relative.
fn assert_close(a: &ClosedLoopResult, b: &ClosedLoopResult, tol: f64, what: &str) {
    assert_eq!(a.failures + b.failures, 0, "{what}: failures");
    let r = rel(a.accumulated_objective, b.accumulated_objective);
    assert!(
        r < tol,
        "{what}: accumulated {} vs IPOPT {} ({r:.2e} relative)",
        a.accumulated_objective,
        b.accumulated_objective
    );
    for (x, y) in a.steps.iter().zip(&b.steps) {
        for (p, q) in x.u.iter().zip(&y.u) {
            assert!(
                rel(*p, *q) < tol.sqrt(),
                "{what}: inputs {:?} vs IPOPT {:?}",
                x.u,
                y.u
            );
        }
    }
}

/// qp (PIQP, and qpOASES) on the subspace model's tracking MPC: the same closed loop as IPOPT
/// to 1e-6 relative in the accumulated objective (IPOPT at tol 1e-8; the QP solvers at 1e-9).
#[test]
fn qp_matches_ipopt_on_subspace_tracking() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let run = |m: Method, extra: Option<&str>| {
        let mut s = short_loop(&dist, "subspace", "mpc", 3, &train, cache.path(), m);
        if let Some(q) = extra {
            s.options.solver_options.insert("qpsol", q);
        }
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    let ipopt = run(Method::Ipopt, None);
    let qp = run(Method::Qp, None);
    assert_close(&qp, &ipopt, 1e-6, "qp (piqp)");
    let qpoases = run(Method::Qp, Some("qpoases"));
    assert_close(&qpoases, &ipopt, 1e-6, "qp (qpoases)");
}

/// qp where it does not apply: a TPWL model (by name, before any work) and the alkylation
/// economic MPC on the subspace model (l_e is not quadratic in the outputs): one-line errors
/// naming what works.
#[test]
fn qp_refused_where_it_does_not_apply() {
    let e = Method::Qp.check_model("tpwl-3").unwrap_err().to_string();
    assert!(e.contains("subspace") && e.contains("ipopt"), "{e}");
    assert!(!e.contains('\n'));
    let e = Method::Rti.check_model("subspace").unwrap_err().to_string();
    assert!(e.contains("use qp"), "{e}");
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let s = short_loop(
        &dist,
        "subspace",
        "empc",
        2,
        &train,
        cache.path(),
        Method::Qp,
    );
    let e = format!("{:#}", closed_loop::run(s, |_, _, _| {}).unwrap_err());
    assert!(
        e.contains("not quadratic") && e.contains("use ipopt"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    let e = Method::parse("sqp").unwrap_err().to_string();
    assert!(e.contains("ipopt, fatrop, qp, rti"), "{e}");
}

/// fatrop on the stage-wise form of the original model's economic MPC (Radau collocation):
/// structure detected, the same closed loop as IPOPT to 1e-6 relative (both converge to 1e-8).
/// Measured when written: 2.8e-9 relative over 4 steps at horizon 5.
#[test]
fn fatrop_matches_ipopt_on_original_empc() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let run = |m: Method| {
        let s = short_loop(&dist, "original", "empc", 3, &train, cache.path(), m);
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    let ipopt = run(Method::Ipopt);
    let fatrop = run(Method::Fatrop);
    assert_close(&fatrop, &ipopt, 1e-6, "fatrop");
}

/// fatrop on the NN predictor (no state variables, every output a function of every input):
/// refused before any solve with a one-line error naming what works.
#[test]
fn fatrop_refused_without_stage_structure() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let s = short_loop(&dist, "nn", "mpc", 1, &train, cache.path(), Method::Fatrop);
    let e = format!("{:#}", closed_loop::run(s, |_, _, _| {}).unwrap_err());
    assert!(
        e.contains("stage structure") && e.contains("use ipopt"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
}

/// rti on the original model's economic MPC (stage-wise collocation NLP, exact Hessian with
/// its stage blocks projected to eigenvalues >= 1e-6, PIQP) and on the NN's tracking MPC
/// (flat NLP): the closed loop within the 0.5 % of IPOPT's accumulated objective. The
/// first step's SQP converged from the cold guess; every later step is one QP, with its
/// preparation and feedback times reported. Measured when written (4 and 3 steps at horizon 5):
/// 6.6e-8 relative on both.
#[test]
fn rti_within_half_a_percent_of_ipopt() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    for (model, ctrl) in [("original", "empc"), ("nn", "mpc")] {
        let run = |m: Method| {
            let s = short_loop(&dist, model, ctrl, 3, &train, cache.path(), m);
            closed_loop::run(s, |_, _, _| {}).unwrap()
        };
        let ipopt = run(Method::Ipopt);
        let rti = run(Method::Rti);
        assert_close(&rti, &ipopt, 5e-3, &format!("rti {model} {ctrl}"));
        assert!(rti.steps[0].outcome.iterations >= 1);
        for s in &rti.steps[1..] {
            assert_eq!(s.outcome.iterations, 1, "one QP per warm step");
            let (p, f) = (
                s.outcome.preparation_seconds.unwrap(),
                s.outcome.feedback_seconds.unwrap(),
            );
            assert!((p + f - s.outcome.solve_seconds).abs() < 1e-9);
        }
    }
}

/// A QP failure (PIQP limited to one iteration) is an RTI failure like an IPOPT failure: the
/// documented fallback applies (the held input before any solution), the loop goes on.
#[test]
fn rti_qp_failure_applies_the_fallback() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let mut s = short_loop(&dist, "nn", "mpc", 2, &train, cache.path(), Method::Rti);
    s.options.solver_options.insert(
        "piqp",
        casadi_ffi::Options::new()
            .set("max_iter", 1)
            .set("verbose", false),
    );
    let u_hold = s.u_guess.clone();
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    assert_eq!(res.failures, 2, "both steps fall back");
    assert!(!res.steps[0].outcome.status.is_success());
    assert_eq!(res.steps[0].u, u_hold);
}
