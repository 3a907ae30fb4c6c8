//! NLP solver tests: published optima (HS071, Rosenbrock), warm start, parametric re-solve,
//! serialization round trip, IPOPT failure as data.
use casadi_ffi::{
    ipopt_quiet_options, Expr, Mx, Nlp, NlpInput, NlpSolver, Options, SolveStatus, Sx,
};

mod common;
use common::{hs071, F_STAR, X_STAR};

/// Deterministic, quiet IPOPT (single-threaded MUMPS through OMP_NUM_THREADS=1 in CI).
fn opts() -> Options {
    ipopt_quiet_options().set("ipopt.tol", 1e-10)
}

/// HS071 (tests/common) reaches its published optimum (f*, x* to 1e-6, the printed digits).
#[test]
fn hs071_reaches_published_optimum() {
    let (x, p, f, g, input) = hs071();
    let solver = NlpSolver::new(
        "hs071",
        "ipopt",
        &Nlp {
            x: &x,
            f: &f,
            g: Some(&g),
            p: Some(&p),
        },
        &opts(),
    )
    .unwrap();
    let sol = solver.solve(&input).unwrap();
    assert_eq!(sol.status, SolveStatus::SolveSucceeded);
    // The published optimum is printed to 7 decimals: 1e-6.
    assert!((sol.f - F_STAR).abs() < 1e-6, "f = {}", sol.f);
    for (a, b) in sol.x.iter().zip(X_STAR) {
        assert!((a - b).abs() < 1e-6, "x = {:?}", sol.x);
    }
    assert!(
        sol.iterations > 0 && sol.iterations < 50,
        "iterations {}",
        sol.iterations
    );
    // The functions' time is part of the solve's: 0 < t_functions <= t_total.
    let t_functions = sol.t_wall_functions();
    assert!(
        t_functions > 0.0 && t_functions <= sol.t_wall_total,
        "functions {t_functions} s of a {} s solve ({:?})",
        sol.t_wall_total,
        sol.t_wall
    );
    assert!(
        sol.n_call.get("nlp_hess_l").copied().unwrap_or(0) > 0,
        "exact Hessian used: {:?}",
        sol.n_call
    );
    // Multipliers: the product constraint is active (lam_g[0] < 0 in CasADi's sign convention).
    assert!(sol.lam_g[0] < -1e-3, "lam_g = {:?}", sol.lam_g);
}

/// Rosenbrock from the classic start (-1.2, 1) converges to the unique minimiser (1, 1), f = 0.
#[test]
fn rosenbrock_reaches_one_one() {
    let x = Sx::sym("x", 2, 1).unwrap();
    let (a, b) = (x.at(0).unwrap(), x.at(1).unwrap());
    let f = (1.0 - &a).sq() + 100.0 * (&b - a.sq()).sq();
    let solver = NlpSolver::new(
        "rosen",
        "ipopt",
        &Nlp {
            x: &x,
            f: &f,
            g: None,
            p: None,
        },
        &opts(),
    )
    .unwrap();
    let sol = solver
        .solve(&NlpInput {
            x0: vec![-1.2, 1.0],
            ..Default::default()
        })
        .unwrap();
    assert!(sol.status.is_success(), "{}", sol.status);
    assert!(
        (sol.x[0] - 1.0).abs() < 1e-8 && (sol.x[1] - 1.0).abs() < 1e-8,
        "{:?}",
        sol.x
    );
    assert!(sol.f.abs() < 1e-14);
}

/// A parametric chain NLP: min sum (x_i - p)^2 + (x_{i+1} - x_i^2)^2 style coupling with
/// bounds; re-solving after a 1 % change of p from the previous primal/dual solution with
/// IPOPT's warm-start options takes fewer iterations than from a cold start.
#[test]
fn warm_start_cuts_iterations() {
    let n = 20;
    let x = Sx::sym("x", n, 1).unwrap();
    let p = Sx::sym("p", 1, 1).unwrap();
    let e = x.elements().unwrap();
    let mut f = Sx::constant(0.0);
    let mut g = Vec::new();
    for i in 0..n {
        f = f + (&e[i] - &p).sq();
        if i + 1 < n {
            g.push(&e[i + 1] - &e[i] * 0.9 - 0.1 * e[i].sin());
        }
    }
    let g = Sx::vertcat(&g).unwrap();
    let warm = opts()
        .set("ipopt.warm_start_init_point", "yes")
        .set("ipopt.warm_start_bound_push", 1e-9)
        .set("ipopt.warm_start_mult_bound_push", 1e-9)
        .set("ipopt.mu_init", 1e-6);
    let nlp = Nlp {
        x: &x,
        f: &f,
        g: Some(&g),
        p: Some(&p),
    };
    let cold = NlpSolver::new("cold", "ipopt", &nlp, &opts()).unwrap();
    let hot = NlpSolver::new("warm", "ipopt", &nlp, &warm).unwrap();
    let base = NlpInput {
        x0: vec![0.0; n],
        p: vec![2.0],
        lbx: vec![-1.5; n],
        ubx: vec![1.5; n],
        lbg: vec![-0.05; n - 1],
        ubg: vec![0.05; n - 1],
        ..Default::default()
    };
    let first = cold.solve(&base).unwrap();
    assert!(first.status.is_success());
    let changed = NlpInput {
        p: vec![2.02],
        ..base.clone()
    };
    let from_cold = cold.solve(&changed).unwrap();
    let from_warm = hot
        .solve(&NlpInput {
            x0: first.x.clone(),
            lam_x0: Some(first.lam_x.clone()),
            lam_g0: Some(first.lam_g.clone()),
            ..changed
        })
        .unwrap();
    assert!(from_cold.status.is_success() && from_warm.status.is_success());
    assert!((from_cold.f - from_warm.f).abs() < 1e-7 * from_cold.f.abs().max(1.0));
    assert!(
        from_warm.iterations < from_cold.iterations,
        "warm {} vs cold {} iterations",
        from_warm.iterations,
        from_cold.iterations
    );
}

/// IPOPT's failure is a status, not an error: an infeasible problem and an iteration limit.
#[test]
fn solver_failure_is_a_status() {
    let x = Sx::sym("x", 1, 1).unwrap();
    let f = x.sq();
    let g = x.clone();
    let solver = NlpSolver::new(
        "inf",
        "ipopt",
        &Nlp {
            x: &x,
            f: &f,
            g: Some(&g),
            p: None,
        },
        &opts(),
    )
    .unwrap();
    // x <= 1 by bounds and x >= 2 by the constraint.
    let sol = solver
        .solve(&NlpInput {
            x0: vec![0.0],
            lbx: vec![-1.0],
            ubx: vec![1.0],
            lbg: vec![2.0],
            ubg: vec![3.0],
            ..Default::default()
        })
        .unwrap();
    assert_eq!(sol.status, SolveStatus::InfeasibleProblemDetected);
    assert!(!sol.status.is_success());

    let y = Sx::sym("y", 2, 1).unwrap();
    let (a, b) = (y.at(0).unwrap(), y.at(1).unwrap());
    let rosen = (1.0 - &a).sq() + 100.0 * (&b - a.sq()).sq();
    let limited = NlpSolver::new(
        "lim",
        "ipopt",
        &Nlp {
            x: &y,
            f: &rosen,
            g: None,
            p: None,
        },
        &opts().set("ipopt.max_iter", 1),
    )
    .unwrap();
    let sol = limited
        .solve(&NlpInput {
            x0: vec![-1.2, 1.0],
            ..Default::default()
        })
        .unwrap();
    assert_eq!(sol.status, SolveStatus::MaximumIterationsExceeded);
    assert_eq!(sol.iterations, 1);
}

/// Wrong input lengths are an `Err` naming the field, before reaching CasADi.
#[test]
fn wrong_lengths_are_errors() {
    let x = Sx::sym("x", 2, 1).unwrap();
    let f = x.sq().sum();
    let solver = NlpSolver::new(
        "q",
        "ipopt",
        &Nlp {
            x: &x,
            f: &f,
            g: None,
            p: None,
        },
        &opts(),
    )
    .unwrap();
    let err = solver
        .solve(&NlpInput {
            x0: vec![1.0; 3],
            ..Default::default()
        })
        .unwrap_err();
    assert!(err.to_string().contains("x0"), "{err}");
}

/// An unknown IPOPT option is reported by CasADi/IPOPT at construction as an error with its message.
#[test]
fn unknown_solver_is_casadi_error() {
    let x = Sx::sym("x", 1, 1).unwrap();
    let f = x.sq();
    let err = NlpSolver::new(
        "bad",
        "no_such_solver",
        &Nlp {
            x: &x,
            f: &f,
            g: None,
            p: None,
        },
        &opts(),
    )
    .unwrap_err();
    assert!(matches!(err, casadi_ffi::Error::Casadi(_)), "{err:?}");
    assert!(err.to_string().contains("no_such_solver"), "{err}");
}

/// An MX-structured NLP (each interval calls one SX Function) gives the same optimum as the same
/// NLP written in pure SX, and both survive a save/load round trip bit-exactly.
#[test]
fn mx_calling_sx_function_matches_pure_sx_and_roundtrips() {
    // Discrete dynamics x+ = x + 0.1 (-x^3 + u), N intervals, min sum x^2 + u^2, x0 = p.
    let n = 8;
    let xs = Sx::sym("x", 1, 1).unwrap();
    let us = Sx::sym("u", 1, 1).unwrap();
    let step = &xs + 0.1 * (-(xs.powf(3.0)) + &us);
    let fstep =
        casadi_ffi::Function::new("step", &[("x", &xs), ("u", &us)], &[("xn", &step)]).unwrap();

    // MX: decision vector w = [x_0..x_N, u_0..u_{N-1}], mapped step over the intervals.
    let w = Mx::sym("w", 2 * n + 1, 1).unwrap();
    let p = Mx::sym("p", 1, 1).unwrap();
    let x = w.rows_range(0..n + 1).unwrap();
    let u = w.rows_range(n + 1..2 * n + 1).unwrap();
    let fmap = fstep.map(n, "serial").unwrap();
    let xn = fmap
        .call(&[&x.rows_range(0..n).unwrap().t(), &u.t()])
        .unwrap()
        .remove(0);
    let g_mx = Mx::vertcat(&[
        x.at(0).unwrap() - &p,
        (x.rows_range(1..n + 1).unwrap().t() - xn).t(),
    ])
    .unwrap();
    let f_mx = x.sq().sum() + u.sq().sum();
    let s_mx = NlpSolver::new(
        "mx",
        "ipopt",
        &Nlp {
            x: &w,
            f: &f_mx,
            g: Some(&g_mx),
            p: Some(&p),
        },
        &opts(),
    )
    .unwrap();

    // Pure SX version of the same problem.
    let ws = Sx::sym("w", 2 * n + 1, 1).unwrap();
    let ps = Sx::sym("p", 1, 1).unwrap();
    let we = ws.elements().unwrap();
    let mut g = vec![&we[0] - &ps];
    for k in 0..n {
        let next = fstep.call(&[&we[k], &we[n + 1 + k]]).unwrap().remove(0);
        g.push(&we[k + 1] - next);
    }
    let g_sx = Sx::vertcat(&g).unwrap();
    let f_sx = ws.sq().sum();
    let s_sx = NlpSolver::new(
        "sx",
        "ipopt",
        &Nlp {
            x: &ws,
            f: &f_sx,
            g: Some(&g_sx),
            p: Some(&ps),
        },
        &opts(),
    )
    .unwrap();

    let input = NlpInput {
        x0: vec![0.0; 2 * n + 1],
        p: vec![1.5],
        lbx: vec![-2.0; 2 * n + 1],
        ubx: vec![2.0; 2 * n + 1],
        lbg: vec![0.0; n + 1],
        ubg: vec![0.0; n + 1],
        ..Default::default()
    };
    let a = s_mx.solve(&input).unwrap();
    let b = s_sx.solve(&input).unwrap();
    assert!(a.status.is_success() && b.status.is_success());
    assert!(
        (a.f - b.f).abs() < 1e-9 * b.f.abs(),
        "MX {} vs SX {}",
        a.f,
        b.f
    );

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nlp.casadi");
    s_mx.save(&path).unwrap();
    let loaded = NlpSolver::load(&path).unwrap();
    let c = loaded.solve(&input).unwrap();
    assert_eq!(
        c.x, a.x,
        "a loaded solver reproduces the solution bit-exactly"
    );
    assert_eq!(c.iterations, a.iterations);
}

/// The run-time installation check: the loaded libcasadi is the build's version and the IPOPT
/// plugin is present; a mismatched version or a missing plugin is a one-line error naming
/// scripts/setup.sh.
#[test]
fn installation_check_names_the_fix() {
    assert_eq!(
        casadi_ffi::casadi_runtime_version(),
        casadi_ffi::casadi_version()
    );
    casadi_ffi::check_installation().unwrap();
    let lib = std::path::Path::new(casadi_ffi::casadi_lib_dir());
    let e = casadi_ffi::check_installation_of("3.8.2", "3.7.0", lib).unwrap_err();
    assert_eq!(
        e,
        "CasADi 3.7.0 is installed but mpc-compare was built against CasADi 3.8.2; run \
         scripts/setup.sh (casadi==3.8.2) or rebuild with cargo build --release"
    );
    let empty = tempfile::tempdir().unwrap();
    let e = casadi_ffi::check_installation_of("3.8.2", "3.8.2", empty.path()).unwrap_err();
    assert!(
        e.contains("IPOPT plugin is missing") && e.contains("scripts/setup.sh"),
        "{e}"
    );
}
