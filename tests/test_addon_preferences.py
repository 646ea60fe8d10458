"""Preferences: what is found or missing, and the PyTorch install command line."""

import sys

from addon_helpers import call


def test_install_command_is_pinned_pip_into_target(addon, tmp_path):
    from addon.core import native

    cmd = native.install_command("/opt/blender/python/bin/python3.11", tmp_path)
    assert cmd[:4] == ["/opt/blender/python/bin/python3.11", "-m", "pip", "install"]
    assert cmd[-1] == "torch==2.15.0"
    assert cmd[cmd.index("--target") + 1] == str(tmp_path)
    assert cmd[cmd.index("--progress-bar") + 1] == "raw"


def test_install_operator_runs_command_and_parses_progress(addon, tmp_path, monkeypatch):
    import bpy

    from addon import preferences

    marker = tmp_path / "ran"
    script = f"open({str(marker)!r}, 'w').write('ok'); print('Progress 5 of 10')"
    monkeypatch.setattr(preferences.SDFM_OT_install_torch, "command", [sys.executable, "-c", script])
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
