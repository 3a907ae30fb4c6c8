//! Build script of casadi-ffi: find the CasADi installation (never download it), compile the C++
//! shim against its headers, generate Rust bindings for the shim's C header, and link libcasadi
//! with an rpath. The library directory is exported as `DEP_CASADI_LIB_DIR` (`links = "casadi"`)
//! so that dependent crates can embed the same rpath.
//!
//! Search order: `CASADI_DIR` (the directory holding libcasadi.so and include/), then the `casadi`
//! package of `python3` (or `$PYTHON`). The version must be the pinned one (scripts/setup.sh).
use std::path::{Path, PathBuf};
use std::process::Command;

/// The casadi wheel version this crate is written and tested against (scripts/setup.sh pins it).
const CASADI_VERSION: &str = "3.8.2";

fn fail(msg: &str) -> ! {
    eprintln!("\nerror: {msg}\n");
    panic!("casadi-ffi: {msg}");
}

fn find_casadi() -> PathBuf {
    if let Ok(dir) = std::env::var("CASADI_DIR") {
        let p = PathBuf::from(dir);
        if !p.join("include/casadi/casadi.hpp").exists() {
            fail(&format!(
                "CASADI_DIR={} does not contain include/casadi/casadi.hpp; point it at the casadi \
                 package directory or unset it and run scripts/setup.sh",
                p.display()
            ));
        }
        return p;
    }
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_string());
    let out = Command::new(&python)
        .args([
            "-c",
            "import importlib.util as u, os; s = u.find_spec('casadi'); \
             print(os.path.dirname(s.origin) if s else '')",
        ])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let dir = String::from_utf8_lossy(&o.stdout).trim().to_string();
            if dir.is_empty() {
                fail(&format!(
                    "CasADi not found: `{python}` has no `casadi` package and CASADI_DIR is unset. \
                     Run scripts/setup.sh (installs casadi=={CASADI_VERSION} from PyPI)"
                ));
            }
            PathBuf::from(dir)
        }
        _ => fail(&format!(
            "CasADi not found: could not run `{python}` and CASADI_DIR is unset. Run \
             scripts/setup.sh or set CASADI_DIR to the casadi package directory"
        )),
    }
}

fn check_version(dir: &Path) -> String {
    let config = dir.join("include/casadi/config.h");
    let text = std::fs::read_to_string(&config)
        .unwrap_or_else(|e| fail(&format!("cannot read {}: {e}", config.display())));
    let version = text
        .lines()
        .find_map(|l| l.strip_prefix("#define CASADI_VERSION_STRING "))
        .map(|v| v.trim().trim_matches('"').to_string())
        .unwrap_or_else(|| fail(&format!("no CASADI_VERSION_STRING in {}", config.display())));
    if version != CASADI_VERSION && std::env::var("CASADI_FFI_ALLOW_VERSION").is_err() {
        fail(&format!(
            "CasADi {version} found in {} but casadi-ffi is pinned to {CASADI_VERSION}; run \
             scripts/setup.sh (or set CASADI_FFI_ALLOW_VERSION=1 to try anyway)",
            dir.display()
        ));
    }
    version
}

fn main() {
    println!("cargo:rerun-if-env-changed=CASADI_DIR");
    println!("cargo:rerun-if-env-changed=PYTHON");
    println!("cargo:rerun-if-env-changed=CASADI_FFI_ALLOW_VERSION");
    println!("cargo:rerun-if-changed=shim/casadi_ffi.h");
    println!("cargo:rerun-if-changed=shim/casadi_ffi.cpp");

    let dir = find_casadi();
    let version = check_version(&dir);
    if !dir.join("libcasadi.so").exists() {
        fail(&format!(
            "{} has no libcasadi.so; reinstall with scripts/setup.sh",
            dir.display()
        ));
    }
    let include = dir.join("include");

    // The wheel's libcasadi was built with these definitions; without them class layouts differ.
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .file("shim/casadi_ffi.cpp")
        .include("shim")
        .flag("-isystem")
        .flag(include.to_str().expect("utf-8 path"))
        .define("CASADI_WITH_THREAD", None)
        .define("CASADI_WITH_THREADSAFE_SYMBOLICS", None)
        .define("CASADI_SNPRINTF", Some("snprintf"))
        .flag_if_supported("-Wno-unused-parameter")
        .compile("casadi_ffi_shim");

    let bindings = bindgen::Builder::default()
        .header("shim/casadi_ffi.h")
        .allowlist_function("cffi_.*")
        .allowlist_type("cffi_.*")
        .allowlist_var("CFFI_.*")
        .opaque_type("cffi_sx|cffi_mx|cffi_function|cffi_dict")
        .layout_tests(false)
        .generate()
        .unwrap_or_else(|e| fail(&format!("bindgen failed on shim/casadi_ffi.h: {e}")));
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    bindings
        .write_to_file(out.join("bindings.rs"))
        .unwrap_or_else(|e| fail(&format!("cannot write bindings: {e}")));

    println!("cargo:rustc-link-search=native={}", dir.display());
    println!("cargo:rustc-link-lib=dylib=casadi");
    // This crate's own tests and examples; dependents use DEP_CASADI_LIB_DIR in their build.rs.
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.display());
    println!("cargo:lib_dir={}", dir.display());
    println!("cargo:version={version}");
    println!("cargo:rustc-env=CASADI_FFI_LIB_DIR={}", dir.display());
    println!("cargo:rustc-env=CASADI_FFI_BUILD_VERSION={version}");
    debian_ipopt(&out);
}

/// The optional second IPOPT (module `debian_ipopt`): Debian's Ipopt 3.11 from
/// `coinor-libipopt-dev`. bindgen on its C interface `IpStdCInterface.h`, and a link to the
/// library **by its exact file name** `libipopt.so.1`: a plain `-lipopt` would pick the wheel's
/// `libipopt.so` (Ipopt 3.14), which is first on the search path. Debian's `ipopt.pc` libraries
/// are not passed through (`libipopt.so.1` carries MUMPS and BLAS as DT_NEEDED).
/// Without it the crate still builds with `cfg(debian_ipopt)` off, a cargo warning says so, and
/// using the backend is an error naming scripts/setup.sh.
fn debian_ipopt(out: &Path) {
    println!("cargo::rustc-check-cfg=cfg(debian_ipopt)");
    println!("cargo:rerun-if-env-changed=DEBIAN_IPOPT_INCLUDE");
    println!("cargo:rerun-if-env-changed=DEBIAN_IPOPT_LIB_DIR");
    let include = PathBuf::from(
        std::env::var("DEBIAN_IPOPT_INCLUDE").unwrap_or_else(|_| "/usr/include/coin".into()),
    );
    let lib_dir =
        PathBuf::from(std::env::var("DEBIAN_IPOPT_LIB_DIR").unwrap_or_else(|_| "/usr/lib".into()));
    let header = include.join("IpStdCInterface.h");
    let lib = lib_dir.join("libipopt.so.1");
    println!("cargo:rerun-if-changed={}", header.display());
    if !header.is_file() || !lib.exists() {
        println!(
            "cargo:warning=Debian's Ipopt not found ({} / {}): the ipopt-debian backend is \
             disabled in this build; run scripts/setup.sh (coinor-libipopt-dev) and rebuild",
            header.display(),
            lib.display()
        );
        return;
    }
    bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{}", include.display()))
        .allowlist_function(
            "CreateIpoptProblem|FreeIpoptProblem|AddIpopt(Str|Num|Int)Option|IpoptSolve|\
             SetIntermediateCallback",
        )
        .layout_tests(false)
        .generate()
        .unwrap_or_else(|e| fail(&format!("bindgen failed on {}: {e}", header.display())))
        .write_to_file(out.join("debian_ipopt.rs"))
        .unwrap_or_else(|e| fail(&format!("cannot write the Ipopt bindings: {e}")));
    println!("cargo:rustc-link-search=native={}", lib_dir.display());
    println!("cargo:rustc-link-lib=dylib:+verbatim=libipopt.so.1");
    println!("cargo:rustc-cfg=debian_ipopt");
    let version = std::fs::read_to_string(lib_dir.join("pkgconfig/ipopt.pc"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Version:").map(|v| v.trim().to_string()))
        })
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=DEBIAN_IPOPT_VERSION={version}");
}
