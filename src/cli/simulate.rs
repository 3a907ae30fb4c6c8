//! `mpc-compare simulate`: one open-loop run of a plant with the stiff integrator.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use models::integrator::OdeOptions;
use mpc_compare::io::{write_atomic, write_json, Provenance};
use mpc_compare::numfmt::Compact;
use mpc_compare::sim::open_loop::{self, InputSignal, OpenLoopSpec};
use mpc_compare::units::minutes_to_model;

use super::options::OutFileArgs;
use super::positive;

const EXAMPLES: &str = "Examples:
  mpc-compare simulate --plant bsm1 --days 14 --start nominal --out bsm1.csv
  mpc-compare simulate --plant alkylation --hours 1 --input-file steps.txt --out alk.json";

/// The most output samples a run may have: every sample keeps the state (145 values for BSM1),
/// so 1e6 samples hold about 1.2 GB; one year of BSM1 at 1 min is 5.3e5.
const MAX_SAMPLES: f64 = 1e6;

/// Simulate a plant open loop with the stiff integrator (piecewise-constant inputs).
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Plant: alkylation or bsm1.
    #[arg(long)]
    plant: String,
    /// Duration in days.
    #[arg(long, conflicts_with_all = ["hours", "minutes"])]
    days: Option<f64>,
    /// Duration in hours.
    #[arg(long, conflicts_with = "minutes")]
    hours: Option<f64>,
    /// Duration in minutes.
    #[arg(long)]
    minutes: Option<f64>,
    /// Output sampling period in minutes (default: 15 for bsm1, 2 for alkylation).
    #[arg(long)]
    sample_minutes: Option<f64>,
    /// Initial state: "generic" (BSM1's generic start of the reference simulation; alkylation's
    /// InitPoint of the published code) or "nominal" (the published steady state).
    #[arg(long, default_value = "generic")]
    start: String,
    /// Piecewise-constant inputs: rows "t u_1 .. u_nu" in model time units (bsm1: days, physical
    /// KLa5 and Qa; alkylation: seconds, normalised inputs). Default: nominal inputs.
    #[arg(long)]
    input_file: Option<PathBuf>,
    /// BSM1 influent: constant (default), dry or rain (the IWA 14-day files; storm is not shipped) or FILE (t [d], 13 ASM1 concentrations, Q0; or the 22-column bsm2-python layout).
    #[arg(long)]
    influent: Option<PathBuf>,
    /// Integrator relative tolerance.
    #[arg(long, default_value = "1e-6")]
    rtol: f64,
    /// Integrator absolute tolerance.
    #[arg(long, default_value = "1e-6")]
    atol: f64,
    #[command(flatten)]
    output: OutFileArgs,
}

pub fn run(a: Args) -> Result<()> {
    let plant = models::plant_by_name(&a.plant)?;
    let unit = plant.time_unit();
    let (flag, given, minutes) = match (a.days, a.hours, a.minutes) {
        (Some(d), _, _) => ("days", d, positive("days", d)? * 1440.0),
        (_, Some(h), _) => ("hours", h, positive("hours", h)? * 60.0),
        (_, _, Some(m)) => ("minutes", m, positive("minutes", m)?),
        _ => bail!("give the duration with --days, --hours or --minutes"),
    };
    let default_sample = if plant.name() == "bsm1" { 15.0 } else { 2.0 };
    let sample_min = positive("sample-minutes", a.sample_minutes.unwrap_or(default_sample))?;
    let samples = minutes / sample_min;
    if samples > MAX_SAMPLES {
        bail!(
            "--{flag} {} at a sampling period of {} min is {samples:.1e} output samples; at most \
             {MAX_SAMPLES:e} (shorten the run or lengthen --sample-minutes)",
            Compact(given),
            Compact(sample_min)
        );
    }
    let duration = minutes_to_model(minutes, unit)?;
    let sample = minutes_to_model(sample_min, unit)?.min(duration);
    positive("rtol", a.rtol)?;
    positive("atol", a.atol)?;
    let x0 = open_loop::initial_state(plant.as_ref(), &a.start)?;
    let inputs = match &a.input_file {
        Some(p) => InputSignal::from_file(p, plant.nu(), &plant.input_bounds())?,
        None => InputSignal::constant(plant.nominal().u),
    };
    let dist = open_loop::disturbance(plant.as_ref(), a.influent.as_deref())?;
    if let (Some(i), "bsm1") = (&a.influent, plant.name()) {
        models::bsm1::influent::Influent::named(&i.to_string_lossy())?
            .check_covers(0.0, duration)?;
    }
    a.output.check(&["json", "csv"])?;
    let spec = OpenLoopSpec {
        duration,
        sample,
        x0,
        inputs,
        options: OdeOptions {
            rtol: a.rtol,
            atol: a.atol,
            ..Default::default()
        },
    };
    let n = (duration / sample).round().max(1.0) as u64;
    let bar = indicatif::ProgressBar::new(n);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} samples, {elapsed} elapsed, eta {eta}",
        )
        .expect("valid template"),
    );
    bar.set_message(format!("simulating {}", plant.name()));
    let traj = open_loop::run(plant.as_ref(), dist.as_ref(), &spec, |f| {
        bar.set_position((f * n as f64).round() as u64)
    })
    .with_context(|| format!("simulating {}", plant.name()))?;
    bar.finish_and_clear();

    let s = traj.integrator;
    let mut summary = format!(
        "{}: {} {unit} simulated in {:.2} s wall ({} steps, {} rejected, {} rhs, {} Jacobians, {} LU)",
        plant.name(),
        fmt_g(duration),
        traj.wall_seconds,
        s.steps,
        s.rejected,
        s.rhs_evals,
        s.jac_evals,
        s.lu_factorizations
    );
    let mut perf_json = serde_json::Value::Null;
    if plant.name() == "bsm1" {
        let last = traj.t.len() - 1;
        let p = models::bsm1::indices::Performance::evaluate(&[models::bsm1::indices::Sample {
            t: traj.t[last],
            y: &traj.y[last],
            u: &traj.u[last],
            qe: dist.at(traj.t[last])[13] - models::bsm1::QW,
        }]);
        summary += &format!(
            "; final EQ {:.2}, AE {:.2}, PE {:.2}, ME {:.1}, SP {:.2}, OCI {:.1}",
            p.eq, p.ae, p.pe, p.me, p.sp, p.oci
        );
        let avg = open_loop::bsm1_performance(&traj, dist.as_ref());
        perf_json = serde_json::json!({ "final_instantaneous": p, "run_average": avg });
    } else {
        let y = traj.y.last().expect("at least one sample");
        summary += &format!("; final {} = {:.4}", plant.output_names()[0], y[0]);
    }
    if let Some(out) = &a.output.out {
        write_trajectory(out, plant.as_ref(), &traj, &spec, &a, perf_json)?;
        summary += &format!("; wrote {}", out.display());
    }
    println!("{summary}");
    Ok(())
}

/// A whole number below 1e15 without decimals, anything else in compact form.
fn fmt_g(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        mpc_compare::numfmt::compact(v)
    }
}

fn write_trajectory(
    out: &Path,
    plant: &dyn models::DynPlant,
    traj: &open_loop::Trajectory,
    spec: &OpenLoopSpec,
    a: &Args,
    performance: serde_json::Value,
) -> Result<()> {
    if out.extension().and_then(|e| e.to_str()) == Some("csv") {
        let text = mpc_compare::data::csv_table(
            &format!("t_{}", traj.time_unit),
            plant,
            &traj.t,
            &traj.u,
            &traj.y,
            &traj.x,
        );
        return write_atomic(out, text.as_bytes());
    }
    let doc = serde_json::json!({
        "schema": "mpc-compare/simulation/v1",
        "provenance": Provenance::collect(),
        "plant": plant.name(),
        "start": a.start,
        "duration": spec.duration,
        "sample": spec.sample,
        "input_file": a.input_file,
        "influent": a.influent,
        "integrator": { "method": "TR-BDF2 (exact CasADi Jacobian)", "options": spec.options, "stats": traj.integrator },
        "wall_seconds": traj.wall_seconds,
        "state_names": plant.state_names(),
        "input_names": plant.input_names(),
        "output_names": plant.output_names(),
        "performance": performance,
        "trajectory": { "time_unit": traj.time_unit, "t": traj.t, "u": traj.u, "y": traj.y, "x": traj.x },
    });
    write_json(out, &doc)
}
