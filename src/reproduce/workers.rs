//! Closed loops of a scenario as worker processes: each row is one `mpc-compare solve` (the
//! project's own binary, `OMP_NUM_THREADS=1`), at most `jobs` at a time, so the rows of the
//! 14-day dry-weather scenario share the machine's cores. CasADi and MUMPS keep global state, so
//! the rows run in separate processes, not threads.
//!
//! A worker writes its run file (`solve --out`, atomically) and its log; the result is read
//! back from that file, so a row computed by a worker is the same closed loop as one computed
//! in the reproducing process (same setup: [`crate::study::setup_from`] from the same start
//! with the same cache; `tests/bsm1_dry_weather.rs` compares both routes).
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use crate::nlp::blas::Blas;
use crate::sim::closed_loop::ClosedLoopResult;

/// How the rows of a scenario run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Workers {
    /// At most this many rows at a time; 1 runs every row in the reproducing process.
    pub jobs: usize,
    /// The `mpc-compare` binary the workers run (required with `jobs` > 1).
    pub exe: Option<PathBuf>,
    /// The OpenBLAS of every worker's IPOPT (`solve --blas`), the reproducing process's.
    pub blas: Blas,
}

impl Workers {
    /// Every row in the reproducing process, one after the other.
    pub fn in_process() -> Self {
        Workers {
            jobs: 1,
            exe: None,
            blas: Blas::Wheel,
        }
    }

    /// `jobs` worker processes running `exe`.
    pub fn processes(jobs: usize, exe: PathBuf) -> Self {
        Workers {
            jobs: jobs.max(1),
            exe: Some(exe),
            blas: Blas::Wheel,
        }
    }

    /// The same workers with `blas` (`--blas` of `reproduce`, passed on to each worker).
    pub fn with_blas(self, blas: Blas) -> Self {
        Workers { blas, ..self }
    }

    /// The executable, when rows run as worker processes.
    pub fn pooled(&self) -> Option<&Path> {
        self.exe.as_deref().filter(|_| self.jobs > 1)
    }
}

/// One dry-weather row for a worker: `solve` of `model` with `controller` on the influent
/// `influent` over `steps` steps, writing `run_file`.
#[derive(Debug, Clone)]
pub struct RowJob {
    pub model: String,
    pub controller: String,
    pub influent: String,
    /// The training data's excitation (`solve --excitation`), when the row has a surrogate.
    pub excitation: Option<String>,
    pub steps: usize,
    /// The common warm-up before the controller (`solve --warm-up`).
    pub warm_up: crate::sim::warm_up::WarmUp,
    pub run_file: PathBuf,
    pub log_file: PathBuf,
    /// The row needs the preparation of [`run_rows`] (its surrogate fitted) before it starts.
    pub needs_preparation: bool,
}

impl RowJob {
    /// The worker's arguments (the cache is the reproduction's `cache/`).
    pub fn args(&self, cache: &Path) -> Vec<String> {
        let mut args: Vec<String> = vec![
            "solve".into(),
            "--plant".into(),
            "bsm1".into(),
            "--model".into(),
            self.model.clone(),
            "--controller".into(),
            self.controller.clone(),
            "--influent".into(),
            self.influent.clone(),
            "--steps".into(),
            self.steps.to_string(),
            "--out-dir".into(),
            cache.display().to_string(),
            "--out".into(),
            self.run_file.display().to_string(),
        ];
        if self.warm_up != crate::sim::warm_up::WarmUp::None {
            args.extend(["--warm-up".into(), self.warm_up.name().into()]);
        }
        if let (Some(e), false) = (&self.excitation, self.model == "original") {
            args.extend(["--excitation".into(), e.clone()]);
        }
        args
    }
}

/// A finished row: its closed loop (or why there is none) and the worker's wall time.
pub struct RowOutcome {
    pub result: Result<ClosedLoopResult>,
    pub wall_seconds: f64,
}

/// Run `jobs` (in this order of start) with at most `workers.jobs` processes; `on_done(i,
/// outcome)` for each job as it finishes. Returns the outcomes in the order of `jobs`.
///
/// `prepare` runs once, in this process, as soon as every job before the first one that
/// [`RowJob::needs_preparation`] has started (first, if none does), while those workers run (so fitting the
/// surrogates overlaps the original model's rows instead of idling the other cores); the jobs
/// that need it start after it. If it fails, the running workers are stopped and its error
/// returned.
pub fn run_rows(
    workers: &Workers,
    exe: &Path,
    cache: &Path,
    jobs: &[RowJob],
    prepare: impl FnOnce() -> Result<()>,
    mut on_done: impl FnMut(usize, &RowOutcome),
) -> Result<Vec<RowOutcome>> {
    let mut outcomes: Vec<Option<RowOutcome>> = (0..jobs.len()).map(|_| None).collect();
    let mut next = 0;
    let mut running: Vec<(Child, usize, Instant)> = Vec::new();
    let mut prepare = Some(prepare);
    if !jobs.iter().any(|j| j.needs_preparation) {
        if let Some(p) = prepare.take() {
            p()?;
        }
    }
    while next < jobs.len() || !running.is_empty() {
        while running.len() < workers.jobs.max(1)
            && next < jobs.len()
            && (prepare.is_none() || !jobs[next].needs_preparation)
        {
            let job = &jobs[next];
            // A result left by an earlier, interrupted run must not be read as this one's.
            let _ = std::fs::remove_file(&job.run_file);
            running.push((spawn(exe, cache, job, workers.blas)?, next, Instant::now()));
            next += 1;
        }
        let waiting = next < jobs.len() && jobs[next].needs_preparation;
        if let (true, Some(p)) = (waiting, prepare.take()) {
            if let Err(e) = p() {
                for (child, _, _) in &mut running {
                    let _ = child.kill();
                    let _ = child.wait();
                }
                return Err(e);
            }
            continue;
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].0.try_wait()? {
                None => k += 1,
                Some(status) => {
                    let (_, i, t0) = running.swap_remove(k);
                    let result = read_row(&jobs[i], status.success());
                    // The closed loop's own wall time: a worker that ends while `prepare`
                    // runs is collected only after it.
                    let wall_seconds = match &result {
                        Ok(r) => r.wall_seconds,
                        Err(_) => t0.elapsed().as_secs_f64(),
                    };
                    let outcome = RowOutcome {
                        result,
                        wall_seconds,
                    };
                    on_done(i, &outcome);
                    outcomes[i] = Some(outcome);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(outcomes
        .into_iter()
        .map(|o| o.expect("every job ran"))
        .collect())
}

fn spawn(exe: &Path, cache: &Path, job: &RowJob, blas: Blas) -> Result<Child> {
    let log = std::fs::File::create(&job.log_file)
        .with_context(|| format!("cannot create {}", job.log_file.display()))?;
    Command::new(exe)
        .args(job.args(cache))
        .args(["--blas", blas.name()])
        .env("OMP_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start worker {}", exe.display()))
}

/// The closed loop a worker wrote, or the last line of its log when it failed.
fn read_row(job: &RowJob, success: bool) -> Result<ClosedLoopResult> {
    if !success {
        let log = std::fs::read_to_string(&job.log_file).unwrap_or_default();
        let last = log
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("no output");
        bail!(
            "worker failed ({}): {last}",
            job.log_file
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
        );
    }
    let doc = crate::io::read_json(&job.run_file, "run file")?;
    let result = doc
        .get("result")
        .cloned()
        .with_context(|| format!("{}: no closed-loop result", job.run_file.display()))?;
    serde_json::from_value(result)
        .with_context(|| format!("{}: not a closed-loop result", job.run_file.display()))
}
