//! Garbage in, a clear error out: random bytes, truncated and type-confused JSON fed to every
//! loader of user-supplied files (data sets, surrogates, input and influent files). None may
//! panic; each must return an error.
use std::path::Path;

use models::{Alkylation, Bsm1};
use mpc_compare::data::rng::Stream;
use mpc_compare::data::DataSet;
use mpc_compare::surrogate::Surrogate;

/// Every loader on one file; returns how many accepted it.
fn load_all(path: &Path) -> usize {
    let alk = Alkylation;
    let bsm = Bsm1::exact();
    let bounds = models::PlantInfo::input_bounds(&alk);
    let results = [
        DataSet::load(path, &alk).is_ok(),
        Surrogate::load(path, &alk).is_ok(),
        Surrogate::load(path, &bsm).is_ok(),
        mpc_compare::sim::open_loop::InputSignal::from_file(path, 7, &bounds).is_ok(),
        models::bsm1::influent::Influent::from_file(path).is_ok(),
    ];
    results.iter().filter(|ok| **ok).count()
}

fn check(bytes: &[u8], what: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("input.json");
    std::fs::write(&path, bytes).unwrap();
    let r = std::panic::catch_unwind(|| load_all(&path));
    match r {
        Ok(n) => assert_eq!(n, 0, "{what}: a loader accepted garbage"),
        Err(_) => panic!("{what}: a loader panicked"),
    }
}

#[test]
fn loaders_reject_garbage_without_panicking() {
    let mut rng = Stream::new(42);
    // Random bytes of random lengths.
    for i in 0..40 {
        let n = rng.int(0, 400);
        let bytes: Vec<u8> = (0..n).map(|_| rng.int(0, 255) as u8).collect();
        check(&bytes, &format!("random bytes #{i}"));
    }
    // Structured garbage: JSON of the wrong shape, truncated documents, bad numbers.
    let cases: [&str; 12] = [
        "{}",
        "[]",
        "null",
        "{\"schema\": \"mpc-compare/dataset/v1\"}",
        "{\"schema\": \"mpc-compare/dataset/v1\", \"spec\": 3, \"u\": \"x\"}",
        "{\"schema\": \"mpc-compare/surrogate/v1\", \"plant\": \"alkylation\", \"surrogate\": {\"family\": \"tpwl\"}}",
        "{\"schema\": \"mpc-compare/surrogate/v1\", \"plant\": \"alkylation\", \"model\": \"nn\", \"surrogate\": {\"family\": \"nn\", \"name\": \"nn\", \"ts\": -1}}",
        "{\"schema\": \"mpc-compare/surrogate/v1\", \"plant\": \"alkyl",
        "0 1 2\n1 NaN 3\n",
        "t u1\n0 1e999 0 0 0 0 0 0\n",
        "0 1 1 1 1 1 1 1\n-1 0 0 0 0 0 0 0\n",
        "1 2 3 4 5 6 7 8 9 10 11 12 13 14 15\n0 1 2 3 4 5 6 7 8 9 10 11 12 13 14\n",
    ];
    for (i, c) in cases.iter().enumerate() {
        check(c.as_bytes(), &format!("case #{i}: {c}"));
    }
}
