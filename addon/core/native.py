"""Finds the native `sdfm` module and its PyTorch runtime lazily, so the add-on registers (and a
.blend opens) where they are missing; says exactly what is missing, and what installing it
downloads.

The runtime is PyTorch's libtorch, not a Python `torch` sdfm imports: by default the CPU runtime,
PyTorch's wheel without its dependencies plus the only two CUDA libraries its libtorch_cpu.so
needs (`import torch` does not work there, sdfm never runs it); GPU support adds the rest of
PyTorch's NVIDIA packages, which sdfm then loads at run time (native/core/src/runtime.rs)."""

import importlib
import importlib.util
import os
import re
import sys
import tempfile

from . import state

TORCH_VERSION = "2.15.0"  # the libtorch the native module is built against (requirements.txt)
TORCH_SPEC = f"torch=={TORCH_VERSION}"
# Installed with --no-deps: torch and the two libraries its libtorch_cpu.so names (readelf -d).
CPU_PACKAGES = (TORCH_SPEC, "nvidia-cuda-runtime==13.2.86", "nvidia-cuda-cupti==13.2.86")
# GPU support: torch 2.15.0's NVIDIA requirements (its METADATA: cuda-toolkit[cublas,cudart,cufft,
# cufile,cupti,cusolver,cusparse,nvjitlink,nvrtc,nvtx]==13.2.2, cuDNN, cuSPARSELt, NCCL, NVSHMEM)
# with every dependency pip resolved for them, each pinned, installed with --no-deps; not triton or
# the Python-only ones, which only `import torch` uses.
GPU_PACKAGES = ("nvidia-cudnn-cu13==9.26.0.51", "nvidia-cusparselt-cu13==0.8.1", "nvidia-nccl-cu13==2.30.7",
                "nvidia-nvshmem-cu13==3.7.2", "cuda-toolkit==13.2.2", "nvidia-cublas==13.4.1.3",
                "nvidia-cuda-nvrtc==13.2.86", "nvidia-cufft==12.2.0.57", "nvidia-cufile==1.17.1.22",
                "nvidia-cusolver==12.2.0.11", "nvidia-cusparse==12.7.10.12", "nvidia-nvtx==13.2.86",
                "nvidia-nvjitlink==13.5.79", "nvidia-cuda-cccl==13.3.5.0.6", "nvidia-cuda-runtime==13.2.86",
                "nvidia-cuda-cupti==13.2.86")
# The sha256 of every wheel above (Linux x86-64; torch's for cp311 and cp313), so pip installs with
# --require-hashes and a file that differs from PyPI's is refused. From PyPI's index through pip's
# own client, no wheel downloaded: `pip install --dry-run --ignore-installed --no-deps
# --only-binary=:all: --python-version 3.11 --platform manylinux_2_28_x86_64 --target /tmp/x
# --report r.json torch==2.15.0 …` (archive_info.hashes; the GPU set resolved without --no-deps).
WHEEL_SHA256 = {
    TORCH_SPEC: ("48c2d861134c0b5697c7602cb5ffa68f62a2989fdcd1717e593356f67996ca1e",  # cp311 manylinux_2_28_x86_64
                 "241fea2bac4ed8351307cd13eca5020fbe231f990891be299cf683897caebfbc"),  # cp313
    "cuda-toolkit==13.2.2": ("d12edc1aad1356236a2ee10c0d794b1aff5d3e79bfeca54867c3bb8e5afd87b0",),
    "nvidia-cublas==13.4.1.3": ("a5917cb642cfb07f4a0231ee16aec7e2e0357d8cb8b1b78a0c9c68dba3e6afc7",),
    "nvidia-cuda-cccl==13.3.5.0.6": ("d5230098fa2df5021e1a00c0c4eee41797671a91119d31e892463e5ccf3ee326",),
    "nvidia-cuda-cupti==13.2.86": ("8fa29f15dd8336181f961764d9d95236fc6b931dd0c8fcf8cd70aab0c310b586",),
    "nvidia-cuda-nvrtc==13.2.86": ("8111c5130e967b78222ea2124145f8efe9ce201b752b2579a2513100a53be1c5",),
    "nvidia-cuda-runtime==13.2.86": ("3498247680dfddce31bad102af7e3e26fc795342a3cac64722bb0fa95e7f60f0",),
    "nvidia-cudnn-cu13==9.26.0.51": ("9c976d539786698c71d6bcdbe2053b7485fae062ff7e1215d2f2ff67b1a2149a",),
    "nvidia-cufft==12.2.0.57": ("34da27fadf3979b0b042c43823f0530be8408b86df31ee0108e1ca0b621d4ef6",),
    "nvidia-cufile==1.17.1.22": ("87feaf8c3ad20d3d03a01933181801ff6892bace5c8f0b1e4b48f319d3e62d36",),
    "nvidia-cusolver==12.2.0.11": ("fab5778f6769947389a1a6abc07e635576825a08c0ffc68c3ae7f1392c794b42",),
    "nvidia-cusparse==12.7.10.12": ("25907c75e4db1581685f06f61cc6cdecc04611765516a52373e0a18ebd69fa00",),
    "nvidia-cusparselt-cu13==0.8.1": ("786ce87568c303fadb5afcc7102d454cd3040d75f6f8626f5db460d1871f4dd0",),
    "nvidia-nccl-cu13==2.30.7": ("cefa7fdb9710efd0f39c5f1be1d61ff6fc9a996c451265bd7fbdcf9455ed4b50",),
    "nvidia-nvjitlink==13.5.79": ("a5921ccc7a3b110952e60bfac6b4886d296f526d51c07beeef7e51113651dcf0",),
    "nvidia-nvshmem-cu13==3.7.2": ("b9a4f843c62b5dded8ad33fd6d220e007dcd39f06cee549292f5ba14ce4c235c",),
    "nvidia-nvtx==13.2.86": ("968ce72baee2a01791c7d3254000eac81f24677b0b91c62d21b449a1f309c245",),
}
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


def requirements_text(packages):
    """A pip requirements file pinning each of `packages` to its wheels' sha256 (WHEEL_SHA256); a
    path to a torch wheel on disk gets torch's hashes, so an offline wheel is checked too."""
    lines = []
    for spec in packages:
        key = TORCH_SPEC if str(spec).endswith(".whl") else spec
        if key not in WHEEL_SHA256:
            raise ValueError(f"{spec} has no pinned sha256 in the add-on (addon/core/native.py WHEEL_SHA256)")
        lines.append(" ".join([str(spec)] + [f"--hash=sha256:{h}" for h in WHEEL_SHA256[key]]))
    return "\n".join(lines) + "\n"


def install_command(python, target, packages=CPU_PACKAGES, wheel_dir=None):
    """The pip command line that installs `packages` into `target` (a folder on Blender's
    sys.path) with --require-hashes from a requirements file written into `target` (or the
    temporary folder). Every package is listed, so --no-deps. `--progress-bar raw` makes pip
    print machine-readable 'Progress N of M' lines; `wheel_dir`: install from the wheel files in
    that folder only (no network)."""
    folder = str(target) if target else tempfile.gettempdir()
    os.makedirs(folder, exist_ok=True)
    requirements = os.path.join(folder, ".sdfm-requirements.txt")
    with open(requirements, "w", encoding="utf-8") as fh:
        fh.write(requirements_text(packages))
    cmd = [python, "-m", "pip", "install", "--disable-pip-version-check", "--no-input",
           "--progress-bar", "raw", "--upgrade", "--no-deps", "--require-hashes"]
    if target:
        cmd += ["--target", str(target)]
    if wheel_dir:
        cmd += ["--no-index", "--find-links", str(wheel_dir)]
    return cmd + ["-r", requirements]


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
