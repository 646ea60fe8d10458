"""Preferences: what is found or missing, and the PyTorch install command line."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from addon_helpers import WindowManager, Workspace, call, drive_modal


@pytest.fixture
def online(monkeypatch):
    """Blender allowed online (bpy as a module starts with online access off)."""
    from addon.core import blender_compat

    monkeypatch.setattr(blender_compat, "online_access", lambda: True)


def test_install_command_is_pinned_pip_into_target(addon, tmp_path):
    from addon.core import native

    cmd = native.install_command("/opt/blender/python/bin/python3.11", tmp_path)
    assert cmd[:4] == ["/opt/blender/python/bin/python3.11", "-m", "pip", "install"]
    # the CPU runtime: torch without its dependencies, plus the two CUDA libraries it names,
    # every one pinned to its wheels' sha256
    assert "--no-deps" in cmd and "--require-hashes" in cmd and "--no-index" not in cmd
    requirements = Path(cmd[cmd.index("-r") + 1]).read_text().splitlines()
    assert [line.split()[0] for line in requirements] == ["torch==2.15.0", "nvidia-cuda-runtime==13.2.86", "nvidia-cuda-cupti==13.2.86"]
    assert all(re.search(r"--hash=sha256:[0-9a-f]{64}\b", line) for line in requirements)
    assert requirements[0].count("--hash=") == 2  # cp311 and cp313
    assert cmd[cmd.index("--target") + 1] == str(tmp_path)
    assert cmd[cmd.index("--progress-bar") + 1] == "raw"
    gpu = native.install_command("python", tmp_path, native.GPU_PACKAGES)
    gpu_lines = Path(gpu[gpu.index("-r") + 1]).read_text().splitlines()
    assert "--require-hashes" in gpu and any(p.startswith("nvidia-cudnn-cu13==") for p in gpu_lines)
    assert all("--hash=sha256:" in line for line in gpu_lines)
    assert not any(p.startswith(("triton", "torch")) for p in gpu_lines)
    local = native.install_command("python", tmp_path, ["/w/torch.whl"], wheel_dir="/w")
    assert local[local.index("--find-links") + 1] == "/w" and "--no-index" in local
    assert Path(local[local.index("-r") + 1]).read_text().startswith("/w/torch.whl --hash=sha256:48c2d861")
    with pytest.raises(ValueError, match="no pinned sha256"):
        native.install_command("python", tmp_path, ["numpy==2.0.0"])


def test_a_wheel_that_differs_from_pypis_is_refused_by_pip(addon, tmp_path):
    """The real pip, offline: a file named like PyTorch's wheel but with other bytes fails its
    hash check before anything is installed."""
    from addon.core import native

    wheels = tmp_path / "wheels"
    wheels.mkdir()
    fake = wheels / f"torch-2.15.0-{native.python_abi()}-{native.python_abi()}-manylinux_2_28_x86_64.whl"
    fake.write_bytes(b"PK\x05\x06" + b"\0" * 18)  # an empty zip
    target = tmp_path / "target"
    cmd = native.install_command(sys.executable, target, [str(fake)], wheel_dir=str(wheels))
    at = cmd.index("--progress-bar")  # "raw" is newer than this venv's pip; Blender's has it
    run = subprocess.run(cmd[:at] + cmd[at + 2:], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0 and "HASH" in run.stdout + run.stderr, run.stdout + run.stderr
    assert not any(p.name.startswith("torch") for p in target.iterdir())


def test_install_operator_runs_command_and_parses_progress(addon, online, tmp_path, monkeypatch):
    import bpy

    from addon import preferences

    marker = tmp_path / "ran"
    script = f"open({str(marker)!r}, 'w').write('ok'); print('Progress 5 of 10')"
    monkeypatch.setattr(preferences.SDFM_OT_install_torch, "command", [sys.executable, "-c", script])
    monkeypatch.setattr(preferences, "torch_target_dir", lambda prefs=None, create=True: str(tmp_path))
    assert bpy.ops.sdfm.install_torch() == {'FINISHED'}
    assert marker.read_text() == "ok"
    assert preferences.parse_progress("Progress 5 of 10") == (5, 10)
    assert preferences.parse_progress("Collecting torch") is None
    monkeypatch.setattr(preferences.SDFM_OT_install_torch, "command", [sys.executable, "-c", "raise SystemExit(3)"])
    assert call(bpy.ops.sdfm.install_torch) == {'CANCELLED'}


def test_native_status_found(addon):
    from addon.core import native

    ok, text = native.status()
    assert ok, text


def test_install_runs_in_background_process_with_progress(addon, online, monkeypatch, tmp_path):
    """The UI path (invoke + modal timer) with a stand-in for pip: its raw progress lines reach
    the window manager's progress bar and the status bar, and the operator finishes."""
    from addon import preferences

    op_cls = preferences.SDFM_OT_install_torch
    script = "import time\nfor i in range(1, 5):\n    print(f'Progress {i} of 4', flush=True); time.sleep(0.05)\nprint('Successfully installed torch-2.15.0')"
    monkeypatch.setattr(op_cls, "command", [sys.executable, "-c", script])
    monkeypatch.setattr(preferences, "torch_target_dir", lambda prefs=None, create=True: str(tmp_path))
    result, ctx, reports = drive_modal(op_cls, monkeypatch)
    assert result == {'FINISHED'}, reports
    updates = [p[1] for p in ctx.window_manager.progress if p[0] == "update"]
    assert updates and updates[-1] == 100.0
    assert ctx.window_manager.progress[-1] == ("end",)
    assert any(t and "torch==2.15.0" in t for t in ctx.workspace.texts) and ctx.workspace.texts[-1] is None
    assert reports and "installed" in reports[-1][1]
