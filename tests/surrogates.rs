//! Cross-checks of the TPWL/POD family: two routes that must agree.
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
}

/// The TPWL weights along straight paths x(s) = x_a + s (x_b - x_a), s in [0, 1], between the
/// linearisation points: they sum to 1 (1e-14), lie in [0, 1], the nearest point dominates at
/// each end, and they are continuous with bounded derivatives. The relative distances rho_j
/// are affine in x (module docs), so d rho_j / ds = d_j is constant and the softmax gives
/// dw_i/ds = -c w_i (d_i - sum_k w_k d_k), |dw_i/ds| <= c (max d - min d) with
/// c = BETA / spacing; every difference quotient on a 400-interval grid must respect it, and
/// the central difference must equal the formula (1e-6 relative to the bound).
#[test]
fn tpwl_weights_are_a_smooth_partition_of_unity() {
    use mpc_compare::surrogate::tpwl::BETA;
    let data = short_data();
    let tpwl = Tpwl::fit(&Alkylation, &data, 3).unwrap();
    let c = BETA / tpwl.spacing;
    let n = 400;
    for (a, b) in [(0, 1), (1, 2), (0, 2)] {
        let (xa, xb) = (&tpwl.points[a].x, &tpwl.points[b].x);
        let at = |s: f64| -> Vec<f64> { (0..25).map(|k| xa[k] + s * (xb[k] - xa[k])).collect() };
        let d: Vec<f64> = {
            let (r0, r1) = (
                tpwl.relative_deltas::<f64>(&at(0.0)),
                tpwl.relative_deltas::<f64>(&at(1.0)),
            );
            r0.iter().zip(&r1).map(|(p, q)| q - p).collect()
        };
        let spread =
            d.iter().fold(f64::MIN, |m, v| m.max(*v)) - d.iter().fold(f64::MAX, |m, v| m.min(*v));
        let bound = c * spread;
        let h = 1.0 / n as f64;
        let mut prev: Option<Vec<f64>> = None;
        for step in 0..=n {
            let s = step as f64 * h;
            let w = tpwl.weights::<f64>(&at(s));
            assert_eq!(w.len(), 3);
            let sum: f64 = w.iter().sum();
            assert!(
                (sum - 1.0).abs() < 1e-14,
                "path {a}-{b}, s = {s}: sum {sum}"
            );
            assert!(
                w.iter().all(|v| (0.0..=1.0).contains(v)),
                "path {a}-{b}, s = {s}: {w:?}"
            );
            if let Some(p) = &prev {
                for i in 0..3 {
                    let q = (w[i] - p[i]).abs() / h;
                    assert!(
                        q <= bound * (1.0 + 1e-9),
                        "path {a}-{b}, s = {s}: |dw_{i}/ds| >= {q} > {bound}"
                    );
                }
            }
            // The derivative formula against a central difference.
            if step > 0 && step < n {
                let (wm, wp) = (
                    tpwl.weights::<f64>(&at(s - 1e-6)),
                    tpwl.weights::<f64>(&at(s + 1e-6)),
                );
                let mean: f64 = (0..3).map(|k| w[k] * d[k]).sum();
                for i in 0..3 {
                    let fd = (wp[i] - wm[i]) / 2e-6;
                    let exact = -c * w[i] * (d[i] - mean);
                    assert!(
                        (fd - exact).abs() <= 1e-6 * bound.max(1.0),
                        "path {a}-{b}, s = {s}, w_{i}: {fd} vs {exact}"
                    );
                }
            }
            prev = Some(w);
        }
        let (w0, w1) = (tpwl.weights::<f64>(xa), tpwl.weights::<f64>(xb));
        assert!(w0[a] > 0.5 && w1[b] > 0.5, "path {a}-{b}: {w0:?} {w1:?}");
    }
}

/// POD with a truncated basis (k = 3 of 25) on the short training set: the basis is
/// orthonormal (U^T U = I to 1e-12), the singular values are sorted, the squared
/// reconstruction error of the scaled snapshots equals the discarded energy
/// sum_{i>k} sigma_i^2 (Eckart-Young; 1e-9 of the total energy), and the energy-based order
/// is the smallest k whose leading singular values hold the asked fraction.
#[test]
fn truncated_pod_discards_exactly_the_trailing_energy() {
    use mpc_compare::surrogate::pod::PodBasis;
    let data = short_data();
    let tpwl = Tpwl::fit(&Alkylation, &data, 1).unwrap();
    let (x_ref, scale) = (&tpwl.x_nominal, &tpwl.scale);
    let k = 3;
    let basis = PodBasis::fit(&data, x_ref, scale, PodOrder::Fixed(k)).unwrap();
    assert_eq!(basis.order(), k);
    // project(lift(z)) = U^T S^-1 (S U z) = U^T U z: column j of U^T U from the unit vector e_j.
    for j in 0..k {
        let mut e = vec![0.0; k];
        e[j] = 1.0;
        let col = basis.project(&basis.lift(&e));
        for (i, dot) in col.iter().enumerate() {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((dot - want).abs() < 1e-12, "U^T U [{i}][{j}] = {dot}");
        }
    }
    let sv = &basis.singular_values;
    assert_eq!(sv.len(), 25);
    assert!(sv.windows(2).all(|p| p[0] >= p[1]), "{sv:?}");
    let energy: Vec<f64> = sv.iter().map(|v| v * v).collect();
    let total: f64 = energy.iter().sum();
    let discarded: f64 = energy[k..].iter().sum();
    assert!(
        discarded > 1e-6 * total,
        "k = {k} must discard something: {sv:?}"
    );
    let mut error = 0.0;
    for x in &data.x {
        let back = basis.lift(&basis.project(x));
        error += (0..25)
            .map(|i| ((x[i] - back[i]) / scale[i]).powi(2))
            .sum::<f64>();
    }
    assert!(
        (error - discarded).abs() <= 1e-9 * total,
        "reconstruction error {error} vs discarded energy {discarded} (total {total})"
    );
    // Energy order: fractions just above and at the cumulative energy of the first j values.
    let cumulative = |j: usize| energy[..j].iter().sum::<f64>() / total;
    for j in 1..5 {
        let just_above = cumulative(j) + 0.5 * (cumulative(j + 1) - cumulative(j));
        let b = PodBasis::fit(&data, x_ref, scale, PodOrder::Energy(just_above)).unwrap();
        assert_eq!(b.order(), j + 1, "fraction {just_above}");
        let b = PodBasis::fit(
            &data,
            x_ref,
            scale,
            PodOrder::Energy(cumulative(j) * (1.0 - 1e-12)),
        )
        .unwrap();
        assert_eq!(b.order(), j, "fraction {}", cumulative(j));
    }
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
