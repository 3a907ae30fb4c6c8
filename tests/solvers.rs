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

/// rti on the subspace model's tracking MPC (an LTI model: every linearisation is the same QP)
/// reaches the QP's closed loop to 1e-6 relative, as a converged method: the feedback takes the
/// objective's gradient at the measured state (y_0 depends on it). With the gradient from the
/// previous step's parameters the loops parted from the third step on (measured: inputs 0.75
/// against -0.07 at step 2, the accumulated cost 15 % above the QP's over 20 steps at horizon
/// 15; docs/performance.md P65).
#[test]
fn rti_on_the_lti_model_is_the_qp() {
    let [qp, rti] = short_loops("subspace", "mpc", 8, [Method::Qp, Method::Rti]);
    assert_close(&rti, &qp, 1e-6, "rti on the subspace MPC against qp");
}

/// The short loop of `model` under `ctrl` solved by each of `methods` (one training data set).
fn short_loops<const K: usize>(
    model: &str,
    ctrl: &str,
    steps: usize,
    methods: [Method; K],
) -> [ClosedLoopResult; K] {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    methods.map(|m| {
        let s = short_loop(&dist, model, ctrl, steps, &train, cache.path(), m);
        closed_loop::run(s, |_, _, _| {}).unwrap()
    })
}

/// qp where it does not apply: a TPWL model (by name, before any work) and the alkylation
/// economic MPC on the subspace model (l_e is not quadratic in the outputs): one-line errors
/// naming what works.
#[test]
fn qp_refused_where_it_does_not_apply() {
    let e = Method::Qp.check_model("tpwl-3").unwrap_err().to_string();
    assert!(e.contains("subspace") && e.contains("ipopt"), "{e}");
    assert!(!e.contains('\n'));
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
    let [ipopt, fatrop] = short_loops("original", "empc", 3, [Method::Ipopt, Method::Fatrop]);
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

/// rti on the original model's and TPWL-3's economic MPC (stage-wise collocation NLP, exact
/// Hessian with its stage blocks projected to eigenvalues >= 1e-6, condensed onto the inputs
/// and slacks, PIQP), on the NN's tracking MPC (flat NLP) and on the subspace model's economic
/// MPC (flat condensed LTI NLP, l_e not quadratic): the closed loop within the 0.5 %
/// of IPOPT's accumulated objective. The first step converged (IPOPT, the default cold
/// start); every later step is one QP, with its preparation and feedback times reported.
/// Measured when written (3 steps at horizon 5): original 6.6e-8, TPWL-3 6.5e-8 relative.
#[test]
fn rti_within_half_a_percent_of_ipopt() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    for (model, ctrl) in [
        ("original", "empc"),
        ("tpwl-3", "empc"),
        ("nn", "mpc"),
        ("subspace", "empc"),
    ] {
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
/// documented fallback applies (the held input before any solution), the loop goes on. The
/// cold step by the RTI's own SQP (`cold=sqp`), so that both steps solve QPs.
#[test]
fn rti_qp_failure_applies_the_fallback() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let mut s = short_loop(&dist, "nn", "mpc", 2, &train, cache.path(), Method::Rti);
    s.options.solver_options.insert("cold", "sqp");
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

/// RTI with HPIPM on the original model's stage-wise QP in OCP form (the collocation points
/// eliminated per stage, `nlp::ocp_qp`) with the stage-wise blocks convexified
/// (`convexify_at=full`): the same QP as PIQP's sparse one, so the same closed loop to the QP
/// solvers' tolerances (1e-6 relative in the accumulated objective), and within the RTI
/// tolerance of IPOPT (0.5 %), on the tracking and the economic MPC.
#[test]
fn rti_hpipm_matches_piqp_and_ipopt_on_original() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    for ctrl in ["mpc", "empc"] {
        let run = |m: Method, qpsol: Option<&str>| {
            let mut s = short_loop(&dist, "original", ctrl, 3, &train, cache.path(), m);
            if let Some(q) = qpsol {
                s.options.solver_options.insert("qpsol", q);
                s.options.solver_options.insert("convexify_at", "full");
            }
            closed_loop::run(s, |_, _, _| {}).unwrap()
        };
        let ipopt = run(Method::Ipopt, None);
        let piqp = run(Method::Rti, None);
        let hpipm = run(Method::Rti, Some("hpipm"));
        assert_close(
            &hpipm,
            &piqp,
            1e-6,
            &format!("rti hpipm vs piqp original {ctrl}"),
        );
        assert_close(&hpipm, &ipopt, 5e-3, &format!("rti hpipm original {ctrl}"));
        for s in &hpipm.steps[1..] {
            assert_eq!(s.outcome.iterations, 1, "one QP per warm step");
        }
    }
}

/// An HPIPM failure (one interior-point iteration allowed) applies the documented fallback
/// like a PIQP failure: both steps of the cold-by-SQP loop fall back, the held input first.
#[test]
fn rti_hpipm_failure_applies_the_fallback() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let mut s = short_loop(
        &dist,
        "original",
        "mpc",
        2,
        &train,
        cache.path(),
        Method::Rti,
    );
    s.options.solver_options.insert("cold", "sqp");
    s.options.solver_options.insert("qpsol", "hpipm");
    s.options
        .solver_options
        .insert("hpipm", casadi_ffi::Options::new().set("iter_max", 1));
    let u_hold = s.u_guess.clone();
    let res = closed_loop::run(s, |_, _, _| {}).unwrap();
    assert_eq!(res.failures, 2, "both steps fall back");
    assert!(!res.steps[0].outcome.status.is_success());
    assert_eq!(res.steps[0].u, u_hold);
}

/// The largest Hessian block of `method`'s solver on the study's `model` under `ctrl` at
/// horizon 5 (the option the RTI solver reports).
fn largest_block(model: &str, ctrl: &str, hessian: Option<&str>) -> usize {
    use models::PlantInfo;
    use mpc_compare::nlp::controller::Controller;
    use mpc_compare::nlp::horizon::{Forms, Horizon};
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let mut s = short_loop(&dist, model, ctrl, 1, &train, cache.path(), Method::Rti);
    if let Some(h) = hessian {
        s.options.solver_options.insert("hessian", h);
    }
    let o = &s.options;
    let forms = Forms {
        transcription: o.graph,
        lti: o.lti_form,
        single_piece: o.single_piece,
        weights: o.weights,
        nn: o.nn,
        disturbance: false,
    };
    let bounds = Alkylation.input_bounds();
    let h = Horizon::build_with(&s.model, o.horizon, s.ts, o.degree, &bounds, forms).unwrap();
    let c = Controller::new(h, &s.objective, &Alkylation, o).unwrap();
    match c.solver_options().get("largest_hessian_block") {
        Some(casadi_ffi::OptValue::Int(v)) => *v as usize,
        other => panic!("no block size reported: {other:?}"),
    }
}

/// RTI on TPWL-3 (lifted distances rho, 3 per collocation point): the Hessian blocks of the
/// stage-wise NLP are single stages. By hand (alkylation nx = 25, nu = 7, degree 2, 3 pieces,
/// one output): a stage holds its state copy [x, rho] (28), u (7), two points of 28 and the
/// output slacks of y_k and, at the last stage, y_N (2): at most 93 variables. Before the state
/// copy carried rho, y_k read the previous block's rho and the whole horizon was one block
/// (5 stages, about 450 variables).
#[test]
fn rti_hessian_blocks_are_stages_on_tpwl() {
    let b = largest_block("tpwl-3", "empc", None);
    assert!(b <= 93, "largest Hessian block {b} > one stage (93)");
    assert!(
        b >= 63,
        "largest Hessian block {b} smaller than a stage's own block (63)"
    );
}

/// The condensed RTI QP ([`mpc_compare::nlp::condense`]) against the sparse one on TPWL-3
/// EMPC: the same QP solved two ways, so the same closed loop to the QP solver's tolerance
/// (1e-8 relative in the accumulated objective, applied inputs to 1e-4).
#[test]
fn rti_condensed_equals_sparse_on_tpwl() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let run = |condense: bool| {
        let mut s = short_loop(
            &dist,
            "tpwl-3",
            "empc",
            3,
            &train,
            cache.path(),
            Method::Rti,
        );
        s.options.solver_options.insert("condense", condense);
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    let dense = run(true);
    let sparse = run(false);
    assert_close(&dense, &sparse, 1e-8, "condensed vs sparse");
    for s in &dense.steps[1..] {
        let split = s.outcome.preparation_split.expect("RTI preparation split");
        assert!(split[2] > 0.0, "condensing time reported");
    }
}

/// Gauss-Newton Hessian (2 J_r' J_r of the tracking residuals) on the original model's
/// tracking MPC: within 0.5 % of IPOPT; on the economic MPC (no least-squares form) refused
/// with a one-line error naming what works.
#[test]
fn rti_gauss_newton_on_tracking() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let run = |m: Method, ctrl: &str| {
        let mut s = short_loop(&dist, "original", ctrl, 3, &train, cache.path(), m);
        if m == Method::Rti {
            s.options.solver_options.insert("hessian", "gauss-newton");
        }
        closed_loop::run(s, |_, _, _| {})
    };
    let ipopt = run(Method::Ipopt, "mpc").unwrap();
    let gn = run(Method::Rti, "mpc").unwrap();
    assert_close(&gn, &ipopt, 5e-3, "rti gauss-newton original mpc");
    let e = match run(Method::Rti, "empc") {
        Ok(_) => panic!("gauss-newton on the economic MPC must be refused"),
        Err(e) => format!("{e:#}"),
    };
    assert!(e.contains("hessian=exact"), "{e}");
    assert!(!e.contains('\n'), "{e}");
}

/// `solve --solver X --export DIR --export-step 1` writes step 1's flat NLP and X's result on
/// it; `nlp-solve` solves the instance with IPOPT and `crosscheck` compares the two results
/// within the tolerances of docs/crosschecks.md: converged methods (fatrop on the original
/// EMPC, qp on the subspace MPC) objective 1e-6 relative, x 1e-3 scaled; rti (one QP from the
/// shifted solution) objective 5e-3, x 7e-2, constraint violation 5e-2 (measured 2026-12-17:
/// rti 5.6e-7 / 6.4e-4 / 1.8e-2, fatrop 4.4e-9 / 2.3e-9, qp 1.8e-7 / 5.1e-4). With the
/// default tolerances (objective 1e-8) the rti and qp results disagree (exit 1).
#[test]
fn exported_steps_of_each_solver_crosscheck_against_ipopt() {
    let cache = tempfile::tempdir().unwrap();
    let bin = || {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"));
        c.env("OMP_NUM_THREADS", "1");
        c
    };
    let cases = [
        ("original", "empc", "rti", ["5e-3", "7e-2", "5e-2"], true),
        (
            "original",
            "empc",
            "fatrop",
            ["1e-6", "1e-3", "1e-4"],
            false,
        ),
        ("subspace", "mpc", "qp", ["1e-6", "1e-3", "1e-4"], true),
    ];
    for (model, ctrl, solver, tol, default_fails) in cases {
        let dir = tempfile::tempdir().unwrap();
        let o = bin()
            .args(["solve", "--plant", "alkylation", "--model", model])
            .args(["--controller", ctrl, "--steps", "2", "--horizon", "5"])
            .args(["--solver", solver, "--export-step", "1", "--export"])
            .arg(dir.path())
            .arg("--out-dir")
            .arg(cache.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let ours = dir.path().join("step1.result.json");
        let ipopt = dir.path().join("ipopt.json");
        let r = mpc_compare::crosscheck::load_result(&ours).unwrap();
        assert_eq!(r.backend, format!("mpc-compare-{solver}"));
        let o = bin()
            .arg("nlp-solve")
            .arg(dir.path().join("step1.json"))
            .arg("--out")
            .arg(&ipopt)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let check = |tols: Option<[&str; 3]>| {
            let mut c = bin();
            c.arg("crosscheck").arg(&ours).arg(&ipopt);
            if let Some([to, tx, tv]) = tols {
                c.args(["--tol-objective", to, "--tol-x", tx, "--tol-violation", tv]);
            }
            let o = c.output().unwrap();
            (
                o.status.code(),
                String::from_utf8_lossy(&o.stdout).into_owned(),
            )
        };
        let (code, out) = check(Some(tol));
        assert_eq!(code, Some(0), "{solver} on {model} {ctrl}:\n{out}");
        if default_fails {
            let (code, out) = check(None);
            assert_eq!(code, Some(1), "{solver}: default tolerances:\n{out}");
        }
    }
}

/// HPIPM on the OCP form with each stage's reduced Hessian convexified after the elimination
/// (`convexify_at=reduced`, `nlp::ocp_qp`; what `auto` picks on alkylation): a different QP
/// from the stage-wise blocks' convexification, still one QP per warm step and within the RTI
/// tolerance of IPOPT (0.5 %) on the original model's tracking and economic MPC.
#[test]
fn rti_hpipm_reduced_convexification_within_tolerance() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    for ctrl in ["mpc", "empc"] {
        let setup = |m: Method| short_loop(&dist, "original", ctrl, 3, &train, cache.path(), m);
        let ipopt = closed_loop::run(setup(Method::Ipopt), |_, _, _| {}).unwrap();
        let mut s = setup(Method::Rti);
        s.options.solver_options.insert("qpsol", "hpipm");
        s.options.solver_options.insert("convexify_at", "reduced");
        let reduced = closed_loop::run(s, |_, _, _| {}).unwrap();
        assert_close(
            &reduced,
            &ipopt,
            5e-3,
            &format!("rti reduced original {ctrl}"),
        );
        for s in &reduced.steps[1..] {
            assert_eq!(s.outcome.iterations, 1, "one QP per warm step");
        }
    }
}

/// HPIPM on a horizon without stage structure (the NN) is refused before any solve with a
/// one-line error naming what works (it failed every QP of such loops, P65).
#[test]
fn rti_hpipm_refused_without_stage_structure() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let mut s = short_loop(&dist, "nn", "mpc", 2, &train, cache.path(), Method::Rti);
    s.options.solver_options.insert("qpsol", "hpipm");
    let e = closed_loop::run(s, |_, _, _| {}).err().unwrap().to_string();
    assert!(e.contains("stage-wise") && e.contains("qpsol=piqp"), "{e}");
    assert!(!e.contains('\n'), "{e}");
}

/// `convexify_at`: an unknown value, and `reduced` where there is no OCP form (PIQP's sparse
/// QP), are one-line errors naming what works.
#[test]
fn rti_convexify_at_bad_input() {
    let err = rti_option_error;
    let e = err(&[("qpsol", "hpipm"), ("convexify_at", "stage")]);
    assert!(
        e.contains("'stage'") && e.contains("full, reduced, auto"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    let e = err(&[("convexify_at", "reduced")]);
    assert!(
        e.contains("qpsol=hpipm") && e.contains("convexify_at=full"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
}

/// The study's loop of alkylation TPWL-3 under economic MPC at the study's horizon 15,
/// shortened to `steps` steps, solved by `method` with the solver options `opts`.
fn study_horizon_loop<'a>(
    dist: &'a ConstantDisturbance,
    steps: usize,
    train: &mpc_compare::data::DataSet,
    cache: &std::path::Path,
    method: Method,
    opts: &[(&str, &str)],
) -> ClosedLoopSetup<'a> {
    let mut s = short_loop(dist, "tpwl-3", "empc", steps, train, cache, method);
    s.options.horizon = 15;
    for (k, v) in opts {
        insert_typed(&mut s, k, v);
    }
    s
}

/// The one-line error of a 1-step RTI loop of the alkylation original tracking MPC with the
/// solver options `opts` (typed as [`insert_typed`]), for the bad-input tests.
fn rti_option_error(opts: &[(&str, &str)]) -> String {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let mut s = short_loop(
        &dist,
        "original",
        "mpc",
        1,
        &train,
        cache.path(),
        Method::Rti,
    );
    for (k, v) in opts {
        insert_typed(&mut s, k, v);
    }
    format!("{:#}", closed_loop::run(s, |_, _, _| {}).unwrap_err())
}

/// A solver option as the command line types it: an integer, else a float, else a string.
fn insert_typed(s: &mut ClosedLoopSetup<'_>, k: &str, v: &str) {
    let o = &mut s.options.solver_options;
    if let Ok(i) = v.parse::<i64>() {
        o.insert(k, i);
    } else if let Ok(f) = v.parse::<f64>() {
        o.insert(k, f);
    } else {
        o.insert(k, v);
    }
}

/// Several SQP iterations per warm step (`sqp_iter`, `sqp_tol`, the l1-merit line search) on the
/// blended TPWL-3 economic MPC at the study's horizon 15 (HPIPM): 4 steps reach IPOPT's applied
/// inputs and accumulated objective within the RTI tolerance (0.5 %), where one QP per warm
/// step (the real-time iteration proper) does not. Measured when written (`mpc-compare solve
/// --plant alkylation --model tpwl-3 --controller empc --steps 4 --solver rti --solver-option
/// qpsol=hpipm [--solver-option sqp_iter=10 --solver-option sqp_tol=1e-6]`, the same loop): one
/// QP -79.101111 against IPOPT's -68.011947 (1.6e-1 relative, docs/performance.md P54); the
/// iterations 4, 7 and 7 on the warm steps, -68.011903 (6.4e-7), inputs 1.1e-8 relative (P60).
#[test]
fn rti_sqp_iterations_reach_ipopt_on_tpwl() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let run = |m: Method, opts: &[(&str, &str)]| {
        let s = study_horizon_loop(&dist, 4, &train, cache.path(), m, opts);
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    let ipopt = run(Method::Ipopt, &[]);
    let one = run(Method::Rti, &[("qpsol", "hpipm")]);
    let r1 = rel(one.accumulated_objective, ipopt.accumulated_objective);
    assert!(
        r1 > 5e-3,
        "one QP per step is already within 0.5 %: {r1:.2e}"
    );
    let sqp = run(
        Method::Rti,
        &[("qpsol", "hpipm"), ("sqp_iter", "10"), ("sqp_tol", "1e-6")],
    );
    assert_close(&sqp, &ipopt, 5e-3, "rti sqp_iter=10 tpwl-3 empc");
    for s in &sqp.steps[1..] {
        assert!(
            (2..=10).contains(&s.outcome.iterations),
            "iterations per warm step: {}",
            s.outcome.iterations
        );
        let (p, f) = (
            s.outcome.preparation_seconds.unwrap(),
            s.outcome.feedback_seconds.unwrap(),
        );
        assert!((p + f - s.outcome.solve_seconds).abs() < 1e-9);
        // Every QP call is inside the feedback.
        let qp = s.outcome.qp_seconds.unwrap();
        assert!(qp > 0.0 && qp <= f, "qp call {qp} s, feedback {f} s");
    }
}

/// `sqp_iter`, `sqp_tol` and `line_search`: a bad value is a one-line error naming what works.
#[test]
fn rti_sqp_iter_bad_input() {
    let err = rti_option_error;
    for bad in ["0", "two", "-3"] {
        let e = err(&[("sqp_iter", bad)]);
        assert!(e.contains("sqp_iter") && e.contains(">= 1"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }
    let e = err(&[("sqp_tol", "-1")]);
    assert!(e.contains("sqp_tol") && e.contains(">= 0"), "{e}");
    assert!(!e.contains('\n'), "{e}");
    let e = err(&[("line_search", "wolfe")]);
    assert!(e.contains("'wolfe'") && e.contains("none, merit"), "{e}");
    assert!(!e.contains('\n'), "{e}");
    let e = err(&[("sqp_fallback", "qp")]);
    assert!(
        e.contains("sqp_fallback") && e.contains("none or ipopt"),
        "{e}"
    );
    let e = err(&[("sqp_fallback", "ipopt")]);
    assert!(e.contains("needs sqp_tol > 0"), "{e}");
    assert!(!e.contains('\n'), "{e}");
}

/// `sqp_fallback=ipopt`: a warm RTI step whose SQP has not reached `sqp_tol` within `sqp_iter`
/// QPs is re-solved by IPOPT from the same shifted start with the warm options, so on TPWL-3
/// EMPC (where 3 QPs rarely converge to 1e-6, docs/performance.md P63) the closed loop is
/// IPOPT's: measured 0.0 relative over 20 steps, asserted to 1e-9 over 4; each fallback is
/// recorded as a retry after `Maximum_Iterations_Exceeded`.
#[test]
fn rti_sqp_fallback_to_ipopt_gives_ipopt_loop() {
    let cache = tempfile::tempdir().unwrap();
    let train = training_data(cache.path());
    let dist = ConstantDisturbance(vec![]);
    let run = |m: Method, opts: &[(&str, &str)]| {
        let s = study_horizon_loop(&dist, 4, &train, cache.path(), m, opts);
        closed_loop::run(s, |_, _, _| {}).unwrap()
    };
    let ipopt = run(Method::Ipopt, &[]);
    let fb = run(
        Method::Rti,
        &[
            ("qpsol", "hpipm"),
            ("sqp_iter", "3"),
            ("sqp_tol", "1e-6"),
            ("sqp_fallback", "ipopt"),
        ],
    );
    let r = rel(fb.accumulated_objective, ipopt.accumulated_objective);
    assert!(r < 1e-9, "rti with the ipopt fallback vs ipopt: {r:.2e}");
    let retried = fb.steps[1..]
        .iter()
        .filter(|s| s.outcome.retried_after.is_some())
        .count();
    assert!(retried >= 1, "no warm step fell back to ipopt");
    for s in fb.steps[1..]
        .iter()
        .filter(|s| s.outcome.retried_after.is_some())
    {
        assert_eq!(
            s.outcome.retried_after,
            Some(casadi_ffi::SolveStatus::MaximumIterationsExceeded)
        );
        assert!(!s.outcome.fallback);
    }
}
