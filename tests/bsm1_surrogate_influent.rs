//! The BSM1 surrogates with the influent as a measured input (`<model>-influent`): their
//! linearisation in the influent against the plant's finite differences, the horizons that
//! read the forecast slots against the models' own f64 equations, short closed loops on the
//! dry-weather file, and the bad-input cases.
use std::sync::OnceLock;

use casadi_ffi::Function;
use models::bsm1::influent::Influent;
use models::bsm1::Bsm1;
use models::{DynPlant, PlantInfo};
use mpc_compare::data::{DataSet, DataSpec};
use mpc_compare::nlp::horizon::{Forms, Horizon, LtiForm, NnForm, PredictionModel, Transcription};
use mpc_compare::sim::closed_loop;
use mpc_compare::sim::forecast::Forecast;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::EstimatorKind;
use mpc_compare::surrogate::nn::Window;
use mpc_compare::surrogate::{ModelSpec, StudySettings, Surrogate};

const TS: f64 = 1.0 / 48.0;

fn mpc_compare() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
}

/// 1100 samples (about 23 days) of the varying-influent training data: enough block rows for
/// a low-order subspace model with the influent channels.
fn data() -> &'static DataSet {
    static DATA: OnceLock<DataSet> = OnceLock::new();
    DATA.get_or_init(|| {
        let plant = Bsm1::exact();
        let mut spec = DataSpec::study_influent(&plant, false).unwrap();
        spec.samples = 1100;
        let none = models::simulate::ConstantDisturbance(plant.nominal().d);
        DataSet::generate(&plant, &none, &spec, |_, _| {}).unwrap()
    })
}

/// Small settings for the test fits: POD order 8, subspace order 4, a 4-neuron NN trained
/// for 3 epochs.
fn settings(plant: &dyn DynPlant) -> StudySettings {
    StudySettings {
        pod_order: 8,
        subspace_order: 4,
        nn_hidden: vec![4],
        nn_max_epochs: 3,
        nn_window: Window {
            n_past: 4,
            n_future: 3,
            ..StudySettings::for_plant(plant).unwrap().nn_window
        },
        ..StudySettings::for_plant(plant).unwrap()
    }
}

fn fit(name: &str) -> Surrogate {
    let plant = Bsm1::exact();
    let s = Surrogate::fit(
        &plant,
        data(),
        &ModelSpec::parse(name).unwrap(),
        &settings(&plant),
        |_| {},
    )
    .unwrap();
    assert_eq!(s.name(), name);
    assert!(s.takes_influent());
    s
}

fn eval(h: &Horizon, w: &[f64], p: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let f: Function = h.expr.function().unwrap();
    let mut out = f.eval(&[w, p]).unwrap();
    let y = out.pop().unwrap();
    (out.pop().unwrap(), y)
}

/// A non-nominal influent sample: the dry-weather file at 10:00 on day 3.
fn dry_sample() -> Vec<f64> {
    Influent::named("dry")
        .unwrap()
        .at(3.0 + 10.0 / 24.0)
        .to_vec()
}

/// TPWL-1 linearised in the influent: B_w and D_w are the plant's df/dd and dg/dd at the
/// point (central differences with steps of 1e-4 of each channel's value, 1e-5 relative to the
/// column's largest entry).
#[test]
fn tpwl_influent_jacobians_match_finite_differences() {
    let plant = Bsm1::exact();
    let Surrogate::Tpwl(t) = fit("tpwl-1-influent") else {
        panic!("a TPWL model");
    };
    assert_eq!(t.nd, plant.nd());
    let p = &t.points[0];
    assert_eq!(
        p.d,
        data().d[0],
        "linearised at the first sample's influent"
    );
    for j in [1, 2, 9, 13] {
        let h = 1e-4 * p.d[j].abs();
        let shifted = |s: f64| {
            let mut d = p.d.clone();
            d[j] += s * h;
            (
                plant.rhs_f64(&p.x, &p.u, &d).unwrap(),
                plant.output_f64(&p.x, &p.u, &d).unwrap(),
            )
        };
        let ((f1, g1), (f0, g0)) = (shifted(1.0), shifted(-1.0));
        for (m, a, b) in [(&p.bw, &f1, &f0), (&p.dw, &g1, &g0)] {
            let col: Vec<f64> = (0..a.len()).map(|i| (a[i] - b[i]) / (2.0 * h)).collect();
            let big = col.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-12);
            for (i, fd) in col.iter().enumerate() {
                assert!(
                    (m[(i, j)] - fd).abs() <= 1e-5 * big,
                    "channel {j} row {i}: {} vs {fd}",
                    m[(i, j)]
                );
            }
        }
    }
}

/// The condensed single-piece horizons (TPWL-1 and POD-TPWL-1 with influent inputs, MX) are
/// implicit Euler on the model's own f64 equations, solved here by hand: with A from unit
/// differences of the affine right-hand side, (I - ts A) x_{k+1} = x_k + ts f(0, u, d), and y_1,
/// y_2 = g(x_1, u, d_1), g(x_2, u, d_2), slot i holding a non-nominal influent scaled by
/// 1 + 0.05 i (so a slot read at the wrong place shows; 1e-8 relative); the horizon has no
/// states and no constraints.
#[test]
fn condensed_single_piece_horizons_are_implicit_euler() {
    use mpc_compare::surrogate::linalg::Mat;
    let plant = Bsm1::exact();
    let bounds = plant.input_bounds();
    let (n, degree) = (2, 1);
    let d = dry_sample();
    for name in ["tpwl-1-influent", "pod-tpwl-1-influent"] {
        let s = fit(name);
        let x0 = s.state_guess(&data().x[10]);
        let pred = PredictionModel::from(s.clone());
        let forms = Forms {
            disturbance: true,
            single_piece: LtiForm::Condensed,
            ..Forms::default()
        };
        let h = Horizon::build_with(&pred, n, TS, degree, &bounds, forms).unwrap();
        assert_eq!((h.ng, h.states_per_block, h.nw), (0, 0, 2 * n), "{name}");
        let slots = h.disturbance.clone().expect("slots");
        let model: Box<dyn DynPlant> = match s {
            Surrogate::Tpwl(m) => Box::new(m),
            Surrogate::PodTpwl(m) => Box::new(m),
            _ => unreachable!(),
        };
        let nx = model.nx();
        let u0: Vec<f64> = plant.nominal().u.iter().map(|u| u * 0.9).collect();
        let mut w = Vec::new();
        for _ in 0..n {
            w.extend(u0.iter().zip(&h.u_scale).map(|(u, s)| u / s));
        }
        let slot =
            |i: usize| -> Vec<f64> { d.iter().map(|v| v * (1.0 + 0.05 * i as f64)).collect() };
        let mut p = x0.clone();
        for i in 0..slots.times.len() {
            p.extend(slot(i));
        }
        let (_, y) = eval(&h, &w, &p);
        let f0 = |k: usize| model.rhs_f64(&vec![0.0; nx], &u0, &slot(k)).unwrap();
        let a = Mat::from_fn(nx, nx, |i, j| {
            let mut e = vec![0.0; nx];
            e[j] = 1.0;
            model.rhs_f64(&e, &u0, &d).unwrap()[i] - f0(0)[i]
        });
        let m = Mat::identity(nx, nx) - a * TS;
        let lu = m.lu();
        let mut x = x0.clone();
        let ny = h.ny;
        for k in 1..=n {
            let rhs: Vec<f64> = x.iter().zip(&f0(k)).map(|(x, f)| x + TS * f).collect();
            let next = lu
                .solve(&nalgebra::DVector::from_column_slice(&rhs))
                .unwrap();
            x = next.iter().copied().collect();
            let want = model.output_f64(&x, &u0, &slot(k)).unwrap();
            for (i, want) in want.iter().enumerate() {
                let got = y[k * ny + i];
                assert!(
                    (got - want).abs() <= 1e-8 * want.abs().max(1.0),
                    "{name}: y_{k}[{i}] {got} vs {want}"
                );
            }
        }
    }
}

/// A warm start's states simulated from the initial condition ([`WarmSimulator`]) are the
/// horizon's implicit-Euler trajectory of its inputs: on the sparse TPWL-1 and POD-TPWL-1
/// horizons (SX and MX, a different influent in every slot), w starting at x_0 repeated, the
/// simulation converges, leaves the inputs as they were, and gives the outputs of the
/// condensed horizon of the same model (each interval solved in closed form, P69) at those
/// inputs, to 1e-8 relative.
#[test]
fn warm_start_states_are_the_simulated_trajectory() {
    use mpc_compare::nlp::horizon::{WarmSimulator, NEWTON_TOL};
    let plant = Bsm1::exact();
    let bounds = plant.input_bounds();
    let (n, degree) = (3, 1);
    let d = dry_sample();
    for (name, graph) in [
        ("tpwl-1-influent", Transcription::Sx),
        ("pod-tpwl-1-influent", Transcription::Mx),
    ] {
        let s = fit(name);
        let x0 = s.state_guess(&data().x[10]);
        let pred = PredictionModel::from(s);
        let build = |single_piece| {
            let forms = Forms {
                disturbance: true,
                single_piece,
                transcription: graph,
                ..Forms::default()
            };
            Horizon::build_with(&pred, n, TS, degree, &bounds, forms).unwrap()
        };
        let (sparse, condensed) = (build(LtiForm::Sparse), build(LtiForm::Condensed));
        let slots = sparse.disturbance.clone().expect("slots");
        let mut p = x0.clone();
        for i in 0..slots.times.len() {
            p.extend(d.iter().map(|v| v * (1.0 + 0.05 * i as f64)));
        }
        let us: Vec<Vec<f64>> = (0..n)
            .map(|k| {
                let f = 0.8 + 0.1 * k as f64;
                plant.nominal().u.iter().map(|u| u * f).collect()
            })
            .collect();
        let mut w = sparse.guess(&us[0], &x0).unwrap();
        let nu = us[0].len();
        for (k, u) in us.iter().enumerate() {
            for j in 0..nu {
                w[k * sparse.block + j] = u[j] / sparse.u_scale[j];
            }
        }
        let before = w.clone();
        let sim = WarmSimulator::of(&sparse).unwrap().expect("state blocks");
        let r = sim.simulate(&mut w, &p).unwrap();
        assert!(r.converged && r.residual <= NEWTON_TOL, "{name}: {r:?}");
        let (g, y) = eval(&sparse, &w, &p);
        assert!(g.iter().all(|v| v.abs() <= NEWTON_TOL), "{name}");
        for k in 0..n {
            for j in 0..nu {
                assert_eq!(
                    w[k * sparse.block + j],
                    before[k * sparse.block + j],
                    "{name}"
                );
            }
        }
        let wc: Vec<f64> = us
            .iter()
            .flat_map(|u| u.iter().zip(&condensed.u_scale).map(|(u, s)| u / s))
            .collect();
        let (_, want) = eval(&condensed, &wc, &p);
        assert_eq!(y.len(), want.len());
        for (i, (got, want)) in y.iter().zip(&want).enumerate() {
            assert!(
                (got - want).abs() <= 1e-8 * want.abs().max(1.0),
                "{name}: y[{i}] {got} vs {want}"
            );
        }
        // The unsimulated start is not the trajectory: the check above can fail.
        let (g0, _) = eval(&sparse, &before, &p);
        assert!(g0.iter().any(|v| v.abs() > 1e-3), "{name}");
    }
}

/// MUMPS' permuting scaling is off by default exactly on the dense blended horizons that read
/// the influent forecast (P70): POD-TPWL-2-influent (MX, lifted weights) with forecast slots;
/// it stays MUMPS' own choice on the same model without slots or in SX, and on the sparse
/// TPWL-1 horizon with slots, and an option set by the user is kept.
#[test]
fn mumps_permuting_scaling_off_on_forecast_pod_tpwl_horizons() {
    use casadi_ffi::{OptValue, Options};
    use mpc_compare::nlp::controller::linear_solver_defaults;
    use mpc_compare::nlp::horizon::HorizonExpr;
    let plant = Bsm1::exact();
    let bounds = plant.input_bounds();
    let key = "ipopt.mumps_permuting_scaling";
    // MX as on the study's order-47 pieces (these order-8 test pieces stay SX under auto).
    let horizon = |name: &str, disturbance: bool, transcription| {
        let pred = PredictionModel::from(fit(name));
        let forms = Forms {
            disturbance,
            single_piece: LtiForm::Sparse,
            transcription,
            ..Forms::default()
        };
        Horizon::build_with(&pred, 2, TS, 1, &bounds, forms).unwrap()
    };
    let pod = horizon("pod-tpwl-2-influent", true, Transcription::Mx);
    assert!(matches!(pod.expr, HorizonExpr::Mx(_)) && pod.lift.is_some());
    let o = linear_solver_defaults(&pod, Options::new());
    assert!(matches!(o.get(key), Some(OptValue::Int(0))), "{o:?}");
    let mine = linear_solver_defaults(&pod, Options::new().set(key, 7));
    assert!(matches!(mine.get(key), Some(OptValue::Int(7))), "{mine:?}");
    for h in [
        horizon("pod-tpwl-2-influent", false, Transcription::Mx),
        horizon("pod-tpwl-2-influent", true, Transcription::Sx),
        horizon("tpwl-1-influent", true, Transcription::Auto),
    ] {
        assert!(linear_solver_defaults(&h, Options::new())
            .get(key)
            .is_none());
    }
}

/// The continuous horizons (TPWL-1 in SX, POD-TPWL-1 in SX and MX) read the influent from the
/// forecast slots: y_0 = g(x_0, u_0, D_0) and the first implicit-Euler residual
/// (Z_1 - x_0 - ts f(Z_1, u_0, D_1)) / scale, both computed here from the model's f64 equations
/// at a non-nominal influent; without slots the same horizon uses the nominal influent.
#[test]
fn continuous_horizons_read_the_influent_slots() {
    let plant = Bsm1::exact();
    let bounds = plant.input_bounds();
    let (n, degree) = (2, 1);
    let d = dry_sample();
    for (name, transcription) in [
        ("tpwl-1-influent", Transcription::Sx),
        ("pod-tpwl-1-influent", Transcription::Sx),
        ("pod-tpwl-1-influent", Transcription::Mx),
    ] {
        let s = fit(name);
        let x0 = s.state_guess(&data().x[10]);
        let pred = PredictionModel::from(s.clone());
        let forms = Forms {
            disturbance: true,
            transcription,
            single_piece: LtiForm::Sparse,
            ..Forms::default()
        };
        let h = Horizon::build_with(&pred, n, TS, degree, &bounds, forms).unwrap();
        let slots = h.disturbance.clone().expect("slots");
        assert_eq!(slots.nd, 14);
        let model: Box<dyn DynPlant> = match s {
            Surrogate::Tpwl(m) => Box::new(m),
            Surrogate::PodTpwl(m) => Box::new(m),
            _ => unreachable!(),
        };
        let nx = model.nx();
        // w: u_0 = nominal inputs, Z_1 = x_0 + 1 % per state, the rest copies.
        let u0 = plant.nominal().u;
        let z1: Vec<f64> = x0.iter().map(|v| v * 1.01 + 1e-3).collect();
        let mut w = Vec::new();
        for _ in 0..n {
            w.extend(u0.iter().zip(&h.u_scale).map(|(u, s)| u / s));
            w.extend(z1.iter().zip(&h.state_scale).map(|(z, s)| z / s));
        }
        let mut p = x0.clone();
        for _ in &slots.times {
            p.extend(&d);
        }
        let (g, y) = eval(&h, &w, &p);
        let y0 = model.output_f64(&x0, &u0, &d).unwrap();
        let f1 = model.rhs_f64(&z1, &u0, &d).unwrap();
        for i in 0..y0.len() {
            assert!(
                (y[i] - y0[i]).abs() <= 1e-8 * y0[i].abs().max(1.0),
                "{name}: y_0[{i}] {} vs {}",
                y[i],
                y0[i]
            );
        }
        for i in 0..nx {
            let r = (z1[i] - x0[i] - TS * f1[i]) / h.state_scale[i];
            assert!(
                (g[i] - r).abs() <= 1e-8 * r.abs().max(1.0),
                "{name}: residual {i} {} vs {r}",
                g[i]
            );
        }
        // The nominal influent differs from the sample: the slots matter (the dynamics; the
        // outputs do not read the influent directly).
        let f_nom = model.rhs_f64(&z1, &u0, &model.nominal().d).unwrap();
        assert!(
            f1.iter()
                .zip(&f_nom)
                .any(|(a, b)| (a - b).abs() > 1e-3 * b.abs().max(1.0)),
            "{name}: the influent changes the dynamics"
        );
    }
}

/// The subspace and NN horizons with influent slots predict what the models predict in f64
/// on [u; d_c] rows: the LTI simulation from x_0, the NN's one-call prediction from its window.
#[test]
fn discrete_horizons_read_the_influent_slots() {
    let plant = Bsm1::exact();
    let bounds = plant.input_bounds();
    let n = 3;
    let d = dry_sample();
    // The NN inline: its outputs are then the network's equations of w and p.
    let forms = Forms {
        disturbance: true,
        nn: NnForm::Inline,
        ..Forms::default()
    };
    let u: Vec<Vec<f64>> = (0..n)
        .map(|k| vec![120.0 + 20.0 * k as f64, 20000.0 - 3000.0 * k as f64])
        .collect();
    // Slot k: the sample scaled by 1 + 0.05 k (every slot different).
    let slot = |k: usize| -> Vec<f64> { d.iter().map(|v| v * (1.0 + 0.05 * k as f64)).collect() };
    for name in ["subspace-influent", "nn-influent"] {
        let s = fit(name);
        let inf = s.influent_inputs().expect("influent inputs").clone();
        assert!(inf.channels.contains(&13), "Q0 varies in the data");
        assert!(!inf.channels.contains(&7), "S_O is zero in the file");
        let pred = PredictionModel::from(s.clone());
        let h = Horizon::build_with(&pred, n, TS, 1, &bounds, forms).unwrap();
        let slots = h.disturbance.clone().expect("slots");
        assert_eq!(slots.times.len(), n);
        let w: Vec<f64> = u
            .iter()
            .flat_map(|uk| uk.iter().zip(&h.u_scale).map(|(a, b)| a / b))
            .collect();
        let rows: Vec<Vec<f64>> = (0..n).map(|k| inf.extend(&u[k], &slot(k))).collect();
        let (own, expected) = match &s {
            Surrogate::Subspace(m) => {
                let x0: Vec<f64> = (0..m.model.lti.order()).map(|i| 0.1 * i as f64).collect();
                (x0.clone(), m.model.simulate(&x0, &rows))
            }
            Surrogate::Nn(m) => {
                let win = m.model.window;
                // Past window at the nominal point with the data's first outputs, then y_0.
                let y_past = &data().y[0];
                let u_past = inf.extend_nominal(&plant.nominal().u);
                let mut own = Vec::new();
                for _ in 0..win.n_past - 1 {
                    own.extend(&u_past);
                    own.extend(y_past);
                }
                own.extend(y_past);
                let mut feat = own[..own.len() - y_past.len()].to_vec();
                feat.extend(&rows[0]);
                feat.extend(y_past);
                for t in 1..win.n_future {
                    feat.extend(&rows[t.min(n - 1)]);
                }
                let out = m.model.predict(&feat);
                let ny = win.ny;
                let mut ys = vec![y_past.clone()];
                ys.extend((0..n).map(|t| out[t * ny..(t + 1) * ny].to_vec()));
                (own, ys)
            }
            _ => unreachable!(),
        };
        let mut p = own;
        for k in 0..n {
            p.extend(slot(k));
        }
        assert_eq!(p.len(), h.np);
        let (_, y) = eval(&h, &w, &p);
        let ny = plant.ny();
        for (k, e) in expected.iter().enumerate().take(n) {
            for i in 0..ny {
                let got = y[k * ny + i];
                assert!(
                    (got - e[i]).abs() <= 1e-8 * e[i].abs().max(1.0),
                    "{name}: y_{k}[{i}] {got} vs {}",
                    e[i]
                );
            }
        }
    }
}

/// Short closed loops on the dry-weather file: TPWL-1 and the subspace model with the
/// influent as an input (MPC, 2 steps, horizon 3) run without failures, and the forecast
/// enters the prediction: perfect and hold forecasts give different first moves from the same
/// state.
#[test]
fn short_closed_loops_on_the_dry_weather_file() {
    let plant = Bsm1::exact();
    let dry = Influent::named("dry").unwrap();
    let ss = study::steady_state("bsm1").unwrap();
    let cache = tempfile::tempdir().unwrap();
    for model in ["tpwl-1-influent", "subspace-influent"] {
        let run = |forecast: Forecast| {
            let mut s = study::setup_from(
                &plant,
                &dry,
                model,
                "mpc",
                Some(2),
                &ss,
                Some(data()),
                cache.path(),
                study::dynamic_influent_start(&plant),
                EstimatorKind::None,
                &settings(&plant),
            )
            .unwrap();
            s.options.horizon = 3;
            s.forecast = Some(forecast);
            closed_loop::run(s, |_, _, _| {}).unwrap()
        };
        let (perfect, hold) = (run(Forecast::Perfect), run(Forecast::Hold));
        assert_eq!(perfect.failures + hold.failures, 0, "{model}");
        let (a, b) = (&perfect.steps[0].u, &hold.steps[0].u);
        assert!(
            a.iter()
                .zip(b)
                .any(|(x, y)| (x - y).abs() > 1e-6 * y.abs().max(1.0)),
            "{model}: perfect {a:?} vs hold {b:?}"
        );
    }
}

/// The constant-influent data keep their spec (and so their hash and cache keys): the new
/// field is absent from the JSON when unused.
#[test]
fn constant_influent_specs_are_unchanged() {
    let plant = Bsm1::exact();
    let spec = DataSpec::study(&plant, false).unwrap();
    let json = serde_json::to_value(&spec).unwrap();
    assert!(json.get("influent").is_none(), "{json}");
    let varied = DataSpec::study_influent(&plant, false).unwrap();
    assert_ne!(varied.hash(), spec.hash());
    let val = DataSpec::study_influent(&plant, true).unwrap();
    assert_eq!(val.samples, 672, "the 14 days of the dry-weather file");
}

/// Bad input: a constant-influent surrogate with `--influent dry` and an influent-input model
/// on a plant without influent are one-line errors naming the fix, before any data are made.
#[test]
fn bad_influent_inputs_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (
            &[
                "solve",
                "--plant",
                "bsm1",
                "--model",
                "tpwl-1",
                "--controller",
                "mpc",
                "--influent",
                "dry",
            ],
            "use 'tpwl-1-influent'",
        ),
        (
            &[
                "identify",
                "--plant",
                "alkylation",
                "--model",
                "tpwl-3-influent",
            ],
            "bsm1 only",
        ),
        (
            &[
                "solve",
                "--plant",
                "bsm1",
                "--model",
                "original-influent",
                "--controller",
                "mpc",
            ],
            "use 'original'",
        ),
    ];
    for (args, needle) in cases {
        let out = mpc_compare()
            .args(args)
            .arg("--out-dir")
            .arg(dir.path())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(
        std::fs::read_dir(dir.path().join("data")).map_or(true, |mut d| d.next().is_none()),
        "no data made"
    );
}

/// The diagnostics' closed-loop-region error of the discrete-time influent-input models runs
/// them at the nominal influent: the subspace model's error equals the open-loop error measure
/// of its own simulation on [u; d_c,nominal] rows (computed here), the NN's is finite.
#[test]
fn closed_loop_region_error_takes_influent_input_models() {
    let plant = Bsm1::exact();
    let x0 = plant.nominal().x;
    let u: Vec<Vec<f64>> = (0..6)
        .map(|k| vec![100.0 + 10.0 * k as f64, 18000.0])
        .collect();
    for name in ["subspace-influent", "nn-influent"] {
        let s = fit(name);
        let e = mpc_compare::diagnose::closed_loop_error(&plant, &s, &x0, &u, TS).unwrap();
        assert!(e.is_finite(), "{name}: {e}");
        if let Surrogate::Subspace(m) = &s {
            let inf = m.influent.as_ref().unwrap();
            let rows: Vec<Vec<f64>> = u.iter().map(|r| inf.extend_nominal(r)).collect();
            let pred = m.model.simulate(&vec![0.0; m.model.lti.order()], &rows);
            let mut sim = models::simulate::Simulator::new(&plant, Default::default()).unwrap();
            let dist = models::simulate::ConstantDisturbance(plant.nominal().d);
            let mut x = x0.clone();
            let mut truth = Vec::new();
            for (k, uk) in u.iter().enumerate() {
                truth.push(plant.output_f64(&x, uk, &dist.0).unwrap());
                sim.advance(&mut x, uk, k as f64 * TS, (k + 1) as f64 * TS, &dist)
                    .unwrap();
            }
            let want = mpc_compare::pipeline::open_loop_error("bsm1", &pred, &truth, 0..u.len());
            assert!((e - want).abs() <= 1e-12 * want.max(1e-12), "{e} vs {want}");
        }
    }
}
