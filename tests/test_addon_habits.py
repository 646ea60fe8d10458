"""Blender habits: undo on every operator that changes data, a .sdfm dropped onto the viewport
(FileHandler), progress and Esc-to-cancel on the add-on's USD export and bakes, and ARKit
captures (a Live Link Face CSV) keyed onto a face."""

import types

import numpy as np
import pytest

from addon_helpers import WindowManager, Workspace, add_face, call, mesh_co

# Operators that change no Blender data (they write files or preferences only).
NO_UNDO = {"sdfm.export_usd"}


def test_every_operator_that_changes_data_has_undo(addon):
    import bpy

    from addon import preferences

    ops = [c for c in addon.CLASSES if issubclass(c, bpy.types.Operator) and c not in preferences.CLASSES]
    missing = [c.bl_idname for c in ops if c.bl_idname not in NO_UNDO and 'UNDO' not in c.bl_options]
    assert not missing  # main: sdfm.load_model, use_model, add_demo_face, bake_point_cache, update_texture


def test_added_face_undoes_and_redoes(addon, face_model_files, tmp_path):
    import bpy

    bpy.ops.ed.undo_push(message="before")
    out = tmp_path / "face.pc2"
    obj = add_face(bpy, face_model_files["main"])
    bpy.ops.ed.undo_push(message="face")
    # Called as the UI calls it: the third positional argument asks bpy.ops to push the undo step.
    assert bpy.ops.sdfm.bake_point_cache('EXEC_DEFAULT', True, filepath=str(out), add_modifier=True) == {'FINISHED'}
    copy = f"{obj.name} (point cache)"
    assert copy in bpy.data.objects
    bpy.ops.ed.undo()
    assert copy not in bpy.data.objects  # main: the copy stays (no undo step of its own)
    bpy.ops.ed.redo()
    assert copy in bpy.data.objects


def test_dropped_sdfm_files_add_faces(addon, face_model_files):
    import bpy

    from addon.core import blender_compat, view
    from addon.core import state
    from addon.ui.face import operators

    if blender_compat.file_handler_base() is None:
        pytest.skip("this Blender has no FileHandler")
    handler = operators.SDFM_FH_face_model
    assert handler.is_registered and handler.bl_file_extensions == ".sdfm"
    assert handler.bl_import_operator == "sdfm.add_face_from_file"
    area = lambda kind: types.SimpleNamespace(area=types.SimpleNamespace(type=kind))  # noqa: E731
    assert handler.poll_drop(area('VIEW_3D')) and not handler.poll_drop(area('IMAGE_EDITOR'))
    # What Blender runs for a drop of two files: the import operator, invoked with them.
    main, other = face_model_files["main"], face_model_files["other"]
    import os
    folder = os.path.dirname(main)
    files = [{"name": os.path.basename(main)}, {"name": os.path.basename(other)}]
    assert bpy.ops.sdfm.add_face_from_file('INVOKE_DEFAULT', directory=folder, files=files) == {'FINISHED'}
    faces = view.faces()
    assert sorted(f.sdfm.model_path for f in faces) == sorted([main, other])
    assert call(bpy.ops.sdfm.add_face_from_file, filepath=face_model_files["corrupt"]) == {'CANCELLED'}


def _stand_in(op_cls, properties):
    """An instance-like stand-in of `op_cls` (headless Blender cannot run modal operators) and
    a context whose window manager records the progress calls."""
    import bpy

    attrs = {}
    for klass in reversed(op_cls.__mro__):
        attrs.update({k: v for k, v in vars(klass).items() if not k.startswith("__") and not isinstance(v, tuple)})
    op = type("Op", (), attrs)()
    op.reports = []
    op.report = lambda level, msg: op.reports.append((level, msg))
    for k, v in properties.items():
        setattr(op, k, v)
    ctx = types.SimpleNamespace(window_manager=WindowManager(), workspace=Workspace(), window=None,
                                scene=bpy.context.scene, view_layer=bpy.context.view_layer,
                                collection=bpy.context.collection, active_object=bpy.context.active_object)
    return op, ctx


def _animate(bpy, obj, frames=10):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    w = obj.sdfm.weights[0]
    w.value = 0.0
    w.keyframe_insert("value", frame=1)
    w.value = 1.0
    w.keyframe_insert("value", frame=frames)
    scene.frame_set(3)


@pytest.mark.parametrize("op_name", ["SDFM_OT_export_usd", "SDFM_OT_bake_point_cache", "SDFM_OT_bake_shape_keys"])
def test_long_operators_show_progress_and_stop_on_esc(addon, face_model_files, tmp_path, op_name):
    import bpy

    from addon.core import face
    from addon.core import state
    from addon.ui.bake import operators as bake_ops
    from addon.core import state
    from addon.ui.export import operators as export_ops

    op_cls = getattr(bake_ops, op_name, None) or getattr(export_ops, op_name)
    obj = add_face(bpy, face_model_files["main"])
    _animate(bpy, obj)
    scene = bpy.context.scene
    out = tmp_path / ("face.usda" if "usd" in op_name else "face.pc2")
    props = {"filepath": str(out), "blendshapes": False, "texture": False, "add_modifier": False}
    timer, esc = types.SimpleNamespace(type='TIMER'), types.SimpleNamespace(type='ESC')

    op, ctx = _stand_in(op_cls, props)
    assert op_cls.start(op, ctx) == {'RUNNING_MODAL'}
    assert op_cls.modal(op, ctx, timer) == {'RUNNING_MODAL'}
    assert op_cls.modal(op, ctx, esc) == {'CANCELLED'}
    assert not out.exists() and f"{obj.name} (shape keys)" not in bpy.data.objects
    assert scene.frame_current == 3 and state.faces.suspended == 0
    assert ctx.window_manager.progress[0] == ("begin", 0, 10) and ctx.window_manager.progress[-1] == ("end",)
    assert any("Esc cancels" in t for t in ctx.workspace.texts if t) and ctx.workspace.texts[-1] is None

    op, ctx = _stand_in(op_cls, props)
    assert op_cls.start(op, ctx) == {'RUNNING_MODAL'}
    result = None
    for _ in range(10):
        result = op_cls.modal(op, ctx, timer)
        if result != {'RUNNING_MODAL'}:
            break
    assert result == {'FINISHED'}, op.reports
    updates = [p[1] for p in ctx.window_manager.progress if p[0] == "update"]
    assert updates == sorted(updates) and updates[-1] == 10 and len(updates) > 1
    assert scene.frame_current == 3 and state.faces.suspended == 0
    assert out.exists() or f"{obj.name} (shape keys)" in bpy.data.objects


# --- ARKit captures ------------------------------------------------------------------------------

ARKIT = ["eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
         "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
         "eyeSquintRight", "eyeWideRight", "jawForward", "jawLeft", "jawRight", "jawOpen", "mouthClose", "mouthFunnel",
         "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
         "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
         "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
         "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft",
         "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff", "cheekSquintLeft",
         "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut"]
EXTRA = ["HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw",
         "RightEyePitch", "RightEyeRoll"]


def write_live_link_face_csv(path, seconds=1.0, rate=60):
    """Live Link Face's layout: Timecode (HH:MM:SS:FF.fff at 60 fps), BlendShapeCount, the 52
    shapes capitalised, then head and eye rotations. jawOpen ramps 0 → 1 over the take."""
    header = ["Timecode", "BlendShapeCount"] + [n[0].upper() + n[1:] for n in ARKIT] + EXTRA
    lines = [",".join(header)]
    n = int(seconds * rate) + 1
    for i in range(n):
        t = 3600 * 14 + 60 * 5 + 7 + i / rate  # 14:05:07 plus i frames
        tc = f"{int(t // 3600):02d}:{int(t // 60 % 60):02d}:{int(t % 60):02d}:{(t % 1) * rate:06.3f}"
        shapes = {name: 0.0 for name in ARKIT}
        shapes["jawOpen"] = i / (n - 1)
        shapes["mouthSmileLeft"] = 0.5
        lines.append(",".join([tc, "61"] + [f"{shapes[a]:.6f}" for a in ARKIT] + ["0.01"] * len(EXTRA)))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_live_link_face_csv_keys_the_face_at_the_scene_rate(addon, face_model_files, tmp_path):
    import bpy

    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start = 1
    capture = write_live_link_face_csv(tmp_path / "MySlate_1_iPhone.csv")
    names = tmp_path / "names.csv"  # the test model's expressions are not ARKit's names
    names.write_text("arkit,expression\njawOpen,jaw_open\nmouthSmileLeft,smile\n")
    assert bpy.ops.sdfm.import_arkit(filepath=str(capture), map_path=str(names)) == {'FINISHED'}
    ignored = [w for w in state.reports.warnings if "columns ignored" in w]
    assert len(ignored) == 1 and "HeadYaw" in ignored[0] and "BlendShapeCount" in ignored[0] and "eyeBlinkLeft" in ignored[0]
    jaw = obj.sdfm.weights["jaw_open"]
    for frame, expected in ((1, 0.0), (13, 0.5), (25, 1.0)):  # 1 s at 60 fps → frames 1..25 at 24 fps
        scene.frame_set(frame)
        assert abs(jaw.value - expected) < 1e-3, (frame, jaw.value)
        assert abs(obj.sdfm.weights["smile"].value - 0.5) < 1e-4
    np.testing.assert_allclose(mesh_co(obj)[:1], mesh_co(obj)[:1])  # decodes without error
    assert call(bpy.ops.sdfm.import_arkit, filepath=str(capture)) == {'CANCELLED'}  # no name matches
    assert "name map" in state.reports.operator_error[1]


def test_sdfm_retarget_arkit_cli(face_model_files, tmp_path):
    from conftest import run_sdfm

    import sdfm.dataset

    capture = write_live_link_face_csv(tmp_path / "take.csv", seconds=0.5)
    names = tmp_path / "names.csv"
    names.write_text("jawOpen,jaw_open\n")
    neutral = tmp_path / "neutral.obj"
    m = face_model_files["api"].load(face_model_files["main"])
    v = np.asarray(m.face(np.asarray(m.mean_identity(), np.float32)).vertices(np.zeros((1, len(m.expressions)), np.float32)))[0]
    tris = np.asarray(m.triangles)
    neutral.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris))
    out = tmp_path / "out"
    r = run_sdfm("retarget", face_model_files["main"], "--target-neutral", neutral, "--arkit", capture,
                 "--arkit-map", names, "--fps", "24", "--out", out, "--device", "cpu")
    assert r.returncode == 0, r.stderr
    assert "columns ignored" in r.stderr and r.stderr.count("columns ignored") == 1
    perf = sdfm.apps.read_performance(out / "performance.csv") if hasattr(sdfm, "apps") else None
    if perf is None:
        import sdfm.apps
        perf = sdfm.apps.read_performance(out / "performance.csv")
    jaw = list(perf["expressions"]).index("jaw_open")
    assert list(perf["frames"]) == list(range(13))
    np.testing.assert_allclose(np.asarray(perf["weights"])[:, jaw], np.arange(13) / 12, atol=1e-4)
    # usage errors exit 2, failed runs 1
    assert run_sdfm("retarget", face_model_files["main"], "--arkit", capture).returncode == 2
    bad = run_sdfm("retarget", face_model_files["main"], "--target-neutral", neutral, "--arkit", tmp_path / "missing.csv",
                   "--out", out, "--device", "cpu")
    assert bad.returncode == 1 and "missing.csv" in bad.stderr
