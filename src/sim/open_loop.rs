//! Open-loop simulation of a plant with piecewise-constant inputs, sampled on a regular grid.
use std::path::Path;

use crate::numfmt::Compact;
use anyhow::{bail, Context, Result};
use models::bsm1::indices::{Performance, Sample};
use models::bsm1::influent::Influent;
use models::integrator::{OdeOptions, OdeStats};
use models::simulate::{ConstantDisturbance, Disturbance, Simulator};
use models::{Alkylation, Bsm1, DynPlant};
use serde::Serialize;

/// A piecewise-constant input signal: `u(t) = values[k]` for `times[k] <= t < times[k+1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSignal {
    pub times: Vec<f64>,
    pub values: Vec<Vec<f64>>,
}

impl InputSignal {
    pub fn constant(u: Vec<f64>) -> Self {
        InputSignal {
            times: vec![f64::NEG_INFINITY],
            values: vec![u],
        }
    }

    /// The input held at time t.
    pub fn at(&self, t: f64) -> &[f64] {
        let k = self.times.partition_point(|&s| s <= t).saturating_sub(1);
        &self.values[k]
    }

    /// Times in (t0, t1) where the input switches.
    pub fn switches(&self, t0: f64, t1: f64) -> impl Iterator<Item = f64> + '_ {
        self.times
            .iter()
            .copied()
            .filter(move |&s| s > t0 && s < t1)
    }

    /// Parse a CSV/whitespace file with rows `t, u_1, ..., u_nu` (model time units, `#` comments,
    /// an optional header line of names). Errors name the file and line.
    pub fn from_file(path: &Path, nu: usize, bounds: &(Vec<f64>, Vec<f64>)) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read input file {}", path.display()))?;
        let mut times = Vec::new();
        let mut values = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = line
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|s| !s.is_empty())
                .collect();
            if times.is_empty()
                && values.is_empty()
                && fields.iter().any(|f| f.parse::<f64>().is_err())
            {
                continue; // header
            }
            let nums: Vec<f64> = fields
                .iter()
                .map(|f| f.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| anyhow::anyhow!("{}:{}: not a number ({e})", path.display(), n + 1))?;
            if nums.len() != nu + 1 {
                bail!(
                    "{}:{}: {} columns, expected {} (t and {nu} inputs)",
                    path.display(),
                    n + 1,
                    nums.len(),
                    nu + 1
                );
            }
            if nums.iter().any(|v| !v.is_finite()) {
                bail!("{}:{}: non-finite value", path.display(), n + 1);
            }
            if let Some(&prev) = times.last() {
                if nums[0] <= prev {
                    bail!(
                        "{}:{}: time {} is not increasing",
                        path.display(),
                        n + 1,
                        Compact(nums[0])
                    );
                }
            }
            for i in 0..nu {
                let v = nums[i + 1];
                if v < bounds.0[i] || v > bounds.1[i] {
                    bail!(
                        "{}:{}: input {} = {} outside its bounds [{}, {}]",
                        path.display(),
                        n + 1,
                        i + 1,
                        Compact(v),
                        Compact(bounds.0[i]),
                        Compact(bounds.1[i])
                    );
                }
            }
            times.push(nums[0]);
            values.push(nums[1..].to_vec());
        }
        if times.is_empty() {
            bail!("{}: no input rows", path.display());
        }
        Ok(InputSignal { times, values })
    }
}

/// Settings of one open-loop run.
pub struct OpenLoopSpec {
    /// Duration in model time units.
    pub duration: f64,
    /// Output sampling period in model time units.
    pub sample: f64,
    pub x0: Vec<f64>,
    pub inputs: InputSignal,
    pub options: OdeOptions,
}

/// The sampled trajectory and the integrator's statistics.
#[derive(Debug, Clone, Serialize)]
pub struct Trajectory {
    pub time_unit: String,
    pub t: Vec<f64>,
    pub x: Vec<Vec<f64>>,
    pub u: Vec<Vec<f64>>,
    pub y: Vec<Vec<f64>>,
    pub integrator: OdeStats,
    pub wall_seconds: f64,
}

/// Run `spec` on `plant`, calling `progress(fraction)` after every sample.
pub fn run(
    plant: &dyn DynPlant,
    dist: &dyn Disturbance,
    spec: &OpenLoopSpec,
    mut progress: impl FnMut(f64),
) -> Result<Trajectory> {
    if spec.duration <= 0.0 || !spec.duration.is_finite() {
        bail!("duration must be positive, got {}", Compact(spec.duration));
    }
    if spec.sample <= 0.0 || !spec.sample.is_finite() {
        bail!(
            "sampling period must be positive, got {}",
            Compact(spec.sample)
        );
    }
    let started = std::time::Instant::now();
    let mut sim = Simulator::new(plant, spec.options)?;
    let mut x = spec.x0.clone();
    let n = (spec.duration / spec.sample).round().max(1.0) as usize;
    let mut out = Trajectory {
        time_unit: plant.time_unit().to_string(),
        t: Vec::with_capacity(n + 1),
        x: Vec::with_capacity(n + 1),
        u: Vec::with_capacity(n + 1),
        y: Vec::with_capacity(n + 1),
        integrator: OdeStats::default(),
        wall_seconds: 0.0,
    };
    let record = |out: &mut Trajectory, t: f64, x: &[f64]| -> Result<()> {
        let u = spec.inputs.at(t).to_vec();
        let y = plant.output_f64(x, &u, &dist.at(t))?;
        out.t.push(t);
        out.x.push(x.to_vec());
        out.u.push(u);
        out.y.push(y);
        Ok(())
    };
    record(&mut out, 0.0, &x)?;
    for k in 0..n {
        let (t0, t1) = (
            k as f64 * spec.sample,
            ((k + 1) as f64 * spec.sample).min(spec.duration),
        );
        // Split the interval where the input switches, so each piece has a constant input.
        let mut cuts: Vec<f64> = vec![t0];
        cuts.extend(spec.inputs.switches(t0, t1));
        cuts.push(t1);
        for w in cuts.windows(2) {
            let u = spec.inputs.at(w[0]).to_vec();
            sim.advance(&mut x, &u, w[0], w[1], dist)?;
        }
        record(&mut out, t1, &x)?;
        progress((k + 1) as f64 / n as f64);
    }
    out.integrator = sim.stats();
    out.wall_seconds = started.elapsed().as_secs_f64();
    Ok(out)
}

/// The starting states a user can name on the command line.
pub const START_NAMES: [&str; 2] = ["nominal", "generic"];

/// Initial state by name: "nominal" = the published steady state; "generic" = BSM1's generic
/// far-from-steady start (bsm1.md §11) or alkylation's InitPoint of the published code.
pub fn initial_state(plant: &dyn DynPlant, start: &str) -> Result<Vec<f64>> {
    match (plant.name(), start) {
        (_, "nominal") => Ok(plant.nominal().x),
        ("bsm1", "generic") => Ok(Bsm1::generic_initial_state()),
        ("alkylation", "generic") => Ok(Alkylation::initial_state_code()),
        (_, other) => bail!(
            "unknown start '{other}'; valid starts: {}",
            START_NAMES.join(", ")
        ),
    }
}

/// The plant's disturbance: BSM1's influent (constant or from a file); none for alkylation.
pub fn disturbance(plant: &dyn DynPlant, influent: Option<&Path>) -> Result<Box<dyn Disturbance>> {
    match (plant.name(), influent) {
        ("bsm1", None) => Ok(Box::new(Influent::default())),
        ("bsm1", Some(p)) => Ok(Box::new(Influent::named(&p.to_string_lossy())?)),
        (_, Some(_)) => bail!("--influent applies to bsm1 only"),
        (_, None) => Ok(Box::new(ConstantDisturbance(plant.nominal().d))),
    }
}

/// BSM1 performance over a trajectory (2008 indices, trapezoidal averages).
pub fn bsm1_performance(traj: &Trajectory, dist: &dyn Disturbance) -> Performance {
    let samples: Vec<Sample<'_>> = (0..traj.t.len())
        .map(|k| Sample {
            t: traj.t[k],
            y: &traj.y[k],
            u: &traj.u[k],
            qe: dist.at(traj.t[k])[13] - models::bsm1::QW,
        })
        .collect();
    Performance::evaluate(&samples)
}
