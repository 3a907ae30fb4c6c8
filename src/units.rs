//! Time units of the command line versus the plants' model time.
use anyhow::{bail, Result};

/// Seconds per unit of a plant's model time ("s" or "d").
pub fn seconds_per_model_unit(unit: &str) -> Result<f64> {
    match unit {
        "s" => Ok(1.0),
        "min" => Ok(60.0),
        "h" => Ok(3600.0),
        "d" => Ok(86400.0),
        other => bail!("unknown model time unit '{other}'"),
    }
}

/// A duration given in minutes, expressed in model time units.
pub fn minutes_to_model(minutes: f64, unit: &str) -> Result<f64> {
    Ok(minutes * 60.0 / seconds_per_model_unit(unit)?)
}
