//! `mpc-compare sweep plan|run|collect`: grids of closed loops (see the library's
//! [`mpc_compare::sweep`] for the sweep file and the manifest).
use std::path::PathBuf;

use anyhow::{bail, Result};
use mpc_compare::sweep::run::{run_local, Event};
use mpc_compare::sweep::{Manifest, SweepSpec};

const EXAMPLES: &str = "Examples:
  mpc-compare sweep plan examples/sweep_alkylation_tpwl.toml --out sweeps/tpwl
  mpc-compare sweep run sweeps/tpwl --executor local -j 2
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
        /// Executor: local (worker processes on this machine).
        #[arg(long, default_value = "local")]
        executor: String,
        /// Worker processes (each single-threaded: OMP_NUM_THREADS=1).
        #[arg(short = 'j', long, default_value_t = 1)]
        jobs: usize,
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
        } => {
            match executor.as_str() {
                "local" => {}
                "slurm" => bail!("--executor slurm is not supported yet; use --executor local"),
                other => bail!("unknown --executor '{other}'; valid: local"),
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
