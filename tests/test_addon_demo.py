"""Add Demo Face: synthesizes a tiny database, trains a small model, adds a face (background
mode runs it synchronously; the UI runs it in a worker thread with a progress bar)."""

import numpy as np
import pytest

from addon_helpers import mesh_co


def test_add_demo_face(addon, tmp_path):
    import bpy

    import sdfm

    if not hasattr(sdfm, "synth") and __import__("importlib").util.find_spec("sdfm.synth") is None:
        pytest.skip("sdfm.synth (the synth branch) is not built into this sdfm")
    scene = bpy.context.scene.sdfm
    scene.demo_subjects, scene.demo_vertices, scene.demo_epochs = 4, 600, 2
    bpy.ops.ed.undo_push(message="before")
    # As the UI calls it: bpy.ops' third positional argument pushes the operator's undo step.
    assert bpy.ops.sdfm.add_demo_face('EXEC_DEFAULT', True, out_dir=str(tmp_path)) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.name.startswith("Demo Face") and obj.sdfm.is_face
    assert (tmp_path / "demo.sdfm").exists()
    name = obj.name
    bpy.ops.ed.undo()  # main: Add Demo Face had no undo step (redo below found no face)
    assert name not in bpy.data.objects
    bpy.ops.ed.redo()
    obj = bpy.data.objects[name]
    before = mesh_co(obj).copy()
    obj.sdfm.weights[0].value = 1.0
    assert not np.allclose(mesh_co(obj), before)


def test_demo_face_ui_path_trains_in_worker_with_progress(addon, face_model_files, monkeypatch, tmp_path):
    """The UI path of Add Demo Face: the work runs in a thread, its progress callbacks reach the
    progress bar and status bar, and the face is added on the main thread at the end. The
    synthesizer is replaced by a copy of a tiny trained model here (it has its own tests)."""
    import shutil
    import threading

    import bpy

    from addon.core import demo
    from addon.ui.model.operators import SDFM_OT_add_demo_face
    from addon_helpers import drive_modal

    threads = []

    def fake_run(out_dir, subjects, vertices, seed, epochs, progress=None):
        threads.append(threading.current_thread() is not threading.main_thread())
        for i in range(1, 4):
            assert progress("train", i, 3, f"epoch {i}/3") is False
        path = str(tmp_path / ("demo" + __import__("os").path.splitext(face_model_files["main"])[1]))
        shutil.copy(face_model_files["main"], path)
        return path

    monkeypatch.setattr(demo, "run", fake_run)
    result, ctx, reports = drive_modal(SDFM_OT_add_demo_face, monkeypatch, {"out_dir": str(tmp_path)})
    assert result == {'FINISHED'}, reports
    assert threads == [True]
    assert [p for p in ctx.window_manager.progress if p[0] == "update"][-1] == ("update", 100.0)
    assert any(t and "epoch 3/3" in t for t in ctx.workspace.texts) and ctx.workspace.texts[-1] is None
    assert bpy.context.active_object.name.startswith("Demo Face")
