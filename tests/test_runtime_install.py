"""The installation contract (issue 23): the module and the CLI link only libtorch_cpu/libc10 and
load PyTorch's CUDA part at run time where it is installed, so the CPU runtime (PyTorch's wheel
with only the two CUDA libraries libtorch_cpu.so names) runs them; the built module asks no glibc
newer than manylinux_2_28's."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, SDFM_BIN

# What libtorch_cpu.so names of CUDA (readelf -d): the CPU runtime keeps these two files.
CPU_RUNTIME_CUDA_LIBS = ("libcudart.so.13", "libcupti.so.13")


def venv_site():
    """The site-packages holding the build's (CUDA) torch, found without importing torch."""
    return Path(importlib.util.find_spec("torch").origin).parent.parent


@pytest.fixture(scope="module")
def cpu_runtime(tmp_path_factory):
    """A site-packages folder with PyPI's torch and, of the NVIDIA packages, only the two
    libraries above: links to the venv's own files (torch/lib file by file, so the loader's
    `$ORIGIN` is this folder and libtorch_cuda's dependencies are looked for here)."""
    src, dst = venv_site(), tmp_path_factory.mktemp("cpu_runtime")
    (dst / "torch" / "lib").mkdir(parents=True)
    for entry in (src / "torch").iterdir():
        if entry.name != "lib":
            os.symlink(entry, dst / "torch" / entry.name)
    for entry in (src / "torch" / "lib").iterdir():
        os.symlink(entry, dst / "torch" / "lib" / entry.name)
    cuda_lib = dst / "nvidia" / "cu13" / "lib"  # where libtorch_cpu's rpath looks for them
    cuda_lib.mkdir(parents=True)
    for name in CPU_RUNTIME_CUDA_LIBS:
        os.symlink(src / "nvidia" / "cu13" / "lib" / name, cuda_lib / name)
    return dst


def run_on(runtime, argv):
    """Runs argv with the dynamic loader finding libtorch in `runtime` first (as the wheel's
    `$ORIGIN/../torch/lib` rpath does once installed beside it; here the module's first rpath
    entry, the build venv, would win otherwise)."""
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD",)}
    env["LD_LIBRARY_PATH"] = str(runtime / "torch" / "lib")
    return subprocess.run(argv, capture_output=True, text=True, env=env)


DECODE = """
import json, sys
import numpy as np
import sdfm
from sdfm.model import FaceModel
model = FaceModel.load(sys.argv[1], "auto")
weights = np.zeros((2, len(model.expressions)), np.float32); weights[1, 0] = 1.0
vertices, albedo = model.decode(model.sample_identity(3), weights)
np.save(sys.argv[2], vertices)
mapped = sorted({l.split()[-1] for l in open("/proc/self/maps") if "/nvidia/" in l or "libtorch" in l})
print(json.dumps({"doctor": sdfm.doctor(), "mapped": mapped, "torch_imported": "torch" in sys.modules}))
"""


def test_cpu_runtime_imports_the_module_and_decodes_a_face(cpu_runtime, face_model_files, tmp_path):
    out = tmp_path / "vertices.npy"
    r = run_on(cpu_runtime, [sys.executable, "-c", DECODE, face_model_files["main"], str(out)])
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    doctor = got["doctor"]
    assert doctor["libtorch_loaded"] == str(cpu_runtime / "torch" / "lib" / "libtorch_cpu.so")
    assert doctor["cuda_library"] is None and doctor["auto_device"] == "cpu"
    assert "does not load" in doctor["cuda_reason"] and "cannot open shared object file" in doctor["cuda_reason"]
    assert not got["torch_imported"]
    nvidia = {Path(p).name for p in got["mapped"] if "/nvidia/" in p}
    assert nvidia == set(CPU_RUNTIME_CUDA_LIBS), got["mapped"]
    assert not any(p.endswith("libtorch_cuda.so") for p in got["mapped"])
    # the same numbers as the full runtime in this process
    model = face_model_files["api"].load(face_model_files["main"], "cpu")
    weights = np.zeros((2, len(model.expressions)), np.float32)
    weights[1, 0] = 1.0
    expected, _ = model.decode(model.sample_identity(3), weights)
    np.testing.assert_allclose(np.load(out), expected, rtol=1e-5, atol=1e-5)


def test_cli_doctor_on_the_cpu_runtime_says_why_there_is_no_cuda(cpu_runtime):
    r = run_on(cpu_runtime, [str(SDFM_BIN), "doctor"])
    assert r.returncode == 0, r.stderr
    assert f"libtorch loaded: {cpu_runtime}/torch/lib/libtorch_cpu.so" in r.stdout
    assert "CUDA: " in r.stdout and "NVIDIA packages are not installed" in r.stdout, r.stdout
    assert "device for --device auto: cpu" in r.stdout
    r = run_on(cpu_runtime, [str(SDFM_BIN), "doctor", "--json"])
    assert json.loads(r.stdout)["cuda_library"] is None


def dynamic_section(path):
    return subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True, check=True).stdout


def native_module():
    import sdfm._native

    return Path(sdfm._native.__file__)


@pytest.mark.parametrize("artifact", ["module", "cli"])
def test_artifacts_link_libtorch_cpu_but_not_libtorch_cuda(artifact):
    needed = dynamic_section(native_module() if artifact == "module" else SDFM_BIN)
    assert "[libtorch_cpu.so]" in needed and "[libc10.so]" in needed
    assert "libtorch_cuda" not in needed and "libc10_cuda" not in needed and "libcudart" not in needed


def test_full_runtime_loads_libtorch_cuda_at_run_time():
    """With PyPI's CUDA torch (this venv) libtorch_cuda is dlopened before the first device
    query, so `--device auto` picks a GPU where there is one; loading it needs no GPU."""
    import sdfm

    info = sdfm.doctor()
    torch_lib = venv_site() / "torch" / "lib"
    assert info["cuda_library"] == str(torch_lib / "libtorch_cuda.so"), info["cuda_reason"]
    assert info["cuda_reason"].startswith("loaded ")
    mapped = Path("/proc/self/maps").read_text()
    assert "libtorch_cuda.so" in mapped and "libcudnn" in mapped
    assert info["auto_device"] == ("cuda:0" if info["cuda_available"] else "cpu")
