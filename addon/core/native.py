"""Finds the native `sdfm` module and PyTorch lazily, so the add-on registers (and a .blend opens)
where they are missing, and says exactly what is missing and how to install it."""

import importlib
import importlib.util
import sys

TORCH_SPEC = "torch==2.15.0"  # the libtorch the native module links against (requirements.txt)

_sdfm = None
_error = None


def _import_sdfm():
    # Indirection so tests can simulate an installation without the native module.
    return importlib.import_module("sdfm")


def sdfm():
    """The `sdfm` package, or raises `MissingNative` with the reason and the fix."""
    global _sdfm, _error
    if _sdfm is not None:
        return _sdfm
    try:
        module = _import_sdfm()
    except Exception as exc:  # ImportError, SdfmNotInstalledError, or a broken install
        _error = describe_missing(exc)
        raise MissingNative(_error) from exc
    try:
        importlib.import_module("sdfm.model")
    except Exception as exc:
        _error = (f"the installed sdfm {getattr(module, '__version__', '?')} ({getattr(module, '__file__', '?')}) "
                  f"has no face model support ({exc}); install the sdfm extension zip of this add-on's version")
        raise MissingNative(_error) from exc
    _sdfm, _error = module, None
    return module


def available():
    try:
        sdfm()
        return True
    except MissingNative:
        return False


def reset():
    """Forget the cached import result (after an install, or in tests)."""
    global _sdfm, _error
    _sdfm, _error = None, None


class MissingNative(RuntimeError):
    """The native module or PyTorch is not importable; the message says how to fix it."""


def torch_found():
    return importlib.util.find_spec("torch") is not None


def describe_missing(exc):
    text = str(exc)
    if not torch_found() or "libtorch" in text or "torch" in text.lower() and "No module named" in text:
        return (f"PyTorch is missing ({text}). sdfm needs {TORCH_SPEC}: press 'Install PyTorch' in the "
                f"add-on preferences, or run: \"{sys.executable}\" -m pip install {TORCH_SPEC}")
    return (f"the sdfm native module is not installed ({text}). Install the sdfm extension zip "
            "(it carries the sdfm wheel) from Preferences > Get Extensions > Install from Disk")


def status():
    """(ok, message) for the preferences and panels."""
    try:
        module = sdfm()
    except MissingNative as exc:
        return False, str(exc)
    return True, f"sdfm {module.__version__} found; PyTorch found"


def install_command(python, target, spec=TORCH_SPEC):
    """The pip command line that installs PyTorch into `target` (a folder on Blender's sys.path).
    `--progress-bar raw` makes pip print machine-readable 'Progress N of M' lines."""
    cmd = [python, "-m", "pip", "install", "--disable-pip-version-check", "--no-input",
           "--progress-bar", "raw", "--upgrade"]
    if target:
        cmd += ["--target", str(target)]
    return cmd + [spec]
