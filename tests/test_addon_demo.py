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
    assert bpy.ops.sdfm.add_demo_face(out_dir=str(tmp_path)) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.name.startswith("Demo Face") and obj.sdfm.is_face
    assert (tmp_path / "demo.sdfm").exists()
    before = mesh_co(obj).copy()
    obj.sdfm.weights[0].value = 1.0
    assert not np.allclose(mesh_co(obj), before)
