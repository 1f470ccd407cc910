// Shared build script of every crate that links libtorch (named by `build = ...` in
// its Cargo.toml). It records libtorch's folder as the binaries' run path, so `pr3`
// and the test binaries start without the user exporting LD_LIBRARY_PATH. Run paths
// are written as RUNPATH, which LD_LIBRARY_PATH still overrides: the same binary
// can run against another machine's torch of the same version.
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let Some(libtorch) = std::env::var_os("LIBTORCH") else {
        println!("cargo:warning=LIBTORCH is not set; run scripts/setup first");
        return;
    };
    let lib = PathBuf::from(libtorch).join("lib");
    // Resolve the `.libtorch` link, so the run path survives a moved checkout.
    let lib = lib.canonicalize().unwrap_or(lib);
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    // Without --no-as-needed the linker drops libtorch_cuda (nothing references it
    // by symbol) and CUDA would never be seen at run time.
    if lib.join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
