//! The TPWL point rule (`surrogate::tpwl::PointRule`, docs/performance.md P56): on BSM1 the
//! distance rule takes a training state whose linearisation is unstable (a settler layer on
//! the switch of the Takács flux), the `stable` rule does not; on the alkylation plant both
//! rules choose the same points, so its results cannot move; bad names.
use models::bsm1::Bsm1;
use mpc_compare::data::{DataSet, DataSpec};
use mpc_compare::surrogate::linalg::max_real_eigenvalue;
use mpc_compare::surrogate::tpwl::{PointRule, Tpwl};
use mpc_compare::surrogate::{ModelSpec, StudySettings, Surrogate};

/// The first `n` samples of the study's training data of `plant` (its default excitation).
fn data(plant: &dyn models::DynPlant, n: usize) -> DataSet {
    let mut spec = DataSpec::study(plant, false).unwrap();
    spec.samples = n;
    let none = models::simulate::ConstantDisturbance(plant.nominal().d);
    DataSet::generate(plant, &none, &spec, |_, _| {}).unwrap()
}

/// BSM1, 640 samples (13.3 days) of the `paper:0.1` training signal, 8 points. The distance
/// rule takes sample 49, whose Jacobian has an eigenvalue of 678.4 1/d (measured; the same
/// mode as P56's sample 7 of the 4-point model on the full data: 678.4 1/d, a positive
/// diagonal entry of 747 1/d in the settler layer 8 TSS), every other point has -0.117 ..
/// -0.115 1/d; the stable rule keeps the first point and takes eight stable points.
#[test]
fn bsm1_stable_rule_takes_no_unstable_point() {
    let plant = Bsm1::exact();
    let d = data(&plant, 640);
    let old = Tpwl::fit(&plant, &d, 8).unwrap();
    assert_eq!(old.point_rule, PointRule::Distance);
    let alpha_old: Vec<f64> = old
        .points
        .iter()
        .map(|p| max_real_eigenvalue(&p.a))
        .collect();
    let i = old.point_samples.iter().position(|&k| k == 49).unwrap();
    assert!(
        (alpha_old[i] - 678.4).abs() < 0.5,
        "distance rule: samples {:?}, largest real parts {alpha_old:?}",
        old.point_samples
    );
    let unstable = alpha_old.iter().filter(|a| **a >= 0.0).count();
    assert_eq!(unstable, 1, "{alpha_old:?}");
    let new = Tpwl::fit_with(&plant, &d, 8, PointRule::Stable).unwrap();
    assert_eq!(new.point_rule, PointRule::Stable);
    assert_eq!(new.points.len(), 8);
    assert_eq!(new.point_samples[0], 0);
    assert!(!new.point_samples.contains(&49), "{:?}", new.point_samples);
    for (k, p) in new.point_samples.iter().zip(&new.points) {
        let alpha = max_real_eigenvalue(&p.a);
        assert!(alpha < 0.0, "stable rule: sample {k} has {alpha}");
    }
    // The rule is recorded in the surrogate file; a file without the field reads as the
    // distance rule.
    let json = serde_json::to_value(&new).unwrap();
    assert_eq!(json["point_rule"], "stable");
    let mut json_old = serde_json::to_value(&old).unwrap();
    assert!(json_old.get("point_rule").is_none());
    json_old["point_rule"] = serde_json::Value::Null;
    json_old.as_object_mut().unwrap().remove("point_rule");
    let back: Tpwl = serde_json::from_value(json_old).unwrap();
    assert_eq!(back.point_rule, PointRule::Distance);
}

/// Alkylation (the 5-level signal, 1200 samples): its settings keep the distance rule (so its
/// cache keys and the pinned loops of tests/controllers.rs), and the study's fit through the
/// settings equals `Tpwl::fit`. The stable rule would move its points: the first training state
/// (the nominal steady state under the first input) has a Jacobian with an eigenvalue of real
/// part >= 0, so the stable rule starts at sample 1 (measured: 3 points at samples 1, 198, 695
/// against 0, 5, 200).
#[test]
fn alkylation_keeps_the_distance_rule() {
    let plant = models::alkylation::Alkylation;
    let d = data(&plant, 1200);
    let settings = StudySettings::for_plant(&plant).unwrap();
    assert_eq!(settings.tpwl_points, PointRule::Distance);
    assert!(!serde_json::to_string(&settings)
        .unwrap()
        .contains("tpwl_points"));
    let old = Tpwl::fit(&plant, &d, 3).unwrap();
    let Surrogate::Tpwl(fit) = Surrogate::fit(
        &plant,
        &d,
        &ModelSpec::parse("tpwl-3").unwrap(),
        &settings,
        |_| {},
    )
    .unwrap() else {
        panic!("a TPWL model");
    };
    assert_eq!(fit.point_samples, old.point_samples);
    assert_eq!(old.point_samples, vec![0, 5, 200]);
    let stable = Tpwl::fit_with(&plant, &d, 3, PointRule::Stable).unwrap();
    assert_eq!(stable.point_samples, vec![1, 198, 695]);
}

#[test]
fn bad_rule_names_are_rejected() {
    let e = PointRule::parse("nearest").unwrap_err().to_string();
    assert!(e.contains("distance, stable"), "{e}");
    assert_eq!(PointRule::parse("distance").unwrap(), PointRule::Distance);
    for cmd in [
        &["identify", "--plant", "bsm1", "--model", "tpwl-4"][..],
        &["open-loop", "--plant", "bsm1", "--models", "tpwl-4"][..],
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
            .args(cmd)
            .args(["--tpwl-points", "nearest", "--out-dir"])
            .arg(std::env::temp_dir().join("tpwl-points-bad-input"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{cmd:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{cmd:?}: {err}");
        assert!(
            err.contains("--tpwl-points") && err.contains("distance, stable"),
            "{err}"
        );
    }
}
