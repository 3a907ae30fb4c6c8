//! The benchmark plants of mpc-compare, written once over a generic scalar ([`Scalar`]: f64 or
//! CasADi `Sx`), and the stiff simulator that advances them.
//!
//! - [`alkylation::Alkylation`]: benzene alkylation, 25 states, 7 normalised inputs, seconds.
//! - [`bsm1::Bsm1`]: IWA BSM1 wastewater plant, 145 states, inputs (KLa5, Qa), days.
//! - [`integrator::TrBdf2`]: adaptive L-stable TR-BDF2 with exact (CasADi) Jacobians.
//! - [`simulate::Simulator`]: piecewise-constant inputs over sampling intervals.
#![forbid(unsafe_code)]

pub mod alkylation;
pub mod bsm1;
pub mod integrator;
pub mod plant;
pub mod scalar;
pub mod simulate;

pub use alkylation::Alkylation;
pub use bsm1::Bsm1;
pub use plant::{DynPlant, OperatingPoint, Plant, PlantFunctions, PlantInfo};
pub use scalar::Scalar;

/// Errors of the model layer.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{plant}: {what} has length {got}, expected {want}")]
    Dimension {
        plant: String,
        what: String,
        got: usize,
        want: usize,
    },
    #[error(transparent)]
    Casadi(#[from] casadi_ffi::Error),
    #[error(transparent)]
    Integrator(#[from] integrator::OdeError),
    #[error("{0}")]
    Input(String),
}

/// Names of the plants this crate provides, for CLI validation.
pub const PLANT_NAMES: [&str; 2] = ["alkylation", "bsm1"];

/// Construct a plant by name (exact model).
pub fn plant_by_name(name: &str) -> Result<Box<dyn DynPlant>, ModelError> {
    match name {
        "alkylation" => Ok(Box::new(Alkylation)),
        "bsm1" => Ok(Box::new(Bsm1::exact())),
        other => Err(ModelError::Input(format!(
            "unknown plant '{other}'; valid plants: {}",
            PLANT_NAMES.join(", ")
        ))),
    }
}

/// The economic stage cost l_e(y, u) of the original plant `plant` (default settings), for
/// surrogates that predict the same outputs: they inherit the plant's cost instead of a copy.
pub fn economic_cost<S: Scalar>(plant: &str, y: &[S], u: &[S]) -> Result<S, ModelError> {
    match plant {
        "alkylation" => Ok(Alkylation.stage_cost(y, u)),
        "bsm1" => Ok(Bsm1::exact().stage_cost(y, u)),
        other => Err(ModelError::Input(format!(
            "unknown plant '{other}'; valid plants: {}",
            PLANT_NAMES.join(", ")
        ))),
    }
}
