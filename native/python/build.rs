include!("../build/torch_version.rs");
include!("../build/link_torch.rs");

/// The glibc symbols glibc_compat.c binds to their glibc 2.28 versions (manylinux_2_28).
const PINNED_GLIBC_SYMBOLS: &[&str] = &[
    "log", "hypotf", "dlopen", "dlerror", "dlsym", "pthread_create", "pthread_detach", "pthread_key_create",
    "pthread_key_delete", "pthread_setspecific", "pthread_attr_setstacksize", "pthread_attr_getstack",
    "pthread_attr_getguardsize", "pthread_getattr_np", "pthread_setname_np", "stat64", "fstat64", "lstat64", "gettid",
];

fn main() {
    link_torch();
    println!("cargo:rerun-if-changed=glibc_compat.c");
    println!("cargo:rerun-if-changed=glibcxx_compat.cpp");
    // whole-archive: the wrappers must be in the link before Rust's std asks for them.
    cc::Build::new().file("glibc_compat.c").link_lib_modifier("+whole-archive").compile("sdfm_glibc_compat");
    cc::Build::new()
        .cpp(true)
        .std("c++20") // as torch-sys: its rvalue stringbuf::str() is C++20
        .file("glibcxx_compat.cpp")
        .link_lib_modifier("+whole-archive")
        .compile("sdfm_glibcxx_compat");
    for symbol in PINNED_GLIBC_SYMBOLS {
        println!("cargo:rustc-link-arg-cdylib=-Wl,--wrap={symbol}");
    }
}
