//! The Debian-Ipopt route (`debian_ipopt`): Debian's Ipopt 3.11 driven through its C interface
//! with CasADi Functions as callbacks. It must reach the same optimum as CasADi's nlpsol on the
//! same problem, keep IPOPT's verdict as data, and contain panics and NaNs in callbacks.
use std::rc::Rc;

mod common;
use common::{hs071, F_STAR};

use casadi_ffi::debian_ipopt::{self, Callback, DebianSolver, Derivatives, Fault};
use casadi_ffi::{
    ipopt_quiet_options, Error, Expr, Nlp, NlpInput, NlpSolver, Options, SolveStatus, Sx,
};

fn options() -> Options {
    ipopt_quiet_options().set("ipopt.tol", 1e-10)
}

fn debian(opts: &Options) -> DebianSolver {
    let (x, p, f, g, _) = hs071();
    let d = Rc::new(Derivatives::new(&x, &p, &f, &g).unwrap());
    DebianSolver::new(d, opts).unwrap()
}

#[test]
fn hs071_matches_casadi_nlpsol() {
    assert!(
        debian_ipopt::available(),
        "built without Debian's Ipopt; run scripts/setup.sh"
    );
    assert_eq!(debian_ipopt::version(), "3.11.9");
    let (x, p, f, g, input) = hs071();
    let ours = debian(&options()).solve(&input).unwrap();
    let nlp = Nlp {
        x: &x,
        f: &f,
        g: Some(&g),
        p: Some(&p),
    };
    let reference = NlpSolver::new("hs071", "ipopt", &nlp, &options())
        .unwrap()
        .solve(&input)
        .unwrap();
    assert_eq!(ours.status, SolveStatus::SolveSucceeded);
    assert_eq!(reference.status, SolveStatus::SolveSucceeded);
    // Published optimum of HS071 (Ipopt's documentation; printed to 7 decimals).
    assert!((ours.f - F_STAR).abs() < 1e-6, "{}", ours.f);
    assert!(
        (ours.f - reference.f).abs() <= 1e-10 * reference.f.abs(),
        "{} vs {}",
        ours.f,
        reference.f
    );
    for (a, b) in ours.x.iter().zip(&reference.x) {
        assert!((a - b).abs() < 1e-7, "{:?} vs {:?}", ours.x, reference.x);
    }
    for (a, b) in ours.lam_g.iter().zip(&reference.lam_g) {
        assert!(
            (a - b).abs() < 1e-6,
            "{:?} vs {:?}",
            ours.lam_g,
            reference.lam_g
        );
    }
    for (a, b) in ours.lam_x.iter().zip(&reference.lam_x) {
        assert!(
            (a - b).abs() < 1e-6,
            "{:?} vs {:?}",
            ours.lam_x,
            reference.lam_x
        );
    }
    // Debian's Ipopt 3.11 and the wheel's 3.14 take the same path on HS071 (Ipopt's own
    // example: 8 iterations in its documentation's output with these settings).
    assert_eq!(ours.iterations, reference.iterations);
    // The callbacks' time is part of the solve's: 0 < t_functions <= t_total.
    let t_functions = ours.t_wall_functions();
    assert!(
        t_functions > 0.0 && t_functions <= ours.t_wall_total,
        "functions {t_functions} s of a {} s solve",
        ours.t_wall_total
    );
    assert!(ours.n_call.get("nlp_hess_l").copied().unwrap_or(0) > 0);
}

#[test]
fn iteration_limit_is_a_status_not_an_error() {
    let (.., input) = hs071();
    let sol = debian(&options().set("ipopt.max_iter", 1))
        .solve(&input)
        .unwrap();
    assert_eq!(sol.status, SolveStatus::MaximumIterationsExceeded);
    assert_eq!(sol.iterations, 1);
}

#[test]
fn unknown_and_foreign_options_are_errors() {
    let (x, p, f, g, input) = hs071();
    let d = Rc::new(Derivatives::new(&x, &p, &f, &g).unwrap());
    let e = DebianSolver::new(d.clone(), &options().set("expand", true))
        .err()
        .unwrap();
    assert!(e.to_string().contains("'expand'"), "{e}");
    let s = DebianSolver::new(d, &options().set("ipopt.no_such_option", 3)).unwrap();
    let e = s.solve(&input).unwrap_err();
    assert!(e.to_string().contains("no_such_option"), "{e}");
}

#[test]
fn a_panic_in_a_callback_is_contained_and_reported() {
    for which in [
        Callback::F,
        Callback::G,
        Callback::GradF,
        Callback::JacG,
        Callback::Hess,
    ] {
        let (.., input) = hs071();
        let mut s = debian(&options());
        s.set_fault(Some(Fault::Panic(which)));
        match s.solve(&input) {
            Err(Error::Callback(msg)) => assert!(msg.contains("injected panic"), "{msg}"),
            other => panic!("{which:?}: expected a callback error, got {other:?}"),
        }
        // The solver is still usable afterwards.
        s.set_fault(None);
        assert_eq!(s.solve(&input).unwrap().status, SolveStatus::SolveSucceeded);
    }
}

#[test]
fn a_nan_in_a_function_evaluation_is_a_status() {
    let (.., input) = hs071();
    let mut s = debian(&options());
    s.set_fault(Some(Fault::Nan(Callback::F)));
    let sol = s.solve(&input).unwrap();
    assert!(!sol.status.is_success(), "{:?}", sol.status);
    eprintln!("NaN objective: {}", sol.status);
}

/// NaN from the model itself (not injected), on both IPOPT routes, for min x - ln(x)
/// (x* = 1; ln is NaN left of 0): from x0 = -1 the start is NaN, IPOPT's
/// Invalid_Number_Detected (a status, not an error); from x0 = 3 the full Newton step lands at
/// x = -3 (step -f'/f'' = -(1 - 1/3) * 9 = -6), the evaluation there fails, IPOPT cuts the step
/// and both routes still converge to x* = 1.
#[test]
fn nan_from_the_model_is_data_on_both_routes() {
    let x = Sx::sym("x", 1, 1).unwrap();
    let p = Sx::sym("p", 0, 1).unwrap();
    let g = Sx::zeros(0, 1).unwrap();
    let f = x.clone() - x.ln();
    let opts = options();
    let nlp = Nlp {
        x: &x,
        f: &f,
        g: Some(&g),
        p: Some(&p),
    };
    let casadi = NlpSolver::new("nan", "ipopt", &nlp, &opts).unwrap();
    let d = Rc::new(Derivatives::new(&x, &p, &f, &g).unwrap());
    let debian = DebianSolver::new(d, &opts).unwrap();
    let at = |x0: f64| NlpInput {
        x0: vec![x0],
        ..Default::default()
    };
    for sol in [
        casadi.solve(&at(-1.0)).unwrap(),
        debian.solve(&at(-1.0)).unwrap(),
    ] {
        assert_eq!(sol.status, SolveStatus::InvalidNumberDetected);
    }
    for sol in [
        casadi.solve(&at(3.0)).unwrap(),
        debian.solve(&at(3.0)).unwrap(),
    ] {
        assert_eq!(sol.status, SolveStatus::SolveSucceeded);
        assert!((sol.x[0] - 1.0).abs() < 1e-8, "{}", sol.x[0]);
        assert!((sol.f - 1.0).abs() < 1e-12, "{}", sol.f);
    }
}
