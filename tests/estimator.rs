//! Offset-free estimation (`--estimator output-disturbance`): every model family's tracking MPC
//! on the alkylation plant reaches the set-point, the BSM1 filter's prediction matches the
//! plant, and an unknown estimator name is a one-line error.
use models::simulate::ConstantDisturbance;
use models::{Alkylation, DynPlant, PlantInfo};
use mpc_compare::sim::closed_loop;
use mpc_compare::study;
use mpc_compare::surrogate::disturbance::EstimatorKind;

/// Relative deviation of the tracked outputs from their set-points at the plant state after
/// the last step.
fn final_offset(
    plant: &dyn DynPlant,
    res: &closed_loop::ClosedLoopResult,
    outputs: &[usize],
    y_sp: &[f64],
) -> f64 {
    let x = res.x.last().unwrap();
    let u = &res.steps.last().unwrap().u;
    let y = plant.output_f64(x, u, &plant.nominal().d).unwrap();
    outputs
        .iter()
        .zip(y_sp)
        .map(|(&i, s)| ((y[i] - s) / s).abs())
        .fold(0.0, f64::max)
}

/// Alkylation tracking MPC over 10 steps (20 min) from the study's start (8 % away): with the
/// output-disturbance estimator every model's C_C4 is within 1e-3 of the set-point 5526 at
/// the end (the brief's bound). The relative deviations measured 2026-12-17 at step 10
/// (`mpc-compare solve --plant alkylation --controller mpc --steps 10 --estimator
/// output-disturbance --model M`) are below 5e-4 for every model but the subspace one, 8.4e-4
/// since its filter's q_d is 1e-4 (4.9e-4 with the former q_d = 1; the NN's 1.7e-4 with its
/// per-step disturbance, 2.4e-4 with one d; measured 2026-12-18 with `cargo run --release
/// --example offset_rows -- CACHE --plant alkylation --models subspace,nn --rows mpc`,
/// docs/performance.md P61).
#[test]
fn alkylation_tracking_offsets_vanish_with_the_output_disturbance() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(plant.nominal().d);
    let cache = tempfile::tempdir().unwrap();
    let spec = mpc_compare::data::DataSpec::study(&plant, false).unwrap();
    let (train, _) =
        mpc_compare::pipeline::ensure_data(&plant, &dist, &spec, cache.path(), false, |_, _| {})
            .unwrap();
    let ss = study::steady_state("alkylation").unwrap();
    let mut failures = vec![];
    for model in [
        "original",
        "tpwl-3",
        "tpwl-5",
        "pod-tpwl-3",
        "pod-tpwl-5",
        "subspace",
        "nn",
    ] {
        let s = study::setup_with_estimator(
            &plant,
            &dist,
            model,
            "mpc",
            Some(10),
            &ss,
            Some(&train),
            cache.path(),
            EstimatorKind::OutputDisturbance,
        )
        .unwrap();
        assert!(s.target.is_some() && s.options.disturbance.is_some());
        let res = closed_loop::run(s, |_, _, _| {}).unwrap();
        assert_eq!(res.failures, 0, "{model}");
        // Every step records its disturbance estimate (the NN one per predicted step, d_1..d_15)
        // and its input target.
        let nd = if model == "nn" { 15 } else { 1 };
        assert!(res
            .steps
            .iter()
            .all(|r| r.disturbance.as_ref().is_some_and(|d| d.len() == nd)
                && r.target.as_ref().is_some_and(|t| t.len() == 7)));
        let off = final_offset(&plant, &res, &[0], &[ss.y[0]]);
        eprintln!("{model}: offset {off:.2e}");
        if off >= 1e-3 {
            failures.push(format!("{model}: {off:.2e}"));
        }
    }
    assert!(failures.is_empty(), "offsets >= 1e-3: {failures:?}");
}

/// The estimator kind is recorded by name and an unknown one is refused in one line, naming
/// the valid choices.
#[test]
fn unknown_estimator_is_a_one_line_error() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
        .args([
            "solve",
            "--plant",
            "alkylation",
            "--controller",
            "mpc",
            "--estimator",
            "luenberger",
        ])
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(
        lines,
        ["error: unknown estimator 'luenberger'; valid estimators: none, output-disturbance"],
        "{err}"
    );
}

/// BSM1 tracking MPC of XS_1, XS_2 over 10 steps (5 h; the loop is kept short for CI, and the
/// plant is far from settled after it: the original model's own deviation is 3.9e-3 at step
/// 10). TPWL-1 with the output disturbance ends within 2e-2 of the set-points, without it
/// 0.149 below them (measured 2026-12-17 at step 10: 0.0126 and 0.149 with `mpc-compare solve --plant
/// bsm1 --model tpwl-1 --controller mpc --steps 10 --estimator output-disturbance|none`), with
/// TPWL-1 identified on the `--excitation wide` data, the data of that measurement.
#[test]
fn bsm1_tpwl_tracking_deviation_shrinks_with_the_output_disturbance() {
    let plant = models::Bsm1::exact();
    let dist = ConstantDisturbance(plant.nominal().d);
    let cache = tempfile::tempdir().unwrap();
    let wide = mpc_compare::data::Excitation::Wide;
    let spec = mpc_compare::data::DataSpec::study_with(&plant, false, wide).unwrap();
    let (train, _) =
        mpc_compare::pipeline::ensure_data(&plant, &dist, &spec, cache.path(), false, |_, _| {})
            .unwrap();
    let ss = study::steady_state("bsm1").unwrap();
    let tracked = [
        models::bsm1::out::REACTOR_XS,
        models::bsm1::out::REACTOR_XS + 1,
    ];
    let y_sp = [ss.y[tracked[0]], ss.y[tracked[1]]];
    let mut offsets = vec![];
    for kind in [EstimatorKind::None, EstimatorKind::OutputDisturbance] {
        let s = study::setup_with_estimator(
            &plant,
            &dist,
            "tpwl-1",
            "mpc",
            Some(10),
            &ss,
            Some(&train),
            cache.path(),
            kind,
        )
        .unwrap();
        let res = closed_loop::run(s, |_, _, _| {}).unwrap();
        assert_eq!(res.failures, 0);
        offsets.push(final_offset(&plant, &res, &tracked, &y_sp));
    }
    assert!(offsets[0] > 0.1, "without the estimator: {}", offsets[0]);
    assert!(
        offsets[1] < 2e-2,
        "with the output disturbance: {}",
        offsets[1]
    );
}

/// `--estimator-start`: an unknown start and the at-rest start without the output-disturbance
/// estimator are one-line errors (non-zero exit) before any data are generated.
#[test]
fn bad_estimator_start_is_a_one_line_error() {
    let cases: [(&[&str], &str); 2] = [
        (
            &[
                "--estimator",
                "output-disturbance",
                "--estimator-start",
                "settled",
            ],
            "unknown estimator start 'settled'; valid estimator starts: model, rest",
        ),
        (
            &["--estimator-start", "rest"],
            "--estimator-start rest needs --estimator output-disturbance",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (args, want) in cases {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
            .args([
                "solve",
                "--plant",
                "alkylation",
                "--controller",
                "mpc",
                "--out-dir",
            ])
            .arg(dir.path())
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}
