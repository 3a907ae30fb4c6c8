//! QP solvers through `qpsol` ([`NlpSolver::qp`]): a parametric QP solved by hand, solved by
//! qpOASES and by HPIPM (its stage structure detected from the sparsity), warm start, and a
//! non-quadratic objective refused.
use casadi_ffi::{Expr, Nlp, NlpInput, NlpSolver, Options, SolveStatus, Sx};

/// min (x0 - p)^2 + 2 x1^2 + x0 x1  s.t.  x0 + x1 = 1, at p = 1. By hand: with x1 = 1 - x0,
/// d/dx0 [3 (x0 - 1)^2 + x0 - x0^2] = 4 x0 - 5 = 0, so x0 = 5/4, x1 = -1/4, f = 1/16 + 1/8 - 5/16
/// = -1/8, and the multiplier of the equality (grad f + lam grad g = 0) is lam = -1/4.
fn small_qp() -> (Sx, Sx, Sx, Sx) {
    let x = Sx::sym("x", 2, 1).unwrap();
    let p = Sx::sym("p", 1, 1).unwrap();
    let e = x.elements().unwrap();
    let f = (e[0].clone() - p.clone()).sq() + e[1].sq() * 2.0 + e[0].clone() * e[1].clone();
    let g = e[0].clone() + e[1].clone();
    (x, p, f, g)
}

fn input(p: f64) -> NlpInput {
    NlpInput {
        x0: vec![0.0, 0.0],
        p: vec![p],
        lbg: vec![1.0],
        ubg: vec![1.0],
        ..Default::default()
    }
}

/// qpOASES and OSQP (tolerance 1e-6 for OSQP) reach the hand-computed solution, multiplier
/// and objective; HPIPM refuses a QP without stage structure with CasADi's message.
#[test]
fn qp_solvers_reach_the_hand_solution() {
    let (x, p, f, g) = small_qp();
    let qp = Nlp {
        x: &x,
        f: &f,
        g: Some(&g),
        p: Some(&p),
    };
    for (plugin, o, tol) in [
        ("qpoases", Options::new().set("printLevel", "none"), 1e-9),
        (
            "osqp",
            Options::new().set(
                "osqp",
                Options::new()
                    .set("verbose", false)
                    .set("eps_abs", 1e-9)
                    .set("eps_rel", 1e-9),
            ),
            1e-6,
        ),
    ] {
        let s = NlpSolver::qp("small", plugin, &qp, &o).unwrap();
        let sol = s.solve(&input(1.0)).unwrap();
        assert_eq!(sol.status, SolveStatus::SolveSucceeded, "{plugin}");
        assert!((sol.x[0] - 1.25).abs() < tol, "{plugin}: x = {:?}", sol.x);
        assert!((sol.x[1] + 0.25).abs() < tol, "{plugin}: x = {:?}", sol.x);
        assert!((sol.f + 0.125).abs() < tol, "{plugin}: f = {}", sol.f);
        assert!(
            (sol.lam_g[0] + 0.25).abs() < tol,
            "{plugin}: lam_g = {:?}",
            sol.lam_g
        );
        assert!(sol.t_wall_total > 0.0, "{plugin}: a time is recorded");
    }
    let e = NlpSolver::qp("small", "hpipm", &qp, &Options::new()).unwrap_err();
    assert!(e.to_string().contains("HPIPM"), "{e}");
}

/// A two-stage OCP in HPIPM's order [u0, x1, u1, x2] with the gaps x_{k+1} = 0.9 x_k + 0.5 u_k
/// (x_0 = p = 1): HPIPM (structure detected) and qpOASES (dense) agree to 1e-7, and a
/// warm-started re-solve from the solution returns it.
#[test]
fn hpipm_detects_stages_and_agrees_with_qpoases() {
    let w = Sx::sym("w", 4, 1).unwrap();
    let p = Sx::sym("p", 1, 1).unwrap();
    let e = w.elements().unwrap();
    let (u0, x1, u1, x2) = (&e[0], &e[1], &e[2], &e[3]);
    let f = u0.sq() + u1.sq() + x1.sq() + x2.sq() * 10.0;
    let g = Sx::vertcat(&[
        p.clone() * 0.9 + u0.clone() * 0.5 - x1.clone(),
        x1.clone() * 0.9 + u1.clone() * 0.5 - x2.clone(),
    ])
    .unwrap();
    let qp = Nlp {
        x: &w,
        f: &f,
        g: Some(&g),
        p: Some(&p),
    };
    let data = NlpInput {
        x0: vec![0.0; 4],
        p: vec![1.0],
        lbx: vec![-10.0; 4],
        ubx: vec![10.0; 4],
        lbg: vec![0.0; 2],
        ubg: vec![0.0; 2],
        ..Default::default()
    };
    let hp = NlpSolver::qp("ocp", "hpipm", &qp, &Options::new()).unwrap();
    let qo = NlpSolver::qp(
        "ocp",
        "qpoases",
        &qp,
        &Options::new().set("printLevel", "none"),
    )
    .unwrap();
    let a = hp.solve(&data).unwrap();
    let b = qo.solve(&data).unwrap();
    assert!(a.status.is_success() && b.status.is_success());
    for (x, y) in a.x.iter().zip(&b.x) {
        assert!((x - y).abs() < 1e-7, "hpipm {:?} qpoases {:?}", a.x, b.x);
    }
    let warm = NlpInput {
        x0: a.x.clone(),
        lam_x0: Some(a.lam_x.clone()),
        lam_g0: Some(a.lam_g.clone()),
        ..data
    };
    let c = hp.solve(&warm).unwrap();
    for (x, y) in c.x.iter().zip(&a.x) {
        assert!((x - y).abs() < 1e-7, "warm {:?} cold {:?}", c.x, a.x);
    }
}

/// A quartic objective or a nonlinear constraint is not a QP: refused with an `Err` (CasADi
/// itself would solve the expansion at x = 0).
#[test]
fn non_quadratic_objective_is_refused() {
    let (x, p, f2, g) = small_qp();
    let f = x.elements().unwrap()[0].sq().sq();
    let g2 = x.elements().unwrap()[0].sq();
    let r2 = NlpSolver::qp(
        "bad",
        "qpoases",
        &Nlp {
            x: &x,
            f: &f2,
            g: Some(&g2),
            p: Some(&p),
        },
        &Options::new(),
    );
    assert!(r2.unwrap_err().to_string().contains("not affine"));
    let r = NlpSolver::qp(
        "bad",
        "qpoases",
        &Nlp {
            x: &x,
            f: &f,
            g: Some(&g),
            p: Some(&p),
        },
        &Options::new(),
    );
    assert!(r.unwrap_err().to_string().contains("not quadratic"));
}

/// The QP of [`small_qp`] at p = 1 given as numbers to [`Conic`] (no symbolic derivatives):
/// f = x0^2 - 2 x0 + 1 + 2 x1^2 + x0 x1, so H = [[2, 1], [1, 4]] and g = (-2, 0) (the constant
/// 1 dropped: the cost is f - 1 = -9/8); A = [1 1], lba = uba = 1. The hand solution of
/// [`small_qp`]: x = (5/4, -1/4), lam = -1/4. Also with H given from triplets in another order.
#[test]
fn conic_on_given_sparsities_reaches_the_hand_solution() {
    use casadi_ffi::{Conic, ConicInput, Sparsity};
    let (hsp, order) = Sparsity::from_triplets(2, 2, &[(1, 1), (0, 0), (1, 0), (0, 1)]);
    assert_eq!(order, vec![3, 0, 1, 2], "column-major storage order");
    let mut h = vec![0.0; 4];
    for (k, v) in [4.0, 2.0, 1.0, 1.0].into_iter().enumerate() {
        h[order[k]] = v;
    }
    let asp = Sparsity::dense(1, 2);
    for plugin in ["qpoases", "piqp"] {
        let o = if plugin == "qpoases" {
            Options::new().set("printLevel", "none")
        } else {
            Options::new()
        };
        let qp = Conic::new("small", plugin, &hsp, &asp, &o).unwrap();
        let sol = qp
            .solve(&ConicInput {
                h: &h,
                g: &[-2.0, 0.0],
                a: &[1.0, 1.0],
                lba: &[1.0],
                uba: &[1.0],
                ..Default::default()
            })
            .unwrap();
        assert_eq!(sol.status, SolveStatus::SolveSucceeded, "{plugin}");
        assert!((sol.x[0] - 1.25).abs() < 1e-7, "{plugin}: x = {:?}", sol.x);
        assert!((sol.x[1] + 0.25).abs() < 1e-7, "{plugin}: x = {:?}", sol.x);
        assert!((sol.f + 1.125).abs() < 1e-7, "{plugin}: cost = {}", sol.f);
        assert!(
            (sol.lam_g[0] + 0.25).abs() < 1e-7,
            "{plugin}: {:?}",
            sol.lam_g
        );
    }
    let bad = Conic::new("small", "qpoases", &hsp, &asp, &Options::new()).unwrap();
    let e = bad
        .solve(&ConicInput {
            h: &[1.0],
            ..Default::default()
        })
        .unwrap_err();
    assert!(e.to_string().contains("nonzeros"), "{e}");
}
