"""scripts/bench/addon_update.py runs at its own model-building path (no --model) and its check
that the evaluated mesh follows the sliders holds with few updates, also with --load and several
conditions side by side; no timing is asserted (the figures are ratios of one run). Headless bpy,
in a subprocess as the benchmark runs."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_benchmark_builds_its_model_and_checks_the_mesh():
    r = subprocess.run([sys.executable, str(ROOT / "scripts/bench/addon_update.py"), "--grid", "24", "--updates", "3",
                        "--rounds", "1", "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(r.stdout)  # the JSON alone: Blender's reports go to stderr
    assert (result["vertices"], result["expressions"], result["shape_keys"]) == (576, 24, 24)
    assert result["slider_over_shape_keys"] > 0
    # The add-on's live mesh decodes in half precision (addon/core/registry.py).
    assert [(run["loaded"], run["precision"]) for run in result["runs"]] == [(False, "half")]


def test_the_loaded_side_by_side_runs_each_condition_and_stops_its_busy_processes():
    r = subprocess.run([sys.executable, str(ROOT / "scripts/bench/addon_update.py"), "--grid", "12", "--updates", "2",
                        "--rounds", "1", "--load", "--threads", "1", "--precision", "full,half", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(r.stdout)  # the JSON alone: Blender's reports go to stderr
    conditions = [(run["loaded"], run["threads"], run["precision"]) for run in result["runs"]]
    assert conditions == [(False, 1, "full"), (False, 1, "half"), (True, 1, "full"), (True, 1, "half")]
    assert all(run["slider_over_shape_keys"] > 0 for run in result["runs"])
    # The first condition's figures also sit at the top level, as before the conditions.
    assert result["precision"] == "full" and "load_average_before" in result
