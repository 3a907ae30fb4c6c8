//! CasADi's C++ core from Rust.
//!
//! Layers: a C++ shim (`shim/casadi_ffi.cpp`, compiled by `cc`) exposes a flat C ABI with opaque
//! handles and status codes; `bindgen` generates the raw bindings (private module `sys`); this
//! crate wraps them in a safe API:
//!
//! - [`Sx`] and [`Mx`] symbolic matrices ([`Expr`]): arithmetic, elementary functions,
//!   concatenation, slicing, sparsity, Jacobian/gradient/Hessian;
//! - [`Function`]: build, evaluate on f64, Jacobian, `map`, symbolic call, save/load;
//! - [`NlpSolver`]: `nlpsol("ipopt")` with options, parameters, bounds, warm start, and a
//!   [`NlpSolution`] carrying IPOPT's status, iteration count and timings;
//! - [`debian_ipopt`]: the same NLPs solved by Debian's Ipopt 3.11 through its C interface, the
//!   callbacks evaluating CasADi Functions (a second, independent IPOPT route).
//!
//! No C++ exception crosses the boundary: every shim call returns a status and CasADi's message
//! becomes [`Error::Casadi`]. Handles are reference-counted by CasADi non-atomically, so they are
//! deliberately not `Send`.
//!
//! ```
//! use casadi_ffi::{Expr, Function, Sx};
//! let x = Sx::sym("x", 1, 1).unwrap();
//! let f = Function::new("f", &[("x", &x)], &[("y", &(x.sq() + 1.0))]).unwrap();
//! assert_eq!(f.eval(&[&[3.0]]).unwrap()[0][0], 10.0);
//! ```
pub mod debian_ipopt;
mod error;
mod expr;
mod function;
mod nlpsol;
mod options;
mod plugins;
mod sparsity;
mod sys;

pub use error::{Error, Result};
pub use expr::{call, Binary, Expr, Mx, Sx, Unary};
pub use function::Function;
pub use nlpsol::{
    ipopt_quiet_options, Conic, ConicInput, Nlp, NlpInput, NlpSolution, NlpSolver, SolveStatus,
};
pub use options::{OptValue, Options};
pub use plugins::{
    blas_config, mapped_libraries, select_blas, select_hpipm, BlasSource, HpipmSource,
};
pub use sparsity::Sparsity;

/// Tell glibc's malloc to keep freed memory instead of returning it to the kernel after every
/// solve (mmap threshold 64 MiB, trim threshold 128 MiB; no-op returning true elsewhere).
///
/// IPOPT and MUMPS allocate and free their work arrays on every call. With glibc's defaults a
/// process that has not yet freed large blocks (ours, unlike a Python interpreter after its
/// imports) serves them by mmap and unmaps them on free, so every solve pays page faults:
/// an exported 9-iteration alkylation subspace EMPC NLP (`mpc-compare nlp-solve --repeat
/// 400`) took 6.2 ms, 5.2 ms with these settings, 5.3 ms from CasADi's Python interface;
/// kernel time in `perf` 7.1 % -> 3.4 % of the samples. Call it once, before any solve, from a
/// program's `main` (it changes the whole process's allocator). Returns whether glibc
/// accepted both settings.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(
                param: std::os::raw::c_int,
                value: std::os::raw::c_int,
            ) -> std::os::raw::c_int;
        }
        // glibc's malloc.h: M_TRIM_THRESHOLD -1, M_MMAP_THRESHOLD -3.
        const M_TRIM_THRESHOLD: std::os::raw::c_int = -1;
        const M_MMAP_THRESHOLD: std::os::raw::c_int = -3;
        // SAFETY: mallopt only changes allocator parameters; both values are in range.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 64 << 20) == 1 && mallopt(M_TRIM_THRESHOLD, 128 << 20) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        true
    }
}

/// The CasADi version this crate was compiled against (from the wheel's config.h).
pub fn casadi_version() -> &'static str {
    // Safety: returns a pointer to a static NUL-terminated string literal inside the shim.
    let c = unsafe { std::ffi::CStr::from_ptr(sys::cffi_casadi_version()) };
    c.to_str().unwrap_or("unknown")
}

/// The version of the libcasadi actually loaded (run time; CasADi's `CasadiMeta::version()`).
pub fn casadi_runtime_version() -> &'static str {
    // Safety: CasadiMeta::version() returns a pointer to a static NUL-terminated string.
    let c = unsafe { std::ffi::CStr::from_ptr(sys::cffi_casadi_runtime_version()) };
    c.to_str().unwrap_or("unknown")
}

/// Check the CasADi installation at run time: the loaded libcasadi is the version this crate
/// was built against, and the IPOPT plugin is where CasADi will look for it. The error names
/// the fix (scripts/setup.sh, then rebuild).
pub fn check_installation() -> std::result::Result<(), String> {
    check_installation_of(
        casadi_version(),
        casadi_runtime_version(),
        std::path::Path::new(casadi_lib_dir()),
    )
}

/// [`check_installation`] on given versions and library directory.
pub fn check_installation_of(
    built: &str,
    loaded: &str,
    lib_dir: &std::path::Path,
) -> std::result::Result<(), String> {
    if built != loaded {
        return Err(format!(
            "CasADi {loaded} is installed but mpc-compare was built against CasADi {built}; \
             run scripts/setup.sh (casadi=={built}) or rebuild with cargo build --release"
        ));
    }
    let plugin = lib_dir.join("libcasadi_nlpsol_ipopt.so");
    if !plugin.exists() {
        return Err(format!(
            "CasADi's IPOPT plugin is missing ({}); reinstall the casadi wheel with scripts/setup.sh",
            plugin.display()
        ));
    }
    Ok(())
}

/// The directory of libcasadi this crate was linked against (build time).
pub fn casadi_lib_dir() -> &'static str {
    env!("CASADI_FFI_LIB_DIR")
}

/// The IPOPT version bundled with the supported wheel (casadi 3.8.2 ships Ipopt 3.14.19).
pub const BUNDLED_IPOPT_VERSION: &str = "3.14.19";

/// A valid CasADi Function name from any label: letters, digits and single underscores,
/// starting with a letter ("pod-tpwl-5 f" -> "pod_tpwl_5_f").
pub fn sanitize_name(label: &str) -> String {
    let mut out = String::with_capacity(label.len() + 1);
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c);
        } else if !out.ends_with('_') && !out.is_empty() {
            out.push('_');
        }
    }
    let out = out.trim_end_matches('_').to_string();
    match out.chars().next() {
        Some(c) if c.is_ascii_alphabetic() => out,
        _ => format!("f_{out}"),
    }
}
