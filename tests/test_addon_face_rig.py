"""The face plays like a face rig (issue 34, item 3), in headless Blender: the sliders grouped in
the Expression panel, and face poses as pose assets (save, apply, blend; keyed, undoable, saved
in the .blend). The Live Link Face capture with no map: tests/test_addon_live_link.py."""

import numpy as np
import pytest

from addon_helpers import add_face, call, weights
from test_addon_panels import Layout


def test_expression_panel_draws_the_sliders_in_their_groups(addon, face_model_files):
    import bpy

    from addon.ui.expression.panel import SDFM_PT_expression, SDFM_PT_face_poses

    obj = add_face(bpy, face_model_files["main"])  # jaw_open, smile, brow_raise, blink
    log = []
    SDFM_PT_expression.draw(type("P", (), {"layout": Layout(log)})(), bpy.context)
    panels = [name for kind, name in log if kind == "panel"]
    assert panels == ["sdfm_expression_brows", "sdfm_expression_eyes", "sdfm_expression_jaw",
                      "sdfm_expression_mouth", "sdfm_expression_all"]
    labels = [text for kind, text in log if kind == "label"]
    assert labels[:4] == ["Brows (1)", "Eyes (1)", "Jaw (1)", "Mouth (1)"]
    assert ("list", "SDFM_UL_weights") in log and sum(1 for k, n in log if (k, n) == ("prop", "value")) == len(obj.sdfm.weights)
    assert bpy.ops.sdfm.save_face_pose(name="Grin") == {'FINISHED'}
    log = []
    assert SDFM_PT_face_poses.is_registered
    SDFM_PT_face_poses.draw(type("P", (), {"layout": Layout(log)})(), bpy.context)
    assert ("label", "Grin") in log and ("operator", "sdfm.blend_face_pose") in log


def test_face_pose_assets_save_apply_blend_key_undo_and_reload(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import poses, state

    obj = add_face(bpy, face_model_files["main"])
    name = obj.name  # references to the object do not survive undo and reloading
    scene = bpy.context.scene
    pose = np.array([0.8, 0.3, 0.0, 0.6], np.float32)
    obj.sdfm.weights.foreach_set("value", pose)
    assert bpy.ops.sdfm.save_face_pose(name="Shout") == {'FINISHED'}
    action = bpy.data.actions["Shout"]
    assert action.asset_data is not None and poses.TAG in [t.name for t in action.asset_data.tags]
    assert poses.values_of(action) == pytest.approx(dict(zip([w.name for w in obj.sdfm.weights], pose.tolist())))
    assert obj.animation_data is None or obj.animation_data.action is None  # the face's own animation is untouched

    other = np.array([0.0, 1.0, 0.4, 0.2], np.float32)
    obj.sdfm.weights.foreach_set("value", other)
    assert bpy.ops.sdfm.apply_face_pose(pose="Shout") == {'FINISHED'}
    np.testing.assert_allclose(weights(obj), pose, atol=1e-6)
    obj.sdfm.weights.foreach_set("value", other)
    assert bpy.ops.sdfm.blend_face_pose(pose="Shout") == {'FINISHED'}  # factor 0.5 by default
    np.testing.assert_allclose(weights(obj), (pose + other) / 2, atol=1e-6)

    # Keyed at the current frame where auto-keying is on, as the pose library keys bones.
    scene.tool_settings.use_keyframe_insert_auto = True
    scene.frame_set(7)
    obj.sdfm.weights.foreach_set("value", other)
    assert bpy.ops.sdfm.apply_face_pose(pose="Shout", factor=0.25) == {'FINISHED'}
    scene.frame_set(1)
    scene.frame_set(7)
    np.testing.assert_allclose(weights(obj), other + 0.25 * (pose - other), atol=1e-6)
    scene.tool_settings.use_keyframe_insert_auto = False

    # Undoable as the UI runs it (the third positional argument pushes the undo step).
    obj.sdfm.weights.foreach_set("value", other)
    bpy.ops.ed.undo_push(message="before the pose")
    assert bpy.ops.sdfm.apply_face_pose('EXEC_DEFAULT', True, pose="Shout") == {'FINISHED'}
    bpy.ops.ed.undo()
    obj = bpy.data.objects[name]
    np.testing.assert_allclose(weights(obj), other, atol=1e-6)

    # Saved in the .blend (a marked asset keeps itself) and usable after reloading.
    path = str(tmp_path / "poses.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects[name]
    bpy.context.view_layer.objects.active = obj
    assert bpy.data.actions["Shout"].asset_data is not None
    assert [a.name for a in poses.poses_in_file()] == ["Shout"]
    assert bpy.ops.sdfm.apply_face_pose(pose="Shout") == {'FINISHED'}
    np.testing.assert_allclose(weights(obj), pose, atol=1e-6)

    # A pose names sliders the face may lack: applied where it can, the rest named once.
    assert bpy.ops.sdfm.reset_expression() == {'FINISHED'}
    curves = poses.action_first_curves(bpy.data.actions["Shout"])
    curves.new(poses.slider_path("grin"), index=0).keyframe_points.insert(1, 1.0)
    assert bpy.ops.sdfm.apply_face_pose(pose="Shout") == {'FINISHED'}
    assert [w for w in state.reports.warnings if "grin" in w] == ["pose Shout: the face has no slider grin"]
    np.testing.assert_allclose(weights(obj), pose, atol=1e-6)
    # An action that keys no slider is refused by name.
    bpy.data.actions.new("Walk")
    assert call(bpy.ops.sdfm.apply_face_pose, pose="Walk") == {'CANCELLED'}
    assert "'Walk' is not a face pose" in state.reports.operator_error[1]


def test_face_poses_come_from_the_asset_browsers_active_asset(addon, face_model_files):
    import bpy

    from addon.core import poses

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.weights.foreach_set("value", np.array([0.1, 0.2, 0.3, 0.4], np.float32))
    action = poses.save(obj, "Hmm", 1)
    asset = type("Asset", (), {"local_id": action, "id_type": 'ACTION', "name": "Hmm"})()
    values, name = poses.from_context(type("Context", (), {"asset": asset})())
    assert name == "Hmm" and values == pytest.approx({w.name: w.value for w in obj.sdfm.weights})
    with pytest.raises(ValueError, match="Asset Browser"):
        poses.from_context(type("Context", (), {"asset": None})())
    from addon.ui.expression.operators import VIEW3D_AST_sdfm_face_poses
    assert VIEW3D_AST_sdfm_face_poses.is_registered and VIEW3D_AST_sdfm_face_poses.poll(bpy.context)


def test_flipped_poses_mirror_left_and_right(addon):
    from addon.core import poses

    assert [poses.mirrored_name(n) for n in ("eyeBlink_L", "mouthSmileRight", "smile_left", "jawOpen", "brow.R")] == \
        ["eyeBlink_R", "mouthSmileLeft", "smile_right", "jawOpen", "brow.L"]
    assert poses.flipped({"eyeBlink_L": 1.0, "eyeBlink_R": 0.25, "jawOpen": 0.5}) == \
        {"eyeBlink_R": 1.0, "eyeBlink_L": 0.25, "jawOpen": 0.5}


def test_blend_face_pose_drags_from_the_ui_and_cancels_back(addon, face_model_files, monkeypatch):
    import types

    import bpy

    from addon.core import poses
    from addon.ui import base
    from addon.ui.expression.operators import SDFM_OT_blend_face_pose as op_cls
    from addon_helpers import WindowManager, Workspace

    obj = add_face(bpy, face_model_files["main"])
    pose = np.array([0.8, 0.3, 0.0, 0.6], np.float32)
    obj.sdfm.weights.foreach_set("value", pose)
    poses.save(obj, "Shout", 1)
    start = np.array([0.0, 1.0, 0.4, 0.2], np.float32)
    monkeypatch.setattr(base, "in_background", lambda: False)

    def stand_in():
        """An instance-like stand-in (headless Blender runs no modal operators) with a context
        whose workspace records the status line."""
        attrs = {}
        for klass in reversed(op_cls.__mro__):
            attrs.update({k: v for k, v in vars(klass).items() if not k.startswith("__") and not isinstance(v, tuple)})
        op = type("Op", (), attrs)()
        op.report = lambda level, msg: None
        op.pose, op.flipped, op.factor = "Shout", False, 0.5
        ctx = types.SimpleNamespace(window_manager=WindowManager(), workspace=Workspace(), scene=bpy.context.scene,
                                    active_object=obj)
        return op, ctx

    move = lambda x: types.SimpleNamespace(type='MOUSEMOVE', value='NOTHING', mouse_x=x)
    press = lambda kind: types.SimpleNamespace(type=kind, value='PRESS', mouse_x=0)
    for confirm, expected_factor in (('LEFTMOUSE', 0.75), ('ESC', None)):
        obj.sdfm.weights.foreach_set("value", start)
        op, ctx = stand_in()
        assert op_cls.invoke(op, ctx, move(500)) == {'RUNNING_MODAL'}
        np.testing.assert_allclose(weights(obj), start + 0.5 * (pose - start), atol=1e-6)  # starts at Factor
        assert op_cls.modal(op, ctx, move(500 + op_cls.DRAG_PIXELS // 4)) == {'RUNNING_MODAL'}
        np.testing.assert_allclose(weights(obj), start + 0.75 * (pose - start), atol=1e-6)
        assert "75%" in ctx.workspace.texts[-1]
        result = op_cls.modal(op, ctx, press(confirm))
        assert ctx.workspace.texts[-1] is None
        if expected_factor is None:
            assert result == {'CANCELLED'}
            np.testing.assert_allclose(weights(obj), start, atol=1e-6)
        else:
            assert result == {'FINISHED'} and op.factor == pytest.approx(expected_factor)
            np.testing.assert_allclose(weights(obj), start + 0.75 * (pose - start), atol=1e-6)
