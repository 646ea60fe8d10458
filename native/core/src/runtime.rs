//! What libtorch this process runs on (the facts behind `doctor`'s report), and loading
//! PyTorch's CUDA part at run time.
//!
//! The artifacts link only libtorch_cpu/libc10 (native/build/link_torch.rs), so they load with
//! the CPU runtime (PyPI's torch without its NVIDIA packages). Where libtorch_cuda.so sits next
//! to the libtorch_cpu.so in use and its CUDA libraries are installed, [`cuda`] dlopens it
//! (RTLD_GLOBAL, as `import torch` does): its static initialisers register libtorch's CUDA
//! hooks, so it must happen before the first device query; device.rs and doctor.rs ask through
//! [`cuda_available`], which loads first.

use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

include!("../../build/torch_version.rs");

/// The torch version next to the libtorch this crate was linked against (build.rs).
pub const BUILT_TORCH_VERSION: &str = env!("SDFM_BUILT_TORCH_VERSION");
/// The folder holding that libtorch; also an rpath entry of every sdfm artifact.
pub const BUILT_TORCH_LIB: &str = env!("SDFM_BUILT_TORCH_LIB");

/// The outcome of looking for libtorch_cuda, once per process.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct CudaLoad {
    /// The libtorch_cuda.so now loaded, or None (CPU only).
    pub library: Option<String>,
    /// Why: where it was found, or what was missing.
    pub reason: String,
}

/// Looks for libtorch_cuda once (next to the loaded libtorch_cpu) and loads it if it can.
pub fn cuda() -> &'static CudaLoad {
    static LOAD: OnceLock<CudaLoad> = OnceLock::new();
    LOAD.get_or_init(|| load_cuda_from(&libtorch_dir()))
}

/// `tch::Cuda::is_available()` after [`cuda`] had its chance: the only way sdfm asks.
pub fn cuda_available() -> bool {
    cuda();
    tch::Cuda::is_available()
}

/// The folder of the libtorch_cpu in use: the mapped one, else the one built against.
fn libtorch_dir() -> PathBuf {
    loaded_libtorch()
        .and_then(|p| Path::new(&p).parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from(BUILT_TORCH_LIB))
}

/// dlopens `dir/libtorch_cuda.so` (RTLD_NOW | RTLD_GLOBAL); a missing file or a failed load
/// (its NVIDIA libraries absent) leaves the process on the CPU, with the reason.
pub fn load_cuda_from(dir: &Path) -> CudaLoad {
    let path = dir.join("libtorch_cuda.so");
    if !path.exists() {
        return CudaLoad {
            library: None,
            reason: format!("no libtorch_cuda.so in {}: a PyTorch build without CUDA", dir.display()),
        };
    }
    let c_path = match std::ffi::CString::new(path.to_string_lossy().as_bytes()) {
        Ok(c) => c,
        Err(_) => return CudaLoad { library: None, reason: format!("{} has a NUL in its path", path.display()) },
    };
    // SAFETY: dlopen with a valid C string; the handle is kept for the life of the process.
    let handle = unsafe { libc::dlopen(c_path.as_ptr(), libc::RTLD_NOW | libc::RTLD_GLOBAL) };
    if handle.is_null() {
        // SAFETY: dlerror returns a thread-local C string or null, read at once.
        let err = unsafe {
            let e = libc::dlerror();
            if e.is_null() { "unknown error".to_string() } else { std::ffi::CStr::from_ptr(e).to_string_lossy().into_owned() }
        };
        return CudaLoad {
            library: None,
            reason: format!(
                "{} is there but does not load ({err}): PyTorch's NVIDIA packages are not installed \
                 (the CPU runtime); running on the CPU",
                path.display()
            ),
        };
    }
    CudaLoad { library: Some(path.display().to_string()), reason: format!("loaded {}", path.display()) }
}

/// The path of the libtorch_cpu actually loaded, as the dynamic loader names it (the path it
/// opened, symlinks kept: the folder `$ORIGIN` means for its own dependencies), if any.
pub fn loaded_libtorch() -> Option<String> {
    unsafe extern "C" fn visit(info: *mut libc::dl_phdr_info, _size: libc::size_t, data: *mut libc::c_void) -> libc::c_int {
        // SAFETY: the loader passes a valid dl_phdr_info; `data` is the &mut Option below.
        let (name, found) = unsafe { ((*info).dlpi_name, &mut *(data as *mut Option<String>)) };
        if name.is_null() {
            return 0;
        }
        // SAFETY: dlpi_name is a NUL-terminated string owned by the loader.
        let name = unsafe { std::ffi::CStr::from_ptr(name) }.to_string_lossy();
        if name.ends_with("/libtorch_cpu.so") {
            *found = Some(name.into_owned());
            return 1;
        }
        0
    }
    let mut found: Option<String> = None;
    // SAFETY: the callback only reads the loader's entries and writes `found`.
    unsafe { libc::dl_iterate_phdr(Some(visit), &mut found as *mut Option<String> as *mut libc::c_void) };
    found
}

/// The torch version next to the libtorch in use (its torch/version.py), if found.
pub fn torch_version_loaded() -> Option<String> {
    torch_version_next_to(&libtorch_dir())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_libtorch_cuda_is_a_cpu_build() {
        let dir = tempfile::tempdir().unwrap();
        let load = load_cuda_from(dir.path());
        assert_eq!(load.library, None);
        assert!(load.reason.contains("no libtorch_cuda.so") && load.reason.contains("without CUDA"), "{}", load.reason);
    }

    #[test]
    fn a_libtorch_cuda_that_does_not_load_says_why() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("libtorch_cuda.so"), b"not an ELF file").unwrap();
        let load = load_cuda_from(dir.path());
        assert_eq!(load.library, None);
        assert!(load.reason.contains("does not load") && load.reason.contains("NVIDIA packages"), "{}", load.reason);
    }

    #[test]
    fn the_venv_libtorch_cuda_loads_before_the_first_device_query() {
        // The build venv has PyPI's CUDA torch: libtorch_cuda loads (no GPU needed to load it).
        let load = cuda();
        if Path::new(BUILT_TORCH_LIB).join("libtorch_cuda.so").exists() {
            let lib = load.library.as_deref().expect(&load.reason);
            assert!(lib.ends_with("libtorch_cuda.so"));
            let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
            assert!(maps.contains("libtorch_cuda.so"), "libtorch_cuda not mapped after loading");
        }
        let _ = cuda_available(); // the query after the load works either way
    }
}
