"""Loads ``sdfm._native``. The module finds libtorch through an rpath (native/build/link_torch.rs):
the build venv's torch/lib, then ``$ORIGIN/../torch/lib`` (torch in the same site-packages).
Where neither holds it (the Blender add-on keeps PyTorch in a folder of its own on sys.path),
libc10 and libtorch_cpu are loaded from the first ``torch`` package on sys.path, by path and
RTLD_GLOBAL, so the module's needs are met by soname. That never runs ``import torch``: the CPU
runtime (PyTorch without its NVIDIA packages) has a libtorch sdfm can use but a ``torch._C``
that does not import."""

import ctypes
import importlib
import importlib.util
from pathlib import Path

from .errors import SdfmNotInstalledError

TORCH_NEEDED = "2.15.0"  # the PyTorch whose libtorch the module is built against (requirements.txt)
INSTALL_HINT = f"python -m pip install torch=={TORCH_NEEDED}"


def torch_lib_dir():
    """torch/lib of the first `torch` package on sys.path, without importing it; or None."""
    try:
        spec = importlib.util.find_spec("torch")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0]) / "lib"


def _preload_libtorch(lib):
    for name in ("libc10.so", "libtorch_cpu.so"):
        path = lib / name
        if not path.exists():
            raise SdfmNotInstalledError(f"the PyTorch at {lib.parent} has no {name}: sdfm needs PyTorch "
                                        f"{TORCH_NEEDED}; install it with: {INSTALL_HINT}")
        try:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
        except OSError as exc:
            raise SdfmNotInstalledError(f"the PyTorch at {lib.parent} does not load ({exc}); sdfm needs "
                                        f"PyTorch {TORCH_NEEDED} for this Python; reinstall it with: "
                                        f"{INSTALL_HINT}") from exc


def load_native():
    try:
        return importlib.import_module("sdfm._native")
    except ImportError as first:
        if "libtorch" not in str(first) and "libc10" not in str(first):
            raise SdfmNotInstalledError(
                f"the sdfm native module is not built or not installed ({first}); "
                "run: bash scripts/setup.sh"
            ) from first
    lib = torch_lib_dir()
    if lib is None:
        raise SdfmNotInstalledError(f"sdfm needs PyTorch {TORCH_NEEDED} (libtorch), and no torch package "
                                    f"is on sys.path; install it with: {INSTALL_HINT}")
    _preload_libtorch(lib)
    return importlib.import_module("sdfm._native")
