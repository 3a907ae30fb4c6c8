//! The BSM1 default PI strategy through the benchmark protocol, with the IWA assessment as JSON:
//! 100 d of constant influent in closed loop, then the 14-day scenario, evaluated on days 7-14.
//!
//! ```text
//! cargo run --release --example bsm1_pi -- [dry|rain|FILE] [--kla-max 360|240] [--sensors]
//!     [--stabilise DAYS] [--rtol R] [--atol A] [--sampled-minutes H] [--hold] [--noise SEED]
//! ```
//! `--noise SEED` adds white measurement noise held per minute (seeded ChaCha8, std 0.025 of the
//! measuring range: 0.25 g/m3 on S_O5, range 10; 0.5 g N/m3 on S_NO2, range 20; as the IWA
//! MATLAB `sensorinit.m` configures the default strategy) during the scenario; use it with
//! `--sensors` for the benchmark's default closed loop.
//! `--hold` holds each influent sample over its 15 min (zero-order hold) instead of the linear
//! interpolation of `Influent::at`.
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
use models::bsm1::pi::PiTrajectory;
use models::bsm1::pi::{
    benchmark_protocol, run_sampled, Bsm1Pi, PiParams, PiSimulation, SensorModel,
};
use models::integrator::OdeOptions;
use models::{Plant, PlantInfo};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let mut scenario = "dry".to_string();
    let mut params = PiParams::benchmark();
    let mut stabilise = 100.0;
    let mut options = OdeOptions::default();
    let mut sampled: Option<f64> = None;
    let mut hold = false;
    let mut noise: Option<u64> = None;
    let num = |v: Option<String>, what: &str| -> Result<f64, String> {
        v.ok_or(format!("{what} needs a value"))?
            .parse::<f64>()
            .map_err(|e| format!("{what}: {e}"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--kla-max" => params.oxygen.hi = num(args.next(), "--kla-max")?,
            "--hold" => hold = true,
            "--noise" => noise = Some(num(args.next(), "--noise")? as u64),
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
        None if noise.is_some() => (|| {
            let mut sim = PiSimulation::new(&pi, options)?;
            let stable = sim.run(&pi.nominal().x, &Influent::default(), -stabilise, 0.0, 1.0)?;
            let traj = noisy_run(
                &pi,
                &mut sim,
                stable.x_end,
                &influent,
                days,
                noise.unwrap_or(0),
            )?;
            let a = Assessment::evaluate(&traj.samples(), days / 2.0, days)?;
            Ok::<_, models::ModelError>((traj, a))
        })(),
        None if !hold => benchmark_protocol(&pi, &influent, stabilise, days, days / 2.0, options),
        None => (|| {
            let mut sim = PiSimulation::new(&pi, options)?;
            let stable = sim.run(&pi.nominal().x, &Influent::default(), -stabilise, 0.0, 1.0)?;
            sim.hold_influent = true;
            let traj = sim.run(&stable.x_end, &influent, 0.0, days, SAMPLE_INTERVAL)?;
            let a = Assessment::evaluate(&traj.samples(), days / 2.0, days)?;
            Ok::<_, models::ModelError>((traj, a))
        })(),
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
        "hold_influent": hold,
        "noise_seed": noise,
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

/// Standard normal draws by Box-Muller from a seeded ChaCha8 stream.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u = |rng: &mut ChaCha8Rng| ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let (a, b) = (u(rng), u(rng));
    (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
}

/// The scenario over [0, days] with per-minute measurement noise injected through the set
/// points (e = (r - n) - y), sampled every 15 min.
fn noisy_run(
    pi: &Bsm1Pi,
    sim: &mut PiSimulation<'_>,
    mut x: Vec<f64>,
    influent: &Influent,
    days: f64,
    seed: u64,
) -> Result<PiTrajectory, models::ModelError> {
    influent.check_covers(0.0, days)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let minute = 1.0 / 1440.0;
    let steps = (days / minute).round() as usize;
    let r = pi.setpoints();
    let mut traj = PiTrajectory {
        t: vec![],
        y: vec![],
        q0: vec![],
        x_end: vec![],
    };
    for k in 0..=steps {
        let t = k as f64 * minute;
        let sp = [
            r[0] - 0.25 * normal(&mut rng),
            r[1] - 0.5 * normal(&mut rng),
        ];
        if k % 15 == 0 {
            let d = influent.at(t);
            traj.t.push(t);
            traj.y.push(pi.output(&x, &sp, &d));
            traj.q0.push(d[13]);
        }
        if k < steps {
            sim.advance(&mut x, &sp, t, (k + 1) as f64 * minute, influent)?;
        }
    }
    traj.x_end = x;
    Ok(traj)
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
