"""Loads ``sdfm._native``. The module finds libtorch through an rpath (native/build/link_torch.rs);
where that path does not exist (a wheel moved to another Python), importing torch first maps
libtorch into the process so the dynamic loader finds it by soname."""

import importlib

from .errors import SdfmNotInstalledError


def load_native():
    try:
        return importlib.import_module("sdfm._native")
    except ImportError as first:
        if "libtorch" not in str(first) and "libc10" not in str(first):
            raise SdfmNotInstalledError(
                f"the sdfm native module is not built or not installed ({first}); "
                "run: bash scripts/setup.sh"
            ) from first
    try:
        import torch  # noqa: F401  (maps libtorch_cpu/libc10 into the process)
    except ImportError as no_torch:
        raise SdfmNotInstalledError(
            "sdfm needs PyTorch 2.15.0 (libtorch); install it with: "
            "python -m pip install torch==2.15.0"
        ) from no_torch
    return importlib.import_module("sdfm._native")
