"""scripts/bench/addon_update.py runs at its own model-building path (no --model) and its check
that the evaluated mesh follows the sliders holds with few updates; no timing is asserted (the
figures are ratios of one run). Headless bpy, in a subprocess as the benchmark runs."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_benchmark_builds_its_model_and_checks_the_mesh():
    r = subprocess.run([sys.executable, str(ROOT / "scripts/bench/addon_update.py"), "--grid", "24", "--updates", "3",
                        "--rounds", "1", "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert (result["vertices"], result["expressions"], result["shape_keys"]) == (576, 24, 24)
    assert result["slider_over_shape_keys"] > 0
