// Shared by every crate in native/ that links an artifact (tests, the CLI, the Python module):
// `include!`d from each build.rs because link arguments from a dependency's build script do not
// reach the final link.
//
// 1. rpath to the torch package's lib/ folder, so nothing needs LD_LIBRARY_PATH: the absolute
//    path of the build machine's venv, and `$ORIGIN/../torch/lib` for the Python module when it
//    sits in the same site-packages as torch (Blender extension, wheels).
// 2. Only libtorch_cpu and libc10 are linked: torch-sys asks for libtorch_cuda too, but no symbol
//    of it is referenced and the default `--as-needed` drops it, so the artifacts load without
//    PyTorch's NVIDIA packages. Where those are installed, runtime.rs dlopens libtorch_cuda
//    before the first device query.
// 3. Record the torch version next to the library for `sdfm doctor`.
fn link_torch() {
    let lib = std::env::var("DEP_TCH_LIBTORCH_LIB")
        .expect("torch-sys did not report DEP_TCH_LIBTORCH_LIB; is torch-sys a direct dependency?");
    let lib = std::path::PathBuf::from(lib);
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../torch/lib");
    let version = torch_version_next_to(&lib).unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=SDFM_BUILT_TORCH_VERSION={version}");
    println!("cargo:rustc-env=SDFM_BUILT_TORCH_LIB={}", lib.display());
}

