//! Compiled NLP functions with a cache on disk (`solve --jit`, `bench --jit`).
//!
//! CasADi generates C code for an nlpsol's oracle and derivative functions (what
//! `generate_dependencies` writes: `nlp`, `nlp_f`, `nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`);
//! the system C compiler turns it into a shared library, and `nlpsol(name, "ipopt", library)`
//! evaluates the functions from there instead of CasADi's interpreted virtual machine. The
//! library is keyed by the SHA-256 of the code, the compiler command and the CasADi version, so
//! a second run of the same NLP (same model, horizon, scaling) loads it without compiling; the
//! cold, warm and retry solvers of one controller share one library.
//!
//! Measured (`solve --plant alkylation --model nn --controller mpc --jit`, 20 steps): 0.0182 s
//! per step against 0.0352 interpreted, same objective; the first run compiles 7 MB of C in
//! 29 s (build 32.1 s), the second loads the library (build 2.6 s). The scalar graphs of the
//! collocation models are much larger (alkylation original MPC 14.5 MB, 132 s; TPWL-3 57 MB),
//! so compiling stays opt-in.
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use casadi_ffi::{Function, NlpSolver, Options};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Where compiled NLP libraries are cached and how they are compiled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompileSettings {
    pub cache_dir: PathBuf,
    /// The C compiler (`$CC`, else `gcc`).
    pub compiler: String,
    /// Optimisation flags (-O1: measured, -O0 compiles 2.6x faster and gains nothing).
    pub flags: Vec<String>,
}

impl CompileSettings {
    pub fn new(cache_dir: &Path) -> Self {
        CompileSettings {
            cache_dir: cache_dir.to_path_buf(),
            compiler: std::env::var("CC").unwrap_or_else(|_| "gcc".into()),
            flags: vec!["-O1".into()],
        }
    }
}

/// The library for the NLP of `interpreted` (compiled now unless cached).
pub fn library(interpreted: &NlpSolver, settings: &CompileSettings) -> Result<PathBuf> {
    let code = interpreted.generate_code("mpc_compare_nlp")?;
    library_of_code(&code, "NLP functions", settings)
}

/// `functions` evaluated from one compiled library (compiled now unless cached), in order.
pub fn functions(functions: &[&Function], settings: &CompileSettings) -> Result<Vec<Function>> {
    let code = Function::generate_code(functions, "mpc_compare_functions")?;
    let lib = library_of_code(&code, "functions", settings)?;
    functions
        .iter()
        .map(|f| Ok(Function::external(f.name(), &lib)?))
        .collect()
}

/// The shared library of C `code` (`what` names it in the progress lines), by its hash.
fn library_of_code(code: &str, what: &str, settings: &CompileSettings) -> Result<PathBuf> {
    let mut h = Sha256::new();
    h.update(code.as_bytes());
    h.update(settings.compiler.as_bytes());
    for f in &settings.flags {
        h.update(b"\0");
        h.update(f.as_bytes());
    }
    h.update(casadi_ffi::casadi_runtime_version().as_bytes());
    let key: String = h
        .finalize()
        .iter()
        .take(10)
        .map(|b| format!("{b:02x}"))
        .collect();
    let lib = settings.cache_dir.join(format!("nlp-{key}.so"));
    if lib.exists() {
        return Ok(lib);
    }
    std::fs::create_dir_all(&settings.cache_dir).with_context(|| {
        format!(
            "cannot create the compile cache {}",
            settings.cache_dir.display()
        )
    })?;
    let tag = format!("nlp-{key}.{}", std::process::id());
    let src = settings.cache_dir.join(format!("{tag}.c"));
    let tmp = settings.cache_dir.join(format!("{tag}.so"));
    std::fs::write(&src, code).with_context(|| format!("cannot write {}", src.display()))?;
    eprintln!(
        "compiling the {what} ({:.1} MB of C) with {} {} into {} (once; later runs load it)",
        code.len() as f64 / 1e6,
        settings.compiler,
        settings.flags.join(" "),
        lib.display()
    );
    let started = std::time::Instant::now();
    let out = Command::new(&settings.compiler)
        .args(&settings.flags)
        .args(["-shared", "-fPIC", "-o"])
        .arg(&tmp)
        .arg(&src)
        .output()
        .with_context(|| {
            format!(
                "cannot run the C compiler '{}' (install gcc, or set CC)",
                settings.compiler
            )
        })?;
    let _ = std::fs::remove_file(&src);
    if !out.status.success() {
        let _ = std::fs::remove_file(&tmp);
        let msg = String::from_utf8_lossy(&out.stderr);
        bail!(
            "compiling the {what} failed ({}): {}",
            settings.compiler,
            msg.lines().next().unwrap_or("no message")
        );
    }
    std::fs::rename(&tmp, &lib)
        .with_context(|| format!("cannot move the compiled library to {}", lib.display()))?;
    eprintln!("compiled in {:.1} s", started.elapsed().as_secs_f64());
    Ok(lib)
}

/// A solver evaluating its NLP from `lib` (see [`library`]).
pub fn solver(name: &str, lib: &Path, options: &Options) -> Result<NlpSolver> {
    Ok(NlpSolver::from_library(name, "ipopt", lib, options)?)
}
