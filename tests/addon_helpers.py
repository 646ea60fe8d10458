"""Helpers shared by the add-on tests (tests/test_addon_*.py)."""

import numpy as np


def mesh_co(obj):
    n = len(obj.data.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(n, 3)


def add_face(bpy, path):
    bpy.context.scene.sdfm.model_path = path
    assert bpy.ops.sdfm.add_face() == {'FINISHED'}
    return bpy.context.active_object


def native_vertices(api, path, z, b):
    """What the native model decodes for (z, b), independently of the add-on."""
    m = api.load(path, device="cpu")
    return np.asarray(m.face(np.asarray(z, np.float32)).vertices(np.atleast_2d(np.asarray(b, np.float32))))


def weights(obj):
    return np.array([w.value for w in obj.sdfm.weights], dtype=np.float32)


def z_of(obj):
    return np.asarray(obj.sdfm["z_id"].to_list(), dtype=np.float32)


def call(op, **kwargs):
    """Runs operator `op`; headless Blender raises a RuntimeError for an ERROR report, which the
    UI shows as a message: return {'CANCELLED'} then, and the message via addon.ui.base."""
    try:
        return op(**kwargs)
    except RuntimeError as exc:
        from addon.ui import base
        assert base.last_error is not None and base.last_error[1] in str(exc)
        return {'CANCELLED'}
