//! Link-time wiring of libtorch, shared by every package that links it (the root `fowm` package
//! points its `build` key here too):
//! - an rpath to libtorch's library folder, so binaries and tests run without LD_LIBRARY_PATH
//!   (torch-sys reports the folder as DEP_TCH_LIBTORCH_LIB; the symlink `.torch` is resolved so
//!   the binary names the real, version-keyed cache path);
//! - libtorch_cuda kept as a dependency: it registers the CUDA backend from static initialisers
//!   and nothing references one of its symbols, so the default `--as-needed` link would drop it
//!   and CUDA would be missing even on a GPU machine. In the root package that is done for the
//!   learner executable and the tests only: the `fowm` executable must not load libtorch.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        return;
    };
    let lib = std::fs::canonicalize(&lib).unwrap_or_else(|_| lib.into());
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    println!("cargo:rustc-env=FOWM_LIBTORCH_LIB={}", lib.display());
    if lib.join("libtorch_cuda.so").exists() {
        let keep = "-Wl,--no-as-needed,-ltorch_cuda,--as-needed";
        if std::env::var("CARGO_PKG_NAME").as_deref() == Ok("fowm") {
            println!("cargo:rustc-link-arg-bin=fowm-learn={keep}");
            println!("cargo:rustc-link-arg-tests={keep}");
        } else {
            println!("cargo:rustc-link-arg={keep}");
        }
    }
}
