"""The farm definitions of blender_scripts/farm/ against a single-process run of
blender_scripts/render_batch.py: the Open Job Description template through `openjd run`, the SLURM
array through submitit's local executor and the Flamenco job type (its tasks' commands, compiled
by node) give identical sidecars, masks and manifest; a killed chunk resumes without redoing the
images it finished."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FARM = ROOT / "blender_scripts" / "farm"
sys.path[:0] = [str(ROOT / "blender_scripts"), str(FARM)]
COUNT, CHUNK = 4, 2
RENDER = ["--count", str(COUNT), "--expressions", "neutral,one-hot", "--resolution", "48", "--samples", "1",
          "--vary", "all", "--variety-seed", "5"]


def _env():
    """The environment of a job's processes: this one's (not sys.path: once bpy is imported it
    holds Blender's own `bpy` package, which only imports inside Blender), no LD_ overrides."""
    return {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}


def _outputs(out):
    """{name: content} of the sidecars, masks and manifest of a dataset folder."""
    files = sorted(out.glob("*.json")) + sorted(out.glob("*_mask.png")) + [out / "manifest.jsonl"]
    return {p.name: p.read_bytes() for p in files}


@pytest.fixture(scope="module")
def reference(face_model_files, tmp_path_factory):
    import render_batch

    out = tmp_path_factory.mktemp("farm_reference")
    model = face_model_files["main"]
    render_batch.main(["--model", model, "--out", str(out), *RENDER])
    outputs = _outputs(out)
    assert len([n for n in outputs if n.endswith(".json")]) == COUNT and (out / "contact_sheet.png").exists()
    return model, outputs


def test_openjd_template_runs_two_chunks_and_the_manifest(reference, tmp_path):
    pytest.importorskip("openjd.cli", reason="openjd-cli (requirements.txt) is not installed")
    model, expected = reference
    out = tmp_path / "dataset"
    params = {"Model": model, "Count": COUNT, "ChunkSize": CHUNK, "Resolution": 48, "Engine": "CYCLES", "Samples": 1,
              "Vary": "all", "VarietySeed": 5, "OutputDir": str(out), "SdfmRoot": str(ROOT), "Python": sys.executable}
    template = FARM / "deadline" / "template.yaml"
    check = subprocess.run([sys.executable, "-m", "openjd", "check", str(template)], capture_output=True, text=True, env=_env())
    assert check.returncode == 0, check.stdout + check.stderr
    for step in ("Render", "Manifest"):
        run = subprocess.run([sys.executable, "-m", "openjd", "run", str(template), "--step", step, "--no-run-dependencies",
                              "--job-param", json.dumps(params)], capture_output=True, text=True, env=_env(), timeout=900)
        assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
        if step == "Render":  # two chunks, each one Blender start rendering its two images
            assert run.stdout.count("render_batch: ") == 2 and "tasks 1-2 " in run.stdout and "tasks 3-4 " in run.stdout
    assert _outputs(out) == expected


def test_slurm_array_through_submitit_locally(reference, tmp_path):
    pytest.importorskip("submitit", reason="submitit (requirements.txt) is not installed")
    import submitit

    import submit_slurm

    model, expected = reference
    out = tmp_path / "dataset"
    assert submit_slurm.chunk_ranges(COUNT, CHUNK) == ["1-2", "3-4"] and submit_slurm.chunk_ranges(5, 2)[-1] == "5-5"
    executor = submitit.LocalExecutor(folder=tmp_path / "logs")
    executor.update_parameters(timeout_min=30)
    saved = os.environ.copy()
    os.environ.update(_env())  # the local executor's processes inherit this one's environment
    try:
        array, manifest = submit_slurm.submit(executor, ["--model", model, "--out", str(out), *RENDER[2:]], COUNT, CHUNK)
        manifest.result()
    finally:
        os.environ.clear()
        os.environ.update(saved)
    assert len(array) == 2
    assert _outputs(out) == expected


def test_flamenco_job_type_compiles_to_chunks_that_reproduce_the_run(reference, tmp_path):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (the job type is JavaScript)")
    model, expected = reference
    out = tmp_path / "dataset"
    settings = {"model": model, "output_dir": str(out), "sdfm_root": str(ROOT), "python": sys.executable, "count": COUNT,
                "chunk_size": CHUNK, "resolution": 48, "engine": "CYCLES", "samples": 1, "vary": "all", "variety_seed": 5,
                "expressions": "neutral,one-hot"}
    # Flamenco's globals (author, path) as small stand-ins that record the tasks.
    harness = """
const fs = require("fs"), nodePath = require("path");
global.path = {join: nodePath.join, dirname: nodePath.dirname};
const tasks = [];
global.author = {
  Task: (name, type) => { const t = {name, type, commands: [], deps: [],
    addCommand(c) { this.commands.push(c); }, addDependency(d) { this.deps.push(d.name); }}; return t; },
  Command: (type, params) => ({type, params}),
};
eval(fs.readFileSync(process.argv[1], "utf8") + "\\nglobal.compileJob = compileJob; global.JOB_TYPE = JOB_TYPE;");
const job = {settings: JSON.parse(process.argv[2]), addTask(t) { tasks.push(t); }};
compileJob(job);
console.log(JSON.stringify({label: JOB_TYPE.label, tasks: tasks.map(t => ({name: t.name, type: t.type, deps: t.deps,
  commands: t.commands}))}));
"""
    compiled = subprocess.run([node, "-e", harness, "--", str(FARM / "flamenco" / "sdfm_faces.js"), json.dumps(settings)],
                              capture_output=True, text=True)
    assert compiled.returncode == 0, compiled.stderr
    job = json.loads(compiled.stdout)
    assert [t["name"] for t in job["tasks"]] == ["render-1-2", "render-3-4", "manifest"]
    assert job["tasks"][-1]["deps"] == ["render-1-2", "render-3-4"]
    for task in job["tasks"]:  # what a worker would run, in dependency order
        (command,) = task["commands"]
        assert command["type"] == "exec"
        run = subprocess.run([command["params"]["exe"], *command["params"]["args"]], capture_output=True, text=True,
                             env=_env(), timeout=900)
        assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    assert _outputs(out) == expected


def test_a_killed_chunk_resumes_without_redoing_finished_images(reference, tmp_path):
    model, expected = reference
    out = tmp_path / "dataset"
    command = [sys.executable, str(ROOT / "blender_scripts" / "render_batch.py"), "--model", model, "--out", str(out),
               *RENDER, "--tasks", f"1-{COUNT}", "--finalize", "no"]
    proc = subprocess.Popen(command, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 600
        while len(list(out.glob("*.json"))) < 1 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in out.glob("*") if p.name.startswith("id")}
    done = [n for n in finished if n.endswith(".json")]
    assert 1 <= len(done) < COUNT, "the chunk was to be killed part-way"
    rerun = subprocess.run(command, env=_env(), capture_output=True, text=True, timeout=900)
    assert rerun.returncode == 0, rerun.stderr[-4000:]
    assert f"{len(done)} done, {COUNT - len(done)} to render" in rerun.stdout
    for name in done:  # a finished image's files are not written again
        stem = name[:-len(".json")]
        for p in out.glob(f"{stem}*"):
            assert p.stat().st_mtime_ns == finished[p.name], p.name
    subprocess.run([sys.executable, str(ROOT / "blender_scripts" / "render_batch.py"), "--out", str(out), "--finalize", "only"],
                   env=_env(), check=True, capture_output=True)
    # A temporary the kill left is the rerun's own name for that file again, renamed into place.
    assert not list(out.glob(".*"))
    assert _outputs(out) == expected
