/* manylinux_2_28 for the Python module (issue 23): every glibc symbol the module would bind to a
 * version newer than 2.28, bound to the version glibc 2.28 has instead.
 *
 * The build machine's glibc (2.36) hands out its newest versions at link time: pthread_* and
 * dl* moved into libc in 2.34 (before: libpthread/libdl, GLIBC_2.2.5), stat64/fstat64 became
 * functions in 2.33 (before: __xstat64/__fxstat64), log and hypotf got new versions in 2.29 and
 * 2.35, and GCC 12's libstdc++ headers read __libc_single_threaded (2.32). The references come
 * from Rust's std, torch-sys's C++ and sdfm, so build.rs links with `--wrap=SYMBOL` for each: the
 * linker sends every reference to __wrap_SYMBOL below, which calls the old version pinned with
 * .symver. Those old versions are still in glibc 2.36 (compat symbols), so this build runs here
 * too. tests/test_runtime_install.py reads the highest GLIBC version the module asks for. */
#define _GNU_SOURCE
#include <pthread.h>
#include <stddef.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <sys/types.h>
#include <unistd.h>

#define OLD(ret, name, version, params) \
    ret name##_old params;               \
    __asm__(".symver " #name "_old," #name "@" version);

OLD(double, log, "GLIBC_2.2.5", (double))
OLD(float, hypotf, "GLIBC_2.2.5", (float, float))
OLD(void *, dlopen, "GLIBC_2.2.5", (const char *, int))
OLD(char *, dlerror, "GLIBC_2.2.5", (void))
OLD(void *, dlsym, "GLIBC_2.2.5", (void *, const char *))
OLD(int, pthread_create, "GLIBC_2.2.5", (pthread_t *, const pthread_attr_t *, void *(*)(void *), void *))
OLD(int, pthread_detach, "GLIBC_2.2.5", (pthread_t))
OLD(int, pthread_key_create, "GLIBC_2.2.5", (pthread_key_t *, void (*)(void *)))
OLD(int, pthread_key_delete, "GLIBC_2.2.5", (pthread_key_t))
OLD(int, pthread_setspecific, "GLIBC_2.2.5", (pthread_key_t, const void *))
OLD(int, pthread_attr_setstacksize, "GLIBC_2.2.5", (pthread_attr_t *, size_t))
OLD(int, pthread_attr_getstack, "GLIBC_2.2.5", (const pthread_attr_t *, void **, size_t *))
OLD(int, pthread_attr_getguardsize, "GLIBC_2.2.5", (const pthread_attr_t *, size_t *))
OLD(int, pthread_getattr_np, "GLIBC_2.2.5", (pthread_t, pthread_attr_t *))
OLD(int, pthread_setname_np, "GLIBC_2.12", (pthread_t, const char *))
OLD(int, __xstat64, "GLIBC_2.2.5", (int, const char *, struct stat64 *))
OLD(int, __fxstat64, "GLIBC_2.2.5", (int, int, struct stat64 *))
OLD(int, __lxstat64, "GLIBC_2.2.5", (int, const char *, struct stat64 *))

#define VISIBLE __attribute__((visibility("hidden")))

VISIBLE double __wrap_log(double x) { return log_old(x); }
VISIBLE float __wrap_hypotf(float x, float y) { return hypotf_old(x, y); }
VISIBLE void *__wrap_dlopen(const char *file, int mode) { return dlopen_old(file, mode); }
VISIBLE char *__wrap_dlerror(void) { return dlerror_old(); }
VISIBLE void *__wrap_dlsym(void *handle, const char *name) { return dlsym_old(handle, name); }
VISIBLE int __wrap_pthread_create(pthread_t *t, const pthread_attr_t *a, void *(*f)(void *), void *arg) {
    return pthread_create_old(t, a, f, arg);
}
VISIBLE int __wrap_pthread_detach(pthread_t t) { return pthread_detach_old(t); }
VISIBLE int __wrap_pthread_key_create(pthread_key_t *k, void (*d)(void *)) { return pthread_key_create_old(k, d); }
VISIBLE int __wrap_pthread_key_delete(pthread_key_t k) { return pthread_key_delete_old(k); }
VISIBLE int __wrap_pthread_setspecific(pthread_key_t k, const void *v) { return pthread_setspecific_old(k, v); }
VISIBLE int __wrap_pthread_attr_setstacksize(pthread_attr_t *a, size_t s) { return pthread_attr_setstacksize_old(a, s); }
VISIBLE int __wrap_pthread_attr_getstack(const pthread_attr_t *a, void **p, size_t *s) {
    return pthread_attr_getstack_old(a, p, s);
}
VISIBLE int __wrap_pthread_attr_getguardsize(const pthread_attr_t *a, size_t *s) { return pthread_attr_getguardsize_old(a, s); }
VISIBLE int __wrap_pthread_getattr_np(pthread_t t, pthread_attr_t *a) { return pthread_getattr_np_old(t, a); }
VISIBLE int __wrap_pthread_setname_np(pthread_t t, const char *n) { return pthread_setname_np_old(t, n); }
/* _STAT_VER of x86-64's struct stat64: 1 */
VISIBLE int __wrap_stat64(const char *path, struct stat64 *buf) { return __xstat64_old(1, path, buf); }
VISIBLE int __wrap_fstat64(int fd, struct stat64 *buf) { return __fxstat64_old(1, fd, buf); }
/* lstat64 (2.33): std::fs::remove_dir_all reads the root's link status first */
VISIBLE int __wrap_lstat64(const char *path, struct stat64 *buf) { return __lxstat64_old(1, path, buf); }
/* gettid (2.30) as the system call it wraps */
VISIBLE pid_t __wrap_gettid(void) { return (pid_t)syscall(SYS_gettid); }

/* libstdc++ (GCC 11+) headers skip atomics when this is nonzero; 0 always takes the atomic path,
 * which is what glibc before 2.32 (without the variable) means. */
VISIBLE char __libc_single_threaded = 0;
