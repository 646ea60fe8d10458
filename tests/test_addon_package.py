"""The extension zip: manifest with the wheel under `wheels`, the add-on files, the wheel."""

import importlib.util
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _builder():
    spec = importlib.util.spec_from_file_location("build_extension", ROOT / "scripts" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_extension_zip_lists_wheel_and_addon(tmp_path):
    b = _builder()
    wheel = tmp_path / "sdfm-0.1.0-cp311-abi3-linux_x86_64.whl"
    wheel.write_bytes(b"PK wheel bytes")
    zip_path = b.build_zip(wheel, tmp_path / "dist")
    with zipfile.ZipFile(zip_path) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert manifest["id"] == "sdfm" and manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["wheels"] == [f"./wheels/{wheel.name}"]
    assert f"wheels/{wheel.name}" in names
    assert {"__init__.py", "preferences.py", "core/face.py", "ui/base.py", "ui/expression/panel.py"} <= names
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
    assert not list((tmp_path / "dist").glob(".sdfm-*"))  # the temporary file was renamed away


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
