//! `mpc-compare sweep`: bad sweep files are rejected in one line before anything runs; a local
//! sweep interrupted after its first unit resumes with only the missing units; two workers
//! fitting the same surrogate at once leave one complete cache file and the same closed loops
//! as a serial run; `collect` tabulates exactly the objectives of the result files.
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime};

mod common;
use common::{mpc, stderr, BIN};

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

/// Result files present in a sweep directory, with their modification times.
fn results(sweep: &Path) -> Vec<(String, SystemTime)> {
    let mut v: Vec<(String, SystemTime)> = std::fs::read_dir(sweep.join("units"))
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                .map(|e| {
                    (
                        e.file_name().to_string_lossy().into_owned(),
                        e.metadata().unwrap().modified().unwrap(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn objective(path: &Path) -> f64 {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["result"]["accumulated_objective"].as_f64().unwrap()
}

#[test]
fn bad_sweep_files_are_rejected_in_one_line_naming_the_axis() {
    let dir = tempfile::tempdir().unwrap();
    let base = "plant = [\"alkylation\"]\ncontroller = [\"mpc\"]\n";
    let cases = [
        (
            "empty.toml",
            format!("[axes]\n{base}horizon = []\n"),
            "axis 'horizon' is empty",
        ),
        (
            "unknown.toml",
            format!("[axes]\n{base}colour = [1]\n"),
            "unknown axis 'colour'",
        ),
        (
            "model.toml",
            format!("[axes]\n{base}model = [\"tpwl-0\"]\n"),
            "axis 'model'",
        ),
        (
            "range.toml",
            format!("[axes]\n{base}degree = [0, 2]\n"),
            "axis 'degree': value 0 out of range",
        ),
        (
            "pod.toml",
            format!("[axes]\n{base}pod_order = [5, 10]\n"),
            "axis 'pod_order'",
        ),
        (
            "combo.toml",
            format!("[axes]\n{base}tpwl_points = [1, 2]\n"),
            "axis 'tpwl_points'",
        ),
        (
            "family.toml",
            format!("[axes]\n{base}model = [\"tpwl\"]\n"),
            "axis 'model'",
        ),
        (
            "zero.toml",
            format!("[axes]\n{base}[[exclude]]\ncontroller = \"mpc\"\n"),
            "zero units",
        ),
        (
            "bad.json",
            "{\"axes\": {\"plant\": \"alkylation\"}}".to_string(),
            "axis 'plant': expected a list",
        ),
    ];
    for (name, text, expected) in cases {
        write(dir.path(), name, &text);
        let o = mpc(&["sweep", "plan", name, "--out", "sw"], dir.path());
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{name}: {err}");
        assert!(
            err.contains(expected),
            "{name}: expected '{expected}' in: {err}"
        );
        assert!(
            !dir.path().join("sw").exists(),
            "{name}: nothing is written"
        );
    }
    // A sweep directory without a manifest, and an unsupported executor.
    let o = mpc(&["sweep", "run", "nowhere"], dir.path());
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no manifest.json"), "{}", stderr(&o));
}

#[test]
fn interrupted_local_sweep_reruns_only_the_missing_units() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "s.toml",
        "name = \"resume\"\n[axes]\nplant = [\"alkylation\"]\ncontroller = [\"mpc\"]\nhorizon = [5, 6, 7, 8]\n[fixed]\nsteps = 2\n",
    );
    let o = mpc(&["sweep", "plan", "s.toml", "--out", "sw"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let sweep = dir.path().join("sw");
    // The runner in its own process group, killed with its worker once a unit has finished:
    // a crash of the whole sweep.
    let mut runner = Command::new(BIN)
        .args(["sweep", "run", "sw", "--executor", "local", "-j", "1"])
        .current_dir(dir.path())
        .env("OMP_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    let started = Instant::now();
    while results(&sweep).is_empty() {
        assert!(
            started.elapsed() < Duration::from_secs(180),
            "no unit finished within 180 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let kill = Command::new("kill")
        .args(["-s", "KILL", "--", &format!("-{}", runner.id())])
        .status()
        .unwrap();
    assert!(kill.success());
    runner.wait().unwrap();
    let before = results(&sweep);
    assert!(
        !before.is_empty() && before.len() < 4,
        "killed after {} units",
        before.len()
    );
    let o = mpc(&["sweep", "run", "sw", "-j", "1"], dir.path());
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let expected = format!(
        "{} run, {} skipped (result present), 0 failed",
        4 - before.len(),
        before.len()
    );
    assert!(err.contains(&expected), "expected '{expected}' in: {err}");
    let after = results(&sweep);
    assert_eq!(after.len(), 4);
    // The results written before the interruption were not rewritten.
    for b in &before {
        assert!(after.contains(b), "{} was rewritten", b.0);
    }
    // A third run has nothing to do.
    let o = mpc(&["sweep", "run", "sw", "-j", "2"], dir.path());
    assert!(stderr(&o).contains("0 run, 4 skipped"), "{}", stderr(&o));
}

#[test]
fn two_workers_fitting_one_surrogate_leave_one_complete_cache_file() {
    let dir = tempfile::tempdir().unwrap();
    // Two units (tracking and economic MPC) need the same tpwl-2 surrogate and data set; with
    // -j 2 on an empty cache both workers generate and fit them at the same time.
    let spec = "name = \"shared\"\n[axes]\nplant = [\"alkylation\"]\nmodel = [\"tpwl\"]\ntpwl_points = [2]\ncontroller = [\"mpc\", \"empc\"]\n[fixed]\nsteps = 2\n";
    write(dir.path(), "s.toml", spec);
    for (sw, jobs) in [("par", "2"), ("ser", "1")] {
        let o = mpc(&["sweep", "plan", "s.toml", "--out", sw], dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
        let o = mpc(&["sweep", "run", sw, "-j", jobs], dir.path());
        assert!(o.status.success(), "{sw}: {}", stderr(&o));
        assert!(stderr(&o).contains("2 run, 0 skipped"), "{}", stderr(&o));
    }
    let cache = dir.path().join("par/cache/surrogates");
    let files: Vec<_> = std::fs::read_dir(&cache)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(
        files.len(),
        1,
        "one surrogate file, no temporaries: {files:?}"
    );
    let text = std::fs::read_to_string(&files[0]).unwrap();
    serde_json::from_str::<serde_json::Value>(&text)
        .expect("the cached surrogate is complete JSON");
    // The parallel units are the same closed loops as the serial ones (independent route: a
    // run where each worker found the surrogate fitted by its predecessor in the cache).
    let par = results(&dir.path().join("par"));
    assert_eq!(par.len(), 2);
    for (name, _) in &par {
        let a = objective(&dir.path().join("par/units").join(name));
        let b = objective(&dir.path().join("ser/units").join(name));
        assert!((a - b).abs() <= 1e-9 * b.abs(), "{name}: {a} vs {b}");
    }
    // A third solve loads the surrogate that the concurrent workers wrote.
    let o = mpc(
        &[
            "identify",
            "--plant",
            "alkylation",
            "--model",
            "tpwl-2",
            "--out-dir",
            "par/cache",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("cached, fitted"),
        "the surrogate is loaded from the cache: {out}"
    );
}

#[test]
fn collect_tabulates_the_result_files_and_draws_one_marker_per_unit() {
    let dir = tempfile::tempdir().unwrap();
    let spec = "name = \"collect\"\n[axes]\nplant = [\"alkylation\"]\nmodel = [\"original\", \"tpwl\"]\ntpwl_points = [1]\ncontroller = [\"mpc\"]\n[fixed]\nsteps = 2\n";
    write(dir.path(), "s.toml", spec);
    assert!(mpc(&["sweep", "plan", "s.toml", "--out", "sw"], dir.path())
        .status
        .success());
    let o = mpc(&["sweep", "run", "sw", "-j", "2"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let o = mpc(&["sweep", "collect", "sw"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let table: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("sw/collect/sweep.json")).unwrap(),
    )
    .unwrap();
    let cols: Vec<&str> = table["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    let col = |n: &str| cols.iter().position(|c| *c == n).unwrap();
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let mut objectives = std::collections::BTreeMap::new();
    for r in rows {
        let hash = r[col("unit")].as_str().unwrap();
        let j = objective(&dir.path().join(format!("sw/units/{hash}.json")));
        let shown: f64 = r[col("objective")].as_str().unwrap().parse().unwrap();
        assert!((shown - j).abs() < 1e-4, "{shown} vs {j}");
        objectives.insert(r[col("model")].as_str().unwrap().to_string(), j);
    }
    // Loss by hand from the two result files.
    let (j0, j1) = (objectives["original"], objectives["tpwl-1"]);
    let tpwl_row = rows.iter().find(|r| r[col("model")] == "tpwl-1").unwrap();
    let loss: f64 = tpwl_row[col("loss vs original (%)")]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((loss - 100.0 * (j1 - j0) / j0.abs()).abs() < 1e-3);
    let svg =
        std::fs::read_to_string(dir.path().join("sw/collect/tradeoff-alkylation-mpc.svg")).unwrap();
    // Two unit markers and two legend markers.
    assert_eq!(svg.matches("<circle").count(), 4, "{svg}");
}

#[test]
fn sweep_help_shows_an_example_of_each_subcommand() {
    let dir = tempfile::tempdir().unwrap();
    let o = mpc(&["sweep", "--help"], dir.path());
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for sub in ["plan", "run", "status", "collect"] {
        assert!(out.contains(&format!("mpc-compare sweep {sub}")), "{out}");
    }
    // --executor slurm without the Slurm commands: one line naming the local cluster script.
    write(
        dir.path(),
        "s.toml",
        "[axes]\nplant = [\"alkylation\"]\ncontroller = [\"mpc\"]\n",
    );
    assert!(mpc(&["sweep", "plan", "s.toml", "--out", "sw"], dir.path())
        .status
        .success());
    let o = Command::new(BIN)
        .args(["sweep", "run", "sw", "--executor", "slurm"])
        .current_dir(dir.path())
        .env("PATH", dir.path().join("no-bin"))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("sbatch not found on PATH"), "{err}");
    assert!(err.contains("scripts/slurm-local.sh start"), "{err}");
    let o = mpc(&["sweep", "run", "x", "--executor", "pbs"], dir.path());
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("unknown --executor 'pbs'"),
        "{}",
        stderr(&o)
    );
}

/// The surrogate settings flow into the cache key: the study's values given explicitly load the
/// study's file, another POD order or data seed fits another file (order read back), and an
/// out-of-range value is one line naming the flag.
#[test]
fn surrogate_settings_reach_the_fit_and_the_cache_key() {
    let dir = tempfile::tempdir().unwrap();
    let identify = |extra: &[&str]| {
        let mut args = vec![
            "identify",
            "--plant",
            "alkylation",
            "--model",
            "pod-tpwl-1",
            "--out-dir",
            "c",
        ];
        args.extend_from_slice(extra);
        mpc(&args, dir.path())
    };
    let out = |o: &Output| String::from_utf8_lossy(&o.stdout).into_owned();
    let study = identify(&[]);
    assert!(study.status.success(), "{}", stderr(&study));
    // STUDY.md: POD order 15 for the alkylation plant.
    assert!(
        out(&study).contains("pod-tpwl-1: order 15, fitted"),
        "{}",
        out(&study)
    );
    let path = |o: &Output| out(o).rsplit("; ").next().unwrap().trim().to_string();
    let same = identify(&["--pod-order", "15", "--data-seed", "1"]);
    assert!(out(&same).contains("order 15, cached"), "{}", out(&same));
    assert_eq!(path(&same), path(&study));
    let k5 = identify(&["--pod-order", "5"]);
    assert!(out(&k5).contains("order 5, fitted"), "{}", out(&k5));
    assert_ne!(path(&k5), path(&study));
    let seed3 = identify(&["--data-seed", "3"]);
    assert!(out(&seed3).contains("order 15, fitted"), "{}", out(&seed3));
    assert_ne!(path(&seed3), path(&study));
    for (flags, expected) in [
        (
            vec!["--pod-order", "26"],
            "--pod-order: pod_order 26 is out of range for alkylation: 1..=25",
        ),
        (vec!["--data-seed", "2"], "data_seed 2 is not allowed"),
        (
            vec!["--nn-hidden", "10,0"],
            "--nn-hidden: nn_hidden [10, 0]",
        ),
    ] {
        let o = identify(&flags);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{flags:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{flags:?}: {err}");
        assert!(err.contains(expected), "{flags:?}: {err}");
    }
    let o = mpc(
        &[
            "solve",
            "--plant",
            "alkylation",
            "--controller",
            "mpc",
            "--pod-order",
            "5",
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("apply to surrogate models only"),
        "{}",
        stderr(&o)
    );
}
