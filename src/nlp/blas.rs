//! The OpenBLAS under IPOPT's MUMPS and the wheel's other LAPACK users (qpOASES, CasADi's LAPACK
//! linear solvers; `--blas`): the casadi wheel's, a CORE2 (SSE3) build of
//! OpenBLAS 0.3.24, or OpenBLAS 0.3.34 from the scipy-openblas32 wheel, built for every x86-64
//! generation with the kernels chosen at run time (on the machine of P68 Haswell's AVX2/FMA ones).
//! MUMPS' dense frontal updates are 30-37 % of the BSM1 rows' time in the wheel's dgemm
//! (docs/performance.md P68). `scripts/setup.sh` puts the library and a table of jumps named as
//! the wheel's `libcasadi-tp-openblas.so.0` into a directory; [`Blas::select`] loads it before
//! the IPOPT plugin ([`casadi_ffi::select_blas`]). Other kernels round differently, so iterates
//! and iteration counts move in the last digits; the choice is recorded in every results file
//! ([`crate::io::Provenance`]).
use std::path::PathBuf;

use anyhow::{bail, Result};
use casadi_ffi::BlasSource;

/// Which OpenBLAS the wheel's IPOPT and MUMPS use in this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Blas {
    /// The casadi wheel's OpenBLAS (the default: the same kernels on every x86-64 machine).
    #[default]
    Wheel,
    /// The scipy-openblas32 wheel's OpenBLAS, kernels for this CPU.
    ScipyOpenblas,
}

impl Blas {
    pub const NAMES: [&'static str; 2] = ["wheel", "scipy-openblas"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "wheel" => Ok(Blas::Wheel),
            "scipy-openblas" => Ok(Blas::ScipyOpenblas),
            other => bail!(
                "unknown --blas '{other}'; valid: {}",
                Self::NAMES.join(", ")
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Blas::Wheel => "wheel",
            Blas::ScipyOpenblas => "scipy-openblas",
        }
    }

    /// The directory `scripts/setup.sh` fills for `scipy-openblas`: `MPC_COMPARE_SCIPY_OPENBLAS`,
    /// or `~/.local/share/mpc-compare/scipy-openblas` (an error without either).
    pub fn scipy_openblas_dir() -> Result<PathBuf> {
        super::setup_dir::located(
            "MPC_COMPARE_SCIPY_OPENBLAS",
            "scipy-openblas",
            "--blas scipy-openblas",
        )
    }

    /// Fix this process's BLAS; before its first IPOPT solve.
    pub fn select(self) -> Result<()> {
        let source = match self {
            Blas::Wheel => BlasSource::Wheel,
            Blas::ScipyOpenblas => {
                if !cfg!(target_arch = "x86_64") {
                    bail!("--blas scipy-openblas is set up for x86-64 only; use --blas wheel");
                }
                let dir = Self::scipy_openblas_dir()?;
                super::setup_dir::check_stamp(&dir, "--blas scipy-openblas", "OpenBLAS")?;
                BlasSource::Dir(dir)
            }
        };
        casadi_ffi::select_blas(source).map_err(|e| anyhow::anyhow!("--blas {}: {e}", self.name()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_is_refused() {
        for n in Blas::NAMES {
            assert_eq!(Blas::parse(n).unwrap().name(), n);
        }
        let e = Blas::parse("mkl").unwrap_err().to_string();
        assert!(
            e.contains("unknown --blas 'mkl'") && e.contains("scipy-openblas"),
            "{e}"
        );
    }
}
