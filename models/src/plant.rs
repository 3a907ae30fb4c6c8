//! The plant interface: equations written once over [`Scalar`], plus an object-safe view
//! ([`DynPlant`]) with checked f64 evaluation and CasADi Functions of the same equations.
use casadi_ffi::{Expr, Function, Sx};

use crate::scalar::Scalar;
use crate::ModelError;

/// A state/input/disturbance triple (nominal operating point or any evaluation point).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OperatingPoint {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub d: Vec<f64>,
}

/// Dimensions, names, operating point and bounds of a plant (object-safe).
pub trait PlantInfo {
    /// Short identifier ("alkylation", "bsm1").
    fn name(&self) -> &str;
    fn nx(&self) -> usize;
    fn nu(&self) -> usize;
    fn ny(&self) -> usize;
    /// Length of the disturbance vector.
    fn nd(&self) -> usize;
    /// Unit of the model's time variable ("s", "d").
    fn time_unit(&self) -> &'static str;
    fn state_names(&self) -> Vec<String>;
    fn input_names(&self) -> Vec<String>;
    fn output_names(&self) -> Vec<String>;
    /// The published operating point (steady state and its inputs).
    fn nominal(&self) -> OperatingPoint;
    /// Box bounds on u (lower, upper).
    fn input_bounds(&self) -> (Vec<f64>, Vec<f64>);
}

/// A continuous-time plant dx/dt = f(x, u, d), y = g(x, u, d), with an economic stage cost
/// l_e(y, u). `d` is a measured disturbance (BSM1's influent; empty for alkylation).
///
/// The generic methods may index out of bounds on wrong lengths; use the checked [`DynPlant`]
/// methods on untrusted data.
pub trait Plant: PlantInfo {
    /// dx/dt.
    fn rhs<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S>;
    /// y.
    fn output<S: Scalar>(&self, x: &[S], u: &[S], d: &[S]) -> Vec<S>;
    /// Economic stage cost l_e(y, u) per unit of model time.
    fn stage_cost<S: Scalar>(&self, y: &[S], u: &[S]) -> S;
    /// Output limits q_i(y) <= b_i that an economic controller should respect, as pairs
    /// (q_i(y), b_i); none by default (BSM1: the five IWA effluent limits).
    fn output_limits<S: Scalar>(&self, _y: &[S]) -> Vec<(S, f64)> {
        Vec::new()
    }
}

/// Object-safe, checked evaluation of any [`Plant`] on f64 and on CasADi symbols.
pub trait DynPlant: PlantInfo {
    /// dx/dt on f64, with length checks.
    fn rhs_f64(&self, x: &[f64], u: &[f64], d: &[f64]) -> Result<Vec<f64>, ModelError>;
    /// y on f64, with length checks.
    fn output_f64(&self, x: &[f64], u: &[f64], d: &[f64]) -> Result<Vec<f64>, ModelError>;
    /// l_e(y, u) on f64, with length checks.
    fn stage_cost_f64(&self, y: &[f64], u: &[f64]) -> Result<f64, ModelError>;
    /// The same equations on CasADi symbols (column vectors in, column vector out).
    fn rhs_sx(&self, x: &Sx, u: &Sx, d: &Sx) -> Result<Sx, ModelError>;
    fn output_sx(&self, x: &Sx, u: &Sx, d: &Sx) -> Result<Sx, ModelError>;
    fn stage_cost_sx(&self, y: &Sx, u: &Sx) -> Result<Sx, ModelError>;
    /// [`Plant::output_limits`] on f64 (with a length check) and on symbols.
    fn output_limits_f64(&self, y: &[f64]) -> Result<Vec<(f64, f64)>, ModelError>;
    fn output_limits_sx(&self, y: &Sx) -> Result<Vec<(Sx, f64)>, ModelError>;
}

fn check_len(what: &str, plant: &str, got: usize, want: usize) -> Result<(), ModelError> {
    if got == want {
        Ok(())
    } else {
        Err(ModelError::Dimension {
            plant: plant.to_string(),
            what: what.to_string(),
            got,
            want,
        })
    }
}

fn sx_elements(v: &Sx) -> Result<Vec<Sx>, ModelError> {
    v.elements().map_err(ModelError::from)
}

impl<P: Plant> DynPlant for P {
    fn rhs_f64(&self, x: &[f64], u: &[f64], d: &[f64]) -> Result<Vec<f64>, ModelError> {
        let n = self.name();
        check_len("x", n, x.len(), self.nx())?;
        check_len("u", n, u.len(), self.nu())?;
        check_len("d", n, d.len(), self.nd())?;
        Ok(self.rhs(x, u, d))
    }
    fn output_f64(&self, x: &[f64], u: &[f64], d: &[f64]) -> Result<Vec<f64>, ModelError> {
        let n = self.name();
        check_len("x", n, x.len(), self.nx())?;
        check_len("u", n, u.len(), self.nu())?;
        check_len("d", n, d.len(), self.nd())?;
        Ok(self.output(x, u, d))
    }
    fn stage_cost_f64(&self, y: &[f64], u: &[f64]) -> Result<f64, ModelError> {
        let n = self.name();
        check_len("y", n, y.len(), self.ny())?;
        check_len("u", n, u.len(), self.nu())?;
        Ok(self.stage_cost(y, u))
    }
    fn rhs_sx(&self, x: &Sx, u: &Sx, d: &Sx) -> Result<Sx, ModelError> {
        let n = self.name();
        let (xe, ue, de) = (sx_elements(x)?, sx_elements(u)?, sx_elements(d)?);
        check_len("x", n, xe.len(), self.nx())?;
        check_len("u", n, ue.len(), self.nu())?;
        check_len("d", n, de.len(), self.nd())?;
        Ok(Sx::vertcat(&self.rhs(&xe, &ue, &de))?)
    }
    fn output_sx(&self, x: &Sx, u: &Sx, d: &Sx) -> Result<Sx, ModelError> {
        let n = self.name();
        let (xe, ue, de) = (sx_elements(x)?, sx_elements(u)?, sx_elements(d)?);
        check_len("x", n, xe.len(), self.nx())?;
        check_len("u", n, ue.len(), self.nu())?;
        check_len("d", n, de.len(), self.nd())?;
        Ok(Sx::vertcat(&self.output(&xe, &ue, &de))?)
    }
    fn stage_cost_sx(&self, y: &Sx, u: &Sx) -> Result<Sx, ModelError> {
        let n = self.name();
        let (ye, ue) = (sx_elements(y)?, sx_elements(u)?);
        check_len("y", n, ye.len(), self.ny())?;
        check_len("u", n, ue.len(), self.nu())?;
        Ok(self.stage_cost(&ye, &ue))
    }
    fn output_limits_f64(&self, y: &[f64]) -> Result<Vec<(f64, f64)>, ModelError> {
        check_len("y", self.name(), y.len(), self.ny())?;
        Ok(self.output_limits(y))
    }
    fn output_limits_sx(&self, y: &Sx) -> Result<Vec<(Sx, f64)>, ModelError> {
        let ye = sx_elements(y)?;
        check_len("y", self.name(), ye.len(), self.ny())?;
        Ok(self.output_limits(&ye))
    }
}

/// CasADi Functions of a plant's equations: `f(x,u,d) -> xdot`, `g(x,u,d) -> y`,
/// `jac_x(x,u,d) -> df/dx` (sparse, exact), `jac_u(x,u,d) -> df/du`, `l(y,u) -> l_e`.
pub struct PlantFunctions {
    pub f: Function,
    pub g: Function,
    pub jac_x: Function,
    pub jac_u: Function,
    pub l: Function,
}

impl PlantFunctions {
    pub fn new(plant: &dyn DynPlant) -> Result<Self, ModelError> {
        let x = Sx::sym("x", plant.nx(), 1)?;
        let u = Sx::sym("u", plant.nu(), 1)?;
        let d = Sx::sym("d", plant.nd(), 1)?;
        let y = Sx::sym("y", plant.ny(), 1)?;
        let xdot = plant.rhs_sx(&x, &u, &d)?;
        let out = plant.output_sx(&x, &u, &d)?;
        let jx = xdot.jacobian(&x)?;
        let ju = xdot.jacobian(&u)?;
        let l = plant.stage_cost_sx(&y, &u)?;
        let ins = [("x", &x), ("u", &u), ("d", &d)];
        let name = casadi_ffi::sanitize_name(plant.name());
        Ok(PlantFunctions {
            f: Function::new(&format!("{name}_f"), &ins, &[("xdot", &xdot)])?,
            g: Function::new(&format!("{name}_g"), &ins, &[("y", &out)])?,
            jac_x: Function::new(&format!("{name}_jac_x"), &ins, &[("J", &jx)])?,
            jac_u: Function::new(&format!("{name}_jac_u"), &ins, &[("J", &ju)])?,
            l: Function::new(&format!("{name}_l"), &[("y", &y), ("u", &u)], &[("l", &l)])?,
        })
    }
}
