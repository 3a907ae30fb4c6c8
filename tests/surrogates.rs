//! Cross-checks of the TPWL/POD family: two routes that must agree.
use casadi_ffi::{Expr, Sx};
use models::{Alkylation, DynPlant, PlantFunctions};
use mpc_compare::data::{DataSet, DataSpec};
use mpc_compare::surrogate::linalg::mul_vec;
use mpc_compare::surrogate::linearize::Linearizer;
use mpc_compare::surrogate::pod::{PodOrder, PodTpwl};
use mpc_compare::surrogate::tpwl::Tpwl;

/// A short alkylation training set (the study's signal, 400 samples).
fn short_data() -> DataSet {
    let plant = Alkylation;
    let mut spec = DataSpec::study(&plant, false).unwrap();
    spec.samples = 400;
    DataSet::generate(
        &plant,
        &models::simulate::ConstantDisturbance(vec![]),
        &spec,
        |_, _| {},
    )
    .unwrap()
}

#[test]
fn tpwl_with_one_point_is_the_linearisation_there() {
    let plant = Alkylation;
    let data = short_data();
    let tpwl = Tpwl::fit(&plant, &data, 1).unwrap();
    let p = &tpwl.points[0];
    // At the point itself: f(x_1, u_1) exactly, and the Jacobian equals A_1 (the TPWL model's own
    // symbolic Jacobian, computed by CasADi, against the plant's linearisation).
    let f = tpwl.rhs_f64(&p.x, &p.u, &[]).unwrap();
    let f_plant = plant.rhs_f64(&p.x, &p.u, &[]).unwrap();
    for i in 0..25 {
        assert!(
            (f[i] - f_plant[i]).abs() <= 1e-12 * f_plant[i].abs().max(1e-9),
            "f[{i}]"
        );
    }
    let fun = PlantFunctions::new(&tpwl).unwrap();
    let jac = fun.jac_x.eval(&[&p.x, &p.u, &[]]).unwrap().remove(0);
    let sp = fun.jac_x.sparsity_out(0).unwrap();
    let dense = sp.to_dense(&jac);
    let lin = Linearizer::new(&plant)
        .unwrap()
        .at(&p.x, &p.u, &[])
        .unwrap();
    for i in 0..25 {
        for j in 0..25 {
            assert!(
                (dense[i][j] - lin.a[(i, j)]).abs() <= 1e-12 * lin.a[(i, j)].abs().max(1e-12),
                "A[{i}][{j}]"
            );
        }
    }
    // Away from the point it is affine: f_1 + A_1 dx + B_1 du.
    let x: Vec<f64> = p.x.iter().map(|v| v * 1.01).collect();
    let u = vec![0.3; 7];
    let f = tpwl.rhs_f64(&x, &u, &[]).unwrap();
    let dx: Vec<f64> = (0..25).map(|k| x[k] - p.x[k]).collect();
    let du: Vec<f64> = (0..7).map(|k| u[k] - p.u[k]).collect();
    let ax = mul_vec(&lin.a, &dx);
    let bu = mul_vec(&lin.b, &du);
    for i in 0..25 {
        let want = lin.f[i] + ax[i] + bu[i];
        assert!(
            (f[i] - want).abs() <= 1e-9 * want.abs().max(1.0),
            "affine f[{i}] {} vs {want}",
            f[i]
        );
    }
}

#[test]
fn pod_with_full_order_reproduces_tpwl() {
    let plant = Alkylation;
    let data = short_data();
    let tpwl = Tpwl::fit(&plant, &data, 3).unwrap();
    assert_eq!(tpwl.points.len(), 3);
    let pod = PodTpwl::fit(&tpwl, &data, PodOrder::Fixed(25)).unwrap();
    for &k in &[0usize, 57, 199, 333] {
        let x = &data.x[k];
        let u = &data.u[k];
        let z = pod.basis.project(x);
        let lifted = pod.basis.lift(&z);
        for i in 0..25 {
            assert!(
                (lifted[i] - x[i]).abs() <= 1e-9 * x[i].abs(),
                "lift(project(x)) = x"
            );
        }
        let fz = pod.rhs_f64(&z, u, &[]).unwrap();
        let fx = tpwl.rhs_f64(x, u, &[]).unwrap();
        // dx/dt = S U dz/dt
        let back: Vec<f64> = {
            let v = mul_vec(&pod.basis.u, &fz);
            (0..25).map(|i| pod.basis.scale[i] * v[i]).collect()
        };
        for i in 0..25 {
            assert!(
                (back[i] - fx[i]).abs() <= 1e-8 * fx[i].abs().max(1e-6),
                "sample {k} state {i}: {} vs {}",
                back[i],
                fx[i]
            );
        }
        let yz = pod.output_f64(&z, u, &[]).unwrap();
        let yx = tpwl.output_f64(x, u, &[]).unwrap();
        assert!((yz[0] - yx[0]).abs() <= 1e-9 * yx[0].abs());
    }
    // Weights are symbolic-smooth: the Hessian of the weighted model exists (CasADi builds it).
    let z = Sx::sym("z", 25, 1).unwrap();
    let u = Sx::sym("u", 7, 1).unwrap();
    let f = pod.rhs_sx(&z, &u, &Sx::zeros(0, 1).unwrap()).unwrap();
    let h = f.at(0).unwrap().hessian(&z).unwrap();
    assert_eq!(h.dims().0, 25);
}

#[test]
fn same_seed_gives_identical_data() {
    let a = short_data();
    let b = short_data();
    assert!(a == b, "same seed must give identical data");
    let dir = tempfile::tempdir().unwrap();
    a.save(dir.path(), "a", &Alkylation).unwrap();
    b.save(dir.path(), "b", &Alkylation).unwrap();
    for ext in ["csv", "json"] {
        let fa = std::fs::read(dir.path().join(format!("a.{ext}"))).unwrap();
        let fb = std::fs::read(dir.path().join(format!("b.{ext}"))).unwrap();
        assert!(fa == fb, "{ext} files differ");
    }
    let back = DataSet::load(&dir.path().join("a.json"), &Alkylation).unwrap();
    assert!(back == a, "a saved data set reloads bit-exactly");
    let err = DataSet::load(&dir.path().join("a.json"), &models::Bsm1::exact()).unwrap_err();
    assert!(
        format!("{err:#}").contains("is for plant 'alkylation', not 'bsm1'"),
        "{err:#}"
    );
}

#[test]
fn same_seed_gives_identical_surrogate_files() {
    use mpc_compare::surrogate::{ModelSpec, StudySettings, Surrogate};
    let plant = Alkylation;
    let data = short_data();
    let mut settings = StudySettings::for_plant(&plant).unwrap();
    settings.nn_max_epochs = 3;
    let dir = tempfile::tempdir().unwrap();
    for model in ["tpwl-3", "pod-tpwl-3", "subspace", "nn"] {
        let spec = ModelSpec::parse(model).unwrap();
        let mut files = vec![];
        for rep in 0..2 {
            let s = Surrogate::fit(&plant, &data, &spec, &settings, |_| {}).unwrap();
            let p = dir.path().join(format!("{model}-{rep}.json"));
            s.save(&p, &plant, &data, 0.0).unwrap();
            files.push(std::fs::read(&p).unwrap());
        }
        assert!(
            files[0] == files[1],
            "{model}: two fits with the same seed wrote different files"
        );
        let back = Surrogate::load(&dir.path().join(format!("{model}-0.json")), &plant).unwrap();
        assert_eq!(back.model, model);
    }
}

/// The MX transcription of blended-affine models (matrix products) and the SX one (scalar
/// graph of the same equations), each with the weights inline, the distances lifted or the
/// distances and weights lifted, are the same NLP: residuals and outputs agree at random
/// trajectories, for TPWL and POD-TPWL with several points; the lifted forms' extra residuals
/// (rho = L x + l0, w = softmax(rho)) vanish where the lifted values are computed from the
/// states.
#[test]
fn transcriptions_of_tpwl_horizons_agree() {
    use mpc_compare::nlp::horizon::{
        Forms, Horizon, HorizonExpr, PredictionModel, Transcription, WeightForm,
    };
    let plant = Alkylation;
    let data = short_data();
    let tpwl = Tpwl::fit(&plant, &data, 3).unwrap();
    let pod = PodTpwl::fit(&tpwl, &data, PodOrder::Fixed(15)).unwrap();
    // The linearisation points in each model's coordinates: states are drawn between two of
    // them, where the weights are far from 0 and 1 (near a single point they saturate and
    // would hide errors in the weights).
    let anchors: Vec<Vec<f64>> = tpwl.points.iter().map(|p| p.x.clone()).collect();
    let pod_anchors: Vec<Vec<f64>> = anchors.iter().map(|x| pod.basis.project(x)).collect();
    type Case = (
        &'static str,
        Box<dyn mpc_compare::nlp::horizon::NlpModel>,
        Vec<Vec<f64>>,
    );
    let models: Vec<Case> = vec![
        ("tpwl-3", Box::new(tpwl), anchors),
        ("pod-tpwl-3", Box::new(pod), pod_anchors),
    ];
    let mut rng = mpc_compare::data::rng::Stream::new(7);
    let (n, degree) = (4, 3);
    for (name, m, anchors) in models {
        let nx = m.nx();
        let model = PredictionModel::Continuous {
            model: m,
            bounded: false,
        };
        let bounds = models::PlantInfo::input_bounds(&plant);
        let build = |transcription, weights| {
            let forms = Forms {
                transcription,
                weights,
                ..Forms::default()
            };
            Horizon::build_with(&model, n, 120.0, degree, &bounds, forms).unwrap()
        };
        let reference = build(Transcription::Sx, WeightForm::Inline);
        assert!(matches!(reference.expr, HorizonExpr::Sx(_)));
        assert!(reference.lift.is_none());
        let fr = reference.expr.function().unwrap();
        for (t, wf) in [
            (Transcription::Mx, WeightForm::Inline),
            (Transcription::Sx, WeightForm::Lifted),
            (Transcription::Mx, WeightForm::Lifted),
            (Transcription::Sx, WeightForm::LiftedWeights),
            (Transcription::Mx, WeightForm::LiftedWeights),
        ] {
            let h = build(t, wf);
            assert_eq!(matches!(h.expr, HorizonExpr::Mx(_)), t == Transcription::Mx);
            let lifted = h
                .lift
                .as_ref()
                .map_or(0, |l| l.l0.len() * if l.weights { 2 } else { 1 });
            let want = match wf {
                WeightForm::Lifted => 3,
                WeightForm::LiftedWeights => 6,
                _ => 0,
            };
            assert_eq!(lifted, want, "{wf:?}");
            assert_eq!(h.nw, reference.nw + n * degree * lifted);
            assert_eq!(h.ng, reference.ng + n * degree * lifted);
            let fh = h.expr.function().unwrap();
            let mut mixed = 0;
            for _ in 0..3 {
                // States between two linearisation points, inputs in range.
                let x: Vec<Vec<f64>> = (0..n * degree)
                    .map(|k| {
                        let (i, j) = (k % anchors.len(), (k + 1) % anchors.len());
                        let a = 0.45 + 0.1 * rng.uniform();
                        (0..nx)
                            .map(|c| a * anchors[i][c] + (1.0 - a) * anchors[j][c])
                            .collect()
                    })
                    .collect();
                if let Some(l) = &h.lift {
                    for xk in &x {
                        let rho: Vec<f64> = mul_vec(&l.l, xk)
                            .iter()
                            .zip(&l.l0)
                            .map(|(a, b)| a + b)
                            .collect();
                        let w = mpc_compare::surrogate::tpwl::weights_of(&rho, 3, l.sharpness);
                        mixed += w.iter().filter(|v| **v > 0.05 && **v < 0.95).count().min(1);
                    }
                }
                let u: Vec<Vec<f64>> = (0..n)
                    .map(|_| (0..7).map(|_| 2.0 * rng.uniform() - 1.0).collect())
                    .collect();
                let p: Vec<f64> = x[0].iter().map(|v| v * 1.01).collect();
                let wr = reference.from_trajectory(&u, &x).unwrap();
                let wh = h.from_trajectory(&u, &x).unwrap();
                let (a, b) = (fr.eval(&[&wr, &p]).unwrap(), fh.eval(&[&wh, &p]).unwrap());
                let close = |va: f64, vb: f64, what: &str| {
                    assert!(
                        (va - vb).abs() <= 1e-9 * va.abs().max(1.0),
                        "{name} {t:?} {wf:?} {what}: reference {va} vs {vb}"
                    )
                };
                // g per interval: degree * nx collocation residuals, then (lifted) the
                // degree * s lift residuals.
                let per = degree * nx;
                for k in 0..n {
                    let at = k * (per + degree * lifted);
                    for i in 0..per {
                        close(a[0][k * per + i], b[0][at + i], &format!("g[{k}][{i}]"));
                    }
                    for i in 0..degree * lifted {
                        let r = b[0][at + per + i];
                        assert!(r.abs() <= 1e-7, "{name} {t:?} lift residual {r}");
                    }
                }
                assert_eq!(a[1].len(), b[1].len());
                for (i, (va, vb)) in a[1].iter().zip(&b[1]).enumerate() {
                    close(*va, *vb, &format!("y[{i}]"));
                }
            }
            if h.lift.is_some() {
                assert!(
                    mixed >= n * degree,
                    "{name}: only {mixed} of {} states have a weight in (0.05, 0.95)",
                    3 * n * degree
                );
            }
        }
    }
}
