//! Symbolic/numeric agreement, exact derivative sparsity and values, and errors that must come
//! back as `Err` with CasADi's message.
use casadi_ffi::{Error, Expr, Function, Mx, Sparsity, Sx};

/// f(x, y) = [exp(x) * sin(y) + x^2.5, log(1 + y^2) / sqrt(x) + tanh(x - y) + |x - 3|, fmax(x, y)]
fn numeric(x: f64, y: f64) -> [f64; 3] {
    [
        x.exp() * y.sin() + x.powf(2.5),
        (1.0 + y * y).ln() / x.sqrt() + (x - y).tanh() + (x - 3.0).abs(),
        x.max(y),
    ]
}

#[test]
fn function_eval_matches_f64() {
    let x = Sx::sym("x", 1, 1).unwrap();
    let y = Sx::sym("y", 1, 1).unwrap();
    let out = Sx::vertcat(&[
        x.exp() * y.sin() + x.powf(2.5),
        (1.0 + y.sq()).ln() / x.sqrt() + (&x - &y).tanh() + (&x - 3.0).abs(),
        x.fmax(&y),
    ])
    .unwrap();
    let f = Function::new("f", &[("x", &x), ("y", &y)], &[("out", &out)]).unwrap();
    for &(a, b) in &[(0.3, 1.7), (2.0, -0.4), (4.5, 4.6), (1.0, 0.0)] {
        let got = f.eval(&[&[a], &[b]]).unwrap();
        let want = numeric(a, b);
        for i in 0..3 {
            let rel = (got[0][i] - want[i]).abs() / want[i].abs().max(1e-300);
            assert!(
                rel < 1e-14,
                "({a},{b}) output {i}: {} vs {}",
                got[0][i],
                want[i]
            );
        }
    }
}

/// g(x) = [x0 x1, x1^3, sin(x2)] : Jacobian [[x1, x0, 0], [0, 3 x1^2, 0], [0, 0, cos x2]] has
/// exactly 4 structural nonzeros; the Hessian of h = x0^2 x1 + exp(x2) is
/// [[2 x1, 2 x0, 0], [2 x0, 0, 0], [0, 0, exp x2]] with 4 nonzeros (x1's diagonal is structurally zero).
#[test]
fn jacobian_and_hessian_sparsity_and_values_are_exact() {
    let x = Sx::sym("x", 3, 1).unwrap();
    let e = x.elements().unwrap();
    let g = Sx::vertcat(&[&e[0] * &e[1], e[1].powf(3.0), e[2].sin()]).unwrap();
    let jac = g.jacobian(&x).unwrap();
    let sp = jac.sparsity().unwrap();
    assert_eq!((sp.rows, sp.cols, sp.nnz()), (3, 3, 4));
    let mut t = sp.triplets();
    t.sort();
    assert_eq!(t, vec![(0, 0), (0, 1), (1, 1), (2, 2)]);
    let fj = Function::new("j", &[("x", &x)], &[("J", &jac)]).unwrap();
    let v = [2.0, 3.0, 0.5];
    let nz = fj.eval(&[&v]).unwrap().remove(0);
    let dense = sp.to_dense(&nz);
    assert_eq!(dense[0], vec![3.0, 2.0, 0.0]);
    assert_eq!(dense[1], vec![0.0, 27.0, 0.0]);
    assert_eq!(dense[2], vec![0.0, 0.0, 0.5f64.cos()]);

    let h = e[0].sq() * &e[1] + e[2].exp();
    let hess = h.hessian(&x).unwrap();
    let hs = hess.sparsity().unwrap();
    let mut ht = hs.triplets();
    ht.sort();
    assert_eq!(ht, vec![(0, 0), (0, 1), (1, 0), (2, 2)]);
    let fh = Function::new("h", &[("x", &x)], &[("H", &hess)]).unwrap();
    let hd = hs.to_dense(&fh.eval(&[&v]).unwrap()[0]);
    assert_eq!(hd[0], vec![6.0, 4.0, 0.0]);
    assert_eq!(hd[1], vec![4.0, 0.0, 0.0]);
    assert_eq!(hd[2], vec![0.0, 0.0, 0.5f64.exp()]);

    // Function::jacobian of an SX Function agrees with the symbolic Jacobian.
    let fg = Function::new("g", &[("x", &x)], &[("g", &g)]).unwrap();
    let jf = fg.jacobian().unwrap();
    assert_eq!(jf.n_in(), 2, "inputs: x and the nominal output");
    // The nominal-output input is structurally empty (unused by this Jacobian).
    let nominal = vec![0.0; jf.nnz_in(1)];
    let nz2 = jf.eval(&[&v, &nominal]).unwrap().remove(0);
    assert_eq!(jf.sparsity_out(0).unwrap(), sp);
    assert_eq!(nz2, nz);
}

#[test]
fn slicing_concatenation_and_constants() {
    let m = Sx::from_dense(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap(); // [[1,3,5],[2,4,6]]
    assert_eq!(m.dims(), (2, 3, 6));
    assert_eq!(
        m.block(0..2, 1..3).unwrap().eval_constant().unwrap(),
        vec![3.0, 4.0, 5.0, 6.0]
    );
    assert_eq!(
        m.t().eval_constant().unwrap(),
        vec![1.0, 3.0, 5.0, 2.0, 4.0, 6.0]
    );
    assert_eq!(m.reshape(3, 2).unwrap().dims(), (3, 2, 6));
    let v = Sx::column(&[1.0, 2.0]);
    let prod = m.t().mtimes(&v).unwrap();
    assert_eq!(prod.eval_constant().unwrap(), vec![5.0, 11.0, 17.0]);
    assert_eq!(
        Sx::horzcat(&[v.clone(), v.clone()]).unwrap().dims(),
        (2, 2, 4)
    );
    assert_eq!(
        m.nz(&[5, 0]).unwrap().eval_constant().unwrap(),
        vec![6.0, 1.0]
    );
    assert_eq!(Sparsity::dense(2, 3), m.sparsity().unwrap());
    // if_else: elementwise choice.
    let c = Sx::column(&[1.0, 0.0]);
    let r = Sx::if_else(&c, &Sx::column(&[10.0, 20.0]), &Sx::column(&[-1.0, -2.0])).unwrap();
    assert_eq!(r.eval_constant().unwrap(), vec![10.0, -2.0]);
    // MX has the same operations.
    let mm = Mx::from_dense(2, 2, &[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!(
        (mm.clone() * 2.0).eval_constant().unwrap(),
        vec![2.0, 4.0, 6.0, 8.0]
    );
    assert_eq!(
        mm.mtimes(&mm).unwrap().eval_constant().unwrap(),
        vec![7.0, 10.0, 15.0, 22.0]
    );
}

#[test]
fn dimension_mismatch_is_casadi_error() {
    let a = Sx::sym("a", 2, 1).unwrap();
    let b = Sx::sym("b", 3, 1).unwrap();
    let err = a.try_binary(casadi_ffi::Binary::Add, &b).unwrap_err();
    match &err {
        Error::Casadi(msg) => assert!(msg.contains("Dimension mismatch"), "{msg}"),
        other => panic!("expected a CasADi error, got {other:?}"),
    }
    assert!(a.mtimes(&b).is_err());
    assert!(a.block(0..3, 0..1).is_err(), "out-of-range slice");
    // A Function input that is not purely symbolic is rejected by CasADi with its message.
    let not_sym = &a * 2.0;
    let err = Function::new("bad", &[("x", &not_sym)], &[("y", &a)]).unwrap_err();
    assert!(matches!(err, Error::Casadi(_)), "{err:?}");
    // A free variable in a Function is reported at construction.
    let f = Function::new("free", &[("a", &a)], &[("y", &(&a + b.at(0).unwrap()))]);
    let msg = f.unwrap_err().to_string();
    assert!(msg.contains("free"), "{msg}");
    // Evaluating with the wrong input length is an Err from the Rust side.
    let g = Function::new("g", &[("a", &a)], &[("y", &a.sq())]).unwrap();
    assert!(matches!(g.eval(&[&[1.0]]), Err(Error::Invalid(_))));
    // Loading a file that is not a serialized Function.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("junk.casadi");
    std::fs::write(&p, "this is not casadi").unwrap();
    assert!(matches!(Function::load(&p), Err(Error::Casadi(_))));
}

#[test]
fn function_save_load_and_map() {
    let x = Sx::sym("x", 2, 1).unwrap();
    let y = Sx::vertcat(&[x.at(0).unwrap() * x.at(1).unwrap(), x.at(0).unwrap().exp()]).unwrap();
    let f = Function::new("f", &[("x", &x)], &[("y", &y)]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.casadi");
    f.save(&p).unwrap();
    let g = Function::load(&p).unwrap();
    assert_eq!(g.name(), "f");
    assert_eq!(
        g.eval(&[&[2.0, 3.0]]).unwrap(),
        f.eval(&[&[2.0, 3.0]]).unwrap()
    );
    let fm = f.map(3, "serial").unwrap();
    assert_eq!(fm.size_in(0).unwrap(), (2, 3, 6));
    let out = fm
        .eval(&[&[1.0, 1.0, 2.0, 2.0, 3.0, 3.0]])
        .unwrap()
        .remove(0);
    assert_eq!(out[0], 1.0);
    assert_eq!(out[2], 4.0);
    assert_eq!(out[4], 9.0);
    assert_eq!(casadi_ffi::casadi_version(), "3.8.2");
}

/// Regression: building SX Jacobians in several threads at once crashed inside CasADi
/// (SXFunction::ad_forward) before the shim serialised its entry points. Each thread builds its
/// own expressions (handles are !Send) and checks a derivative value. Without the lock this test
/// crashed in about 1 of 10 runs on the 2-core development machine (the BSM1 tests, which build
/// larger graphs in parallel, in about 1 of 8): a race detector, not a proof.
#[test]
fn concurrent_symbolic_work_is_safe() {
    let workers: Vec<_> = (0..4)
        .map(|w| {
            std::thread::spawn(move || {
                for rep in 0..30 {
                    let n = 150;
                    let x = Sx::sym("x", n, 1).unwrap();
                    let e = x.elements().unwrap();
                    let mut parts = Vec::new();
                    for i in 0..n {
                        let j = (i + 1) % n;
                        parts.push(
                            e[i].sq() * e[j].exp() + (e[i].clone() * 0.5).tanh() * (w + rep) as f64,
                        );
                    }
                    let f = Sx::vertcat(&parts).unwrap();
                    let jac = f.jacobian(&x).unwrap();
                    let fun = Function::new("j", &[("x", &x)], &[("J", &jac)]).unwrap();
                    let v = vec![0.0; n];
                    let nz = fun.eval(&[&v]).unwrap().remove(0);
                    // At x = 0: dF_i/dx_i = 0.5 (w + rep) * sech^2(0) = 0.5 (w + rep); the
                    // k^2 term contributes only to column i + 2.
                    let sp = jac.sparsity().unwrap();
                    let dense = sp.to_dense(&nz);
                    assert_eq!(dense[3][3], 0.5 * (w + rep) as f64);
                }
            })
        })
        .collect();
    for h in workers {
        h.join().expect("worker thread");
    }
}

/// `from_dense_sparse` keeps the values and makes exact zeros structural.
#[test]
fn dense_data_with_zeros_becomes_a_sparse_constant() {
    // Column-major 2x3: [[1, 0, 3], [0, 0, 4]].
    let data = [1.0, 0.0, 0.0, 0.0, 3.0, 4.0];
    for (kind, (r, c, nnz), values) in [
        (
            "SX",
            Sx::from_dense_sparse(2, 3, &data).unwrap().dims(),
            Sx::from_dense_sparse(2, 3, &data)
                .unwrap()
                .eval_constant()
                .unwrap(),
        ),
        (
            "MX",
            Mx::from_dense_sparse(2, 3, &data).unwrap().dims(),
            Mx::from_dense_sparse(2, 3, &data)
                .unwrap()
                .eval_constant()
                .unwrap(),
        ),
    ] {
        assert_eq!((r, c, nnz), (2, 3, 3), "{kind}");
        assert_eq!(values, data.to_vec(), "{kind}: the values, column-major");
    }
    assert!(Mx::from_dense_sparse(2, 2, &data).is_err());
}
