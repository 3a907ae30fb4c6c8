//! Where HPIPM is loaded from: one source per process, checked before loading.
use casadi_ffi::{select_hpipm, HpipmSource};

#[test]
fn hpipm_has_one_source_per_process() {
    let empty = tempfile::tempdir().unwrap();
    let dir = empty.path().canonicalize().unwrap();
    // A directory without the plugin: refused before CasADi searches anywhere, and nothing
    // is selected by the failed attempt.
    let err = select_hpipm(HpipmSource::Dir(dir.clone()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("libcasadi_conic_hpipm.so is missing"), "{err}");
    select_hpipm(HpipmSource::Wheel).unwrap();
    select_hpipm(HpipmSource::Wheel).unwrap();
    let err = select_hpipm(HpipmSource::Dir(dir)).unwrap_err().to_string();
    assert!(
        err.contains("loaded from the casadi wheel") && err.contains("cannot be reloaded"),
        "{err}"
    );
    // The process's own libraries are listed from /proc/self/maps.
    assert!(casadi_ffi::mapped_libraries("libcasadi")
        .iter()
        .any(|p| p.contains("libcasadi.so")));
}
