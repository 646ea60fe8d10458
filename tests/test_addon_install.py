"""The add-on's PyTorch runtime in the preferences (issue 23): for each state (found, no runtime,
a runtime that does not load, the wrong version loaded first, Blender offline) the message says
what is wrong and the Install buttons are there whenever the runtime does not import; the runtime
folder is shared by Blender versions and keyed by PyTorch version and Python ABI; a local wheel
is checked before pip runs."""

import sys
import types
from pathlib import Path

import pytest

from addon_helpers import call
from test_addon_panels import Layout

ABI = f"cp{sys.version_info[0]}{sys.version_info[1]}"  # cp311 in .venv, cp313 in .venv313 (bpy 5.3)


def draw_preferences(context):
    from addon import preferences

    log = []
    fake = types.SimpleNamespace(layout=Layout(log), bl_rna=preferences.SDFM_AddonPreferences.bl_rna,
                                 model_files=[], torch_target="")
    preferences.SDFM_AddonPreferences.draw(fake, context)
    labels = " ".join(text for kind, text in log if kind == "label")
    operators = [name for kind, name in log if kind == "operator"]
    return labels, operators


@pytest.fixture
def runtime(addon, monkeypatch):
    """Sets what importing sdfm does: `runtime(error=exc)` raises, `runtime(doctor=...)` returns a
    module whose doctor() says that; the real module again after the test."""
    from addon.core import native

    real = native._import_sdfm

    def set_state(error=None, doctor=None, torch_on_path=True):
        def fake_import():
            if error is not None:
                raise error
            module = real()
            return types.SimpleNamespace(__version__=module.__version__, __file__=module.__file__,
                                         doctor=lambda: {**module.doctor(), **(doctor or {})})
        monkeypatch.setattr(native, "_import_sdfm", fake_import)
        monkeypatch.setattr(native, "torch_found", lambda: torch_on_path)
        native.reset()

    yield set_state
    native.reset()


def loader_error_without_torch():
    from sdfm.errors import SdfmNotInstalledError

    # what sdfm._loader raises when the rpath finds no libtorch and no torch is on sys.path
    return SdfmNotInstalledError("sdfm needs PyTorch 2.15.0 (libtorch), and no torch package is on sys.path; "
                                 "install it with: python -m pip install torch==2.15.0")


def test_runtime_found_offers_gpu_support_only_without_cuda(addon, runtime, monkeypatch):
    import bpy

    runtime()
    labels, operators = draw_preferences(bpy.context)
    assert "PyTorch 2.15.0 runtime found" in labels
    assert operators.count("sdfm.install_torch") == 0  # this venv's torch has CUDA: loaded already
    runtime(doctor={"cuda_library": None, "cuda_reason": "no libtorch_cuda.so"})
    labels, operators = draw_preferences(bpy.context)
    assert "sdfm.install_torch" in operators and "sdfm.install_torch_file" not in operators  # Add GPU Support


def test_no_runtime_says_so_with_the_download_size_and_shows_install(addon, runtime):
    import bpy

    runtime(error=loader_error_without_torch(), torch_on_path=False)
    labels, operators = draw_preferences(bpy.context)
    assert "PyTorch runtime is not installed" in labels and "553 MB download" in labels
    assert f"torch-2.15.0-{ABI}" in labels  # the shared folder it goes into
    assert {"sdfm.install_torch", "sdfm.install_torch_file"} <= set(operators)


def test_broken_runtime_shows_install_with_the_reason(addon, runtime, tmp_path):
    """A torch folder whose libtorch does not load (here not an ELF file; in practice another
    Python's build or a half-finished install): the loader's own error, and Install."""
    import bpy

    from sdfm import _loader
    from sdfm.errors import SdfmNotInstalledError

    lib = tmp_path / "torch" / "lib"
    lib.mkdir(parents=True)
    for name in ("libc10.so", "libtorch_cpu.so"):
        (lib / name).write_bytes(b"not a shared library")
    with pytest.raises(SdfmNotInstalledError) as caught:
        _loader._preload_libtorch(lib)
    runtime(error=caught.value, torch_on_path=True)
    labels, operators = draw_preferences(bpy.context)
    assert "runtime found does not load" in labels and str(lib.parent) in labels and ABI in labels
    assert "sdfm.install_torch" in operators


def test_wrong_torch_version_names_both_and_shows_install(addon, runtime):
    import bpy

    from addon.core import native

    runtime(doctor={"torch_version_loaded": "2.9.1+cpu", "libtorch_loaded": "/other/torch/lib/libtorch_cpu.so"})
    labels, operators = draw_preferences(bpy.context)
    assert "sdfm needs PyTorch 2.15.0, but PyTorch 2.9.1+cpu is loaded" in labels
    assert "/other/torch/lib/libtorch_cpu.so" in labels
    assert "sdfm.install_torch" in operators
    assert not native.available()  # the panels refuse rather than run on the wrong libtorch


def test_offline_blender_says_why_and_refuses_to_download(addon, runtime, monkeypatch):
    import bpy

    from addon import preferences
    from addon.core import blender_compat
    from addon.ui import base
    from addon.core import state

    monkeypatch.setattr(blender_compat, "online_access", lambda: False)
    runtime(error=loader_error_without_torch(), torch_on_path=False)
    labels, operators = draw_preferences(bpy.context)
    assert "Blender is set to work offline" in labels and "Allow Online Access" in labels
    assert "Install PyTorch from File" in labels
    assert {"sdfm.install_torch", "sdfm.install_torch_file"} <= set(operators)
    ran = []
    monkeypatch.setattr(preferences.subprocess, "call", lambda cmd: ran.append(cmd) or 0)
    assert call(bpy.ops.sdfm.install_torch) == {'CANCELLED'}
    assert not ran and "work offline" in state.reports.operator_error[1]


def test_runtime_folder_is_shared_by_blender_versions(addon, monkeypatch, tmp_path):
    from addon import preferences
    from addon.core import blender_compat, native

    import bpy

    monkeypatch.setattr(bpy.utils, "resource_path", lambda kind: str(tmp_path / "blender" / "5.0"))
    folder = preferences.torch_target_dir(None, create=True)
    assert folder == str(tmp_path / "blender" / "sdfm" / f"torch-2.15.0-cp{sys.version_info[0]}{sys.version_info[1]}")
    monkeypatch.setattr(bpy.utils, "resource_path", lambda kind: str(tmp_path / "blender" / "4.5"))
    assert preferences.torch_target_dir(None, create=False) == folder  # another Blender, same Python
    assert blender_compat.user_root() == str(tmp_path / "blender")
    assert native.python_abi() == f"cp{sys.version_info[0]}{sys.version_info[1]}"


def test_install_from_file_checks_the_wheel_then_runs_pip_offline(addon, monkeypatch, tmp_path):
    import bpy

    from addon import preferences
    from addon.core import blender_compat
    from addon.ui import base
    from addon.core import state

    monkeypatch.setattr(blender_compat, "online_access", lambda: False)  # a local file needs no network
    monkeypatch.setattr(preferences, "torch_target_dir", lambda prefs=None, create=True: str(tmp_path / "rt"))
    ran = []
    monkeypatch.setattr(preferences.subprocess, "call", lambda cmd: ran.append(cmd) or 0)
    abi = f"cp{sys.version_info[0]}{sys.version_info[1]}"
    wrong = tmp_path / "torch-2.9.1-cp39-cp39-manylinux_2_28_x86_64.whl"
    wrong.write_bytes(b"")
    assert call(bpy.ops.sdfm.install_torch_file, filepath=str(wrong)) == {'CANCELLED'}
    assert "PyTorch 2.9.1 for cp39" in state.reports.operator_error[1] and f"2.15.0 for {abi}" in state.reports.operator_error[1]
    assert call(bpy.ops.sdfm.install_torch_file, filepath=str(tmp_path / "missing.whl")) == {'CANCELLED'}
    assert "does not exist" in state.reports.operator_error[1]
    wheel = tmp_path / f"torch-2.15.0-{abi}-{abi}-manylinux_2_28_x86_64.whl"
    wheel.write_bytes(b"")
    assert call(bpy.ops.sdfm.install_torch_file, filepath=str(wheel)) == {'FINISHED'}
    (cmd,) = ran
    assert "--no-index" in cmd and cmd[cmd.index("--find-links") + 1] == str(tmp_path) and "--require-hashes" in cmd
    # The packages, each with its sha256, are in the requirements file pip is given (issue 37).
    requirements = [line.split()[0] for line in Path(cmd[cmd.index("-r") + 1]).read_text().splitlines()]
    assert requirements == [str(wheel), "nvidia-cuda-runtime==13.2.86", "nvidia-cuda-cupti==13.2.86"]
    assert cmd[cmd.index("--target") + 1] == str(tmp_path / "rt")


def test_torch_version_agrees_with_the_module_and_its_loader():
    import sdfm
    from sdfm import _loader

    from addon.core import native

    assert native.TORCH_VERSION == _loader.TORCH_NEEDED == sdfm.doctor()["torch_version"].split("+")[0]


E2E = """
import json, sys
import bpy
assert bpy.utils.resource_path('USER') == {user!r}, bpy.utils.resource_path('USER')
import addon
addon.register()
from addon.core import native
ok, text = native.status()
assert ok, text
bpy.context.scene.sdfm.model_path = {model!r}
assert bpy.ops.sdfm.add_face() == {{'FINISHED'}}
assert bpy.context.active_object.sdfm.is_face
info = native.sdfm().doctor()
print(json.dumps({{"libtorch": info["libtorch_loaded"], "cuda": info["cuda_library"],
                  "torch_imported": "torch" in sys.modules}}))
"""


def test_blender_finds_the_cpu_runtime_in_the_shared_folder_and_adds_a_face(face_model_files, tmp_path):
    """For real, in a fresh headless Blender without the venv's site-packages: the extension's
    sdfm (its build rpath blanked), the CPU runtime in <user folder>/sdfm/torch-2.15.0-cp3XX as
    Install PyTorch lays it out; registering the add-on puts that folder on sys.path, sdfm's
    loader finds libtorch there, and a face is added."""
    import importlib.util
    import json
    import os
    import subprocess

    from conftest import ROOT
    from test_runtime_install import installed_elsewhere, make_cpu_runtime, venv_site

    if importlib.util.find_spec("torch") is None:
        pytest.skip("no PyTorch package to lay out as the runtime (.venv313 shares sdfm's libtorch only)")

    user = tmp_path / "blender" / "5.0"  # Blender's per-version user folder
    user.mkdir(parents=True)
    abi = f"cp{sys.version_info[0]}{sys.version_info[1]}"
    runtime = make_cpu_runtime(tmp_path / "blender" / "sdfm" / f"torch-2.15.0-{abi}")
    ext = installed_elsewhere(tmp_path / "extension")
    blender_only = tmp_path / "blender_python"  # bpy and numpy, not the venv's torch
    blender_only.mkdir()
    for name in ("bpy", "numpy", "numpy.libs"):
        if (venv_site() / name).exists():
            os.symlink(venv_site() / name, blender_only / name)
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    env["BLENDER_USER_RESOURCES"] = str(user)
    env["PYTHONPATH"] = os.pathsep.join([str(ext), str(blender_only), str(ROOT)])
    script = E2E.format(user=str(user), model=face_model_files["main"])
    r = subprocess.run([sys.executable, "-S", "-c", script], capture_output=True, text=True, env=env,
                       timeout=300, cwd=tmp_path)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["libtorch"] == str(runtime / "torch" / "lib" / "libtorch_cpu.so")
    assert got["cuda"] is None and not got["torch_imported"]
