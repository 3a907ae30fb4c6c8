//! The BSM1 default PI strategy through the benchmark protocol, with the IWA assessment as JSON:
//! 100 d of constant influent in closed loop, then the 14-day scenario, evaluated on days 7-14.
//!
//! ```text
//! cargo run --release --example bsm1_pi -- [dry|rain|FILE] [--kla-max 360|240] [--sensors]
//!     [--stabilise DAYS] [--rtol R] [--atol A] [--sampled-minutes H]
//! ```
//! `--sampled-minutes H` runs the scenario with the sampled PI route (control period H min,
//! held inputs; `models::bsm1::pi::run_sampled`) after the same continuous stabilisation, to
//! measure what a fixed control interval would change.
//! The published figures of this strategy on dry weather (days 7-14, 2008 criteria) are
//! EQ 6123 kg PU/d, AE 3698 kWh/d, PE 241 kWh/d, SP 2441 kg/d, OCI 16382, N_tot > 18 for 18.3 %
//! and S_NH > 4 for 17.1 % of the time (tests/bsm1_pi.rs cites them).
use std::process::ExitCode;
use std::time::Instant;

use models::bsm1::assessment::Assessment;
use models::bsm1::influent::Influent;
use models::bsm1::influent_files::SAMPLE_INTERVAL;
use models::bsm1::pi::{
    benchmark_protocol, run_sampled, Bsm1Pi, PiParams, PiSimulation, SensorModel,
};
use models::integrator::OdeOptions;
use models::PlantInfo;

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let mut scenario = "dry".to_string();
    let mut params = PiParams::benchmark();
    let mut stabilise = 100.0;
    let mut options = OdeOptions::default();
    let mut sampled: Option<f64> = None;
    let num = |v: Option<String>, what: &str| -> Result<f64, String> {
        v.ok_or(format!("{what} needs a value"))?
            .parse::<f64>()
            .map_err(|e| format!("{what}: {e}"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--kla-max" => params.oxygen.hi = num(args.next(), "--kla-max")?,
            "--sensors" => params = params.with_sensors(SensorModel::Benchmark),
            "--stabilise" => stabilise = num(args.next(), "--stabilise")?,
            "--rtol" => options.rtol = num(args.next(), "--rtol")?,
            "--atol" => options.atol = num(args.next(), "--atol")?,
            "--sampled-minutes" => sampled = Some(num(args.next(), "--sampled-minutes")?),
            s if s.starts_with("--") => return Err(format!("unknown option {s}")),
            s => scenario = s.to_string(),
        }
    }
    let influent = Influent::named(&scenario).map_err(|e| e.to_string())?;
    let days = match influent.span() {
        Some((_, end)) => end.round(),
        None => 14.0,
    };
    let pi = Bsm1Pi::new(params);
    let start = Instant::now();
    let (traj, assessment) = match sampled {
        None => benchmark_protocol(&pi, &influent, stabilise, days, days / 2.0, options),
        Some(h) => (|| {
            let mut sim = PiSimulation::new(&pi, options)?;
            let stable = sim.run(&pi.nominal().x, &Influent::default(), -stabilise, 0.0, 1.0)?;
            let dt = SAMPLE_INTERVAL;
            let traj = run_sampled(
                &params,
                &stable.x_end,
                &influent,
                0.0,
                days,
                h / 1440.0,
                dt,
                options,
            )?;
            let a = Assessment::evaluate(&traj.samples(), days / 2.0, days)?;
            Ok::<_, models::ModelError>((traj, a))
        })(),
    }
    .map_err(|e| e.to_string())?;
    let peak = |j: usize| {
        traj.y
            .iter()
            .map(|y| y[j])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let wall = start.elapsed().as_secs_f64();
    let out = serde_json::json!({
        "scenario": scenario,
        "params": params,
        "stabilise_days": stabilise,
        "integrator": options,
        "sampled_minutes": sampled,
        "samples": traj.t.len(),
        "kla5_peak": peak(models::bsm1::NY),
        "qa_peak": peak(models::bsm1::NY + 1),
        "wall_s": wall,
        "assessment": assessment,
    });
    println!(
        "{}",
        serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
