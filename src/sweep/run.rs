//! The local executor: the units of a manifest run as worker processes (the project's own
//! binary, one `solve` per unit, `OMP_NUM_THREADS=1`), at most `jobs` at a time.
//!
//! Resumable: a unit whose result file `DIR/units/<hash>.json` exists and holds a closed-loop
//! result is skipped; `solve` writes that file atomically (temporary file and rename), so an
//! interrupted or crashed unit leaves no result and runs again. Workers share the data and
//! surrogate cache `DIR/cache`: its files are written by atomic rename as well, so two workers
//! fitting the same surrogate at once both write a complete file and readers only ever see a
//! complete one.
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use super::{cache_dir, log_path, result_path, Manifest, Unit};

/// What happened to a unit, reported to the caller's callback.
#[derive(Debug, Clone)]
pub enum Event<'a> {
    /// The unit has a result already.
    Skipped(&'a Unit),
    Started(&'a Unit),
    Finished(&'a Unit, Duration),
    /// The worker exited unsuccessfully; the log holds its messages.
    Failed(&'a Unit, PathBuf),
}

/// Totals of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    pub skipped: usize,
    pub finished: usize,
    /// (hash, log path) of every unit that failed.
    pub failed: Vec<(String, PathBuf)>,
}

/// Whether `dir` holds a complete result for `hash`.
pub fn has_result(dir: &Path, hash: &str) -> bool {
    let path = result_path(dir, hash);
    std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|v| v.get("result").is_some())
}

/// Run every unit of the manifest in `dir` that has no result, with at most `jobs` workers
/// running `exe` (the `mpc-compare` binary).
pub fn run_local(
    dir: &Path,
    manifest: &Manifest,
    exe: &Path,
    jobs: usize,
    mut on_event: impl FnMut(Event),
) -> Result<Summary> {
    let jobs = jobs.max(1);
    for sub in ["units", "logs", "cache", "running"] {
        std::fs::create_dir_all(dir.join(sub))
            .with_context(|| format!("cannot create {}", dir.join(sub).display()))?;
    }
    let mut summary = Summary::default();
    let mut pending = Vec::new();
    for u in &manifest.units {
        if has_result(dir, &u.hash) {
            summary.skipped += 1;
            on_event(Event::Skipped(u));
        } else {
            pending.push(u);
        }
    }
    pending.reverse();
    let mut running: Vec<(Child, &Unit, Instant)> = Vec::new();
    while !pending.is_empty() || !running.is_empty() {
        while running.len() < jobs {
            let Some(u) = pending.pop() else { break };
            let child = spawn(dir, u, exe)?;
            on_event(Event::Started(u));
            running.push((child, u, Instant::now()));
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].0.try_wait()? {
                None => k += 1,
                Some(status) => {
                    let (_, u, t0) = running.swap_remove(k);
                    let _ = std::fs::remove_file(running_path(dir, &u.hash));
                    if status.success() && has_result(dir, &u.hash) {
                        summary.finished += 1;
                        on_event(Event::Finished(u, t0.elapsed()));
                    } else {
                        let log = log_path(dir, &u.hash);
                        summary.failed.push((u.hash.clone(), log.clone()));
                        on_event(Event::Failed(u, log));
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(summary)
}

fn spawn(dir: &Path, u: &Unit, exe: &Path) -> Result<Child> {
    let log = std::fs::File::create(log_path(dir, &u.hash))
        .with_context(|| format!("cannot create {}", log_path(dir, &u.hash).display()))?;
    let args = u
        .settings
        .solve_args(&result_path(dir, &u.hash), &cache_dir(dir));
    let child = Command::new(exe)
        .args(&args)
        .env("OMP_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start worker {}", exe.display()))?;
    let _ = std::fs::write(running_path(dir, &u.hash), child.id().to_string());
    Ok(child)
}

/// `DIR/running/<hash>.pid`: the process id of the local worker running a unit, removed when
/// it ends (left behind by a crash of the runner, which [`is_running_locally`] detects).
pub fn running_path(dir: &Path, hash: &str) -> PathBuf {
    dir.join("running").join(format!("{hash}.pid"))
}

/// Whether a local worker of this machine is running the unit now.
pub fn is_running_locally(dir: &Path, hash: &str) -> bool {
    std::fs::read_to_string(running_path(dir, hash))
        .ok()
        .and_then(|t| t.trim().parse::<u32>().ok())
        .is_some_and(|pid| {
            // The process exists and is the worker of this unit (its command line names the
            // unit's result file), not another process that reused the id.
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(&format!("{hash}.json")))
        })
}
