#!/usr/bin/env python3
"""Builds the installable Blender extension zip: the abi3 native wheel (maturin), the add-on and
its manifest with the wheel listed under `wheels`, into dist/sdfm-<version>.zip.

    python scripts/build_extension.py              # builds the wheel, then the zip
    python scripts/build_extension.py --wheel W    # packs an already built wheel

Install it in Blender with Preferences > Get Extensions > (menu) Install from Disk. PyTorch is
not in the zip: the add-on's preferences install its CPU runtime (553 MB download), GPU support
on request, or PyTorch from wheel files on disk.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ADDON = ROOT / "addon"
EXCLUDE_DIRS = {"__pycache__"}
EXCLUDE_SUFFIXES = {".pyc", ".pyo"}


def build_wheel(out_dir):
    out_dir.mkdir(parents=True, exist_ok=True)
    before = set(out_dir.glob("*.whl"))
    # libtorch is not bundled (it comes from the pinned PyPI torch the add-on installs), so the
    # auditwheel repair that would copy 1-5 GB of torch/CUDA libraries into the wheel is skipped.
    # The module's symbol versions are manylinux_2_28's (native/python/glibc_compat.c; checked by
    # tests/test_runtime_install.py), so it is tagged so: it loads on EL8 and Rocky/Alma 9.
    subprocess.run(["maturin", "build", "--release", "--locked", "--compatibility", "manylinux_2_28",
                    "--auditwheel", "skip",
                    "-m", str(ROOT / "native/python/Cargo.toml"),
                    "--out", str(out_dir)], check=True, cwd=ROOT)
    wheels = sorted(set(out_dir.glob("*.whl")) - before) or sorted(out_dir.glob("*.whl"), key=os.path.getmtime)
    if not wheels:
        sys.exit(f"maturin wrote no wheel into {out_dir}")
    return wheels[-1]


def manifest_with_wheels(text, wheel_names):
    """The manifest text with its `wheels = [...]` line listing ./wheels/<name> for each wheel."""
    listed = ", ".join(f'"./wheels/{name}"' for name in wheel_names)
    new, n = re.subn(r"(?m)^wheels\s*=\s*\[[^\]]*\]", f"wheels = [{listed}]", text)
    if n != 1:
        raise ValueError("blender_manifest.toml must have exactly one `wheels = [...]` line")
    tomllib.loads(new)  # still valid TOML
    return new


def addon_files():
    for path in sorted(ADDON.rglob("*")):
        rel = path.relative_to(ADDON)
        if path.is_dir() or EXCLUDE_DIRS & set(rel.parts) or path.suffix in EXCLUDE_SUFFIXES:
            continue
        if rel.name == "blender_manifest.toml":
            continue
        yield path, rel


def build_zip(wheel, out_dir):
    """Writes dist/sdfm-<version>.zip (temporary name, then renamed) and returns its path."""
    text = (ADDON / "blender_manifest.toml").read_text()
    manifest = tomllib.loads(text)
    if manifest.get("id") != "sdfm":
        raise ValueError(f"manifest id is {manifest.get('id')!r}, expected 'sdfm'")
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"sdfm-{manifest['version']}.zip"
    fd, tmp = tempfile.mkstemp(prefix=".sdfm-", suffix=".zip.tmp", dir=out_dir)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("blender_manifest.toml", manifest_with_wheels(text, [Path(wheel).name]))
            for path, rel in addon_files():
                z.write(path, rel.as_posix())
            z.write(wheel, f"wheels/{Path(wheel).name}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--wheel", type=Path, help="an already built sdfm wheel")
    parser.add_argument("--out", type=Path, default=ROOT / "dist")
    args = parser.parse_args()
    wheel = args.wheel or build_wheel(args.out / "wheels")
    print(build_zip(wheel, args.out))


if __name__ == "__main__":
    main()
