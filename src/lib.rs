//! mpc-compare: compare model approximation methods (TPWL, POD-TPWL, subspace identification,
//! multi-step neural networks) inside tracking and economic MPC, on the benzene alkylation
//! process and the IWA BSM1 wastewater plant.
//!
//! Data flows one way: plant (`models`) -> data -> surrogate -> NLP (`casadi-ffi`) -> closed
//! loop -> report. This crate holds everything after the plant, plus the CLI helpers.
#![forbid(unsafe_code)]

pub mod bench;
pub mod crosscheck;
pub mod data;
pub mod diagnose;
pub mod io;
pub mod nlp;
pub mod numfmt;
pub mod pipeline;
pub mod report;
pub mod reproduce;
pub mod sim;
pub mod study;
pub mod surrogate;
pub mod sweep;
pub mod units;
