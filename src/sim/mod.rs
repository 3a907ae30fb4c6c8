//! Simulation runs: the open-loop simulation of a plant (the `simulate` command). Closed loops
//! build on the same [`models::simulate::Simulator`].
pub mod closed_loop;
pub mod forecast;
pub mod open_loop;
pub mod pi;
pub mod warm_up;
