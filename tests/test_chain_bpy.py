"""The whole chain inside headless Blender: mesh → foreach_get → numpy → Rust → libtorch →
numpy → foreach_set, with no per-vertex Python loops."""

import numpy as np


def test_blender_mesh_through_tch_and_back(empty_scene):
    import bpy

    import sdfm

    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32)
    mesh = bpy.context.active_object.data
    n = len(mesh.vertices)
    before = np.empty(n * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", before)
    before = before.reshape(n, 3)

    matrix = np.array([[0, -2, 0, 1], [2, 0, 0, 0], [0, 0, 2, -3], [0, 0, 0, 1]], dtype=np.float32)
    after = sdfm.affine_transform(before, matrix)
    assert after.dtype == np.float32 and after.shape == (n, 3) and after.flags["C_CONTIGUOUS"]

    mesh.vertices.foreach_set("co", after.ravel())
    mesh.update()
    check = np.empty(n * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", check)
    expected = before @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(check.reshape(n, 3), expected, atol=1e-5)
    assert not np.allclose(check.reshape(n, 3), before)
