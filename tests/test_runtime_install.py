"""The installation contract (issue 23): the module and the CLI link only libtorch_cpu/libc10 and
load PyTorch's CUDA part at run time where it is installed, so the CPU runtime (PyTorch's wheel
with only the two CUDA libraries libtorch_cpu.so names) runs them; the built module asks no glibc
newer than manylinux_2_28's."""

import importlib.util
import json
import os
import shutil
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


def make_cpu_runtime(dst, torch_version=None):
    """A site-packages folder with PyPI's torch and, of the NVIDIA packages, only the two
    libraries above: links to the venv's own files (torch/lib file by file, so the loader's
    `$ORIGIN` is this folder and libtorch_cuda's dependencies are looked for here).
    `torch_version`: write that into torch/version.py instead (another PyTorch)."""
    src = venv_site()
    (dst / "torch" / "lib").mkdir(parents=True)
    for entry in (src / "torch").iterdir():
        if entry.name == "version.py" and torch_version:
            (dst / "torch" / "version.py").write_text(f"__version__ = '{torch_version}'\n")
        elif entry.name != "lib":
            os.symlink(entry, dst / "torch" / entry.name)
    for entry in (src / "torch" / "lib").iterdir():
        os.symlink(entry, dst / "torch" / "lib" / entry.name)
    cuda_lib = dst / "nvidia" / "cu13" / "lib"  # where libtorch_cpu's rpath looks for them
    cuda_lib.mkdir(parents=True)
    for name in CPU_RUNTIME_CUDA_LIBS:
        os.symlink(src / "nvidia" / "cu13" / "lib" / name, cuda_lib / name)
    return dst


@pytest.fixture(scope="module")
def cpu_runtime(tmp_path_factory):
    return make_cpu_runtime(tmp_path_factory.mktemp("cpu_runtime"))


def installed_elsewhere(dst):
    """The sdfm package copied to `dst` as Blender installs the extension's wheel: its module's
    build-venv rpath entry overwritten in place (same length, a folder that does not exist), so
    only `$ORIGIN/../torch/lib` or the loader's preload can find libtorch."""
    src = native_module().parent
    shutil.copytree(src, dst / "sdfm", ignore=shutil.ignore_patterns("__pycache__"))
    so = dst / "sdfm" / native_module().name
    data = so.read_bytes()
    built = str(venv_site() / "torch" / "lib").encode()
    assert data.count(built) >= 1, "the module has no build-venv rpath to remove"
    so.write_bytes(data.replace(built, b"/nonexistent".ljust(len(built), b"x")))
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
vertices, albedo = model.decode_blendweights(model.sample_identity(3), weights)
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
    expected, _ = model.decode_blendweights(model.sample_identity(3), weights)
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


def test_installed_module_preloads_the_cpu_runtime_from_sys_path(cpu_runtime, face_model_files, tmp_path):
    """The add-on's layout: the extension's sdfm in one folder, the CPU runtime in another on
    sys.path, no rpath that finds libtorch: sdfm's loader loads libtorch_cpu from the runtime
    (never `import torch`), decodes, and loads no CUDA beyond the two libraries."""
    ext = installed_elsewhere(tmp_path / "extension")
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    env["PYTHONPATH"] = os.pathsep.join([str(ext), str(cpu_runtime)])  # ahead of the venv's torch
    out = tmp_path / "vertices.npy"
    r = subprocess.run([sys.executable, "-c", DECODE, face_model_files["main"], str(out)],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["doctor"]["libtorch_loaded"] == str(cpu_runtime / "torch" / "lib" / "libtorch_cpu.so")
    assert got["doctor"]["cuda_library"] is None and not got["torch_imported"]
    assert {Path(p).name for p in got["mapped"] if "/nvidia/" in p} == set(CPU_RUNTIME_CUDA_LIBS)
    assert np.isfinite(np.load(out)).all()


def test_installed_module_without_any_torch_says_what_to_install(tmp_path):
    ext = installed_elsewhere(tmp_path / "extension")
    numpy_only = tmp_path / "numpy_only"  # numpy without the venv's site-packages (and its torch)
    numpy_only.mkdir()
    for name in ("numpy", "numpy.libs"):
        if (venv_site() / name).exists():
            os.symlink(venv_site() / name, numpy_only / name)
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    env["PYTHONPATH"] = os.pathsep.join([str(ext), str(numpy_only)])
    r = subprocess.run([sys.executable, "-S", "-c", "import sdfm"], capture_output=True, text=True, env=env)
    assert r.returncode != 0
    assert "SdfmNotInstalledError" in r.stderr and "no torch package is on sys.path" in r.stderr, r.stderr
    assert "pip install torch==2.15.0" in r.stderr


def test_doctor_names_both_versions_when_another_pytorch_is_loaded(tmp_path):
    other = make_cpu_runtime(tmp_path / "other", torch_version="2.9.1+cpu")
    r = run_on(other, [str(SDFM_BIN), "doctor", "--json"])
    info = json.loads(r.stdout)
    assert info["torch_version_loaded"] == "2.9.1+cpu"
    assert any("PyTorch 2.9.1+cpu is loaded, but sdfm was built for PyTorch 2.15.0" in p["what"]
               for p in info["problems"]), info["problems"]


def required_versions(path):
    """{library soname: [version names]} from the ELF's version references (what the dynamic
    loader checks before it runs anything), read with `objdump -p`."""
    text = subprocess.run(["objdump", "-p", str(path)], capture_output=True, text=True, check=True).stdout
    needs, current = {}, None
    for line in text.split("Version References:", 1)[-1].splitlines():
        line = line.strip()
        if line.startswith("required from "):
            current = line[len("required from "):].rstrip(":")
            needs[current] = []
        elif current and line and line.split()[-1][:1].isalpha():
            needs[current].append(line.split()[-1])
        elif not line and needs:
            break
    return needs


def highest(names, prefix):
    versions = [tuple(int(x) for x in n[len(prefix):].split(".")) for n in names if n.startswith(prefix)]
    return max(versions) if versions else ()


def test_module_asks_no_glibc_or_libstdcxx_newer_than_manylinux_2_28():
    """Rocky/Alma 9 (the VFX Reference Platform's Linux) has glibc 2.34, EL8 2.28 with GCC 8's
    libstdc++ (GLIBCXX_3.4.25); PyTorch's own libtorch_cpu.so needs no more than that either.
    The build machine's glibc is 2.36: native/python/glibc_compat.c and glibcxx_compat.cpp pin
    what would otherwise ask for 2.35 and 3.4.29."""
    needs = required_versions(native_module())
    glibc = [v for lib in ("libc.so.6", "libm.so.6", "libpthread.so.0", "libdl.so.2") for v in needs.get(lib, [])]
    assert glibc and highest(glibc, "GLIBC_") <= (2, 28), needs
    assert highest(needs["libstdc++.so.6"], "GLIBCXX_") <= (3, 4, 25), needs["libstdc++.so.6"]
    assert highest(needs["libstdc++.so.6"], "CXXABI_") <= (1, 3, 11), needs["libstdc++.so.6"]
    torch_cpu = required_versions(venv_site() / "torch" / "lib" / "libtorch_cpu.so")
    assert highest(torch_cpu["libc.so.6"], "GLIBC_") <= (2, 28)  # the baseline is PyTorch's own


def test_python_doctor_on_the_cpu_runtime_says_which_cuda_it_found(cpu_runtime):
    r = run_on(cpu_runtime, [sys.executable, "-m", "sdfm", "doctor"])
    assert r.returncode == 0, r.stderr
    assert f"libtorch_loaded: {cpu_runtime}/torch/lib/libtorch_cpu.so" in r.stdout
    assert "cuda_library: None" in r.stdout and "cuda_reason: " in r.stdout and "does not load" in r.stdout
