//! The default BSM1 control strategy ([`models::bsm1::pi`]) as a closed loop sampled on the
//! MPC's grid: the plant and the two PI loops are integrated together (continuous control),
//! and the outputs and applied inputs are recorded every `ts`, so the accumulated l_e and the
//! IWA assessment use the same samples as an MPC run of the same length.
use anyhow::{bail, Result};
use models::bsm1::influent::Influent;
use models::bsm1::pi::{Bsm1Pi, PiParams, PiSimulation, NY_PI};
use models::bsm1::{KLA5_DEFAULT, NY, QA_DEFAULT};
use models::integrator::OdeOptions;
use models::DynPlant;
use serde::{Deserialize, Serialize};

/// One sample of a PI closed loop: outputs (41 BSM1 outputs) and applied inputs at t_k.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PiStep {
    pub k: usize,
    pub t: f64,
    pub y: Vec<f64>,
    pub u: Vec<f64>,
    pub stage_cost: f64,
}

/// A PI closed loop (the fields an MPC's [`super::closed_loop::ClosedLoopResult`] shares).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PiClosedLoop {
    pub params: PiParams,
    /// Samples t_0..t_{steps-1}.
    pub steps: Vec<PiStep>,
    /// The sample at the end of the run, t_steps (for the assessment).
    pub end: PiStep,
    /// sum_k l_e(y_k, u_k) over the steps, l_e the stage cost of `cost_plant`.
    pub accumulated_objective: f64,
    /// The extended state (plant, integrators, sensors) at the end.
    pub x_end: Vec<f64>,
    pub wall_seconds: f64,
    pub integrator_steps: u64,
}

impl PiClosedLoop {
    /// (t, outputs, inputs) of every sample including the end, for the assessment.
    pub fn samples(&self) -> Vec<(f64, &[f64], &[f64])> {
        self.steps
            .iter()
            .chain(std::iter::once(&self.end))
            .map(|s| (s.t, s.y.as_slice(), s.u.as_slice()))
            .collect()
    }
}

/// Run the PI strategy `params` from the plant state `x0` (loops in equilibrium at the default
/// inputs KLa5 = 84, Qa = 55 338) over `steps` intervals of `ts` d with `influent`; the stage
/// cost is `cost_plant`'s (the BSM1 plant with the run's economic weights).
pub fn run(
    params: &PiParams,
    cost_plant: &dyn DynPlant,
    influent: &Influent,
    x0: &[f64],
    ts: f64,
    steps: usize,
) -> Result<PiClosedLoop> {
    if steps == 0 {
        bail!("the closed loop needs at least one step");
    }
    let started = std::time::Instant::now();
    let pi = Bsm1Pi::new(*params);
    let z0 = pi.extend_state(x0, [KLA5_DEFAULT, QA_DEFAULT]);
    let mut sim = PiSimulation::new(&pi, OdeOptions::default())?;
    let t_end = steps as f64 * ts;
    let traj = sim.run(&z0, influent, 0.0, t_end, ts)?;
    if traj.t.len() != steps + 1 {
        bail!("PI run: {} samples, expected {}", traj.t.len(), steps + 1);
    }
    let mut samples = Vec::with_capacity(steps + 1);
    for (k, (t, y)) in traj.t.iter().zip(&traj.y).enumerate() {
        debug_assert_eq!(y.len(), NY_PI);
        let (y, u) = (y[..NY].to_vec(), y[NY..NY_PI].to_vec());
        let stage_cost = cost_plant.stage_cost_f64(&y, &u)?;
        samples.push(PiStep {
            k,
            t: *t,
            y,
            u,
            stage_cost,
        });
    }
    let end = samples.pop().expect("steps + 1 samples");
    Ok(PiClosedLoop {
        params: *params,
        accumulated_objective: samples.iter().map(|s| s.stage_cost).sum(),
        steps: samples,
        end,
        x_end: traj.x_end,
        wall_seconds: started.elapsed().as_secs_f64(),
        integrator_steps: sim.stats().steps,
    })
}
