//! The Slurm executor: the units of a manifest that have no result and are not queued already
//! run as one `sbatch` job array, one array task per chunk of units. Each task runs the
//! project's binary (`solve`, `OMP_NUM_THREADS=1`) on its units one after the other; the unit
//! logs are `DIR/logs/<hash>.log` as with the local executor, the task's own log
//! `DIR/slurm/<submission>-task-<i>.log`.
//!
//! Every submission is recorded in `DIR/slurm/jobs.json` (job id, script, the units of each
//! task), so `sweep status` can tell queued and running units from missing and failed ones and
//! a later `sweep run` submits only the units that are neither done nor in a live job.
//!
//! The job is followed with `squeue` until none of its tasks is queued or running; the final
//! state of each task comes from `sacct` when the cluster keeps accounting (the local cluster
//! of `scripts/slurm-local.sh` does, through slurmdbd and MariaDB), waiting up to
//! [`SACCT_WAIT`] for the accounting records of every task to reach a final state; otherwise
//! from `scontrol show job`. The summary says which of the two answered.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::run::has_result;
use super::{cache_dir, log_path, result_path, Manifest, Unit};

/// Resources of the job array (`#SBATCH` lines); `None` leaves Slurm's default.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmOptions {
    #[serde(default)]
    pub partition: Option<String>,
    /// Time limit per array task (`--time`, e.g. `01:00:00`).
    #[serde(default)]
    pub time: Option<String>,
    #[serde(default)]
    pub cpus_per_task: Option<usize>,
    /// Memory per task (`--mem`, e.g. `2G`).
    #[serde(default)]
    pub mem: Option<String>,
    /// Units per array task (default 1).
    #[serde(default)]
    pub chunk: Option<usize>,
}

impl SlurmOptions {
    /// `self` with every option set in `over` replaced.
    pub fn overridden_by(&self, over: &SlurmOptions) -> SlurmOptions {
        SlurmOptions {
            partition: over.partition.clone().or(self.partition.clone()),
            time: over.time.clone().or(self.time.clone()),
            cpus_per_task: over.cpus_per_task.or(self.cpus_per_task),
            mem: over.mem.clone().or(self.mem.clone()),
            chunk: over.chunk.or(self.chunk),
        }
    }

    /// Reject values sbatch would refuse or that would break the script, one line each.
    pub fn check(&self) -> Result<()> {
        if self.chunk == Some(0) {
            bail!("slurm chunk must be at least 1 unit per array task");
        }
        if self.cpus_per_task == Some(0) {
            bail!("slurm cpus_per_task must be at least 1");
        }
        let plain = |what: &str, v: &Option<String>, ok: fn(char) -> bool| -> Result<()> {
            match v {
                Some(s) if s.is_empty() || !s.chars().all(ok) => {
                    bail!("slurm {what} '{s}' has characters sbatch does not accept here")
                }
                _ => Ok(()),
            }
        };
        plain("partition", &self.partition, |c| {
            c.is_ascii_alphanumeric() || "_-.,".contains(c)
        })?;
        plain("time", &self.time, |c| {
            c.is_ascii_digit() || ":-".contains(c)
        })?;
        plain("mem", &self.mem, |c| c.is_ascii_alphanumeric())?;
        Ok(())
    }
}

/// One submission of `DIR/slurm/jobs.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Submission {
    pub job_id: String,
    pub script: PathBuf,
    /// The unit hashes of array task i.
    pub tasks: Vec<Vec<String>>,
}

/// `DIR/slurm/jobs.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Jobs {
    pub submissions: Vec<Submission>,
}

pub fn slurm_dir(dir: &Path) -> PathBuf {
    dir.join("slurm")
}

fn jobs_path(dir: &Path) -> PathBuf {
    slurm_dir(dir).join("jobs.json")
}

impl Jobs {
    pub fn load(dir: &Path) -> Result<Jobs> {
        let path = jobs_path(dir);
        if !path.exists() {
            return Ok(Jobs::default());
        }
        let v = crate::io::read_json(&path, "Slurm job list")?;
        serde_json::from_value(v).with_context(|| format!("{}: not a job list", path.display()))
    }

    fn save(&self, dir: &Path) -> Result<()> {
        crate::io::write_json(&jobs_path(dir), self)
    }
}

/// The state of an array task as Slurm reports it (`PENDING`, `RUNNING`, `COMPLETED`,
/// `FAILED`, `TIMEOUT`, `CANCELLED`, ...) with its exit code (`3:0`).
#[derive(Debug, Clone, PartialEq)]
pub struct TaskState {
    pub state: String,
    pub exit_code: String,
}

/// A one-line error when the Slurm commands are missing or the controller does not answer.
pub fn check_cluster() -> Result<()> {
    for cmd in ["sbatch", "squeue"] {
        if find_on_path(cmd).is_none() {
            bail!("{cmd} not found on PATH: --executor slurm needs a Slurm cluster (start a local one with scripts/slurm-local.sh start)");
        }
    }
    let o = Command::new("squeue")
        .args(["-h", "-o", "%i"])
        .stdin(Stdio::null())
        .output()
        .context("cannot run squeue")?;
    if !o.status.success() {
        let msg = String::from_utf8_lossy(&o.stderr);
        bail!(
            "the Slurm controller does not answer (squeue: {}); start the local cluster with scripts/slurm-local.sh start",
            msg.lines().next().unwrap_or("no message").trim()
        );
    }
    Ok(())
}

fn find_on_path(cmd: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(cmd))
            .find(|f| f.is_file())
    })
}

/// Single-quote `s` for bash.
fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=,:+".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// The job-array script running `tasks` (unit lists) of the sweep in `dir` (absolute) with the
/// binary `exe`; submission number `n` names the task logs.
pub fn job_script(
    dir: &Path,
    name: &str,
    exe: &Path,
    tasks: &[Vec<&Unit>],
    opts: &SlurmOptions,
    n: usize,
) -> String {
    let d = |p: &Path| quote(&p.display().to_string());
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name={}\n", quote(&format!("sweep-{name}")));
    s += &format!("#SBATCH --array=0-{}\n", tasks.len().saturating_sub(1));
    s += &format!(
        "#SBATCH --output={}\n",
        d(&slurm_dir(dir).join(format!("{n}-task-%a.log")))
    );
    s += &format!(
        "#SBATCH --cpus-per-task={}\n",
        opts.cpus_per_task.unwrap_or(1)
    );
    if let Some(p) = &opts.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &opts.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    if let Some(m) = &opts.mem {
        s += &format!("#SBATCH --mem={m}\n");
    }
    s += "# Written by `mpc-compare sweep run --executor slurm`: each array task runs its units\n";
    s += "# one after the other (a log per unit in logs/) and exits non-zero if one failed.\n";
    s += "set -u\nexport OMP_NUM_THREADS=1\n";
    s += &format!("cd {}\n", d(dir));
    s += "failed=0\n";
    s += "unit() {\n  local hash=$1 log=$2; shift 2\n  echo \"unit $hash: start $(date -u +%FT%TZ) on $(hostname)\"\n  if \"$@\" >\"$log\" 2>&1; then\n    echo \"unit $hash: done $(date -u +%FT%TZ)\"\n  else\n    echo \"unit $hash: FAILED with exit status $? (log $log)\"\n    failed=1\n  fi\n}\n";
    s += "case \"$SLURM_ARRAY_TASK_ID\" in\n";
    for (i, units) in tasks.iter().enumerate() {
        s += &format!("{i})\n");
        for u in units {
            let args = u
                .settings
                .solve_args(&result_path(dir, &u.hash), &cache_dir(dir));
            let cmd: Vec<String> = std::iter::once(d(exe))
                .chain(args.iter().map(|a| quote(a)))
                .collect();
            s += &format!(
                "  unit {} {} {}\n",
                u.hash,
                d(&log_path(dir, &u.hash)),
                cmd.join(" ")
            );
        }
        s += "  ;;\n";
    }
    s += "*)\n  echo \"no units for array task $SLURM_ARRAY_TASK_ID\"; exit 2 ;;\nesac\nexit $failed\n";
    s
}

/// What the caller's callback hears while a job runs.
#[derive(Debug, Clone)]
pub enum Event<'a> {
    Submitted {
        job_id: &'a str,
        units: usize,
        tasks: usize,
        script: &'a Path,
    },
    /// Units with a result among those submitted, and (queued, running) tasks.
    Progress {
        done: usize,
        queued: usize,
        running: usize,
    },
}

/// The end of a Slurm run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    pub job_id: Option<String>,
    /// Units with a result before the submission.
    pub skipped: usize,
    /// Units left out because a live job of an earlier submission holds them.
    pub in_live_job: usize,
    pub finished: usize,
    /// (array task, state, exit code, task log) of every task that did not complete.
    pub failed_tasks: Vec<(usize, String, String, PathBuf)>,
    /// (hash, unit log) of every submitted unit without a result at the end.
    pub failed_units: Vec<(String, PathBuf)>,
    /// Where the final task states came from: `sacct` or `scontrol`.
    pub states_from: Option<&'static str>,
}

/// How long to wait for slurmdbd to hold the final state of every task of a finished job
/// (slurmctld sends its records asynchronously) before reading them from `scontrol`.
pub const SACCT_WAIT: Duration = Duration::from_secs(15);

/// States after which an array task does not change any more.
fn is_final(state: &str) -> bool {
    !matches!(
        state,
        "PENDING"
            | "RUNNING"
            | "COMPLETING"
            | "CONFIGURING"
            | "REQUEUED"
            | "RESIZING"
            | "SUSPENDED"
    )
}

/// Live (queued or running) array tasks of `job_id`: task index -> state. Errors when squeue
/// fails.
pub fn live_tasks(job_id: &str) -> Result<BTreeMap<usize, String>> {
    let o = Command::new("squeue")
        .args(["-h", "-r", "-j", job_id, "-o", "%K %T"])
        .stdin(Stdio::null())
        .output()
        .context("cannot run squeue")?;
    let out = String::from_utf8_lossy(&o.stdout);
    if !o.status.success() {
        // squeue refuses an id the controller has forgotten: nothing of it is live.
        let err = String::from_utf8_lossy(&o.stderr);
        if err.contains("Invalid job id") {
            return Ok(BTreeMap::new());
        }
        bail!("squeue: {}", err.lines().next().unwrap_or("failed").trim());
    }
    let mut live = BTreeMap::new();
    for line in out.lines() {
        let mut it = line.split_whitespace();
        if let (Some(k), Some(state)) = (it.next(), it.next()) {
            if let Ok(i) = k.parse::<usize>() {
                live.insert(i, state.to_string());
            } else if let Some(range) = k.strip_prefix('[') {
                // A pending remainder of the array, e.g. "[2-5]" or "[3,5-7%2]".
                let range = range.trim_end_matches(']');
                let range = range.split('%').next().unwrap_or("");
                for part in range.split(',') {
                    let mut ab = part.splitn(2, '-');
                    let a = ab.next().and_then(|v| v.parse::<usize>().ok());
                    let b = ab.next().and_then(|v| v.parse::<usize>().ok()).or(a);
                    if let (Some(a), Some(b)) = (a, b) {
                        for i in a..=b {
                            live.insert(i, state.to_string());
                        }
                    }
                }
            }
        }
    }
    Ok(live)
}

/// Final states of the `ntasks` array tasks of `job_id` and where they came from: from sacct
/// once it holds a final state for every task (polled up to [`SACCT_WAIT`]), else from
/// `scontrol show job`.
pub fn final_states(
    job_id: &str,
    ntasks: usize,
) -> Result<(BTreeMap<usize, TaskState>, &'static str)> {
    let start = std::time::Instant::now();
    while let Some(states) = sacct_states(job_id) {
        if (0..ntasks).all(|i| states.get(&i).is_some_and(|s| is_final(&s.state))) {
            return Ok((states, "sacct"));
        }
        if start.elapsed() > SACCT_WAIT {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    Ok((scontrol_states(job_id)?, "scontrol"))
}

/// The task states sacct holds for `job_id`; `None` when sacct does not answer (no accounting).
fn sacct_states(job_id: &str) -> Option<BTreeMap<usize, TaskState>> {
    let mut states = BTreeMap::new();
    let sacct = Command::new("sacct")
        .args(["-n", "-P", "-X", "-j", job_id, "-o", "JobID,State,ExitCode"])
        .stdin(Stdio::null())
        .output();
    if let Ok(o) = sacct {
        if o.status.success() {
            for line in String::from_utf8_lossy(&o.stdout).lines() {
                let f: Vec<&str> = line.split('|').collect();
                if f.len() == 3 {
                    if let Some(i) = f[0]
                        .rsplit_once('_')
                        .and_then(|(_, i)| i.parse::<usize>().ok())
                    {
                        states.insert(
                            i,
                            TaskState {
                                state: f[1].split_whitespace().next().unwrap_or("").to_string(),
                                exit_code: f[2].to_string(),
                            },
                        );
                    }
                }
            }
            return Some(states);
        }
    }
    None
}

/// The task states `scontrol show job` holds for `job_id` (finished jobs for `MinJobAge`).
fn scontrol_states(job_id: &str) -> Result<BTreeMap<usize, TaskState>> {
    let mut states = BTreeMap::new();
    let o = Command::new("scontrol")
        .args(["show", "job", job_id, "-o"])
        .stdin(Stdio::null())
        .output()
        .context("cannot run scontrol")?;
    for line in String::from_utf8_lossy(&o.stdout).lines() {
        let field = |key: &str| {
            line.split_whitespace()
                .find_map(|kv| kv.strip_prefix(key))
                .map(str::to_string)
        };
        if let (Some(i), Some(state)) = (
            field("ArrayTaskId=").and_then(|v| v.parse::<usize>().ok()),
            field("JobState="),
        ) {
            states.insert(
                i,
                TaskState {
                    state,
                    exit_code: field("ExitCode=").unwrap_or_default(),
                },
            );
        }
    }
    Ok(states)
}

/// Unit hashes held by live tasks of earlier submissions (queued or running), with their state.
pub fn units_in_live_jobs(dir: &Path) -> Result<BTreeMap<String, String>> {
    let jobs = Jobs::load(dir)?;
    let mut held = BTreeMap::new();
    for sub in &jobs.submissions {
        let live = live_tasks(&sub.job_id)?;
        for (i, state) in live {
            for h in sub.tasks.get(i).into_iter().flatten() {
                held.insert(h.clone(), state.clone());
            }
        }
    }
    Ok(held)
}

/// Submit the units of `manifest` that have no result and no live job as one job array and
/// follow it to its end (`poll` between squeue calls).
pub fn run_slurm(
    dir: &Path,
    manifest: &Manifest,
    exe: &Path,
    opts: &SlurmOptions,
    poll: Duration,
    mut on_event: impl FnMut(Event),
) -> Result<Summary> {
    opts.check()?;
    check_cluster()?;
    let dir =
        &std::fs::canonicalize(dir).with_context(|| format!("cannot resolve {}", dir.display()))?;
    for sub in ["units", "logs", "cache", "slurm"] {
        std::fs::create_dir_all(dir.join(sub))
            .with_context(|| format!("cannot create {}", dir.join(sub).display()))?;
    }
    let held = units_in_live_jobs(dir)?;
    let mut summary = Summary::default();
    let mut pending: Vec<&Unit> = Vec::new();
    for u in &manifest.units {
        if has_result(dir, &u.hash) {
            summary.skipped += 1;
        } else if held.contains_key(&u.hash) {
            summary.in_live_job += 1;
        } else {
            pending.push(u);
        }
    }
    if pending.is_empty() {
        return Ok(summary);
    }
    let chunk = opts.chunk.unwrap_or(1);
    let tasks: Vec<Vec<&Unit>> = pending.chunks(chunk).map(|c| c.to_vec()).collect();
    let mut jobs = Jobs::load(dir)?;
    let n = jobs.submissions.len() + 1;
    let script_path = slurm_dir(dir).join(format!("{n}-array.sh"));
    let name = manifest.name.as_deref().unwrap_or("sweep");
    let script = job_script(dir, name, exe, &tasks, opts, n);
    std::fs::write(&script_path, script)
        .with_context(|| format!("cannot write {}", script_path.display()))?;
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(&script_path)
        .current_dir(dir)
        .stdin(Stdio::null())
        .output()
        .context("cannot run sbatch")?;
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        bail!(
            "sbatch refused {}: {}",
            script_path.display(),
            err.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    let job_id = String::from_utf8_lossy(&o.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .to_string();
    if job_id.is_empty() {
        bail!("sbatch printed no job id for {}", script_path.display());
    }
    jobs.submissions.push(Submission {
        job_id: job_id.clone(),
        script: script_path.clone(),
        tasks: tasks
            .iter()
            .map(|t| t.iter().map(|u| u.hash.clone()).collect())
            .collect(),
    });
    jobs.save(dir)?;
    on_event(Event::Submitted {
        job_id: &job_id,
        units: pending.len(),
        tasks: tasks.len(),
        script: &script_path,
    });
    summary.job_id = Some(job_id.clone());
    loop {
        let live = live_tasks(&job_id)?;
        let done = pending.iter().filter(|u| has_result(dir, &u.hash)).count();
        let running = live.values().filter(|s| s.as_str() == "RUNNING").count();
        on_event(Event::Progress {
            done,
            queued: live.len() - running,
            running,
        });
        if live.is_empty() {
            break;
        }
        std::thread::sleep(poll);
    }
    let (states, from) = final_states(&job_id, tasks.len())?;
    summary.states_from = Some(from);
    for (i, units) in tasks.iter().enumerate() {
        let (state, exit_code) = states
            .get(&i)
            .map(|s| (s.state.clone(), s.exit_code.clone()))
            .unwrap_or_else(|| ("UNKNOWN".into(), "-".into()));
        let all_done = units.iter().all(|u| has_result(dir, &u.hash));
        if state != "COMPLETED" || !all_done {
            summary.failed_tasks.push((
                i,
                state,
                exit_code,
                slurm_dir(dir).join(format!("{n}-task-{i}.log")),
            ));
        }
    }
    let mut seen = BTreeSet::new();
    for u in &pending {
        if has_result(dir, &u.hash) {
            summary.finished += 1;
        } else if seen.insert(u.hash.clone()) {
            summary
                .failed_units
                .push((u.hash.clone(), log_path(dir, &u.hash)));
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_keeps_plain_words_and_escapes_the_rest() {
        assert_eq!(quote("--plant"), "--plant");
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's"), r"'it'\''s'");
    }

    #[test]
    fn options_are_checked_and_flags_override_the_spec() {
        let spec = SlurmOptions {
            partition: Some("batch".into()),
            chunk: Some(4),
            ..Default::default()
        };
        let flags = SlurmOptions {
            chunk: Some(2),
            ..Default::default()
        };
        let o = spec.overridden_by(&flags);
        assert_eq!(o.chunk, Some(2));
        assert_eq!(o.partition.as_deref(), Some("batch"));
        let bad = SlurmOptions {
            time: Some("1h; rm".into()),
            ..Default::default()
        };
        assert!(format!("{:#}", bad.check().unwrap_err()).contains("slurm time"));
        let zero = SlurmOptions {
            chunk: Some(0),
            ..Default::default()
        };
        assert!(zero.check().is_err());
    }
}
