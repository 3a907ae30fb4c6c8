//! The measured disturbance over the horizon (the BSM1 influent) as the controller sees it.
use models::simulate::Disturbance;
use serde::{Deserialize, Serialize};

use crate::nlp::horizon::DisturbanceSlots;

/// How the controller forecasts the measured disturbance over its horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Forecast {
    /// The disturbance's own values at every slot time (a known influent file).
    Perfect,
    /// The value measured at the step's start held over the horizon.
    Hold,
}

impl Forecast {
    pub const NAMES: [&'static str; 2] = ["perfect", "hold"];

    pub fn parse(s: &str) -> anyhow::Result<Self> {
        match s {
            "perfect" => Ok(Forecast::Perfect),
            "hold" => Ok(Forecast::Hold),
            other => anyhow::bail!(
                "unknown --forecast '{other}'; valid: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Forecast::Perfect => "perfect",
            Forecast::Hold => "hold",
        }
    }

    /// The parameter values of the horizon's disturbance slots for a step starting at `t`.
    pub fn values(self, dist: &dyn Disturbance, t: f64, slots: &DisturbanceSlots) -> Vec<f64> {
        let held = dist.at(t);
        let mut v = Vec::with_capacity(slots.nd * slots.times.len());
        for &tau in &slots.times {
            match self {
                Forecast::Perfect => v.extend(dist.at(t + tau)),
                Forecast::Hold => v.extend_from_slice(&held),
            }
        }
        v
    }
}
