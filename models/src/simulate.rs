//! The plant simulator: piecewise-constant inputs over sampling intervals, the original plant
//! integrated by [`TrBdf2`] with the exact Jacobian df/dx from CasADi, evaluated on the f64
//! equations. This is the core of every open-loop and closed-loop run.
use casadi_ffi::Function;

use crate::integrator::{OdeOptions, OdeStats, OdeSystem, TrBdf2};
use crate::plant::{DynPlant, PlantFunctions};
use crate::ModelError;

/// A disturbance signal d(t) (e.g. BSM1's influent).
pub trait Disturbance {
    fn at(&self, t: f64) -> Vec<f64>;
}

/// A constant disturbance (possibly empty).
#[derive(Debug, Clone, Default)]
pub struct ConstantDisturbance(pub Vec<f64>);

impl Disturbance for ConstantDisturbance {
    fn at(&self, _t: f64) -> Vec<f64> {
        self.0.clone()
    }
}

impl Disturbance for crate::bsm1::influent::Influent {
    fn at(&self, t: f64) -> Vec<f64> {
        crate::bsm1::influent::Influent::at(self, t).to_vec()
    }
}

struct System<'a> {
    plant: &'a dyn DynPlant,
    jac: &'a Function,
    jac_sp: &'a [(usize, usize)],
    jac_nz: Vec<f64>,
    u: &'a [f64],
    dist: &'a dyn Disturbance,
}

impl OdeSystem for System<'_> {
    fn dim(&self) -> usize {
        self.plant.nx()
    }
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), String> {
        let d = self.dist.at(t);
        let f = self
            .plant
            .rhs_f64(y, self.u, &d)
            .map_err(|e| e.to_string())?;
        dy.copy_from_slice(&f);
        Ok(())
    }
    fn jacobian(&mut self, t: f64, y: &[f64], jac: &mut [f64]) -> Result<(), String> {
        let d = self.dist.at(t);
        let n = self.plant.nx();
        let mut out = [self.jac_nz.as_mut_slice()];
        self.jac
            .eval_into(&[y, self.u, &d], &mut out)
            .map_err(|e| e.to_string())?;
        jac.iter_mut().for_each(|v| *v = 0.0);
        for (k, &(i, j)) in self.jac_sp.iter().enumerate() {
            jac[i * n + j] = self.jac_nz[k];
        }
        Ok(())
    }
}

/// Advances a plant over sampling intervals with piecewise-constant inputs.
pub struct Simulator<'a> {
    plant: &'a dyn DynPlant,
    functions: PlantFunctions,
    jac_sp: Vec<(usize, usize)>,
    integrator: TrBdf2,
    last_u: Vec<f64>,
}

impl<'a> Simulator<'a> {
    /// Build the CasADi Jacobian once; `options` are the integrator tolerances.
    pub fn new(plant: &'a dyn DynPlant, options: OdeOptions) -> Result<Self, ModelError> {
        let functions = PlantFunctions::new(plant)?;
        let jac_sp = functions.jac_x.sparsity_out(0)?.triplets();
        Ok(Simulator {
            plant,
            functions,
            jac_sp,
            integrator: TrBdf2::new(options),
            last_u: vec![],
        })
    }

    pub fn plant(&self) -> &dyn DynPlant {
        self.plant
    }

    /// The plant's CasADi functions (shared with linearisation and NLP code).
    pub fn functions(&self) -> &PlantFunctions {
        &self.functions
    }

    /// Integrator counters so far.
    pub fn stats(&self) -> OdeStats {
        self.integrator.stats
    }

    /// Advance `x` from `t0` to `t1` with constant input `u`. A change of input invalidates the
    /// Jacobian (the step size is kept). Errors carry the plant, the interval and the cause.
    pub fn advance(
        &mut self,
        x: &mut [f64],
        u: &[f64],
        t0: f64,
        t1: f64,
        dist: &dyn Disturbance,
    ) -> Result<(), ModelError> {
        let plant = self.plant;
        if u.len() != plant.nu() {
            return Err(ModelError::Dimension {
                plant: plant.name().into(),
                what: "u".into(),
                got: u.len(),
                want: plant.nu(),
            });
        }
        if x.len() != plant.nx() {
            return Err(ModelError::Dimension {
                plant: plant.name().into(),
                what: "x".into(),
                got: x.len(),
                want: plant.nx(),
            });
        }
        if let Some(bad) = u.iter().find(|v| !v.is_finite()) {
            return Err(ModelError::Input(format!(
                "{}: non-finite input {bad} at t = {t0}",
                plant.name()
            )));
        }
        let nnz = self.jac_sp.len();
        let mut sys = System {
            plant,
            jac: &self.functions.jac_x,
            jac_sp: &self.jac_sp,
            jac_nz: vec![0.0; nnz],
            u,
            dist,
        };
        if self.last_u != u {
            self.integrator.invalidate_jacobian();
            self.last_u = u.to_vec();
        }
        self.integrator.integrate(&mut sys, t0, t1, x).map_err(|e| {
            ModelError::Input(format!(
                "{} simulation from t = {t0} to {t1} {}: {e}",
                plant.name(),
                plant.time_unit()
            ))
        })
    }
}
