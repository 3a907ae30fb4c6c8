//! Our identification against independent references (scripts/crosscheck_ident.py): the
//! subspace ID's Markov parameters against nfoursid (N4SID) on the same data, and the POD's
//! singular values against numpy's SVD of the same snapshot matrix.
use std::path::Path;
use std::process::Command;

use mpc_compare::data::rng::Stream;
use mpc_compare::surrogate::linalg::{from_rows, Mat};
use mpc_compare::surrogate::subspace::{identify, Lti};

fn reference(input: &serde_json::Value) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let (i, o) = (dir.path().join("in.json"), dir.path().join("out.json"));
    std::fs::write(&i, input.to_string()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/crosscheck_ident.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(&i)
        .arg(&o)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "crosscheck_ident.py (scripts/setup.sh installs nfoursid): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&o).unwrap()).unwrap()
}

fn matrix(v: &serde_json::Value) -> Mat {
    from_rows(
        &v.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect::<Vec<Vec<f64>>>(),
    )
    .unwrap()
}

/// A known stable 3-state, 2-input, 2-output system (eigenvalues inside 0.4..0.9), noise-free
/// data: the order chosen at the singular-value gap is 3, and ours and nfoursid recover the
/// same Markov parameters (each to the truth within 1e-6).
#[test]
fn subspace_markov_parameters_match_nfoursid() {
    let truth = Lti {
        a: from_rows(&[
            vec![0.7, 0.2, 0.0],
            vec![-0.1, 0.6, 0.15],
            vec![0.05, 0.0, 0.5],
        ])
        .unwrap(),
        b: from_rows(&[vec![1.0, 0.0], vec![0.3, -0.7], vec![0.0, 0.5]]).unwrap(),
        c: from_rows(&[vec![1.0, 0.5, -0.2], vec![0.0, 1.0, 0.8]]).unwrap(),
        d: from_rows(&[vec![0.1, 0.0], vec![0.0, -0.2]]).unwrap(),
        singular_values: vec![],
        stabilized: false,
    };
    let mut rng = Stream::new(3);
    let u: Vec<Vec<f64>> = (0..2000)
        .map(|_| vec![rng.normal(), rng.normal()])
        .collect();
    let y = truth.simulate(&[0.0; 3], &u);
    let ours = identify(&u, &y, 8, Some(3), 10).unwrap();
    let chosen = identify(&u, &y, 8, None, 10).unwrap();
    assert_eq!(
        chosen.order(),
        3,
        "order chosen at the singular-value gap: {:?}",
        &chosen.singular_values[..6]
    );
    let r =
        reference(&serde_json::json!({"u": u, "y": y, "order": 3, "block_rows": 8, "markov": 10}));
    let (mt, mo) = (truth.markov(10), ours.markov(10));
    let mut worst: f64 = 0.0;
    for k in 0..10 {
        let mr = matrix(&r["markov"][k]);
        assert!(
            (&mt[k] - &mr).amax() < 1e-6,
            "nfoursid vs truth, Markov {k}"
        );
        assert!((&mt[k] - &mo[k]).amax() < 1e-6, "ours vs truth, Markov {k}");
        worst = worst.max((&mo[k] - &mr).amax());
    }
    eprintln!("subspace ID vs nfoursid, 10 Markov parameters: max |difference| {worst:.2e}");
    assert!(worst < 1e-6, "{worst}");
}

/// The POD basis's singular values equal numpy's SVD of the same scaled snapshot matrix.
#[test]
fn pod_singular_values_match_numpy() {
    use models::{Alkylation, PlantInfo};
    use mpc_compare::data::{DataSet, DataSpec};
    use mpc_compare::surrogate::pod::{PodBasis, PodOrder};
    let plant = Alkylation;
    let mut spec = DataSpec::study(&plant, false).unwrap();
    spec.samples = 300;
    let data = DataSet::generate(
        &plant,
        &models::simulate::ConstantDisturbance(vec![]),
        &spec,
        |_, _| {},
    )
    .unwrap();
    let x_ref = plant.nominal().x;
    let scale: Vec<f64> = x_ref.iter().map(|v| v.abs().max(1e-2)).collect();
    let basis = PodBasis::fit(&data, &x_ref, &scale, PodOrder::Fixed(10)).unwrap();
    let snaps: Vec<Vec<f64>> = (0..x_ref.len())
        .map(|i| {
            data.x
                .iter()
                .map(|x| (x[i] - x_ref[i]) / scale[i])
                .collect()
        })
        .collect();
    // Any small system for the subspace part of the script; only the SVD matters here.
    let r = reference(&serde_json::json!({
        "u": data.u, "y": data.y, "order": 2, "block_rows": 10, "markov": 2, "snapshots": snaps,
    }));
    let sv: Vec<f64> = serde_json::from_value(r["singular_values"].clone()).unwrap();
    let top = sv[0];
    let mut worst: f64 = 0.0;
    for (a, b) in basis.singular_values.iter().zip(&sv) {
        worst = worst.max((a - b).abs() / top);
    }
    eprintln!("POD singular values vs numpy: max difference / s_1 = {worst:.2e}");
    assert!(worst < 1e-10, "{worst}");
}
