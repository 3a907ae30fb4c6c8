//! Economic-consistency diagnostics (`mpc-compare diagnose`) on the alkylation plant.
use models::simulate::ConstantDisturbance;
use models::{Alkylation, PlantInfo};
use mpc_compare::diagnose::{self, PlantReference};
use mpc_compare::nlp::horizon::PredictionModel;
use mpc_compare::study;

/// Cross-check: the plant diagnosed as its own model has the plant's gains (sign agreement 1,
/// scaled gain error at round-off of the steady-state solves) and no regret; the plant's
/// economic optimum is the study's (y_s = 5526, uQ5 = -0.86, STUDY.md).
#[test]
fn the_plant_diagnosed_as_its_own_model_has_no_regret() {
    let plant = Alkylation;
    let mut reference = PlantReference::new(&plant).unwrap();
    let u = &reference.optimum.u;
    assert!((u[4] + 0.8624).abs() < 1e-3, "{u:?}");
    assert!((reference.optimum.y[0] - 5526.0).abs() < 1.0);
    let model = PredictionModel::Continuous {
        model: study::nlp_plant("alkylation").unwrap(),
        bounded: true,
    };
    let d = diagnose::diagnose(
        "original",
        &model,
        &plant.nominal().x,
        &plant,
        &mut reference,
    )
    .unwrap();
    assert_eq!(d.sign_agreement_optimum, 1.0);
    assert_eq!(d.sign_agreement_nominal, 1.0);
    assert!(d.gain_error_optimum < 1e-6, "{}", d.gain_error_optimum);
    assert!(d.regret.abs() < 1e-8, "{}", d.regret);
}

/// The measured explanation of the alkylation subspace EMPC row (it holds uQ5 at +1): the
/// identified LTI model's steady-state map is affine, so its economic optimum is a vertex of
/// the input box, and its gain dC_C4/duQ5 at the plant's optimum (126, measured 2026-12-17
/// with `mpc-compare diagnose --plant alkylation`) exceeds the plant's (103), the marginal gain
/// at which the plant's interior optimum uQ5 = -0.86 balances the heat cost: u*_M has uQ5 = +1
/// and the plant loses 35 % of its optimal stage cost there. Tolerances: the gains to 5 %, the
/// regret between 0.3 and 0.4.
#[test]
fn subspace_economic_optimum_holds_q5_at_its_upper_bound() {
    let plant = Alkylation;
    let dist = ConstantDisturbance(plant.nominal().d);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let (s, _, _) = mpc_compare::pipeline::ensure_surrogate(
        &plant,
        &train,
        "subspace",
        cache.path(),
        false,
        |_| {},
    )
    .unwrap();
    let mut reference = PlantReference::new(&plant).unwrap();
    let model = PredictionModel::from(s.clone());
    let d = diagnose::diagnose(
        "subspace",
        &model,
        &s.state_guess(&[]),
        &plant,
        &mut reference,
    )
    .unwrap();
    assert!(
        (d.model_optimum.u[4] - 1.0).abs() < 1e-6,
        "{:?}",
        d.model_optimum.u
    );
    let (gm, gp) = (d.gain_optimum[0][4], d.plant_gain_optimum[0][4]);
    assert!((gm / 126.2 - 1.0).abs() < 0.05, "model gain {gm}");
    assert!((gp / 103.15 - 1.0).abs() < 0.05, "plant gain {gp}");
    assert!(d.regret > 0.3 && d.regret < 0.4, "regret {}", d.regret);
}

/// The identification choice that moves the alkylation subspace model's economic optimum:
/// B and D by least squares on the simulated output error (`--subspace-bd output-error`)
/// lower its gain dC_C4/duQ5 from 126.2 to 101.6, below the plant's break-even 103.15 at u*,
/// so u*_M has uQ5 = -1 and the regret falls from 0.353 to 0.0016 (measured 2026-12-17 with
/// `cargo run --release --example subspace_search`; docs/diagnostics.md). Tolerances: the gain
/// to 0.5 (its distance to the break-even is 1.5), the regret below 0.01. The choice is
/// recorded in the surrogate file and its cache key; the default settings serialise without
/// it, so the study's cache keys are those of earlier versions.
#[test]
fn output_error_b_and_d_lower_the_subspace_q5_gain_below_the_break_even() {
    use mpc_compare::surrogate::subspace::BdEstimate;
    use mpc_compare::surrogate::{StudySettings, Surrogate};
    let plant = Alkylation;
    let dist = ConstantDisturbance(plant.nominal().d);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let study = StudySettings::for_plant(&plant).unwrap();
    assert!(!serde_json::to_string(&study)
        .unwrap()
        .contains("subspace_id"));
    let mut settings = study.clone();
    settings.subspace_id.bd = BdEstimate::OutputError;
    let (s, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
        &plant,
        &train,
        "subspace",
        &settings,
        cache.path(),
        false,
        |_| {},
    )
    .unwrap();
    let path =
        mpc_compare::pipeline::surrogate_path(cache.path(), &plant, "subspace", &train, &settings)
            .unwrap();
    let study_path =
        mpc_compare::pipeline::surrogate_path(cache.path(), &plant, "subspace", &train, &study)
            .unwrap();
    assert_ne!(path, study_path);
    let file = std::fs::read_to_string(&path).unwrap();
    assert!(
        file.contains("\"output-error\""),
        "the choice is not in the file"
    );
    let Surrogate::Subspace(m) = &s else {
        panic!("not a subspace model")
    };
    assert_eq!(m.model.id_options.bd, BdEstimate::OutputError);
    let mut reference = PlantReference::new(&plant).unwrap();
    let model = PredictionModel::from(s.clone());
    let d = diagnose::diagnose(
        "subspace",
        &model,
        &s.state_guess(&[]),
        &plant,
        &mut reference,
    )
    .unwrap();
    let gm = d.gain_optimum[0][4];
    assert!((gm - 101.64).abs() < 0.5, "model gain {gm}");
    assert!(
        (d.model_optimum.u[4] + 1.0).abs() < 1e-6,
        "{:?}",
        d.model_optimum.u
    );
    assert!(d.regret < 0.01, "regret {}", d.regret);
}

/// Why the output-error subspace model still holds uQ5 at +1 in the study's EMPC although its
/// steady-state optimum has uQ5 = -1 (docs/diagnostics.md): the model is linear and l_e is
/// linear in C_C4 at fixed F8, so the EMPC puts uQ5 at stage j of its N-stage horizon at +1
/// exactly when 200 F8 S_{N-1-j} exceeds the heat weight 5e-4 x 5e5 = 250, S_m the model's
/// step response (independent of the state estimate). Its complex poles make S overshoot the
/// steady-state gain 101.64: S_14 = 103.92 is above the break-even 250 / (200 F8) = 103.15
/// (F8 at uF4 = uF6 = 1, a hand computation from the plant's flows), S_29 = 101.70 below.
/// So stage 0 of the 15-stage horizon, the applied input, is +1; with a 30-stage horizon it
/// is -1. Checked against the closed loop: 3 steps apply uQ5 = +1 with the study's horizon
/// and -1 with 30 stages (measured 2026-12-17 with `mpc-compare solve --plant alkylation
/// --model subspace --subspace-bd output-error --controller empc [--horizon 30]`: the 20-step
/// costs -2515.69 and -6242.82). Tolerances: S to 0.1 (the margins are 0.77 and 1.45).
#[test]
fn output_error_subspace_step_response_overshoot_sets_the_applied_q5() {
    use mpc_compare::sim::closed_loop;
    use mpc_compare::surrogate::subspace::BdEstimate;
    use mpc_compare::surrogate::{StudySettings, Surrogate};
    let plant = Alkylation;
    let dist = ConstantDisturbance(plant.nominal().d);
    let cache = tempfile::tempdir().unwrap();
    let train = study_training_data(&plant, &dist, cache.path());
    let mut settings = StudySettings::for_plant(&plant).unwrap();
    settings.subspace_id.bd = BdEstimate::OutputError;
    let (s, _, _) = mpc_compare::pipeline::ensure_surrogate_with(
        &plant,
        &train,
        "subspace",
        &settings,
        cache.path(),
        false,
        |_| {},
    )
    .unwrap();
    let Surrogate::Subspace(m) = &s else {
        panic!("not a subspace model")
    };
    let step = m.model.step_response(4, 0, 400);
    let f8 = Alkylation::f8(&[1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0]);
    let break_even = models::alkylation::ECON_BETA * models::alkylation::U_MAX[4]
        / (models::alkylation::ECON_ALPHA * f8);
    assert!(
        (break_even - 103.15).abs() < 0.01,
        "break-even {break_even}"
    );
    assert!(
        (step[399] - 101.64).abs() < 0.1,
        "steady-state gain {}",
        step[399]
    );
    assert!((step[14] - 103.92).abs() < 0.1, "S_14 {}", step[14]);
    assert!((step[29] - 101.70).abs() < 0.1, "S_29 {}", step[29]);
    let ss = study::steady_state("alkylation").unwrap();
    for (horizon, want) in [(15, 1.0), (30, -1.0)] {
        let x0 = study::closed_loop_start(&plant);
        let mut setup = study::setup_from(
            &plant,
            &dist,
            "subspace",
            "empc",
            Some(3),
            &ss,
            Some(&train),
            cache.path(),
            x0,
            mpc_compare::surrogate::disturbance::EstimatorKind::None,
            &settings,
        )
        .unwrap();
        setup.options.horizon = horizon;
        let r = closed_loop::run(setup, |_, _, _| {}).unwrap();
        for st in &r.steps {
            assert!(
                (st.u[4] - want).abs() < 1e-4,
                "horizon {horizon}, step {}: uQ5 {}",
                st.k,
                st.u[4]
            );
        }
    }
}

/// The study's alkylation training data (seed 1), made in `cache`.
fn study_training_data(
    plant: &Alkylation,
    dist: &ConstantDisturbance,
    cache: &std::path::Path,
) -> mpc_compare::data::DataSet {
    let spec = mpc_compare::data::DataSpec::study(plant, false).unwrap();
    mpc_compare::pipeline::ensure_data(plant, dist, &spec, cache, false, |_, _| {})
        .unwrap()
        .0
}
