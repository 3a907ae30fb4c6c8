//! Surrogate models of the study: TPWL and POD-TPWL (continuous time, implementing the same
//! [`models::Plant`] trait as the original plants), with their building blocks (exact
//! linearisation, POD, dense linear algebra).
pub mod linalg;
pub mod linearize;
pub mod nn;
pub mod pod;
pub mod subspace;
pub mod tpwl;
