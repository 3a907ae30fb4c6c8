//! `sweep run --executor slurm` through real `sbatch` on the local cluster of
//! `scripts/slurm-local.sh`: a small sweep (4 units, 2 steps) collected from the Slurm run has
//! the objectives of the same units run by the local executor (independent route: worker
//! processes spawned directly); a unit that cannot write its result fails its array task, is
//! reported with the task's log and is the only unit re-submitted by the next run.
//!
//! With accounting (slurmdbd, as `scripts/slurm-local.sh` sets up) the final task states come
//! from `sacct`, and sacct's own record of the failed task is checked against the report.
//!
//! Without a cluster the test prints why and passes, unless `CI` is set: CI starts the cluster
//! (`.ci/run`), so there the test always runs, with accounting.
use std::path::Path;
use std::process::Command;

mod common;
use common::{mpc, stderr, BIN};

/// Why the cluster cannot take jobs, or None when its node is up.
fn cluster_down() -> Option<String> {
    match Command::new("sinfo")
        .args(["-h", "-N", "-o", "%T"])
        .output()
    {
        Err(e) => Some(format!("sinfo cannot run ({e})")),
        Ok(o) if !o.status.success() => Some(format!(
            "sinfo: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(o) => {
            let states = String::from_utf8_lossy(&o.stdout).into_owned();
            let up = states.lines().any(|s| {
                ["idle", "mixed", "allocated", "completing"]
                    .iter()
                    .any(|u| s.trim().starts_with(u))
            });
            (!up).then(|| format!("no node is up (sinfo: {})", states.trim()))
        }
    }
}

/// Whether the cluster keeps accounting through slurmdbd (`scontrol show config`).
fn accounting() -> bool {
    Command::new("scontrol")
        .args(["show", "config"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("accounting_storage/slurmdbd"))
        .unwrap_or(false)
}

/// unit hash -> accumulated objective, from `sweep collect`'s JSON table.
fn collected(sweep: &Path) -> std::collections::BTreeMap<String, f64> {
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sweep.join("collect/sweep.json")).unwrap())
            .unwrap();
    let cols: Vec<&str> = t["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    let col = |n: &str| cols.iter().position(|c| *c == n).unwrap();
    t["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r[col("unit")].as_str().unwrap().to_string(),
                r[col("objective")].as_str().unwrap().parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn slurm_sweep_matches_the_local_run_and_resubmits_only_failed_units() {
    if let Some(why) = cluster_down() {
        if std::env::var_os("CI").is_some() {
            panic!("CI is set and the Slurm cluster is not up: {why} (.ci/run starts it with scripts/slurm-local.sh start)");
        }
        println!("skipped: the local Slurm cluster is not up: {why}; start it with scripts/slurm-local.sh start");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("s.toml"),
        "name = \"slurm-test\"\n[axes]\nplant = [\"alkylation\"]\nmodel = [\"original\", \"tpwl\"]\ntpwl_points = [1]\ncontroller = [\"mpc\", \"empc\"]\n[fixed]\nsteps = 2\n[slurm]\nchunk = 2\ntime = \"00:20:00\"\n",
    )
    .unwrap();
    for sw in ["slurm", "local"] {
        let o = mpc(&["sweep", "plan", "s.toml", "--out", sw], dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let sweep = dir.path().join("slurm");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sweep.join("manifest.json")).unwrap())
            .unwrap();
    let hashes: Vec<String> = manifest["units"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u["hash"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(hashes.len(), 4);
    // The last unit cannot write its result (a directory stands at its path): its solve fails.
    let blocked = sweep.join("units").join(format!("{}.json", hashes[3]));
    std::fs::create_dir_all(&blocked).unwrap();
    let o = mpc(
        &[
            "sweep",
            "run",
            "slurm",
            "--executor",
            "slurm",
            "--poll",
            "0.5",
        ],
        dir.path(),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("submitted job"), "{err}");
    assert!(err.contains("3 run in Slurm job"), "{err}");
    // Two array tasks of two units each: the second fails and is named with its log.
    assert!(err.contains("array task 1: FAILED"), "{err}");
    assert!(err.contains("1-task-1.log"), "{err}");
    assert!(
        err.contains(&format!("1 units failed, e.g. {}", hashes[3])),
        "{err}"
    );
    if std::env::var_os("CI").is_some() {
        assert!(
            accounting(),
            "CI: scripts/slurm-local.sh start sets up accounting"
        );
    }
    if accounting() {
        assert!(err.contains("final task states from sacct"), "{err}");
        let job = err
            .split("submitted job ")
            .nth(1)
            .and_then(|r| r.split(':').next())
            .unwrap();
        let o = Command::new("sacct")
            .args(["-n", "-P", "-X", "-j", job, "-o", "JobID,State"])
            .output()
            .unwrap();
        let rows = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(rows.contains(&format!("{job}_0|COMPLETED")), "{rows}");
        assert!(rows.contains(&format!("{job}_1|FAILED")), "{rows}");
    }
    let script = std::fs::read_to_string(sweep.join("slurm/1-array.sh")).unwrap();
    assert!(script.contains("#SBATCH --array=0-1"), "{script}");
    assert!(script.contains("#SBATCH --time=00:20:00"), "{script}");
    assert!(script.contains("OMP_NUM_THREADS=1"), "{script}");
    let task_log = std::fs::read_to_string(sweep.join("slurm/1-task-1.log")).unwrap();
    assert!(
        task_log.contains(&format!("unit {}: FAILED", hashes[3])),
        "{task_log}"
    );
    // status: three done, one failed.
    let o = mpc(&["sweep", "status", "slurm"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("4 units: 3 done, 0 running, 0 queued, 1 failed, 0 missing"),
        "{}",
        stderr(&o)
    );
    // The next run re-submits the failed unit only.
    std::fs::remove_dir(&blocked).unwrap();
    let o = mpc(
        &[
            "sweep",
            "run",
            "slurm",
            "--executor",
            "slurm",
            "--poll",
            "0.5",
        ],
        dir.path(),
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("1 units in 1 array tasks"), "{err}");
    assert!(err.contains("1 run in Slurm job"), "{err}");
    assert!(err.contains("3 skipped"), "{err}");
    // The same units through the local executor; collect gives the same objectives.
    let o = mpc(&["sweep", "run", "local", "-j", "2"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    for sw in ["slurm", "local"] {
        let o = mpc(&["sweep", "collect", sw], dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (a, b) = (collected(&sweep), collected(&dir.path().join("local")));
    assert_eq!(a.len(), 4);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (h, ja) in &a {
        let jb = b[h];
        // The table shows 4 decimals; the runs are the same deterministic closed loops.
        assert!((ja - jb).abs() <= 1e-4, "{h}: slurm {ja} vs local {jb}");
    }
    // A controller that does not answer (the cluster's configuration with a port nothing
    // listens on): one line naming the script that starts the local cluster.
    let conf = std::fs::read_to_string(
        std::env::var("SLURM_CONF").unwrap_or_else(|_| "/etc/slurm/slurm.conf".into()),
    )
    .unwrap();
    let down: String = conf
        .lines()
        .filter(|l| !l.starts_with("SlurmctldPort"))
        .chain(["SlurmctldPort=1"])
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(dir.path().join("down.conf"), down).unwrap();
    std::fs::remove_file(sweep.join("units").join(format!("{}.json", hashes[0]))).unwrap();
    let o = Command::new(BIN)
        .args(["sweep", "run", "slurm", "--executor", "slurm"])
        .current_dir(dir.path())
        .env("SLURM_CONF", dir.path().join("down.conf"))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("does not answer"), "{err}");
    assert!(err.contains("scripts/slurm-local.sh start"), "{err}");
}
