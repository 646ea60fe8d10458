#!/usr/bin/env python3
"""Builds the installable Blender extension zip: the abi3 native wheel (maturin), the add-on and
its manifest with the wheel listed under `wheels`, and the built-in head (a model trained on the
ICT database, f16, with its super-resolution companion) under models/, into dist/sdfm-<version>.zip.

    python scripts/build_extension.py                  # builds the wheel, then the zip
    python scripts/build_extension.py --wheel W        # packs an already built wheel
    python scripts/build_extension.py --head smoke     # the tests' few-subject head instead
    python scripts/build_extension.py --head-file M    # a given model (its companion beside it)
    python scripts/build_extension.py --head none      # no head: Add Built-in Head says so

The head comes from its cache (scripts/builtin_head.py, docs/builtin-head.md); where the cache
lacks it, the recipe trains it first (the full head: about 20-30 minutes on a 2-core machine),
once.

Install it in Blender with Preferences > Get Extensions > (menu) Install from Disk. PyTorch is
not in the zip: the add-on's preferences install its CPU runtime (553 MB download), GPU support
on request, or PyTorch from wheel files on disk.
"""

import argparse
import contextlib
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
# Where the add-on finds the built-in head inside its own folder (addon/core/builtin_head.py).
HEAD_DIR = "models"
HEAD_NAME = "builtin-head.sdfm"


@contextlib.contextmanager
def _zip_written_whole(target):
    """A ZipFile that becomes `target` in one rename once the block ends, or leaves nothing. Written
    under a temporary name beside it (mkstemp's file is private, 0600, so it gets the mode any new
    file would: 0666 less the umask, or other users could not install it)."""
    fd, tmp = tempfile.mkstemp(prefix=".sdfm-", suffix=".zip.tmp", dir=Path(target).parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            yield z
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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
    return strip_debug_info(wheels[-1])


def strip_debug_info(wheel):
    """Rewrites `wheel` (in place: a temporary file, then renamed) with the debug info of its
    native libraries removed (`strip --strip-debug`), their RECORD lines updated. The release
    profile's line tables are ~90 % of the module (116 MB -> 12 MB; deflated 26.6 -> 6.7 MB), and
    only without them does the zip with the built-in head stay inside its 80 MB budget. The
    symbols stay, so a backtrace still names functions. Without `strip` on PATH it says so and
    leaves the wheel as it is."""
    import base64
    import hashlib
    import shutil

    strip = shutil.which("strip")
    if strip is None:
        print(f"warning: no `strip` on PATH: {Path(wheel).name} keeps its debug info (~20 MB more in the zip)")
        return wheel
    with zipfile.ZipFile(wheel) as src:
        entries = [(info, src.read(info)) for info in src.infolist()]
    changed = {}
    with tempfile.TemporaryDirectory() as work:
        for info, data in entries:
            if info.filename.endswith(".so"):
                lib = Path(work) / "lib.so"
                lib.write_bytes(data)
                subprocess.run([strip, "--strip-debug", str(lib)], check=True)
                changed[info.filename] = lib.read_bytes()

    def record_line(name, data):
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        return f"{name},sha256={digest},{len(data)}"

    with _zip_written_whole(wheel) as out:
        for info, data in entries:
            if info.filename.endswith(".dist-info/RECORD"):
                lines = [record_line(n, changed[n]) if n in changed else line
                         for line in data.decode().splitlines() for n in [line.split(",", 1)[0]]]
                data = ("\n".join(lines) + "\n").encode()
            out.writestr(info, changed.get(info.filename, data), compress_type=zipfile.ZIP_DEFLATED)
    return wheel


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


def builtin_head_module():
    """scripts/builtin_head.py (the recipe and its cache), the module beside this one."""
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    import builtin_head

    return builtin_head


def head_files(model):
    """(source, name in the zip) of the head `model` and its super-resolution companion, which
    `sdfm model pack` wrote beside it under the name the model records."""
    model = Path(model)
    if not model.is_file():
        raise FileNotFoundError(f"{model}: no such model file for the built-in head")
    companion = model.with_name(model.stem + ".sr.safetensors")
    if not companion.is_file():
        raise FileNotFoundError(f"{model}: its super-resolution companion {companion.name} is not beside it "
                                "(scripts/builtin_head.py writes both)")
    stem = Path(HEAD_NAME).stem
    return [(model, f"{HEAD_DIR}/{HEAD_NAME}"), (companion, f"{HEAD_DIR}/{stem}.sr.safetensors")]


def build_zip(wheel, out_dir, head=None):
    """Writes dist/sdfm-<version>.zip (temporary name, then renamed) and returns its path; `head`:
    the built-in head's model file to ship under models/ (None: a zip without it)."""
    text = (ADDON / "blender_manifest.toml").read_text()
    manifest = tomllib.loads(text)
    if manifest.get("id") != "sdfm":
        raise ValueError(f"manifest id is {manifest.get('id')!r}, expected 'sdfm'")
    shipped = head_files(head) if head is not None else []
    if shipped and shipped[0][0].name != HEAD_NAME:
        # The model records its companion's file name; only the name pack gave it matches.
        raise ValueError(f"{head}: the built-in head must be named {HEAD_NAME} (as scripts/builtin_head.py "
                         "writes it), so that the companion name it records is the one shipped")
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"sdfm-{manifest['version']}.zip"
    with _zip_written_whole(target) as z:
        z.writestr("blender_manifest.toml", manifest_with_wheels(text, [Path(wheel).name]))
        for path, rel in addon_files():
            z.write(path, rel.as_posix())
        z.write(wheel, f"wheels/{Path(wheel).name}")
        for path, name in shipped:
            z.write(path, name)
    return target


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--wheel", type=Path, help="an already built sdfm wheel")
    parser.add_argument("--out", type=Path, default=ROOT / "dist")
    parser.add_argument("--head", choices=("full", "smoke", "none"), default="full",
                        help="the built-in head's scale (scripts/builtin_head.toml), or none")
    parser.add_argument("--head-file", type=Path, help="ship this model file as the built-in head instead")
    args = parser.parse_args()
    head = args.head_file
    try:
        if head is None and args.head != "none":
            head = builtin_head_module().ensure(args.head)
        elif head is not None:
            head_files(head)  # a missing file is refused before the wheel builds
        wheel = args.wheel or build_wheel(args.out / "wheels")
        zip_path = build_zip(wheel, args.out, head)
    except (FileNotFoundError, ValueError) as exc:
        sys.exit(f"build_extension: {exc}")
    except subprocess.CalledProcessError as exc:
        sys.exit(f"build_extension: {' '.join(map(str, exc.cmd))} failed with exit status {exc.returncode}")
    print(f"{zip_path} ({zip_path.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
