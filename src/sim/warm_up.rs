//! A common warm-up of the dynamic-influent closed loops, a deviation from the BSM1 benchmark
//! protocol offered as an explicit option (`solve --warm-up pi`, `reproduce --dry-warm-up pi`):
//! days 0-7 of the influent file under the default PI strategy (the scenario's PI row,
//! KLa5 in [0, 240]), then each controller runs the IWA evaluation window, days 7-14, from the
//! plant state the PI loop leaves at day 7. Every controller so starts from the same state
//! and only the assessed week costs solves. The benchmark's protocol runs each controller
//! over the whole 14 days; the PI row of a scenario is the same either way.
use anyhow::{bail, Result};
use models::bsm1::influent::Influent;
use models::bsm1::pi::PiParams;
use models::bsm1::NX;
use models::DynPlant;
use serde::{Deserialize, Serialize};

/// How a dynamic-influent closed loop starts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarmUp {
    /// The benchmark's protocol: the controller from t = 0 (the nominal steady state).
    #[default]
    None,
    /// Days 0-7 under the default PI strategy, the controller from day 7.
    Pi,
}

/// Length of the warm-up (d): the IWA protocol's stabilisation week before the evaluation
/// window of days 7-14.
pub const WARM_UP_DAYS: f64 = 7.0;

/// The controllers' start after a warm-up.
#[derive(Debug, Clone, PartialEq)]
pub struct WarmStart {
    /// Plant state at `t0`.
    pub x: Vec<f64>,
    /// Start time of the controller (d).
    pub t0: f64,
    /// The PI loop's applied input at `t0` (KLa5, Qa).
    pub u: Vec<f64>,
    /// Sampling intervals the warm-up covered.
    pub steps: usize,
}

impl WarmUp {
    pub const NAMES: [&'static str; 2] = ["none", "pi"];

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(WarmUp::None),
            "pi" => Ok(WarmUp::Pi),
            other => bail!(
                "unknown warm-up '{other}'; valid: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            WarmUp::None => "none",
            WarmUp::Pi => "pi",
        }
    }

    /// Sampling intervals of length `ts` the warm-up takes (0 without one).
    pub fn steps(self, ts: f64) -> usize {
        match self {
            WarmUp::None => 0,
            WarmUp::Pi => ((WARM_UP_DAYS / ts) + 1e-9).round() as usize,
        }
    }

    /// Run the warm-up from `x0` on `influent` (`cost_plant`: the BSM1 plant whose l_e the PI
    /// run records): `None` without one, else the state, time and input at its end.
    pub fn start(
        self,
        cost_plant: &dyn DynPlant,
        influent: &Influent,
        x0: &[f64],
        ts: f64,
    ) -> Result<Option<WarmStart>> {
        let steps = self.steps(ts);
        if steps == 0 {
            return Ok(None);
        }
        if cost_plant.name() != "bsm1" {
            bail!("a warm-up applies to --plant bsm1 only");
        }
        if influent.span().is_none() {
            bail!("a warm-up applies to a dynamic influent (dry, rain or FILE)");
        }
        influent.check_covers(0.0, steps as f64 * ts)?;
        let res = super::pi::run(&PiParams::study_box(), cost_plant, influent, x0, ts, steps)?;
        Ok(Some(WarmStart {
            x: res.x_end[..NX].to_vec(),
            t0: steps as f64 * ts,
            u: res.end.u.clone(),
            steps,
        }))
    }
}
