//! BSM1 closed loops on a dynamic influent: the original model's NLP takes the influent over
//! the horizon as parameters (`solve --influent`, `--forecast perfect|hold`), the PI strategy
//! through `solve --controller pi`, and the bad-input cases of both.
use models::bsm1::influent::Influent;
use models::bsm1::pi::{run_sampled, Bsm1Pi, PiParams};
use models::bsm1::{Bsm1, NX};
use models::integrator::OdeOptions;
use models::{DynPlant, PlantInfo};
use mpc_compare::nlp::horizon::{disturbance_slot_times, Forms, Horizon, PredictionModel};
use mpc_compare::sim::closed_loop::{self, ClosedLoopResult};
use mpc_compare::sim::forecast::Forecast;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::EstimatorKind;

const TS: f64 = 1.0 / 48.0;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn mpc_compare() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
}

/// The horizon with the influent as parameters evaluates the same residuals and outputs as the
/// built-in nominal influent when every slot holds the constant influent, and each collocation
/// residual uses its own slot: interval 0 of the degree-1 (implicit Euler) horizon is
/// (Z_1 - x_0 - ts f(Z_1, u_0, d(ts))) / scale, computed here from the plant's f directly.
#[test]
fn influent_parameters_enter_at_their_slot_times() {
    let (n, degree) = (3, 1);
    let plant = Bsm1::smooth();
    let bounds = plant.input_bounds();
    let model = || PredictionModel::Continuous {
        model: study::nlp_plant("bsm1").unwrap(),
        bounded: true,
    };
    let built_in = Horizon::build(&model(), n, TS, degree, &bounds).unwrap();
    let forms = Forms {
        disturbance: true,
        ..Forms::default()
    };
    let param = Horizon::build_with(&model(), n, TS, degree, &bounds, forms).unwrap();
    let slots = param.disturbance.clone().expect("influent slots");
    assert_eq!(slots.nd, 14);
    assert_eq!(slots.times, disturbance_slot_times(n, TS, degree));
    assert_eq!(slots.times, vec![0.0, TS, 2.0 * TS, 3.0 * TS]);
    assert_eq!(param.np, NX + 14 * 4);
    assert!(built_in.disturbance.is_none() && built_in.np == NX);
    let x0 = study::closed_loop_start(&plant);
    let u = [60.0, 20000.0];
    let w = param.simulated_guess(&plant, &x0, &u, TS, degree).unwrap();
    let eval = |h: &Horizon, p: &[f64]| h.expr.function().unwrap().eval(&[&w, p]).unwrap();
    // Constant influent in every slot: the built-in horizon's values.
    let nominal = plant.nominal().d;
    let mut p_const = x0.clone();
    for _ in 0..slots.times.len() {
        p_const.extend_from_slice(&nominal);
    }
    let (a, b) = (eval(&built_in, &x0), eval(&param, &p_const));
    for (va, vb) in a.iter().flatten().zip(b.iter().flatten()) {
        assert!((va - vb).abs() <= 1e-9 * va.abs().max(1.0), "{va} vs {vb}");
    }
    // The dry-weather influent: interval 0 uses slot 1 (t = ts).
    let dry = Influent::named("dry").unwrap();
    let p_dry = {
        let mut p = x0.clone();
        p.extend(Forecast::Perfect.values(&dry, 0.0, &slots));
        p
    };
    let g = eval(&param, &p_dry).remove(0);
    let z1: Vec<f64> = (0..NX).map(|i| w[2 + i] * param.state_scale[i]).collect();
    let f = plant.rhs_f64(&z1, &u, &dry.at(TS)).unwrap();
    let mut worst = 0.0f64;
    for i in 0..NX {
        let hand = (z1[i] - x0[i] - TS * f[i]) / param.state_scale[i];
        worst = worst.max((g[i] - hand).abs() / hand.abs().max(1e-6));
    }
    assert!(
        worst < 1e-8,
        "interval-0 residual off by {worst} (relative)"
    );
    // The flow at t = ts differs from t = 0, so using the wrong slot would show.
    assert!(rel(dry.at(TS)[13], dry.at(0.0)[13]) > 1e-3);
}

fn dry_empc(forecast: Forecast, steps: usize) -> ClosedLoopResult {
    let plant = Bsm1::exact();
    let dry = Influent::named("dry").unwrap();
    let ss = study::steady_state("bsm1").unwrap();
    let dir = std::env::temp_dir().join("mpc-compare-bsm1-influent-test");
    let mut s = study::setup_from(
        &plant,
        &dry,
        "original",
        "empc",
        Some(steps),
        &ss,
        None,
        &dir,
        study::dynamic_influent_start(&plant),
        EstimatorKind::None,
        &mpc_compare::surrogate::StudySettings::for_plant(&plant).unwrap(),
    )
    .unwrap();
    s.forecast = Some(forecast);
    closed_loop::run(s, |_, _, _| {}).unwrap()
}

/// Dry weather from midnight, 4 steps: the perfect forecast sees the night's falling load over
/// the 5-h horizon, the hold forecast keeps the midnight influent (the file's highest of the
/// next 5 h), so the first NLP optimum predicts a lower economic cost with the perfect
/// forecast: lower by more than 2 % (measured 202842 against 213969, -5.2 %, with
/// `solve --influent dry --forecast perfect|hold --steps 6`).
#[test]
fn dry_weather_perfect_and_hold_forecasts_differ() {
    let dry = Influent::named("dry").unwrap();
    // The reason, from the file: the flow over the first horizon (10 steps) falls below its
    // value at midnight.
    let q: Vec<f64> = (0..=10).map(|k| dry.at(k as f64 * TS)[13]).collect();
    assert!(q[1..].iter().all(|&v| v < q[0]), "flows {q:?}");
    let perfect = dry_empc(Forecast::Perfect, 4);
    let hold = dry_empc(Forecast::Hold, 4);
    let (op, oh) = (
        perfect.steps[0].outcome.objective,
        hold.steps[0].outcome.objective,
    );
    eprintln!("first NLP optimum: perfect {op:.1}, hold {oh:.1}");
    assert!(!perfect.steps[0].outcome.fallback && !hold.steps[0].outcome.fallback);
    assert!(op < 0.98 * oh, "perfect {op} against hold {oh}");
    assert_eq!(perfect.steps.len(), 4);
}

/// Dry weather from midnight with the perfect forecast, 8 steps (4 h): the original model's
/// EMPC converges on every step. With the constant-influent NLP's flux width of the smooth
/// settler (1 g/(m^2 d)) step 5 stopped at the iteration limit and fell back, as did every step
/// to 17 (`solve --influent dry --steps 24`, docs/performance.md P28 and P32): its square
/// collocation system with the inputs fixed stalled at 7.7e-3 in the TSS balance of layers
/// 7-8, which sit on the kink of min(J_i, J_{i+1}). Measured with the forecast variant
/// (`SettlerSmoothing::forecast`, 1000 g/(m^2 d)): 53 iterations for the cold step 0, 4-7 for
/// the warm steps 1-7.
#[test]
fn dry_weather_perfect_forecast_converges_through_the_first_night() {
    let run = dry_empc(Forecast::Perfect, 8);
    assert_eq!(run.steps.len(), 8);
    for s in &run.steps {
        let o = &s.outcome;
        assert!(!o.fallback, "step {}: fallback ({})", s.k, o.status);
        let limit = if s.k == 0 { 150 } else { 30 };
        assert!(
            o.iterations <= limit,
            "step {}: {} iterations (limit {limit})",
            s.k,
            o.iterations
        );
    }
}

/// `solve --controller pi` against the library's PI closed loop from the same start (the
/// nominal steady state with the loops at the default inputs) on dry weather, 8 steps: the
/// same accumulated l_e to 1e-9; and against the sampled PI route (forward-Euler integrators,
/// 15-s period, an independent discretisation of the same law) within 0.1 %.
#[test]
fn solve_controller_pi_matches_the_library_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pi.json");
    let o = mpc_compare()
        .args([
            "solve",
            "--plant",
            "bsm1",
            "--controller",
            "pi",
            "--influent",
            "dry",
            "--steps",
            "8",
            "--out-dir",
        ])
        .arg(dir.path())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let cli = doc["result"]["accumulated_objective"].as_f64().unwrap();
    assert_eq!(doc["influent"]["name"], "dry");
    assert_eq!(doc["result"]["steps"].as_array().unwrap().len(), 8);
    let plant = Bsm1::exact();
    let dry = Influent::named("dry").unwrap();
    let x0 = study::dynamic_influent_start(&plant);
    let lib = mpc_compare::sim::pi::run(&PiParams::benchmark(), &plant, &dry, &x0, TS, 8).unwrap();
    assert!(
        rel(cli, lib.accumulated_objective) < 1e-9,
        "{cli} vs {}",
        lib.accumulated_objective
    );
    let pi = Bsm1Pi::new(PiParams::benchmark());
    let z0 = pi.extend_state(&x0, [models::bsm1::KLA5_DEFAULT, models::bsm1::QA_DEFAULT]);
    let h = 15.0 / 86400.0;
    let sampled = run_sampled(
        &PiParams::benchmark(),
        &z0,
        &dry,
        0.0,
        8.0 * TS,
        h,
        TS,
        OdeOptions::default(),
    )
    .unwrap();
    let second: f64 = (0..8)
        .map(|k| {
            let y = &sampled.y[k];
            plant
                .stage_cost_f64(&y[..models::bsm1::NY], &y[models::bsm1::NY..])
                .unwrap()
        })
        .sum();
    assert!(rel(cli, second) < 1e-3, "{cli} vs sampled {second}");
    let eq = doc["assessment"]["performance"]["eq"].as_f64().unwrap();
    assert!(eq > 0.0);
}

/// Bad influent input on `solve`: one stderr line, a non-zero exit, no result file.
#[test]
fn solve_influent_bad_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cols = dir.path().join("cols.csv");
    std::fs::write(&cols, "0 1 2 3\n0.5 1 2 3\n").unwrap();
    let nonfinite = dir.path().join("nan.csv");
    let row =
        |t: f64, q: &str| format!("{t} 30 69.5 51.2 202.32 28.17 0 0 0 0 31.56 6.95 10.59 7 {q}\n");
    std::fs::write(&nonfinite, row(0.0, "18446") + &row(0.5, "NaN")).unwrap();
    let short = dir.path().join("short.csv");
    std::fs::write(&short, row(0.0, "18446") + &row(0.05, "18446")).unwrap();
    let out = dir.path().join("run.json");
    let p = |x: &std::path::Path| x.display().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--influent".into(), "storm".into()],
            "storm-weather file is not shipped",
        ),
        (
            vec!["--influent".into(), "monsoon".into()],
            "cannot read influent file",
        ),
        (vec!["--influent".into(), p(&cols)], "columns"),
        (vec!["--influent".into(), p(&nonfinite)], "non-finite"),
        (
            vec!["--influent".into(), p(&short), "--steps".into(), "8".into()],
            "shorter than the run",
        ),
        (
            vec![
                "--influent".into(),
                "dry".into(),
                "--steps".into(),
                "700".into(),
            ],
            "shorter than the run",
        ),
        (
            vec!["--forecast".into(), "hold".into()],
            "--forecast applies to a dynamic influent",
        ),
        (
            vec![
                "--influent".into(),
                "dry".into(),
                "--forecast".into(),
                "oracle".into(),
            ],
            "unknown --forecast 'oracle'",
        ),
        (
            vec!["--pi-sensors".into(), "benchmark".into()],
            "apply to --controller pi only",
        ),
    ];
    for (extra, want) in cases {
        for ctrl in ["empc", "pi"] {
            if want.contains("--controller pi only") && ctrl == "pi" {
                continue;
            }
            let o = mpc_compare()
                .args([
                    "solve",
                    "--plant",
                    "bsm1",
                    "--controller",
                    ctrl,
                    "--out-dir",
                ])
                .arg(dir.path().join("cache"))
                .args(&extra)
                .arg("--out")
                .arg(&out)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{ctrl} {extra:?} succeeded");
            assert!(err.contains(want), "{ctrl} {extra:?}: {err}");
            assert_eq!(err.trim().lines().count(), 1, "{ctrl} {extra:?}: {err}");
            assert!(!out.exists(), "{ctrl} {extra:?} wrote {}", out.display());
        }
    }
    // The PI strategy is BSM1's; its options are checked.
    for (args, want) in [
        (
            vec!["--plant", "alkylation", "--controller", "pi"],
            "--controller pi applies to --plant bsm1 only",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--controller",
                "pi",
                "--pi-sensors",
                "perfect",
            ],
            "unknown --pi-sensors 'perfect'",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--controller",
                "pi",
                "--pi-kla-max",
                "inf",
            ],
            "--pi-kla-max must be positive",
        ),
        (
            vec![
                "--plant",
                "bsm1",
                "--controller",
                "pi",
                "--model",
                "subspace",
            ],
            "uses no prediction model",
        ),
    ] {
        let o = mpc_compare()
            .arg("solve")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!out.exists());
    }
}

/// `reproduce`'s BSM1 options: an unknown `--dry-weather` value and a reference that is missing
/// or of another model are one-line errors before the output directory is created.
#[test]
fn reproduce_bsm1_options_bad_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("repro");
    let other = dir.path().join("other.json");
    std::fs::write(
        &other,
        r#"{"plant": "bsm1", "model": "nn", "controller": "empc", "horizon": 10, "result": {"steps": [], "accumulated_objective": 1.0}}"#,
    )
    .unwrap();
    let missing = dir.path().join("missing.json");
    for (args, want) in [
        (
            vec!["--dry-weather".to_string(), "maybe".into()],
            "unknown --dry-weather 'maybe'",
        ),
        (
            vec![
                "--bsm1-reference".to_string(),
                missing.display().to_string(),
            ],
            "cannot read the reference",
        ),
        (
            vec!["--bsm1-reference".to_string(), other.display().to_string()],
            "must be a bsm1 original-model empc run",
        ),
    ] {
        let o = mpc_compare()
            .args(["reproduce", "--plant", "bsm1", "--quick", "--out"])
            .arg(&out)
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} created {}", out.display());
    }
}
