"""The face's status follows what a script sets (issue 37): after `z_id` is set to a wrong
length and then back to a valid code, or a slider is set from Python, the status is re-evaluated
and the mesh re-decoded; it no longer keeps saying the identity code is wrong."""

import numpy as np

from addon_helpers import add_face, mesh_co


def test_setting_a_good_code_back_from_python_clears_the_status(addon, face_model_files):
    import bpy

    from addon.core import view

    obj = add_face(bpy, face_model_files["main"])
    good = list(obj.sdfm["z_id"].to_list())
    shape = mesh_co(obj).copy()
    scene = bpy.context.scene

    def next_frame():  # what runs the handlers after a script's change (an ID property fires none)
        scene.frame_set(scene.frame_current + 1)

    for bad, says in (([1.0, 2.0], "has 2 values"), ([float("nan")] * len(good), "not finite")):
        obj.sdfm["z_id"] = bad
        next_frame()
        assert view.status(obj)[0] == 'ERROR' and says in view.status(obj)[1], view.status(obj)
        obj.sdfm["z_id"] = good  # the very code the mesh was last decoded from
        next_frame()
        assert view.status(obj) == ('INFO', ""), view.status(obj)
        np.testing.assert_allclose(mesh_co(obj), shape, atol=1e-6)
    # A slider set from Python re-evaluates at once (its update callback).
    obj.sdfm["z_id"] = [1.0, 2.0]
    next_frame()
    obj.sdfm["z_id"] = good
    obj.sdfm.weights[0].value = 0.5
    assert view.status(obj) == ('INFO', ""), view.status(obj)
    assert not np.allclose(mesh_co(obj), shape, atol=1e-4)
