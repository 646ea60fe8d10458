"""Interrupted training: `sdfm train` killed with SIGKILL at random points. The last checkpoint on
disk always loads, no half-written file is ever visible under a final name, and resuming from it
reproduces the uninterrupted run's loss curve."""

import json
import random
import signal
import subprocess
import time

import pytest

import tensor_files

from conftest import SDFM_BIN, run_sdfm

EPOCHS = 20
TRAIN = ["--epochs", str(EPOCHS), "--batch-size", "16", "--n-id", "4", "--n-exp", "8", "--seed", "3",
         "--device", "cpu", "--checkpoint-every", "1"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    r = run_sdfm("synth", "--subjects", "5", "--vertices", "2000", "--texture-size", "16", "--seed", "1", "--out", out)
    assert r.returncode == 0, r.stderr
    return out / "dataset.sdfmdata"


def _losses(report):
    return [round(h["loss"], 6) for h in report["history"]]


def _latest_checkpoint(folder):
    files = sorted(p for p in folder.iterdir() if not p.name.startswith("."))
    return files[-1] if files else None


def test_sigkill_at_random_points_then_resume_matches_uninterrupted(dataset, tmp_path):
    full = run_sdfm("train", dataset, "--out", tmp_path / "full.sdfm", "--checkpoint-dir", tmp_path / "ck_full", *TRAIN, "--json")
    assert full.returncode == 0, full.stderr
    reference = json.loads(full.stdout[full.stdout.index("{"):])

    ck = tmp_path / "ck"
    rng = random.Random(12)
    kills = 0
    resume = []
    for attempt in range(6):
        proc = subprocess.Popen([str(SDFM_BIN), "train", str(dataset), "--out", str(tmp_path / "killed.sdfm"),
                                 "--checkpoint-dir", str(ck), *TRAIN, *resume],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3, 2.5))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
        killed = proc.returncode == -signal.SIGKILL
        assert killed or proc.returncode == 0, f"attempt {attempt} failed on its own (exit {proc.returncode})"
        latest = _latest_checkpoint(ck) if ck.exists() else None
        if latest is not None:
            # the next attempt resumes from the last checkpoint: it must load, or the run fails
            resume = ["--resume", str(latest)]
        if (tmp_path / "killed.sdfm").exists():
            break
    assert kills >= 1, "the run finished before any kill; lengthen the run"
    if not (tmp_path / "killed.sdfm").exists():
        done = run_sdfm("train", dataset, "--out", tmp_path / "killed.sdfm", "--checkpoint-dir", ck, *TRAIN, *resume)
        assert done.returncode == 0, done.stderr
    final = run_sdfm("train", dataset, "--out", tmp_path / "again.sdfm", "--checkpoint-dir", ck, *TRAIN,
                     "--resume", _latest_checkpoint(ck), "--json")
    assert final.returncode == 0, final.stderr
    resumed = json.loads(final.stdout[final.stdout.index("{"):])
    assert _losses(resumed) == _losses(reference)
    visible = [p for p in ck.iterdir() if not p.name.startswith(".")]
    assert visible and all(tensor_files.is_complete(p) for p in visible), "a checkpoint under its final name is incomplete"
