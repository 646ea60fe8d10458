"""Finds the native `sdfm` module and its PyTorch runtime lazily, so the add-on registers (and a
.blend opens) where they are missing; says exactly what is missing, and what installing it
downloads.

The runtime is PyTorch's libtorch, not a Python `torch` sdfm imports: by default the CPU runtime,
PyTorch's wheel without its dependencies plus the only two CUDA libraries its libtorch_cpu.so
needs (`import torch` does not work there, sdfm never runs it); GPU support adds the rest of
PyTorch's NVIDIA packages, which sdfm then loads at run time (native/core/src/runtime.rs)."""

import importlib
import importlib.util
import re
import sys

from . import state

TORCH_VERSION = "2.15.0"  # the libtorch the native module is built against (requirements.txt)
TORCH_SPEC = f"torch=={TORCH_VERSION}"
# Installed with --no-deps: torch and the two libraries its libtorch_cpu.so names (readelf -d).
CPU_PACKAGES = (TORCH_SPEC, "nvidia-cuda-runtime==13.2.86", "nvidia-cuda-cupti==13.2.86")
# GPU support: torch 2.15.0's NVIDIA requirements (its METADATA), with their dependencies; not
# triton or the Python-only ones, which only `import torch` uses.
GPU_PACKAGES = ("cuda-toolkit[cublas,cudart,cufft,cufile,cupti,cusolver,cusparse,nvjitlink,nvrtc,nvtx]==13.2.2",
                "nvidia-cudnn-cu13==9.26.0.51", "nvidia-cusparselt-cu13==0.8.1", "nvidia-nccl-cu13==2.30.7",
                "nvidia-nvshmem-cu13==3.7.2")
# Measured (README, Installing): download = the PyPI wheels' sizes for cp311 x86-64, installed =
# the sum of their RECORD sizes. Everything torch==2.15.0 pulls by default: 2,990 MB / 5,414 MB.
CPU_DOWNLOAD_MB, CPU_INSTALLED_MB = 553, 1200
GPU_DOWNLOAD_MB, GPU_INSTALLED_MB = 2143, 3140

# Runtime states, in the order the preferences explain them.
OK, NO_NATIVE, NO_RUNTIME, BROKEN_RUNTIME, WRONG_VERSION = "ok", "no_native", "no_runtime", "broken", "wrong_version"

_found = state.native  # this module owns it: the imported package and (state, message) of the last look


def _import_sdfm():
    # Indirection so tests can simulate an installation without the native module.
    return importlib.import_module("sdfm")


def python_abi():
    """The CPython ABI tag of this Blender's Python (cp311 for 4.2–4.5, cp313 for 5.x): PyTorch's
    wheels are built per ABI."""
    return f"cp{sys.version_info.major}{sys.version_info.minor}"


def sdfm():
    """The `sdfm` package, or raises `MissingNative` with the reason and the fix."""
    if _found.module is not None:
        return _found.module
    try:
        module = _import_sdfm()
    except Exception as exc:  # ImportError, SdfmNotInstalledError, or a broken install
        _found.state = classify_import_error(exc)
        raise MissingNative(_found.state[1]) from exc
    try:
        importlib.import_module("sdfm.model")
    except Exception as exc:
        _found.state = (NO_NATIVE, f"the installed sdfm {getattr(module, '__version__', '?')} ({getattr(module, '__file__', '?')}) "
                                   f"has no face model support ({exc}); install the sdfm extension zip of this add-on's version")
        raise MissingNative(_found.state[1]) from exc
    wrong = version_mismatch(module.doctor())
    if wrong:
        _found.state = (WRONG_VERSION, wrong)
        raise MissingNative(wrong)
    _found.module, _found.state = module, (OK, f"sdfm {module.__version__} found; PyTorch {TORCH_VERSION} runtime found")
    return module


def available():
    try:
        sdfm()
        return True
    except MissingNative:
        return False


def reset():
    """Forget the cached import result (after an install, or in tests)."""
    _found.clear()


class MissingNative(RuntimeError):
    """The native module or PyTorch is not importable; the message says how to fix it."""


def torch_found():
    return importlib.util.find_spec("torch") is not None


def classify_import_error(exc):
    """(state, message) for an exception importing sdfm: the native module missing, no PyTorch
    runtime, or one there that does not load (another Python's build, a half install)."""
    text = str(exc)
    about_torch = "libtorch" in text or "libc10" in text or "PyTorch" in text
    if not about_torch:
        return NO_NATIVE, (f"the sdfm native module is not installed ({text}). Install the sdfm extension zip "
                           "(it carries the sdfm wheel) from Preferences > Get Extensions > Install from Disk")
    if not torch_found():
        return NO_RUNTIME, (f"the PyTorch runtime is not installed: sdfm needs PyTorch {TORCH_VERSION}'s libtorch "
                            f"({CPU_DOWNLOAD_MB} MB download, {CPU_INSTALLED_MB / 1000:.1f} GB on disk for the CPU). "
                            "Press 'Install PyTorch' below")
    return BROKEN_RUNTIME, (f"the PyTorch runtime found does not load ({text}). Press 'Install PyTorch' below to "
                            f"install PyTorch {TORCH_VERSION} for this Blender's Python ({python_abi()})")


def version_mismatch(doctor):
    """A message naming both versions when the libtorch in use is not TORCH_VERSION, else None."""
    loaded = doctor.get("torch_version_loaded") or ""
    if loaded and loaded.split("+")[0] != TORCH_VERSION:
        return (f"sdfm needs PyTorch {TORCH_VERSION}, but PyTorch {loaded} is loaded "
                f"({doctor.get('libtorch_loaded')}; another add-on may have loaded it first). Press 'Install "
                f"PyTorch' below and restart Blender, or disable the add-on that brings PyTorch {loaded}")
    return None


def runtime_state():
    """(state, message): OK or why not, for the preferences and panels."""
    try:
        sdfm()
    except MissingNative:
        pass
    return _found.state


def status():
    """(ok, message) for the panels."""
    found, message = runtime_state()
    return found == OK, message


def cuda_loaded():
    """Whether sdfm loaded PyTorch's CUDA libraries (GPU support installed), with the reason."""
    info = sdfm().doctor()
    return info.get("cuda_library") is not None, info.get("cuda_reason", "")


def install_command(python, target, packages=CPU_PACKAGES, no_deps=True, wheel_dir=None):
    """The pip command line that installs `packages` into `target` (a folder on Blender's
    sys.path). `--progress-bar raw` makes pip print machine-readable 'Progress N of M' lines;
    `wheel_dir`: install from the wheel files in that folder only (no network)."""
    cmd = [python, "-m", "pip", "install", "--disable-pip-version-check", "--no-input",
           "--progress-bar", "raw", "--upgrade"]
    if target:
        cmd += ["--target", str(target)]
    if no_deps:
        cmd.append("--no-deps")
    if wheel_dir:
        cmd += ["--no-index", "--find-links", str(wheel_dir)]
    return cmd + list(packages)


_TORCH_WHEEL = re.compile(r"^torch-(?P<version>[^-]+)-(?P<abi>cp\d+)-[^-]+-(?P<platform>[^-]+)\.whl$")


def check_torch_wheel(filename):
    """Raises ValueError naming the file and what it should be unless `filename` is PyTorch
    TORCH_VERSION's wheel for this Python."""
    name = filename.replace("\\", "/").rsplit("/", 1)[-1]
    m = _TORCH_WHEEL.match(name)
    if not m:
        raise ValueError(f"{filename} is not a PyTorch wheel (expected torch-{TORCH_VERSION}-{python_abi()}-…whl)")
    if m["version"].split("+")[0] != TORCH_VERSION or m["abi"] != python_abi():
        raise ValueError(f"{name} is PyTorch {m['version']} for {m['abi']}; this Blender needs PyTorch "
                         f"{TORCH_VERSION} for {python_abi()} (torch-{TORCH_VERSION}-{python_abi()}-…whl)")
