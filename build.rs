//! Root build script: embed an rpath to CasADi's library directory (exported by casadi-ffi through
//! `links = "casadi"`), so the binary and the tests run without LD_LIBRARY_PATH. Nothing else.
fn main() {
    if let Ok(dir) = std::env::var("DEP_CASADI_LIB_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
