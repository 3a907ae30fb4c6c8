//! Which OpenBLAS the wheel's IPOPT uses: one choice per process, refused before any load
//! when the directory lacks the library, no build string before one is loaded (loading and
//! naming one: `tests/cli.rs::scipy_openblas_under_ipopt_gives_the_same_loop`).
use casadi_ffi::{blas_config, select_blas, BlasSource};

#[test]
fn blas_has_one_source_per_process() {
    let empty = tempfile::tempdir().unwrap();
    let dir = empty.path().canonicalize().unwrap();
    // Nothing loaded yet: no build string (CasADi loads the wheel's with the IPOPT plugin).
    assert_eq!(blas_config(), None);
    // A directory without the library: refused, and the failed attempt chooses nothing.
    let err = select_blas(BlasSource::Dir(dir.clone()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("libcasadi-tp-openblas.so.0 is missing"),
        "{err}"
    );
    select_blas(BlasSource::Wheel).unwrap();
    select_blas(BlasSource::Wheel).unwrap();
    let err = select_blas(BlasSource::Dir(dir)).unwrap_err().to_string();
    assert!(
        err.contains("the BLAS is the casadi wheel") && err.contains("cannot be changed"),
        "{err}"
    );
}
