"""The set-up contract: the module imports without hand-set environment, errors and panics
become sdfm exceptions, and the binary reports its runtime."""

import json

import numpy as np
import pytest

from conftest import run_python, run_sdfm


def test_native_imports_without_torch_or_ld_library_path():
    r = run_python("import sys, sdfm; print('torch' in sys.modules); print(sdfm.doctor()['libtorch_loaded'])")
    assert r.returncode == 0, r.stderr
    torch_imported, loaded = r.stdout.split()
    assert torch_imported == "False"  # the rpath found libtorch, not an `import torch`
    assert loaded.endswith("libtorch_cpu.so")


def test_native_imports_inside_bpy_without_torch():
    r = run_python("import bpy, sys; import sdfm; print(bpy.app.version_string, 'torch' in sys.modules)")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-1] == "False"


def test_doctor_reports_torch_device_threads():
    import sdfm

    info = sdfm.doctor()
    assert info["torch_version"].startswith("2.15.0")
    assert info["auto_device"] == "cpu"  # no GPU on this machine kind
    assert info["threads"] >= 1
    assert info["torch_version_loaded"] == info["torch_version"] and not info["problems"]


def test_cli_version_and_doctor():
    r = run_sdfm("--version")
    assert r.returncode == 0 and "libtorch 2.15.0" in r.stdout, r.stdout + r.stderr
    r = run_sdfm("doctor", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["auto_device"] == "cpu" and info["threads"] >= 1
    assert info["libtorch_loaded"].endswith("libtorch_cpu.so")


def test_rust_errors_become_sdfm_exceptions():
    import sdfm
    from sdfm import errors

    with pytest.raises(errors.SdfmValueError, match="points"):
        sdfm.affine_transform(np.zeros((4, 2)), np.eye(4))
    with pytest.raises(errors.SdfmValueError, match="finite"):
        sdfm.affine_transform(np.full((2, 3), np.nan), np.eye(4))
    with pytest.raises(errors.SdfmValueError, match="device"):
        sdfm.affine_transform(np.zeros((2, 3)), np.eye(4), device="tpu")
    with pytest.raises(errors.SdfmValueError, match="cuda"):
        sdfm.affine_transform(np.zeros((2, 3)), np.eye(4), device="cuda")
    assert issubclass(errors.SdfmValueError, ValueError)


def test_panic_is_caught_and_the_process_survives():
    import sdfm
    from sdfm import errors

    with pytest.raises(errors.SdfmInternalError, match="deliberate panic"):
        sdfm._native._debug_panic()
    # the interpreter and the module still work afterwards
    out = sdfm.affine_transform(np.ones((1, 3)), np.eye(4))
    assert out.tolist() == [[1.0, 1.0, 1.0]]


def test_panic_inside_bpy_does_not_take_blender_down():
    r = run_python(
        "import bpy, sdfm\n"
        "try:\n    sdfm._native._debug_panic()\nexcept sdfm.errors.SdfmInternalError as e:\n    print('caught')\n"
        "print(len(bpy.data.objects))"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[0] == "caught"
