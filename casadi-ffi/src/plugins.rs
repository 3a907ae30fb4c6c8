//! Where CasADi's plugins take their libraries from: HPIPM with its BLASFEO, and the OpenBLAS
//! under IPOPT's MUMPS ([`select_blas`]).
//!
//! CasADi loads a plugin once per process, on first use (`dlopen` with `RTLD_DEEPBIND`), and
//! the plugin's own dependencies (libhpipm.so, libblasfeo.so.0) resolve through its RUNPATH
//! `$ORIGIN`, i.e. from its directory (unless `LD_LIBRARY_PATH` names another: the check
//! below then fails). The wheel's BLASFEO is its generic build (no AVX); a directory holding
//! copies of the wheel's HPIPM plugin and libhpipm.so beside another build of libblasfeo.so.0
//! (same API and matrix layout) gives HPIPM that BLASFEO instead. The choice is the
//! process's: the first HPIPM QP (or [`select_hpipm`]) fixes it, and a later request for the
//! other is an error; so is fatrop after HPIPM from a directory (glibc would bind fatrop's
//! libblasfeo.so.0 to the one already loaded).
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::{invalid, Result};
use crate::expr::cstring;
use crate::{sys, Error};

/// Where HPIPM is loaded from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HpipmSource {
    /// The casadi wheel's plugin, HPIPM and BLASFEO (CasADi's own search paths).
    Wheel,
    /// The plugin and its libraries from this directory (canonical path).
    Dir(PathBuf),
}

impl HpipmSource {
    fn describe(&self) -> String {
        match self {
            HpipmSource::Wheel => "the casadi wheel".to_string(),
            HpipmSource::Dir(d) => d.display().to_string(),
        }
    }
}

static HPIPM: Mutex<Option<HpipmSource>> = Mutex::new(None);

/// Load HPIPM from `source` for this process, before its first QP. Loading from a directory
/// checks that CasADi mapped that directory's plugin and libblasfeo.so.0 (it would otherwise
/// fall back to its own paths without a word). Asking again for the same source is a no-op;
/// for another one, an error.
pub fn select_hpipm(source: HpipmSource) -> Result<()> {
    let mut chosen = HPIPM.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(have) = chosen.as_ref() {
        if *have == source {
            return Ok(());
        }
        return invalid(format!(
            "HPIPM is loaded from {} in this process and cannot be reloaded from {}; \
             run the other choice in its own process",
            have.describe(),
            source.describe()
        ));
    }
    let HpipmSource::Dir(dir) = &source else {
        *chosen = Some(source);
        return Ok(());
    };
    let dir = dir.clone();
    // From CasADi's load on, whatever its outcome, the plugin is CasADi's registered one: no
    // later request may name another source.
    load_from(&dir, || *chosen = Some(source.clone()))
}

/// Whether HPIPM (and with it libblasfeo.so.0) was loaded from a directory in this process.
pub(crate) fn hpipm_from_dir() -> bool {
    let chosen = HPIPM.lock().unwrap_or_else(|p| p.into_inner());
    matches!(chosen.as_ref(), Some(HpipmSource::Dir(_)))
}

/// Before an HPIPM QP is built: the source selected, or the wheel's from now on.
pub(crate) fn hpipm_for_conic() {
    let mut chosen = HPIPM.lock().unwrap_or_else(|p| p.into_inner());
    chosen.get_or_insert(HpipmSource::Wheel);
}

/// Load the plugin from `dir` and check what was mapped; `attempted` runs once CasADi's load
/// has been called.
fn load_from(dir: &Path, attempted: impl FnOnce()) -> Result<()> {
    let dir = dir
        .canonicalize()
        .map_err(|e| Error::Invalid(format!("HPIPM directory {}: {e}", dir.display())))?;
    for f in ["libcasadi_conic_hpipm.so", "libhpipm.so", "libblasfeo.so.0"] {
        if !dir.join(f).is_file() {
            return invalid(format!("HPIPM directory {}: {f} is missing", dir.display()));
        }
    }
    let mapped_before = mapped_libraries("libblasfeo");
    if !mapped_before.is_empty() {
        return invalid(format!(
            "a BLASFEO is loaded already ({}; fatrop's?), so HPIPM would bind to it: \
             load HPIPM from {} first, or in its own process",
            mapped_before.join(", "),
            dir.display()
        ));
    }
    let name = cstring("hpipm")?;
    let cdir = cstring(&dir.to_string_lossy())?;
    // Safety: two NUL-terminated strings that outlive the call.
    let s = unsafe { sys::cffi_load_conic_plugin(name.as_ptr(), cdir.as_ptr()) };
    attempted();
    crate::error::check(s)?;
    for f in ["libcasadi_conic_hpipm.so", "libblasfeo.so.0"] {
        let want = dir.join(f).canonicalize().unwrap_or_else(|_| dir.join(f));
        let want = want.to_string_lossy();
        if !mapped_libraries(f.split('.').next().unwrap_or(f))
            .iter()
            .any(|m| *m == want)
        {
            let mut mapped = mapped_libraries("libblasfeo");
            mapped.extend(mapped_libraries("libhpipm"));
            mapped.extend(mapped_libraries("libcasadi_conic_hpipm"));
            return invalid(format!(
                "CasADi did not load {want} (mapped: {}; LD_LIBRARY_PATH set?); HPIPM's source \
                 is unknown",
                mapped.join(", ")
            ));
        }
    }
    Ok(())
}

/// Paths of the shared objects mapped into this process whose file name starts with `prefix`
/// (from /proc/self/maps; empty where it cannot be read).
pub fn mapped_libraries(prefix: &str) -> Vec<String> {
    let Ok(maps) = std::fs::read_to_string("/proc/self/maps") else {
        return vec![];
    };
    let mut out: Vec<String> = maps
        .lines()
        // The path is the rest of the line from its first '/' (it may hold spaces).
        .filter_map(|l| l.find('/').map(|i| l[i..].trim_end()))
        .filter(|p| {
            Path::new(p)
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(prefix))
        })
        .map(str::to_string)
        .collect();
    out.sort();
    out.dedup();
    out
}

/// Which OpenBLAS the casadi wheel's libraries (IPOPT's MUMPS above all) use.
///
/// They link `libcasadi-tp-openblas.so.0` (IPOPT's MUMPS, qpOASES, CasADi's LAPACK linear
/// solvers, ...), the wheel's OpenBLAS (a CORE2 build), through
/// `$ORIGIN`. A library of that soname loaded first takes its place: glibc matches a needed
/// soname against the objects already loaded before searching any path. [`BlasSource::Dir`]
/// is such a library (`scripts/setup.sh`: jumps to the scipy-openblas32 wheel's OpenBLAS,
/// built with kernels for every x86-64 generation and chosen at run time); it must be loaded
/// before CasADi loads the IPOPT plugin, so the choice is the process's and made first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BlasSource {
    /// The casadi wheel's own OpenBLAS, loaded with the IPOPT plugin on first use.
    Wheel,
    /// `libcasadi-tp-openblas.so.0` from this directory.
    Dir(PathBuf),
}

impl BlasSource {
    fn describe(&self) -> String {
        match self {
            BlasSource::Wheel => "the casadi wheel".to_string(),
            BlasSource::Dir(d) => d.display().to_string(),
        }
    }
}

static BLAS: Mutex<Option<BlasSource>> = Mutex::new(None);

const BLAS_SONAME: &str = "libcasadi-tp-openblas.so.0";
/// The library the jumps of [`BLAS_SONAME`] in a [`BlasSource::Dir`] lead to.
const BLAS_BACKING: &str = "libscipy_openblas.so";

/// Fix the process's OpenBLAS before its first IPOPT solve. The wheel's: no OpenBLAS of the
/// soname may be mapped from elsewhere (e.g. by `LD_PRELOAD`). From a directory: its library
/// is loaded, then the IPOPT plugin, and /proc/self/maps must show that library with the
/// OpenBLAS beside it and no other of the soname (one loaded before is an error, not a silent
/// mix). Asking again for the same source is a no-op; for another one, an error.
pub fn select_blas(source: BlasSource) -> Result<()> {
    let mut chosen = BLAS.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(have) = chosen.as_ref() {
        if *have == source {
            return Ok(());
        }
        return invalid(format!(
            "the BLAS is {} in this process and cannot be changed to {}; run the other \
             choice in its own process",
            have.describe(),
            source.describe()
        ));
    }
    let before = mapped_libraries("libcasadi-tp-openblas");
    let BlasSource::Dir(dir) = &source else {
        let wheel = Path::new(crate::casadi_lib_dir());
        let wheel = wheel.canonicalize().unwrap_or_else(|_| wheel.to_path_buf());
        if let Some(other) = before.iter().find(|m| !Path::new(m).starts_with(&wheel)) {
            return invalid(format!(
                "an OpenBLAS other than the casadi wheel's is loaded ({other}; LD_PRELOAD?), \
                 so IPOPT would run on it"
            ));
        }
        *chosen = Some(source);
        return Ok(());
    };
    let dir = dir
        .canonicalize()
        .map_err(|e| Error::Invalid(format!("BLAS directory {}: {e}", dir.display())))?;
    let lib = dir.join(BLAS_SONAME);
    let backing = dir.join(BLAS_BACKING);
    for f in [&lib, &backing] {
        if !f.is_file() {
            return invalid(format!(
                "BLAS directory {}: {} is missing (run scripts/setup.sh)",
                dir.display(),
                f.file_name().unwrap_or_default().to_string_lossy()
            ));
        }
    }
    if !before.is_empty() {
        return invalid(format!(
            "an OpenBLAS is loaded already ({}), so IPOPT would keep it: choose the BLAS \
             before the first solve",
            before.join(", ")
        ));
    }
    let clib = cstring(&lib.to_string_lossy())?;
    // Safety: a NUL-terminated string that outlives the call.
    let s = unsafe { sys::cffi_load_blas(clib.as_ptr()) };
    // Loaded or not, the process's choice is made: nothing may be labelled otherwise later.
    *chosen = Some(BlasSource::Dir(dir.clone()));
    crate::error::check(s)?;
    let mapped = mapped_libraries("libcasadi-tp-openblas");
    let backing_name = backing.to_string_lossy().into_owned();
    let backing_mapped = mapped_libraries(BLAS_BACKING).contains(&backing_name);
    if mapped != [lib.to_string_lossy().into_owned()] || !backing_mapped {
        let mut all = mapped;
        all.extend(mapped_libraries("libscipy_openblas"));
        return invalid(format!(
            "after loading {} and the IPOPT plugin the mapped OpenBLAS is {}; the BLAS is \
             unknown (LD_LIBRARY_PATH set?)",
            lib.display(),
            all.join(", ")
        ));
    }
    Ok(())
}

/// The build string of the OpenBLAS the wheel's libraries use in this process
/// (`openblas_get_config`) and its thread count, e.g. "OpenBLAS 0.3.24 NO_AFFINITY CORE2
/// MAX_THREADS=16 (1 thread)", or `None` before it is loaded (with the IPOPT plugin, on the
/// first solve).
pub fn blas_config() -> Option<String> {
    let mut p: *mut std::os::raw::c_char = std::ptr::null_mut();
    // Safety: the shim writes a string it allocated into p on success.
    let s = unsafe { sys::cffi_blas_config(&mut p) };
    crate::function::take_string(s, p).ok()
}
