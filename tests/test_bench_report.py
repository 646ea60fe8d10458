"""docs/benchmarks.md's writer (scripts/bench/report.py): `bench.sh --only SECTION` rewrites only
that section and keeps every other one as it was last measured."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts" / "bench"))

import report  # noqa: E402

MACHINE = {"cpu": "test cpu", "cores": 2, "ram_gib": 24, "load": ["1.0", "1.0", "1.0"], "kernel": "k",
           "date": "2026-12-16 18:00 UTC", "commit": "abc1234", "python": "3.11"}


def blender_run(out, rate):
    out.mkdir()
    (out / "machine.json").write_text(json.dumps(MACHINE))
    (out / "blender_49k.out").write_text(json.dumps({
        "blender": "5.0.1", "vertices": 49284, "expressions": 24, "shape_keys": 24, "rounds": 3, "updates": 60,
        "slider_updates_per_s": rate, "shape_key_updates_per_s": 140.0, "slider_over_shape_keys": rate / 140.0,
        "decode_per_s": 300.0, "write_per_s": 400.0, "threads": 2}))
    for ext, text in (("cmd", "python scripts/bench/addon_update.py"), ("load", "1.0 1.0 1.0\n1.1 1.0 1.0"), ("wall", "12.0")):
        (out / f"blender_49k.{ext}").write_text(text)


def test_only_one_section_is_rewritten_and_the_others_stay(tmp_path):
    previous = "\n".join(["# Benchmarks", "", "intro", "", "## Machine", "", "- old machine", "",
                          "## Decode: sdfm vs PyTorch vs the bandwidth floor", "", "old decode table", "",
                          "## Slider → mesh in Blender", "", "old slider text", "",
                          "## Goals, where the time goes, what was fixed", "", "### Decode", "notes", ""])
    blender_run(tmp_path / "run", 101.5)
    doc = report.markdown(tmp_path / "run", only=["blender"], previous=previous)
    assert "old decode table" in doc and "old machine" in doc and "### Decode\nnotes" in doc
    assert "old slider text" not in doc and "**101.5**" in doc and "commit abc1234" in doc
    assert doc.index("## Slider") < doc.index("## Goals")


def test_a_section_the_document_lacks_goes_before_the_notes(tmp_path):
    previous = "# Benchmarks\n\n## Goals, where the time goes, what was fixed\n\nnotes\n"
    blender_run(tmp_path / "run", 90.0)
    doc = report.markdown(tmp_path / "run", only=["blender"], previous=previous)
    assert doc.index("## Slider") < doc.index("## Goals") and "notes" in doc


def test_a_section_without_results_keeps_its_old_text(tmp_path):
    previous = "# Benchmarks\n\n## Training: sdfm vs PyTorch eager\n\nold training\n"
    blender_run(tmp_path / "run", 90.0)
    doc = report.markdown(tmp_path / "run", only=["train"], previous=previous)
    assert "old training" in doc


def test_bench_sh_refuses_an_unknown_section_before_running_anything():
    r = subprocess.run(["bash", str(ROOT / "scripts" / "bench.sh"), "--only", "nosuch"], capture_output=True, text=True,
                       env={"PATH": "/usr/bin:/bin", "BENCH_NICED": "1"})
    assert r.returncode == 2 and "unknown section 'nosuch'" in r.stderr
