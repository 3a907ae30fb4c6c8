//! The stability-preserving POD-TPWL projection (`--pod-projection lyapunov`,
//! `surrogate::pod::PodProjection`): a hand-made case where the Galerkin projection of a stable
//! matrix is unstable and the Lyapunov projection is stable, the BSM1 influent-input model at
//! the study's order with every reduced point stable, old surrogate files, and bad input.
use std::sync::OnceLock;

use models::bsm1::Bsm1;
use mpc_compare::data::{DataSet, DataSpec};
use mpc_compare::surrogate::linalg::{from_rows, lyapunov, max_real_eigenvalue, Mat};
use mpc_compare::surrogate::pod::{PodOrder, PodProjection, PodTpwl};
use mpc_compare::surrogate::tpwl::Tpwl;
use mpc_compare::surrogate::{ModelSpec, StudySettings, Surrogate};

/// A = [[-1, 10], [0, -1]] is stable (eigenvalues -1, -1) but non-normal; with the orthonormal
/// U = [1, 1]^T / sqrt(2) the Galerkin projection U^T A U = (sum of A's entries) / 2 = 4 is
/// unstable. By hand, A^T P + P A = -I gives P = [[1/2, 5/2], [5/2, 51/2]], U^T P U = 31/2,
/// U^T P A U = -1/2, so the Lyapunov projection is Ahat = (-1/2) / (31/2) = -1/31, stable, and
/// Ahat M + M Ahat = -1 = -U^T U with M = 31/2.
#[test]
fn lyapunov_projection_is_stable_where_galerkin_is_not() {
    let a = from_rows(&[vec![-1.0, 10.0], vec![0.0, -1.0]]).unwrap();
    let u = Mat::from_element(2, 1, 1.0 / 2f64.sqrt());
    let p = lyapunov(&a, &Mat::identity(2, 2)).unwrap();
    let want = from_rows(&[vec![0.5, 2.5], vec![2.5, 25.5]]).unwrap();
    assert!((&p - want).amax() < 1e-13, "{p}");
    let galerkin = PodProjection::Galerkin.left_factor(&a, &u).unwrap() * &a * &u;
    assert!((galerkin[(0, 0)] - 4.0).abs() < 1e-14);
    let lyap = PodProjection::Lyapunov.left_factor(&a, &u).unwrap() * &a * &u;
    assert!((lyap[(0, 0)] + 1.0 / 31.0).abs() < 1e-14, "{lyap}");
    let m = u.transpose() * &p * &u;
    assert!((m[(0, 0)] - 15.5).abs() < 1e-13);
    // A 3-state version with a 2-dimensional basis: the same block padded with a fast mode;
    // Galerkin keeps the unstable 4, the Lyapunov projection's eigenvalues are negative.
    let a3 = from_rows(&[
        vec![-1.0, 10.0, 0.0],
        vec![0.0, -1.0, 0.0],
        vec![0.0, 0.0, -5.0],
    ])
    .unwrap();
    let s = 1.0 / 2f64.sqrt();
    let u3 = from_rows(&[vec![s, 0.0], vec![s, 0.0], vec![0.0, 1.0]]).unwrap();
    let g3 = PodProjection::Galerkin.left_factor(&a3, &u3).unwrap() * &a3 * &u3;
    let l3 = PodProjection::Lyapunov.left_factor(&a3, &u3).unwrap() * &a3 * &u3;
    assert!((max_real_eigenvalue(&g3) - 4.0).abs() < 1e-13);
    assert!(max_real_eigenvalue(&l3) < 0.0, "{l3}");
}

/// An unstable piece (the 2x2 case above plus 3 I: eigenvalues 2, 2): the shifted equation with
/// sigma = 2 alpha + 1e-8 |A|_F (alpha = 2) bounds the reduced eigenvalue by sigma; Galerkin gives
/// 4 + 3 = 7, above it; the Lyapunov projection's value lies below sigma.
#[test]
fn unstable_pieces_keep_their_growth_bound() {
    let a = from_rows(&[vec![2.0, 10.0], vec![0.0, 2.0]]).unwrap();
    let u = Mat::from_element(2, 1, 1.0 / 2f64.sqrt());
    let sigma = mpc_compare::surrogate::pod::lyapunov_shift(2.0, a.norm());
    assert!((sigma - 4.0).abs() < 1e-6);
    let g = PodProjection::Galerkin.left_factor(&a, &u).unwrap() * &a * &u;
    assert!((g[(0, 0)] - 7.0).abs() < 1e-13);
    let l = PodProjection::Lyapunov.left_factor(&a, &u).unwrap() * &a * &u;
    assert!(l[(0, 0)] < sigma, "{l}");
}

/// With k = n (U square and orthogonal) the test basis (U^T P U)^-1 U^T P is U^T: both
/// projections give the same reduced matrices (to rounding), on the 2x2 case above.
#[test]
fn full_order_projections_agree() {
    let a = from_rows(&[vec![-1.0, 10.0], vec![0.0, -1.0]]).unwrap();
    let c = std::f64::consts::FRAC_1_SQRT_2;
    let u = from_rows(&[vec![c, -c], vec![c, c]]).unwrap();
    let g = PodProjection::Galerkin.left_factor(&a, &u).unwrap();
    let l = PodProjection::Lyapunov.left_factor(&a, &u).unwrap();
    assert!((g - l).amax() < 1e-12);
}

/// 1100 samples (about 23 days) of the BSM1 varying-influent training data (the study's spec
/// shortened, as in tests/bsm1_surrogate_influent.rs).
fn data() -> &'static DataSet {
    static DATA: OnceLock<DataSet> = OnceLock::new();
    DATA.get_or_init(|| {
        let plant = Bsm1::exact();
        let mut spec = DataSpec::study_influent(&plant, false).unwrap();
        spec.samples = 1100;
        let none = models::simulate::ConstantDisturbance(models::PlantInfo::nominal(&plant).d);
        DataSet::generate(&plant, &none, &spec, |_, _| {}).unwrap()
    })
}

/// pod-tpwl-4-influent at the study's order 47 (the BSM1 settings): with the Lyapunov
/// projection (the BSM1 default) every reduced Jacobian is stable where the full one is, and
/// its eigenvalues stay below the shift 2 alpha where the full piece is unstable (one point of
/// these shortened data, alpha = 0.49 1/d), while the Galerkin projection of the same TPWL
/// model on the same basis has an unstable point (on the full 5376-sample data P52 measured
/// Galerkin 56.2, 1.16, 181, 214 1/d against Lyapunov -0.142, -0.060, -0.114, -0.121). The
/// points by the distance rule (BSM1's default is the stable rule, P56, whose points are all
/// stable; the distance rule's give the projection something to stabilise).
#[test]
fn bsm1_influent_pod_model_is_stable_at_every_point() {
    let plant = Bsm1::exact();
    let study = StudySettings::for_plant(&plant).unwrap();
    assert_eq!(study.pod_order, 47);
    assert_eq!(study.pod_projection, PodProjection::Lyapunov);
    assert_eq!(
        study.tpwl_points,
        mpc_compare::surrogate::tpwl::PointRule::Stable
    );
    let settings = StudySettings {
        tpwl_points: mpc_compare::surrogate::tpwl::PointRule::Distance,
        ..study
    };
    let Surrogate::PodTpwl(lyap) = Surrogate::fit(
        &plant,
        data(),
        &ModelSpec::parse("pod-tpwl-4-influent").unwrap(),
        &settings,
        |_| {},
    )
    .unwrap() else {
        panic!("a POD-TPWL model");
    };
    assert_eq!((lyap.points.len(), lyap.basis.order()), (4, 47));
    assert_eq!(lyap.projection, PodProjection::Lyapunov);
    let tpwl = Tpwl::fit(&plant, data(), 4).unwrap();
    let full: Vec<f64> = tpwl
        .points
        .iter()
        .map(|p| max_real_eigenvalue(&p.a))
        .collect();
    let eig = lyap.largest_real_eigenvalues();
    assert!(full.iter().filter(|v| **v < 0.0).count() >= 3, "{full:?}");
    for (f, l) in full.iter().zip(&eig) {
        // Stable where the full piece is; below the shift 2 alpha where it is not.
        assert!(*l < f.max(0.0) * 2.0 + 1e-6, "full {f}, lyapunov {l}");
    }
    let galerkin = PodTpwl::fit(&tpwl, data(), PodOrder::Fixed(47)).unwrap();
    let geig = galerkin.largest_real_eigenvalues();
    assert!(
        full.iter().zip(&geig).any(|(f, g)| *f < 0.0 && *g > 0.0),
        "galerkin {geig:?}: no stable piece projected to an unstable one"
    );
    // Same trial basis, distances and outputs: only the state equation's left factor differs.
    assert_eq!(galerkin.basis, lyap.basis);
    for (g, l) in galerkin.points.iter().zip(&lyap.points) {
        assert_eq!((&g.p, g.r, &g.c), (&l.p, l.r, &l.c));
    }
}

/// A surrogate file written before the projection existed (no `projection` field) reads as
/// Galerkin; the settings JSON (the cache key) has no `pod_projection` when Galerkin, so the
/// alkylation keys are unchanged; an unknown projection name is a one-line error, from the
/// library and from the CLI.
#[test]
fn old_files_read_as_galerkin_and_bad_names_are_errors() {
    let plant = models::Alkylation;
    let s = StudySettings::for_plant(&plant).unwrap();
    assert_eq!(s.pod_projection, PodProjection::Galerkin);
    let json = serde_json::to_value(&s).unwrap();
    assert!(json.get("pod_projection").is_none());
    let v: PodProjection = serde_json::from_str("\"lyapunov\"").unwrap();
    assert_eq!(v, PodProjection::Lyapunov);
    #[derive(serde::Deserialize)]
    struct Old {
        #[serde(default)]
        projection: PodProjection,
    }
    let old: Old = serde_json::from_str("{}").unwrap();
    assert_eq!(old.projection, PodProjection::Galerkin);
    let err = PodProjection::parse("petrov").unwrap_err().to_string();
    assert_eq!(
        err,
        "unknown POD projection 'petrov'; valid projections: galerkin, lyapunov"
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
        .args([
            "identify",
            "--plant",
            "alkylation",
            "--model",
            "pod-tpwl-3",
            "--pod-projection",
            "petrov",
            "--out-dir",
        ])
        .arg(std::env::temp_dir().join("pod-projection-bad-name"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--pod-projection: unknown POD projection 'petrov'"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}
