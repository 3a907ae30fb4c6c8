//! The data sets' excitation (`--excitation wide|paper|paper:A`): the signals stay in their
//! documented bands, the data sets made before the option keep their hashes, and a
//! linearisation's open-loop error shrinks with the amplitude.
use models::{DynPlant, PlantInfo};
use mpc_compare::data::{signals::Signal, DataSet, DataSpec, Excitation};

/// Column `j` of the signal of `spec`, `n` samples.
fn column(spec: &DataSpec, n: usize, j: usize) -> Vec<f64> {
    spec.signal
        .generate(n, spec.seed)
        .iter()
        .map(|r| r[j])
        .collect()
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        })
}

#[test]
fn wide_data_keep_the_hashes_they_had_before_the_option() {
    // The hashes of the study's data specs as written by the code before `--excitation`
    // existed (the cache file names `bsm1-train-376d86065fc4024f.json`,
    // `bsm1-validation-af5d5399856f2b07.json`, `alkylation-train-e82ef6ccc425454a.json`, `alkylation-validation-198bc06470fb2c2c.json`, made with that code
    // on 2026-12-17).
    let bsm1 = models::Bsm1::exact();
    let wide = |p: &dyn DynPlant, v| DataSpec::study_with(p, v, Excitation::Wide).unwrap().hash();
    assert_eq!(wide(&bsm1, false), "376d86065fc4024f");
    assert_eq!(wide(&bsm1, true), "af5d5399856f2b07");
    // Alkylation: its default is `wide`, so its data and surrogates do not move.
    let alk = models::Alkylation;
    assert_eq!(Excitation::study("alkylation"), Excitation::Wide);
    assert_eq!(
        DataSpec::study(&alk, false).unwrap().hash(),
        ALKYLATION_TRAIN
    );
    assert_eq!(
        DataSpec::study(&alk, true).unwrap().hash(),
        ALKYLATION_VALIDATION
    );
    assert_eq!(wide(&alk, false), ALKYLATION_TRAIN);
    // `wide` is absent from the spec's JSON; `paper` is recorded.
    let text =
        serde_json::to_string(&DataSpec::study_with(&bsm1, false, Excitation::Wide).unwrap())
            .unwrap();
    assert!(!text.contains("excitation"), "{text}");
    let paper = DataSpec::study(&bsm1, false).unwrap();
    let text = serde_json::to_string(&paper).unwrap();
    assert!(
        text.contains(r#""excitation":{"kind":"paper","amplitude":0.1}"#),
        "{text}"
    );
    assert_ne!(paper.hash(), wide(&bsm1, false));
}

/// Hashes of the alkylation study specs made before `--excitation` existed (see above).
const ALKYLATION_TRAIN: &str = "e82ef6ccc425454a";
const ALKYLATION_VALIDATION: &str = "198bc06470fb2c2c";

#[test]
fn bsm1_paper_signal_stays_around_the_nominal_input() {
    // paper:0.1 around u_n = (84, 55338): PRBS levels u_n +- 0.1 (240, 92230) = (60, 108) and
    // (46115, 64561), plus steps of up to 0.1 x the PRBS range (4.8 and 1844.6).
    let bsm1 = models::Bsm1::exact();
    for validation in [false, true] {
        let spec = DataSpec::study(&bsm1, validation).unwrap();
        assert_eq!(
            spec.excitation,
            Excitation::Paper {
                amplitude: Excitation::BSM1_PAPER_AMPLITUDE
            }
        );
        assert_eq!(spec.seed, if validation { 2 } else { 1 });
        let Signal::PrbsWithSteps(s) = &spec.signal else {
            panic!("bsm1 data are a PRBS with steps")
        };
        assert_eq!(s.lo, [60.0, 46115.0]);
        assert_eq!(s.hi, [108.0, 64561.0]);
        for (j, (lo, hi, step)) in [(60.0, 108.0, 4.8), (46115.0, 64561.0, 1844.6)]
            .into_iter()
            .enumerate()
        {
            let (a, b) = min_max(&column(&spec, spec.samples, j));
            assert!(
                a >= lo - step - 1e-9 && b <= hi + step + 1e-9,
                "{j}: {a} {b}"
            );
            // Both levels are visited, the steps move the signal off them.
            assert!(a < lo && b > hi, "{j}: {a} {b}");
        }
    }
}

#[test]
fn paper_amplitude_is_clipped_to_the_input_box() {
    // paper:0.5 on BSM1: KLa5 84 +- 120 -> [0, 204], Qa 55338 +- 46115 -> [9223, 92230].
    let bsm1 = models::Bsm1::exact();
    let e = Excitation::parse("paper:0.5", "bsm1").unwrap();
    let spec = DataSpec::study_with(&bsm1, false, e).unwrap();
    let Signal::PrbsWithSteps(s) = &spec.signal else {
        panic!("bsm1 data are a PRBS with steps")
    };
    assert_eq!(s.lo, [0.0, 9223.0]);
    assert_eq!(s.hi, [204.0, 92230.0]);
    let (lo, hi) = bsm1.input_bounds();
    for j in 0..2 {
        let (a, b) = min_max(&column(&spec, spec.samples, j));
        assert!(a >= lo[j] && b <= hi[j], "{j}: {a} {b}");
        assert!(a == lo[j] || b == hi[j], "{j}: the box clips: {a} {b}");
    }
}

#[test]
fn alkylation_amplitude_narrows_its_five_levels() {
    // paper:0.25 around u_n = 0 on the box [-1, 1]: levels within +-0.5, 5 equally spaced.
    let alk = models::Alkylation;
    assert_eq!(
        Excitation::parse("paper", "alkylation").unwrap(),
        Excitation::Wide
    );
    let e = Excitation::parse("paper:0.25", "alkylation").unwrap();
    let spec = DataSpec::study_with(&alk, true, e).unwrap();
    assert_eq!(spec.seed, 2);
    for j in 0..7 {
        for v in column(&spec, 2000, j) {
            assert!([-0.5, -0.25, 0.0, 0.25, 0.5].contains(&v), "{j}: {v}");
        }
    }
    // The same family and holds as the wide signal: with amplitude 0.5 it is the wide signal.
    let half = DataSpec::study_with(&alk, false, Excitation::Paper { amplitude: 0.5 }).unwrap();
    let wide = DataSpec::study(&alk, false).unwrap();
    assert_eq!(half.signal, wide.signal);
    assert_ne!(
        half.hash(),
        wide.hash(),
        "the excitation is part of the key"
    );
}

#[test]
fn excitation_names_parse_and_bad_ones_are_refused() {
    assert_eq!(Excitation::parse("wide", "bsm1").unwrap(), Excitation::Wide);
    assert_eq!(
        Excitation::parse("paper", "bsm1").unwrap(),
        Excitation::Paper { amplitude: 0.1 }
    );
    assert_eq!(
        Excitation::for_plant(None, "bsm1").unwrap(),
        Excitation::Paper { amplitude: 0.1 }
    );
    let e = Excitation::parse("paper:0.25", "bsm1").unwrap();
    assert_eq!(Excitation::parse(&e.label(), "bsm1").unwrap(), e);
    for bad in ["paper:0", "paper:-0.1", "paper:1.5", "paper:x", "paper:nan"] {
        let msg = Excitation::parse(bad, "bsm1").unwrap_err().to_string();
        assert!(msg.contains("0 < A <= 1"), "{bad}: {msg}");
    }
    let msg = Excitation::parse("narrow", "bsm1").unwrap_err().to_string();
    assert_eq!(
        msg,
        "unknown excitation 'narrow' (valid: wide, paper or paper:A (0 < A <= 1))"
    );
}

#[test]
fn influent_data_take_the_excitation_and_keep_their_influent() {
    let bsm1 = models::Bsm1::exact();
    // By default they keep the wide inputs they were measured with (performance.md P50).
    let default = mpc_compare::pipeline::training_spec_for(&bsm1, "nn-influent", 1).unwrap();
    assert_eq!(default.excitation, Excitation::INFLUENT_DEFAULT);
    assert_eq!(default.excitation, Excitation::Wide);
    let e = Excitation::Paper { amplitude: 0.2 };
    let spec = mpc_compare::pipeline::training_spec_for(&bsm1, "subspace-influent", 3)
        .unwrap()
        .with_excitation(&bsm1, e)
        .unwrap();
    assert_eq!(spec.seed, 3);
    assert!(spec.influent.is_some());
    assert_eq!(spec.excitation, e);
    assert_eq!(
        spec.signal,
        DataSpec::study_with(&bsm1, false, e).unwrap().signal
    );
}

/// Range-scaled open-loop error of TPWL-1 (one linearisation at the nominal point) on `n`
/// samples of validation data, identified on `n` samples of training data, at `excitation`.
fn tpwl1_error(excitation: Excitation, n: usize, dir: &std::path::Path) -> f64 {
    let bsm1 = models::Bsm1::exact();
    let dist = models::simulate::ConstantDisturbance(bsm1.nominal().d);
    let data = |validation| {
        let mut spec = DataSpec::study_with(&bsm1, validation, excitation).unwrap();
        spec.samples = n;
        DataSet::generate(&bsm1, &dist, &spec, |_, _| {}).unwrap()
    };
    let (train, val) = (data(false), data(true));
    let (s, _, _) =
        mpc_compare::pipeline::ensure_surrogate(&bsm1, &train, "tpwl-1", dir, false, |_| {})
            .unwrap();
    let pred = s.predict_open_loop(&val).unwrap();
    mpc_compare::pipeline::open_loop_error("bsm1", &pred, &val.y, 0..n)
}

#[test]
fn linearisation_error_shrinks_with_the_amplitude() {
    // A linearisation's error is second order in the excursion from its point, so its
    // range-scaled error (error / excursion) falls roughly in proportion to the amplitude:
    // three days of data at +-5 % against +-30 % of the input range around the nominal input.
    let dir = tempfile::tempdir().unwrap();
    let small = tpwl1_error(Excitation::Paper { amplitude: 0.05 }, 144, dir.path());
    let large = tpwl1_error(Excitation::Paper { amplitude: 0.3 }, 144, dir.path());
    assert!(small.is_finite() && large.is_finite(), "{small} {large}");
    assert!(small < 0.6 * large, "+-5 %: {small}, +-30 %: {large}");
}

#[test]
fn bad_excitation_is_a_one_line_error_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let refused = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
            .args(args)
            .env("OMP_NUM_THREADS", "1")
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{err}");
        lines[0].to_string()
    };
    let line = refused(&[
        "open-loop",
        "--plant",
        "bsm1",
        "--excitation",
        "narrow",
        "--out-dir",
        out,
    ]);
    assert_eq!(
        line,
        "error: --excitation: unknown excitation 'narrow' (valid: wide, paper or paper:A (0 < A <= 1))"
    );
    let line = refused(&[
        "identify",
        "--plant",
        "alkylation",
        "--model",
        "nn",
        "--excitation",
        "paper:2",
        "--out-dir",
        out,
    ]);
    assert!(
        line.starts_with("error: --excitation: excitation 'paper:2': the amplitude"),
        "{line}"
    );
    let line = refused(&[
        "reproduce",
        "--quick",
        "--excitation",
        "paper:0",
        "--out",
        out,
    ]);
    assert!(line.contains("0 < A <= 1"), "{line}");
    let line = refused(&[
        "solve",
        "--plant",
        "bsm1",
        "--model",
        "original",
        "--controller",
        "mpc",
        "--excitation",
        "wide",
        "--out-dir",
        out,
    ]);
    assert!(
        line.contains("--excitation apply to surrogate models only"),
        "{line}"
    );
    // Nothing was simulated.
    assert!(!dir.path().join("data").exists());
}
