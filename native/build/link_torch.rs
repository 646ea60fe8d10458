// Shared by every crate in native/ that links an artifact (tests, the CLI, the Python module):
// `include!`d from each build.rs because link arguments from a dependency's build script do not
// reach the final link.
//
// 1. rpath to the torch package's lib/ folder, so nothing needs LD_LIBRARY_PATH: the absolute
//    path of the build machine's venv, and `$ORIGIN/../torch/lib` for the Python module when it
//    sits in the same site-packages as torch (Blender extension, wheels).
// 2. When that PyTorch ships CUDA (PyPI's x86_64 torch does), link libtorch_cuda on purpose: the
//    default `--as-needed` drops it, because no symbol of it is referenced, and a GPU machine then
//    silently runs on the CPU.
// 3. Record the torch version next to the library for `sdfm doctor`.
fn link_torch() {
    let lib = std::env::var("DEP_TCH_LIBTORCH_LIB")
        .expect("torch-sys did not report DEP_TCH_LIBTORCH_LIB; is torch-sys a direct dependency?");
    let lib = std::path::PathBuf::from(lib);
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../torch/lib");
    let has_cuda = lib.join("libtorch_cuda.so").exists();
    if has_cuda {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
    println!("cargo:rustc-env=SDFM_BUILT_WITH_CUDA={}", if has_cuda { "1" } else { "0" });
    let version_py = lib.join("..").join("version.py");
    let version = std::fs::read_to_string(&version_py)
        .ok()
        .and_then(|text| {
            text.lines()
                .find_map(|l| l.strip_prefix("__version__ = ").map(|v| v.trim_matches(['\'', '"']).to_string()))
        })
        .unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=SDFM_BUILT_TORCH_VERSION={version}");
    println!("cargo:rustc-env=SDFM_BUILT_TORCH_LIB={}", lib.display());
}
