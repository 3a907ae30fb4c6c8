//! Directories `scripts/setup.sh` fills outside the casadi wheel (HPIPM beside an AVX2
//! BLASFEO, an OpenBLAS with this CPU's kernels): where they are, and whether they were made
//! for the CasADi loaded.
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

/// The directory named by the environment variable `var`, or
/// `~/.local/share/mpc-compare/<name>` (as setup.sh's `${VAR:-...}`: empty counts as unset);
/// `option` names the choice in the error when neither `var` nor HOME is set.
pub fn located(var: &str, name: &str, option: &str) -> Result<PathBuf> {
    let env = |k: &str| std::env::var_os(k).filter(|d| !d.is_empty());
    match (env(var), env("HOME")) {
        (Some(d), _) => Ok(PathBuf::from(d)),
        (None, Some(h)) => Ok(PathBuf::from(h).join(".local/share/mpc-compare").join(name)),
        (None, None) => {
            bail!("{option}: neither {var} nor HOME is set, so its directory is unknown")
        }
    }
}

/// `dir`'s SOURCE stamp names the CasADi loaded; else an error naming `option` and what the
/// directory should hold (`content`).
pub fn check_stamp(dir: &Path, option: &str, content: &str) -> Result<()> {
    let stamp = std::fs::read_to_string(dir.join("SOURCE")).unwrap_or_default();
    let version = casadi_ffi::casadi_runtime_version();
    if !stamp.starts_with(&format!("casadi={version} ")) {
        bail!(
            "{option}: {} holds no {content} for CasADi {version} (run scripts/setup.sh)",
            dir.display()
        );
    }
    Ok(())
}
