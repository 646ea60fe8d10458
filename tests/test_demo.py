"""The README's demo (blender_scripts/demo.py, issue 34 item 4) end to end at a small scale: the
built-in head (the recipe's smoke scale here, from the cache the session fixture fills) is put in
the scene with no training, rendered, and probed on held-out subjects of its database beside the
closed-form models; the small training it also runs is labelled as such and writes its own
report; its face's animation is exported to valid USD."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_demo_shows_the_shipped_head_and_labels_the_small_training(smoke_head, tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, str(ROOT / "blender_scripts" / "demo.py"), "--out", str(out), "--head", "smoke",
           "--subjects", "12", "--vertices", "500", "--epochs", "1", "--resolution", "48", "--samples", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    assert "building it once" not in r.stdout, "the cached head must not be retrained"
    assert "training works: a small model trained here (not the shipped head)" in r.stdout
    summary = json.loads((out / "summary.json").read_text())
    outputs = {k: Path(v) for k, v in summary["outputs"].items()}
    assert outputs["head"] == Path(smoke_head)
    for name in ("blend", "head_sheet", "head_report", "small_model", "small_report", "usd"):
        assert outputs[name].is_file(), name
    assert "small_face.usdc: valid" in r.stdout
    report = outputs["head_report"].read_text()
    for family in ("pairs", "three or more"):
        assert f"## {family} (" in report
    assert "every vertex of the head" in report and "closed-form start of builtin-head.sdfm" in report
    assert "own linear rig" in report and "The head's Δ error over all vertices is " in report and "Over the moving vertices it is " in report
    assert summary["first_face_s"] > 0
