"""The extension zip: manifest with the wheel under `wheels`, the add-on files, the wheel."""

import importlib.util
import tomllib
import zipfile
from pathlib import Path

from conftest import script_module

ROOT = Path(__file__).resolve().parent.parent


def _builder():
    return script_module("build_extension")


def test_extension_zip_lists_wheel_and_addon(tmp_path):
    b = _builder()
    wheel = tmp_path / "sdfm-0.1.0-cp311-abi3-linux_x86_64.whl"
    wheel.write_bytes(b"PK wheel bytes")
    zip_path = b.build_zip(wheel, tmp_path / "dist")
    with zipfile.ZipFile(zip_path) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert manifest["id"] == "sdfm" and manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0" and manifest["blender_version_max"] == "5.4.0"  # tested: 4.2, 5.0, 5.3
    assert manifest["wheels"] == [f"./wheels/{wheel.name}"]
    assert f"wheels/{wheel.name}" in names
    assert {"__init__.py", "preferences.py", "core/face.py", "ui/base.py", "ui/expression/panel.py"} <= names
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
    assert not list((tmp_path / "dist").glob(".sdfm-*"))  # the temporary file was renamed away


def _blender_ext():
    """The extension validator of the Blender running the tests (what `blender --command
    extension validate` and the extensions platform run)."""
    import sys

    import bpy

    path = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    spec = importlib.util.spec_from_file_location("sdfm_test_blender_ext", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    return module


def test_extension_zip_passes_strict_validation(tmp_path):
    """Strict checks the installer skips (4.2 and 5.x limit the tagline and each permission's
    reason to 64 characters), on the zip as built."""
    wheel = tmp_path / "sdfm-0.1.0-cp311-abi3-linux_x86_64.whl"
    wheel.write_bytes(b"PK wheel bytes")
    zip_path = _builder().build_zip(wheel, tmp_path / "dist")
    result = _blender_ext().pkg_manifest_from_archive_and_validate(str(zip_path), strict=True)
    assert not isinstance(result, str), result
    assert result.id == "sdfm" and result.blender_version_min == "4.2.0"


def test_manifest_rewrite_requires_one_wheels_line():
    b = _builder()
    text = 'id = "sdfm"\nwheels = []\n'
    assert 'wheels = ["./wheels/a.whl", "./wheels/b.whl"]' in b.manifest_with_wheels(text, ["a.whl", "b.whl"])
    try:
        b.manifest_with_wheels('id = "sdfm"\n', ["a.whl"])
    except ValueError as exc:
        assert "wheels" in str(exc)
    else:
        raise AssertionError("a manifest without a wheels line was accepted")


def _probe_wheel(folder):
    """A minimal valid pure-Python wheel, standing in for the native one (which takes minutes
    to build): enough for Blender to install it the way it installs the real wheel."""
    import base64
    import hashlib

    name = "sdfm_probe-0.0.0-py3-none-any.whl"
    files = {
        "sdfm_probe/__init__.py": b"PROBE = 'from the extension wheel'\n",
        "sdfm_probe-0.0.0.dist-info/METADATA": b"Metadata-Version: 2.1\nName: sdfm-probe\nVersion: 0.0.0\n",
        "sdfm_probe-0.0.0.dist-info/WHEEL": b"Wheel-Version: 1.0\nGenerator: sdfm-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
    }
    record = []
    for path, data in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(data)}")
    record.append("sdfm_probe-0.0.0.dist-info/RECORD,,")
    files["sdfm_probe-0.0.0.dist-info/RECORD"] = ("\n".join(record) + "\n").encode()
    wheel = Path(folder) / name
    with zipfile.ZipFile(wheel, "w") as z:
        for path, data in files.items():
            z.writestr(path, data)
    return wheel


INSTALL = r"""
import sys
import bpy
r = bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default", enable_on_install=True)
assert r == {{'FINISHED'}}, r
assert "bl_ext.user_default.sdfm" in bpy.context.preferences.addons
import sdfm_probe                                   # the wheel listed in the manifest was installed
prefs = bpy.context.preferences.addons["bl_ext.user_default.sdfm"].preferences
assert prefs.device == "auto"
from bl_ext.user_default.sdfm.core import native
ok, text = native.status()
assert ok, text
bpy.context.scene.sdfm.model_path = {model!r}
assert bpy.ops.sdfm.add_face() == {{'FINISHED'}}
assert bpy.context.active_object.sdfm.is_face
print("INSTALLED-OK")
"""


def test_extension_installs_from_disk_and_adds_a_face(face_model_files, tmp_path):
    """Preferences > Get Extensions > Install from Disk, as Blender's own operator does it, into
    a throwaway user folder (BLENDER_USER_RESOURCES)."""
    import os
    import subprocess
    import sys

    b = _builder()
    zip_path = b.build_zip(_probe_wheel(tmp_path), tmp_path / "dist")
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "user")
    script = INSTALL.format(zip=str(zip_path), model=face_model_files["main"])
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert r.returncode == 0 and "INSTALLED-OK" in r.stdout, (r.stdout[-2000:], r.stderr[-2000:])


def test_the_wheels_native_module_loses_its_debug_info_and_record_follows(tmp_path):
    """build_extension strips the module's line tables (most of its size) and rehashes RECORD."""
    import base64
    import hashlib
    import _json
    import shutil

    import pytest

    if shutil.which("strip") is None:
        pytest.skip("no strip on PATH")
    if not getattr(_json, "__file__", "").endswith(".so"):
        pytest.skip("this Python's _json is built in: no shared library to stand in for the module")
    lib = Path(_json.__file__)  # a shared library of the interpreter's, standing in for the module
    wheel = tmp_path / "sdfm-0.1.0-cp311-abi3-linux_x86_64.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        z.write(lib, "sdfm/_native.abi3.so")
        z.writestr("sdfm/__init__.py", "")
        z.writestr("sdfm-0.1.0.dist-info/RECORD", "sdfm/_native.abi3.so,sha256=old,1\nsdfm/__init__.py,sha256=47DEQpj8HBSa-_TImW-5JCeuQeRkm5NMpJWZG3hSuFU,0\nsdfm-0.1.0.dist-info/RECORD,,\n")
    _builder().strip_debug_info(wheel)
    with zipfile.ZipFile(wheel) as z:
        module, record = z.read("sdfm/_native.abi3.so"), z.read("sdfm-0.1.0.dist-info/RECORD").decode()
    assert module[:4] == b"\x7fELF" and len(module) <= lib.stat().st_size
    digest = base64.urlsafe_b64encode(hashlib.sha256(module).digest()).rstrip(b"=").decode()
    assert f"sdfm/_native.abi3.so,sha256={digest},{len(module)}" in record.splitlines()
    assert "sdfm/__init__.py,sha256=47DEQpj8HBSa-_TImW-5JCeuQeRkm5NMpJWZG3hSuFU,0" in record
    assert not list(tmp_path.glob(".sdfm-*"))
