//! SIGINT during `reproduce`: exit code 130, no temporary or half-written file left, every file
//! written so far complete (JSON parses) and the cached data sets load for the next run.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                files(&p, out);
            } else {
                out.push(p);
            }
        }
    }
}

#[test]
fn sigint_during_reproduce_leaves_only_complete_files() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_mpc-compare"))
        .args(["reproduce", "--plant", "alkylation", "--quick", "--out"])
        .arg(dir.path())
        .env("OMP_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Interrupt once both data sets are cached, while the surrogates are being fitted.
    let data = dir.path().join("cache/data");
    let started = Instant::now();
    loop {
        let mut f = vec![];
        files(&data, &mut f);
        let jsons = f
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .count();
        if jsons >= 2 {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the data sets were not written within 120 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status:?}");
    let mut all = vec![];
    files(dir.path(), &mut all);
    for p in &all {
        let name = p.file_name().unwrap().to_string_lossy();
        assert!(
            !name.starts_with(".mpc-compare-"),
            "temporary left: {}",
            p.display()
        );
        if name.ends_with(".json") {
            let text = std::fs::read_to_string(p).unwrap();
            assert!(
                serde_json::from_str::<serde_json::Value>(&text).is_ok(),
                "incomplete file {}",
                p.display()
            );
        }
    }
    // The cache is usable by the next run.
    let plant = models::Alkylation;
    for p in all
        .iter()
        .filter(|p| p.starts_with(&data) && p.extension().is_some_and(|e| e == "json"))
    {
        mpc_compare::data::DataSet::load(p, &plant).unwrap();
    }
}
