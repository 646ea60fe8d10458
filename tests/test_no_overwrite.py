"""No command writes over its own input (issue 37): every `sdfm` command that writes is run with
each of its outputs set to each of its inputs (the same path, a symbolic link to it, a hard link,
a path inside an input folder); each must fail as a usage error (exit 2) naming both, before any
work, and leave every input byte-identical. The check runs before any input is read, so the
inputs here are small stand-in files: what is tested is that nothing is written over them."""

import os
from pathlib import Path

import pytest

from conftest import SDFM_BIN, run_sdfm

pytestmark = pytest.mark.skipif(not SDFM_BIN.exists(), reason="needs target/release/sdfm")


def _files(root):
    """Stand-in inputs: files with distinct bytes, and folders holding files."""
    root = Path(root)
    made = {}
    for name in ("ds.sdfmdata", "ds2.sdfmdata", "m.sdfm", "m2.sdfm", "cfg.toml", "ck.ckpt", "neutral.obj", "perf.csv",
                 "map.csv", "lm.csv", "lm.safetensors", "sr.safetensors", "vgg.safetensors", "manifest.toml"):
        p = root / name
        p.write_bytes(f"stand-in {name}\n".encode() * 3)
        made[name] = p
    for folder, inside in (("src", "s003/mouth_right.obj"), ("ict", "generic_neutral_mesh.obj"),
                           ("frames", "f0001.obj"), ("sweep", "n4.sdfm")):
        p = root / folder / inside
        p.parent.mkdir(parents=True)
        p.write_bytes(f"stand-in {inside}\n".encode())
        made[folder] = root / folder
        made[f"{folder}/{inside}"] = p
    return made


# (command line with {name} for an input, [flags or positions that name an output])
COMMANDS = [
    ("train {ds.sdfmdata} --config {cfg.toml} --resume {ck.ckpt} --out OUT", ["--out", "--checkpoint-dir", "--report-dir"]),
    ("decode {m.sdfm} --identity-mesh {neutral.obj} --out OUT", ["--out"]),
    ("dataset build {src} --manifest {manifest.toml} --out OUT", ["--out"]),
    ("dataset import-ict {ict} --subjects 1 --out OUT", ["--out"]),
    ("dataset export {ds.sdfmdata} --out OUT", ["--out"]),
    ("eval {m.sdfm} {ds.sdfmdata} --sweep-models {sweep} --beside {m2.sdfm} --out OUT", ["--out"]),
    ("train-albedo {ds.sdfmdata} --config {cfg.toml} --vgg {vgg.safetensors} --model {m.sdfm} --out OUT", ["--out", "--report-dir"]),
    ("albedo-report {ds.sdfmdata} --sr {sr.safetensors} --crops OUT", ["--crops"]),
    ("albedo-texture --sr {sr.safetensors} --model {m.sdfm} --out OUT", ["--out"]),
    ("albedo-texture --sr {sr.safetensors} --dataset {ds.sdfmdata} --sample 0 --out OUT", ["--out"]),
    ("retarget {m.sdfm} --target-neutral {neutral.obj} --weights {perf.csv} --out OUT", ["--out"]),
    ("retarget {m.sdfm} --target-neutral {neutral.obj} --arkit {perf.csv} --arkit-map {map.csv} --out OUT", ["--out"]),
    ("retarget {m.sdfm} --target-neutral {neutral.obj} --source-meshes {frames} --source-neutral {neutral.obj} --out OUT", ["--out"]),
    ("fit {m.sdfm} --meshes {frames} --identity-neutral {neutral.obj} --out OUT", ["--out"]),
    ("edit {perf.csv} --expression smile --add 0.5 --frames 0-1 --out OUT", ["--out"]),
    ("train-landmarks {ds.sdfmdata} --model {m.sdfm} --out OUT", ["--out"]),
    ("capture {m.sdfm} --landmarks {lm.csv} --landmark-model {lm.safetensors} --target-neutral {neutral.obj} --out OUT", ["--out"]),
    ("evaluate-apps {ds.sdfmdata} --model {m.sdfm} --landmark-model {lm.safetensors} --out OUT", ["--out"]),
]


def _cases():
    for line, outputs in COMMANDS:
        inputs = [w[1:-1] for w in line.split() if w.startswith("{")]
        for flag in outputs:
            for name in dict.fromkeys(inputs):
                yield pytest.param(line, flag, name, id=f"{line.split(' {')[0]} {flag}={name}")


def _command(line, flag, target, files, tmp):
    words = [str(files[w[1:-1]]) if w.startswith("{") else w for w in line.split()]
    if flag == "--out" or f"{flag}" in words:
        words[words.index(flag) + 1] = str(target)
    else:
        words[words.index("OUT")] = str(tmp / "elsewhere")
        words += [flag, str(target)]
    return words


def _snapshot(files):
    return {k: p.read_bytes() for k, p in files.items() if p.is_file()}


@pytest.mark.parametrize("line,flag,name", list(_cases()))
def test_every_output_set_to_every_input_is_refused_and_the_input_kept(tmp_path, line, flag, name):
    files = _files(tmp_path)
    before = _snapshot(files)
    target = files[name]
    # The input itself; for a folder, a path inside it (the issue's `--out src/s003/mouth_right.obj`).
    targets = [target] + ([target / "new.out", next(p for p in target.rglob("*") if p.is_file())] if target.is_dir() else [])
    # And the input reached another way: a symbolic link to it, and a hard link to a file.
    link = tmp_path / f"link-{name.replace('/', '_')}"
    os.symlink(target, link)
    targets.append(link)
    if target.is_file():
        hard = tmp_path / f"hard-{name}"
        os.link(target, hard)
        targets.append(hard)
    for out in targets:
        r = run_sdfm(*_command(line, flag, out, files, tmp_path), timeout=120)
        assert r.returncode == 2, (out, r.returncode, r.stderr)
        assert "never writes over its input" in r.stderr and str(out) in r.stderr and str(target) in r.stderr, r.stderr
        assert _snapshot(files) == before, f"{out} changed an input"
        assert not (tmp_path / "elsewhere").exists(), "work started before the check"


def test_train_refuses_zero_epochs_and_a_file_as_checkpoint_folder(tmp_path):
    files = _files(tmp_path)
    r = run_sdfm("train", files["ds.sdfmdata"], "--epochs", "0", "--out", tmp_path / "m.out", timeout=120)
    assert r.returncode == 2 and "epochs = 0" in r.stderr and "at least one epoch" in r.stderr, r.stderr
    r = run_sdfm("train", files["ds.sdfmdata"], "--checkpoint-dir", files["cfg.toml"], "--out", tmp_path / "m.out", timeout=120)
    assert r.returncode == 2 and str(files["cfg.toml"]) in r.stderr and "is a file, not a folder" in r.stderr, r.stderr
    assert not (tmp_path / "m.out").exists()


def test_the_python_api_refuses_the_same_way(tmp_path):
    import sdfm
    import sdfm.apps
    import sdfm.dataset
    import sdfm.model
    from sdfm.errors import SdfmValueError

    files = _files(tmp_path)
    before = _snapshot(files)
    calls = [
        (lambda: sdfm.model.train(files["ds.sdfmdata"], files["ds.sdfmdata"]), files["ds.sdfmdata"]),
        (lambda: sdfm.model.train(files["ds.sdfmdata"], tmp_path / "m.out", checkpoint_dir=files["ds.sdfmdata"]), files["ds.sdfmdata"]),
        (lambda: sdfm.model.train(files["ds.sdfmdata"], files["ck.ckpt"], resume=files["ck.ckpt"]), files["ck.ckpt"]),
        (lambda: sdfm.dataset.build(files["src"], files["src/s003/mouth_right.obj"]), files["src"]),
        (lambda: sdfm.dataset.build(files["src"], files["manifest.toml"], manifest=files["manifest.toml"]), files["manifest.toml"]),
        (lambda: sdfm.dataset.export(files["ds.sdfmdata"], files["ds.sdfmdata"]), files["ds.sdfmdata"]),
        (lambda: sdfm.apps.train_landmarks(files["ds.sdfmdata"], files["m.sdfm"], out=files["m.sdfm"]), files["m.sdfm"]),
        (lambda: sdfm.refuse_overwriting_inputs([("model", files["m.sdfm"]), ("unused", None)], [("output", files["m.sdfm"])]), files["m.sdfm"]),
    ]
    for call, named in calls:
        with pytest.raises(SdfmValueError, match="never writes over its input") as got:
            call()
        assert str(named) in str(got.value), got.value
        assert _snapshot(files) == before
    sdfm.refuse_overwriting_inputs([("model", files["m.sdfm"])], [("output", tmp_path / "other.obj")])
