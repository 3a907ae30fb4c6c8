//! `mpc-compare reproduce`: the whole study, tables, figures and report.
use std::path::PathBuf;

use anyhow::{bail, Result};
use mpc_compare::reproduce::workers::Workers;
use mpc_compare::reproduce::{Options, CONTROLLERS, PLANTS};

const EXAMPLES: &str = "Examples:
  mpc-compare reproduce --quick
  mpc-compare reproduce --plant alkylation --out results/reproduce
  mpc-compare reproduce --plant bsm1 --quick --dry-weather on
  mpc-compare reproduce --plant bsm1 --dry-weather only -j 2 --out results/dry
  mpc-compare reproduce --quick --solver ipopt,qp,rti";

/// The whole study: data, surrogates, open-loop and closed-loop tables for every model and
/// controller, figures, report.md (verdicts on the paper's conclusions) and manifest.json.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation, bsm1 or all.
    #[arg(long, default_value = "all")]
    plant: String,
    /// Short closed loops (alkylation 4 steps, BSM1 3 steps): the whole run in a few minutes.
    #[arg(long)]
    quick: bool,
    /// Output directory (tables, figures, report.md, manifest.json; cache/ inside).
    #[arg(long, default_value = "results/reproduce")]
    out: PathBuf,
    /// Regenerate the data and refit every surrogate even when cached.
    #[arg(long)]
    force: bool,
    /// The BSM1 dry-weather scenario (14 days, its own IWA table and figures): on, off, or
    /// only (that scenario alone, with the training data and surrogates it needs; default: on
    /// in the full run, off with --quick; --quick with on or only runs 6 steps).
    #[arg(long)]
    dry_weather: Option<String>,
    /// Worker processes for the dry-weather rows (default: the online CPUs); 1 runs every row
    /// in this process, one after the other.
    #[arg(long, short = 'j')]
    jobs: Option<usize>,
    /// Dry-weather scenario: `pi` runs days 0-7 under the default PI strategy (KLa5 in [0, 240])
    /// for every row and each controller from the plant state at day 7 over days 7-14 (the IWA
    /// window; half the steps). A deviation from the benchmark protocol, which runs every
    /// controller over the 14 days; named in the table's caption and the manifest. `none`
    /// (default): the protocol.
    #[arg(long, default_value = "none")]
    dry_warm_up: String,
    /// A `solve --out` file of the BSM1 original-model EMPC with a long horizon over the same
    /// steps (e.g. `solve --plant bsm1 --controller empc --steps 48 --horizon 48`): the BSM1
    /// EMPC table gets each row's gap to it.
    #[arg(long)]
    bsm1_reference: Option<PathBuf>,
    /// Per-step methods, comma-separated (ipopt, fatrop, qp, rti): IPOPT always runs (the
    /// reference, the tables' own columns); each other method adds a column group (time per
    /// step, objective, objective relative to IPOPT, failures) to the closed-loop tables, a dash
    /// with the reason where it does not apply.
    #[arg(long, value_delimiter = ',')]
    solver: Vec<String>,
    #[command(flatten)]
    data: super::options::DataArgs,
    #[command(flatten)]
    blas: super::options::BlasArgs,
}

pub fn run(a: Args) -> Result<()> {
    let plants: Vec<String> = match a.plant.as_str() {
        "all" => PLANTS.iter().map(|s| s.to_string()).collect(),
        p if PLANTS.contains(&p) => vec![p.to_string()],
        other => bail!("unknown plant '{other}'; valid: {}, all", PLANTS.join(", ")),
    };
    let (dry_weather, dry_weather_only) = match a.dry_weather.as_deref() {
        None => (!a.quick, false),
        Some("on") => (true, false),
        Some("off") => (false, false),
        Some("only") => (true, true),
        Some(other) => bail!("unknown --dry-weather '{other}'; valid: on, off, only"),
    };
    if dry_weather_only && plants.iter().any(|p| p != "bsm1") {
        bail!("--dry-weather only needs --plant bsm1");
    }
    let dry_warm_up = mpc_compare::sim::warm_up::WarmUp::parse(&a.dry_warm_up)?;
    if dry_warm_up != mpc_compare::sim::warm_up::WarmUp::None && !dry_weather {
        bail!("--dry-warm-up applies to the dry-weather scenario (--dry-weather on or only)");
    }
    let jobs = match a.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let blas = a.blas.parse()?;
    let workers = if jobs > 1 {
        Workers::processes(jobs, std::env::current_exe()?)
    } else {
        Workers::in_process()
    }
    .with_blas(blas);
    if dry_weather && !plants.iter().any(|p| p == "bsm1") && a.dry_weather.is_some() {
        bail!("--dry-weather on needs --plant bsm1 or all");
    }
    let mut solvers = Vec::new();
    for name in &a.solver {
        let m = mpc_compare::nlp::backend::Method::parse(name.trim())?;
        if m != mpc_compare::nlp::backend::Method::Ipopt && !solvers.contains(&m) {
            solvers.push(m);
        }
    }
    for p in &plants {
        a.data.excitation(p)?;
    }
    // Loaded last, after every refusal above.
    a.blas.select()?;
    let opts = Options {
        plants,
        quick: a.quick,
        out: a.out,
        force: a.force,
        dry_weather,
        dry_weather_only,
        workers,
        dry_warm_up,
        bsm1_reference: a.bsm1_reference,
        solvers,
        excitation: a.data.excitation,
    };
    let results = mpc_compare::reproduce::run(&opts)?;
    if opts.dry_weather_only {
        print!(
            "{}",
            std::fs::read_to_string(opts.out.join("iwa-bsm1-dry.md"))?
        );
        println!("report: {}", opts.out.join("report.md").display());
        return Ok(());
    }
    for p in &results {
        for ctrl in CONTROLLERS {
            let md = std::fs::read_to_string(opts.out.join(format!("{ctrl}-{}.md", p.plant)))?;
            println!("{md}");
        }
    }
    println!("report: {}", opts.out.join("report.md").display());
    Ok(())
}
