//! `mpc-compare sweep plan|run|collect`: grids of closed loops (see the library's
//! [`mpc_compare::sweep`] for the sweep file and the manifest).
use std::path::PathBuf;

use anyhow::{bail, Result};
use mpc_compare::sweep::run::{run_local, Event};
use mpc_compare::sweep::slurm::{run_slurm, SlurmOptions};
use mpc_compare::sweep::status::{unit_status, UnitStatus};
use mpc_compare::sweep::{Manifest, SweepSpec};

const EXAMPLES: &str = "Examples:
  mpc-compare sweep plan examples/sweep_alkylation_tpwl.toml --out sweeps/tpwl
  mpc-compare sweep run sweeps/tpwl --executor local -j 2
  mpc-compare sweep run sweeps/tpwl --executor slurm --time 01:00:00 --chunk 4
  mpc-compare sweep status sweeps/tpwl
  mpc-compare sweep collect sweeps/tpwl";

/// Sweeps: plan a grid of closed loops from a sweep file, run it (resumable), collect it.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// Expand a sweep file (TOML or JSON) into run units and write DIR/manifest.json.
    Plan {
        /// The sweep file (.toml or .json).
        spec: PathBuf,
        /// The sweep directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the units of DIR that have no result yet (re-running resumes).
    Run {
        /// The sweep directory (with manifest.json).
        dir: PathBuf,
        /// Executor: local (worker processes on this machine) or slurm (one sbatch job array,
        /// followed with squeue until it ends).
        #[arg(long, default_value = "local")]
        executor: String,
        /// Worker processes of the local executor (each single-threaded: OMP_NUM_THREADS=1).
        #[arg(short = 'j', long, default_value_t = 1)]
        jobs: usize,
        #[command(flatten)]
        slurm: SlurmArgs,
    },
    /// Show every unit of DIR as done, running, queued, failed or missing.
    Status {
        /// The sweep directory (with manifest.json).
        dir: PathBuf,
    },
    /// Tabulate every unit and draw the solve-time vs economic-loss figures.
    Collect {
        /// The sweep directory (with manifest.json).
        dir: PathBuf,
        /// Where the table and figures go (default DIR/collect).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Resources of `--executor slurm`; each overrides the sweep file's `[slurm]` table.
#[derive(clap::Args)]
struct SlurmArgs {
    /// Slurm partition (default: the cluster's default partition).
    #[arg(long, help_heading = "Slurm executor")]
    partition: Option<String>,
    /// Time limit per array task, e.g. 01:00:00 (default: the partition's).
    #[arg(long, help_heading = "Slurm executor")]
    time: Option<String>,
    /// CPUs per array task (default 1; the units run single-threaded).
    #[arg(long, help_heading = "Slurm executor")]
    cpus_per_task: Option<usize>,
    /// Memory per array task, e.g. 2G (default: the partition's).
    #[arg(long, help_heading = "Slurm executor")]
    mem: Option<String>,
    /// Units per array task (default 1).
    #[arg(long, help_heading = "Slurm executor")]
    chunk: Option<usize>,
    /// Seconds between squeue calls while following the job.
    #[arg(long, default_value_t = 2.0, help_heading = "Slurm executor")]
    poll: f64,
}

impl SlurmArgs {
    fn given(&self) -> bool {
        self.partition.is_some()
            || self.time.is_some()
            || self.cpus_per_task.is_some()
            || self.mem.is_some()
            || self.chunk.is_some()
    }
}

pub fn run(a: Args) -> Result<()> {
    match a.command {
        Sub::Plan { spec, out } => {
            let s = SweepSpec::load(&spec)?;
            let m = s.plan(&out)?;
            eprintln!(
                "planned {} units into {}",
                m.units.len(),
                mpc_compare::sweep::manifest_path(&out).display()
            );
            Ok(())
        }
        Sub::Run {
            dir,
            executor,
            jobs,
            slurm,
        } => {
            match executor.as_str() {
                "local" => {
                    if slurm.given() {
                        bail!("--partition, --time, --cpus-per-task, --mem and --chunk apply to --executor slurm only");
                    }
                }
                "slurm" => return run_on_slurm(&dir, &slurm),
                other => bail!("unknown --executor '{other}'; valid: local, slurm"),
            }
            if jobs == 0 {
                bail!("-j must be at least 1");
            }
            let m = Manifest::load(&dir)?;
            let exe = std::env::current_exe()?;
            let bar = indicatif::ProgressBar::new(m.units.len() as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{msg} [{bar:40}] {pos}/{len} units, eta {eta}",
                )
                .expect("valid template"),
            );
            bar.set_message(format!("sweep {}", m.name.as_deref().unwrap_or("")));
            let summary = run_local(&dir, &m, &exe, jobs, |e| match e {
                Event::Skipped(_) => bar.inc(1),
                Event::Started(_) => {}
                Event::Finished(u, t) => {
                    bar.inc(1);
                    bar.println(format!(
                        "done {} ({} {} {}, {:.1} s)",
                        u.hash,
                        u.settings.plant,
                        u.settings.model,
                        u.settings.controller,
                        t.as_secs_f64()
                    ));
                }
                Event::Failed(u, log) => {
                    bar.inc(1);
                    bar.println(format!("FAILED {} (log {})", u.hash, log.display()));
                }
            })?;
            bar.finish_and_clear();
            eprintln!(
                "sweep {}: {} run, {} skipped (result present), {} failed",
                dir.display(),
                summary.finished,
                summary.skipped,
                summary.failed.len()
            );
            if let Some((hash, log)) = summary.failed.first() {
                bail!(
                    "{} units failed, e.g. {hash} (log {}); re-run to retry them",
                    summary.failed.len(),
                    log.display()
                );
            }
            Ok(())
        }
        Sub::Status { dir } => {
            let m = Manifest::load(&dir)?;
            let (status, note) = unit_status(&dir, &m)?;
            println!("| unit | plant | model | controller | status |");
            println!("|---|---|---|---|---|");
            for (u, st) in m.units.iter().zip(&status) {
                println!(
                    "| {} | {} | {} | {} | {} |",
                    u.hash,
                    u.settings.plant,
                    u.settings.model,
                    u.settings.controller,
                    st.name()
                );
            }
            if let Some(n) = note {
                eprintln!("{n}");
            }
            let count = |s: UnitStatus| status.iter().filter(|x| **x == s).count();
            eprintln!(
                "sweep {}: {} units: {} done, {} running, {} queued, {} failed, {} missing",
                dir.display(),
                m.units.len(),
                count(UnitStatus::Done),
                count(UnitStatus::Running),
                count(UnitStatus::Queued),
                count(UnitStatus::Failed),
                count(UnitStatus::Missing)
            );
            Ok(())
        }
        Sub::Collect { dir, out } => {
            let m = Manifest::load(&dir)?;
            let out = out.unwrap_or_else(|| dir.join("collect"));
            let c = mpc_compare::sweep::collect::collect(&dir, &m, &out)?;
            print!("{}", c.table.markdown());
            for n in &c.notes {
                eprintln!("{n}");
            }
            eprintln!(
                "wrote {}/sweep.{{md,csv,json}} and {} figures; {} of {} units have no result",
                out.display(),
                c.figures.len(),
                c.missing,
                m.units.len()
            );
            Ok(())
        }
    }
}

/// `sweep run DIR --executor slurm`.
fn run_on_slurm(dir: &std::path::Path, a: &SlurmArgs) -> Result<()> {
    if !(a.poll.is_finite() && a.poll > 0.0) {
        bail!("--poll must be a positive number of seconds");
    }
    let m = Manifest::load(dir)?;
    let flags = SlurmOptions {
        partition: a.partition.clone(),
        time: a.time.clone(),
        cpus_per_task: a.cpus_per_task,
        mem: a.mem.clone(),
        chunk: a.chunk,
    };
    let opts = m
        .spec
        .slurm
        .clone()
        .unwrap_or_default()
        .overridden_by(&flags);
    let exe = std::env::current_exe()?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} units, elapsed {elapsed}",
        )
        .expect("valid template"),
    );
    let summary = run_slurm(
        dir,
        &m,
        &exe,
        &opts,
        std::time::Duration::from_secs_f64(a.poll),
        |e| match e {
            mpc_compare::sweep::slurm::Event::Submitted {
                job_id,
                units,
                tasks,
                script,
            } => {
                bar.set_length(units as u64);
                bar.suspend(|| {
                    eprintln!(
                        "submitted job {job_id}: {units} units in {tasks} array tasks ({})",
                        script.display()
                    )
                });
            }
            mpc_compare::sweep::slurm::Event::Progress {
                done,
                queued,
                running,
            } => {
                bar.set_position(done as u64);
                bar.set_message(format!("{running} tasks running, {queued} queued"));
            }
        },
    )?;
    bar.finish_and_clear();
    if let Some(from) = summary.states_from {
        eprintln!("final task states from {from}");
    }
    for (i, state, code, log) in &summary.failed_tasks {
        eprintln!(
            "array task {i}: {state} (exit {code}), log {}",
            log.display()
        );
    }
    eprintln!(
        "sweep {}: {} run{}, {} skipped (result present), {} in a live job of an earlier submission, {} failed",
        dir.display(),
        summary.finished,
        summary
            .job_id
            .as_ref()
            .map(|j| format!(" in Slurm job {j}"))
            .unwrap_or_default(),
        summary.skipped,
        summary.in_live_job,
        summary.failed_units.len()
    );
    if let Some((hash, log)) = summary.failed_units.first() {
        bail!(
            "{} units failed, e.g. {hash} (log {}); `sweep run` again re-submits only them",
            summary.failed_units.len(),
            log.display()
        );
    }
    if !summary.failed_tasks.is_empty() {
        bail!(
            "{} array tasks did not complete; see their logs above",
            summary.failed_tasks.len()
        );
    }
    Ok(())
}
