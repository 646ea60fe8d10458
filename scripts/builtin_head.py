#!/usr/bin/env python3
"""Builds the extension's built-in head by its recipe (scripts/builtin_head.toml) and caches it
outside git, so that rebuilding the zip does not retrain (docs/builtin-head.md):

    python scripts/builtin_head.py                 # the full head: prints its cached file
    python scripts/builtin_head.py --scale smoke   # the tests' few-subject head (seconds)
    python scripts/builtin_head.py --print-key     # the cache key only; trains nothing

It runs `sdfm synth --head ict`, `sdfm train`, `sdfm train-albedo` and `sdfm model pack
--precision f16` with the recipe's settings (fixed seeds), in a work folder that is removed after,
and moves the packed model and its super-resolution companion into

    ${SDFM_CACHE_DIR:-${XDG_CACHE_HOME:-~/.cache}/sdfm}/builtin-head/<key>/builtin-head.sdfm
                                                                     /builtin-head.sr.safetensors

in one rename of the folder (written under a temporary name first), so a reader sees both files or
neither. The key is a hash of the scale's settings, the sdfm version, the sha256 of the ICT
asset compiled into sdfm and that of the ground truth's source (native/core/src/synth/: the rig,
the albedo and the database the head learns from) and HEAD_CONTENTS (what the trained file
holds): a changed recipe or truth retrains, an unchanged one reuses the file. Any other code
change that keeps the version does not change the key: `--force` retrains.
"""

import argparse
import contextlib
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RECIPE = ROOT / "scripts" / "builtin_head.toml"
ICT_ASSET = ROOT / "native" / "core" / "assets" / "ict-facekit" / "ict-facekit.sdfmhead.xz"
MODEL_NAME = "builtin-head.sdfm"
# What `sdfm model pack` names the companion of MODEL_NAME (model/pack.rs: <stem>.sr.safetensors).
COMPANION_NAME = "builtin-head.sr.safetensors"
SCALES = ("full", "smoke")
STEPS = ("synth", "train", "albedo")


class RecipeError(ValueError):
    """The recipe file is not one this script can run (names the file, the key and the value)."""


def load_recipe(path=RECIPE, scale="full"):
    """The settings of `scale` in the recipe file: {"synth": {...}, "train": {...}, "albedo": {...}}."""
    try:
        recipe = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise RecipeError(f"{path}: {exc}") from exc
    if scale not in recipe:
        raise RecipeError(f"{path}: no [{scale}] scale (has {', '.join(sorted(recipe)) or 'none'})")
    settings = recipe[scale]
    for step in STEPS:
        if not isinstance(settings.get(step), dict):
            raise RecipeError(f"{path}: [{scale}.{step}] is missing or not a table")
    unknown = sorted(set(settings) - set(STEPS))
    if unknown:
        raise RecipeError(f"{path}: [{scale}] has unknown table(s) {unknown}; expected {list(STEPS)}")
    for key in settings["synth"]:
        if key not in ("subjects", "seed", "texture_size", "dynamic_subjects", "frames"):
            raise RecipeError(f"{path}: [{scale}.synth] key {key!r} = {settings['synth'][key]!r} is not an "
                              "`sdfm synth` setting this script passes (subjects, seed, texture_size, "
                              "dynamic_subjects, frames)")
    for step in ("train", "albedo"):
        if "seed" not in settings[step]:
            raise RecipeError(f"{path}: [{scale}.{step}] has no seed: the recipe must be reproducible")
    if "seed" not in settings["synth"]:
        raise RecipeError(f"{path}: [{scale}.synth] has no seed: the recipe must be reproducible")
    return settings


def cache_root():
    """${SDFM_CACHE_DIR:-${XDG_CACHE_HOME:-~/.cache}/sdfm}/builtin-head."""
    base = os.environ.get("SDFM_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "sdfm")
    return Path(base) / "builtin-head"


def file_sha256(path):
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sdfm_version(sdfm):
    """`sdfm --version`'s answer, e.g. "sdfm 0.1.0"."""
    return subprocess.run([str(sdfm), "--version"], check=True, capture_output=True, text=True).stdout.strip()


def truth_sha256(folder=None):
    """sha256 over the ground truth's source files (their paths and bytes, in sorted order)."""
    folder = folder or ROOT / "native" / "core" / "src" / "synth"
    digest = hashlib.sha256()
    for path in sorted(folder.rglob("*.rs")):
        digest.update(str(path.relative_to(folder)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


# What a trained head file holds that an older cached one lacks, though the version is the same:
# bumped when training starts writing something new into the model, so that caches retrain.
# 2: the training subjects' identity codes, which sampled identities blend (docs/builtin-head.md).
HEAD_CONTENTS = 2


def cache_key(scale, settings, version, asset_sha256, truth="", contents=HEAD_CONTENTS):
    """16 hex digits of sha256 over the scale, its settings (canonical JSON), the sdfm version,
    the ICT asset's sha256, the truth's source sha256 and HEAD_CONTENTS; the scale's name leads,
    so the folder says which it is."""
    payload = json.dumps({"scale": scale, "settings": settings, "sdfm": version, "ict_asset": asset_sha256, "truth": truth,
                          "contents": contents},
                         sort_keys=True, separators=(",", ":"))
    return f"{scale}-{hashlib.sha256(payload.encode()).hexdigest()[:16]}"


def recipe_key(scale, settings, sdfm):
    """The cache key of `scale`'s `settings` (load_recipe's) as `sdfm` would build them now."""
    return cache_key(scale, settings, sdfm_version(sdfm), file_sha256(ICT_ASSET), truth_sha256())


def cached_model(key, root=None):
    """The cached model file of `key`, or None when that build is not (completely) there."""
    folder = (root or cache_root()) / key
    model, companion = folder / MODEL_NAME, folder / COMPANION_NAME
    return model if model.is_file() and companion.is_file() else None


def publish(built_dir, key, root=None):
    """Moves the folder `built_dir` (holding MODEL_NAME and COMPANION_NAME) to <root>/<key> in one
    rename; a concurrent build that got there first wins and this one is discarded."""
    root = root or cache_root()
    for name in (MODEL_NAME, COMPANION_NAME):
        if not (Path(built_dir) / name).is_file():
            raise FileNotFoundError(f"{built_dir}: the build left no {name}")
    root.mkdir(parents=True, exist_ok=True)
    os.chmod(built_dir, 0o755)  # mkdtemp made it private; the cache is readable like any other
    target = root / key
    try:
        os.rename(built_dir, target)  # atomic on one file system; fails if target exists
    except OSError:
        if cached_model(key, root) is None:
            raise
        shutil.rmtree(built_dir, ignore_errors=True)
    return target / MODEL_NAME


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def write_toml(path, table):
    """A flat TOML file of `table` (the recipe's train and albedo tables are flat)."""
    lines = []
    for key, value in table.items():
        if isinstance(value, dict):
            raise RecipeError(f"{RECIPE}: key {key!r}: nested tables are not passed on")
        lines.append(f"{key} = {_toml_value(value)}")
    Path(path).write_text("\n".join(lines) + "\n")


def _run(cmd):
    print("+", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True)


def build(sdfm, settings, work, out_dir):
    """Runs the recipe's four commands in `work`; leaves MODEL_NAME and COMPANION_NAME in `out_dir`."""
    synth = settings["synth"]
    cmd = [sdfm, "synth", "--head", "ict", "--out", work / "db"]
    for key, value in synth.items():
        cmd += [f"--{key.replace('_', '-')}", value]
    _run(cmd)
    dataset = work / "db" / "dataset.sdfmdata"
    write_toml(work / "train.toml", settings["train"])
    write_toml(work / "albedo.toml", settings["albedo"])
    full = work / "model" / "builtin-head.sdfm"
    full.parent.mkdir()
    _run([sdfm, "train", dataset, "--config", work / "train.toml", "--out", full,
          "--report-dir", work / "report"])
    _run([sdfm, "train-albedo", dataset, "--config", work / "albedo.toml", "--model", full,
          "--out", full.with_name(COMPANION_NAME)])
    _run([sdfm, "model", "pack", full, "--out", Path(out_dir) / MODEL_NAME, "--precision", "f16"])


def ensure(scale="full", sdfm=None, force=False, recipe=RECIPE, keep_work=None):
    """The cached model of `scale`, built first when the cache lacks it (or `force`); `keep_work`
    (a folder that must not exist yet) keeps the run's database, full-precision model and training
    report there for probing instead of removing them."""
    sdfm = Path(sdfm or os.environ.get("SDFM_BIN") or ROOT / "target" / "release" / "sdfm")
    if not sdfm.is_file():
        raise FileNotFoundError(f"{sdfm}: no sdfm binary (cargo build --release --locked -p sdfm-cli, or SDFM_BIN=)")
    settings = load_recipe(recipe, scale)
    key = recipe_key(scale, settings, sdfm)
    found = cached_model(key)
    if found is not None and not force:
        return found
    root = cache_root()
    root.mkdir(parents=True, exist_ok=True)
    # The work folder (datasets: 0.2-2 GB) under the system temp; the result is written beside the
    # cache (same file system, so the final rename is atomic) and renamed into place.
    if keep_work is not None:
        Path(keep_work).mkdir(parents=True)
    with contextlib.nullcontext(keep_work) if keep_work else tempfile.TemporaryDirectory(prefix="sdfm-builtin-head-") as work:
        out_dir = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=root))
        try:
            build(sdfm, settings, Path(work), out_dir)
            if force and (root / key).exists():
                shutil.rmtree(root / key)
            return publish(out_dir, key, root)
        finally:
            if out_dir.exists():
                shutil.rmtree(out_dir, ignore_errors=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scale", choices=SCALES, default="full")
    parser.add_argument("--sdfm", type=Path, help="the sdfm binary (default: target/release/sdfm, or $SDFM_BIN)")
    parser.add_argument("--force", action="store_true", help="retrain even when the cache has this key")
    parser.add_argument("--keep-work", type=Path, metavar="DIR",
                        help="build in DIR (new) and keep its database, f32 model and report (for `sdfm model probe`)")
    parser.add_argument("--print-key", action="store_true", help="print the cache key and exit")
    args = parser.parse_args()
    try:
        if args.print_key:
            sdfm = args.sdfm or Path(os.environ.get("SDFM_BIN") or ROOT / "target" / "release" / "sdfm")
            print(recipe_key(args.scale, load_recipe(RECIPE, args.scale), sdfm))
            return
        print(ensure(args.scale, args.sdfm, args.force, keep_work=args.keep_work))
    except (RecipeError, FileNotFoundError, FileExistsError) as exc:
        sys.exit(f"builtin_head: {exc}")
    except subprocess.CalledProcessError as exc:
        sys.exit(f"builtin_head: {' '.join(map(str, exc.cmd))} failed with exit status {exc.returncode}")


if __name__ == "__main__":
    main()
