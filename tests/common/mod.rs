//! Running the project's binary from integration tests (shared by the sweep and Slurm tests).
#![allow(dead_code)]
use std::path::Path;
use std::process::{Command, Output};

pub const BIN: &str = env!("CARGO_BIN_EXE_mpc-compare");

/// `mpc-compare ARGS` in `dir`, single-threaded BLAS/MUMPS.
pub fn mpc(args: &[&str], dir: &Path) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
