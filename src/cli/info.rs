//! `mpc-compare info`: versions of the toolchain and the plants available.
use anyhow::Result;
use mpc_compare::io::Provenance;

const EXAMPLES: &str = "Example:
  mpc-compare info";

/// Print versions of the toolchain (crate, CasADi, IPOPT) and the plants available.
#[derive(clap::Args)]
#[command(after_help = EXAMPLES)]
pub struct Args {}

pub fn run(_: Args) -> Result<()> {
    let p = Provenance::collect();
    println!("mpc-compare {}", p.tool_version);
    println!(
        "CasADi {} ({}; loaded at run time: {})",
        p.casadi_version,
        casadi_ffi::casadi_lib_dir(),
        casadi_ffi::casadi_runtime_version()
    );
    println!("IPOPT {} (bundled with the casadi wheel)", p.ipopt_version);
    if casadi_ffi::debian_ipopt::available() {
        println!(
            "Debian IPOPT {} (backend ipopt-debian)",
            casadi_ffi::debian_ipopt::version()
        );
    } else {
        println!("Debian IPOPT: not built in (backend ipopt-debian unavailable; run scripts/setup.sh and rebuild)");
    }
    println!("plants: {}", models::PLANT_NAMES.join(", "));
    Ok(())
}
