"""The Apps panel (issue #9 via #8): retargeting a performance file, a mesh sequence and another
face's animation onto a face's sliders; editing a slider's animation over a range; landmark
capture from a file and from Movie Clip tracking markers; Adopt Expressions (issue #12)."""

import os

import numpy as np
import pytest

from addon_helpers import WindowManager, add_face, call, mesh_co, native_vertices, z_of
from addon_models import landmark_vertices, project


def _curve(obj, name):
    from addon.core import animation
    i = [w.name for w in obj.sdfm.weights].index(name)
    return animation.weight_fcurve(obj, i)


def _values(fc, frames):
    return np.array([fc.evaluate(float(f)) for f in frames])


@pytest.fixture
def progress(monkeypatch):
    """Records the window manager's progress calls the operators make."""
    from addon.ui import base
    from addon.core import state
    wm = WindowManager()
    monkeypatch.setattr(base, "window_manager", lambda context: wm)
    return wm.progress


def _assert_progress(calls):
    assert calls[0][0] == "begin" and calls[-1] == ("end",), calls
    assert any(c[0] == "update" for c in calls), calls


def test_apps_panel_sits_under_the_face_panel(addon):
    import bpy
    assert bpy.types.SDFM_PT_apps.bl_parent_id == "SDFM_PT_face"
    for op in ("retarget_performance", "retarget_mesh_sequence", "retarget_from_face", "edit_expression",
               "capture_landmark_file", "capture_clip", "adopt_expressions"):
        assert hasattr(bpy.ops.sdfm, op)


def test_retarget_performance_file_keys_sliders_with_offset(addon, face_model_files, tmp_path, progress):
    import bpy
    import sdfm.apps

    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    assert bpy.ops.sdfm.random_identity(next_seed=True) == {'FINISHED'}
    z = z_of(obj).copy()
    names = ["blink", "smile", "grin", "jaw_open"]  # another order, one unknown column
    w = np.array([[0.0, 0.2, 0.5, 1.0], [0.5, 0.8, 0.1, 0.0], [1.0, 2.5, 0.0, 0.3]], np.float32)
    perf = tmp_path / "take.json"  # JSON carries the fps
    sdfm.apps.write_performance(perf, w, names, frames=[0, 1, 2], fps=30)
    assert bpy.ops.sdfm.retarget_performance(filepath=str(perf), frame_offset=10) == {'FINISHED'}
    _assert_progress(progress)
    assert any("grin" in m for m in state.reports.warnings) and any("brow_raise" in m for m in state.reports.warnings)
    assert any("30 fps" in m for m in state.reports.warnings)
    for col, name in enumerate(names):
        if name != "grin":
            np.testing.assert_allclose(_values(_curve(obj, name), [10, 11, 12]), np.clip(w[:, col], -1, 2), atol=1e-6)
    assert _curve(obj, "brow_raise") is None
    np.testing.assert_array_equal(z_of(obj), z)  # the face keeps its identity
    bpy.context.scene.frame_set(11)
    b = np.array([w.value for w in obj.sdfm.weights], np.float32)
    np.testing.assert_allclose(b, [0.0, 0.8, 0.0, 0.5], atol=1e-6)  # jaw_open, smile, brow_raise, blink
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"], z, b)[0], atol=1e-5)


def test_retarget_performance_file_errors_name_the_file(addon, face_model_files, tmp_path):
    import bpy

    from addon.ui import base
    from addon.core import state

    add_face(bpy, face_model_files["main"])
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,smile\n0,zero\n")
    assert call(bpy.ops.sdfm.retarget_performance, filepath=str(bad)) == {'CANCELLED'}
    assert "bad.csv" in state.reports.operator_error[1] and "line 2" in state.reports.operator_error[1]


def _write_obj(path, vertices, tris):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in tris]
    path.write_text("\n".join(lines) + "\n")


def test_retarget_mesh_sequence_fits_source_actor_and_keeps_target_identity(addon, face_model_files, tmp_path, progress):
    import bpy
    import sdfm.apps
    import sdfm.dataset

    from addon.ui import base
    from addon.core import state

    api, path = face_model_files["api"], face_model_files["main"]
    m = api.load(path, device="cpu")
    source_z = m.sample_identity(7)
    truth = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0, 0.8, 0, 0.3], [0, 0, 1, 0], [0.2, 0.2, 0.2, 0.2]], np.float32)
    meshes = native_vertices(api, path, source_z, truth)
    folder = tmp_path / "take"
    folder.mkdir()
    tris = np.asarray(m.triangles)
    for k, verts in enumerate(meshes):  # frame_10 after frame_9: natural order
        _write_obj(folder / f"frame_{k + 8}.obj", verts, tris)
    v = len(meshes[0]) - 3  # a frame not in correspondence, before them
    _write_obj(folder / "frame_7.obj", meshes[0][:v], tris[(tris < v).all(1)])
    neutral = tmp_path / "neutral.obj"
    _write_obj(neutral, meshes[0], tris)

    obj = add_face(bpy, path)
    z = z_of(obj).copy()
    assert bpy.ops.sdfm.retarget_mesh_sequence(directory=str(folder), neutral_path=str(neutral), frame_offset=1) == {'FINISHED'}
    _assert_progress(progress)
    assert any("frame 1 (frame_7.obj)" in w and f"{v} vertices" in w for w in state.reports.warnings), state.reports.warnings
    files = sorted(folder.iterdir(), key=lambda p: int(p.stem.split("_")[1]))
    read = [sdfm.dataset.read_mesh(f)["vertices"] for f in files]
    fitted = sdfm.apps.fit(path, read, neutral=sdfm.dataset.read_mesh(neutral)["vertices"], device="cpu")["weights"]
    for i, w in enumerate(obj.sdfm.weights):
        got = _values(_curve(obj, w.name), range(1, 7))
        np.testing.assert_allclose(got, np.clip(fitted[:, i], -1, 2), atol=1e-5)
    got = np.stack([_values(_curve(obj, w.name), range(2, 7)) for w in obj.sdfm.weights], 1)
    assert np.argmax(got[1]) == 0 and np.argmax(got[3]) == 2, got  # the one-hot frames are found
    np.testing.assert_array_equal(z_of(obj), z)
    bpy.context.scene.frame_set(5)  # the target performs the source's fitted weights
    np.testing.assert_allclose(mesh_co(obj), native_vertices(api, path, z, got[3])[0], atol=1e-5)


def test_retarget_mesh_sequence_fits_onto_the_actors_scanned_expressions(addon, face_model_files, tmp_path):
    import bpy
    import sdfm.apps
    import sdfm.dataset

    from addon.core import state

    api, path = face_model_files["api"], face_model_files["main"]
    m = api.load(path, device="cpu")
    source_z = m.sample_identity(7)
    names = list(m.expressions)
    tris = np.asarray(m.triangles)
    # The actor's scans: its neutral and each expression, the first one exaggerated (a scan the
    # model's own shape of that identity does not match).
    scans = tmp_path / "scans"
    scans.mkdir()
    onehot = np.eye(len(names), dtype=np.float32)
    onehot[0, 0] = 1.6
    for name, verts in zip(["neutral"] + names, native_vertices(api, path, source_z, np.vstack([np.zeros((1, len(names)), np.float32), onehot]))):
        _write_obj(scans / f"{name}.obj", verts, tris)
    folder = tmp_path / "take"
    folder.mkdir()
    for k, verts in enumerate(native_vertices(api, path, source_z, np.array([[0.8, 0, 0, 0], [0, 0.5, 0.5, 0]], np.float32))):
        _write_obj(folder / f"frame_{k}.obj", verts, tris)
    obj = add_face(bpy, path)
    assert bpy.ops.sdfm.retarget_mesh_sequence(directory=str(folder), actor_expressions_path=str(scans), frame_offset=1) == {'FINISHED'}
    assert any("scanned expressions" in w for w in state.reports.warnings), state.reports.warnings
    read = [sdfm.dataset.read_mesh(folder / f"frame_{k}.obj")["vertices"] for k in range(2)]
    expected = sdfm.apps.fit(path, read, actor_expressions=scans, retarget=True, device="cpu")
    got = np.stack([_values(_curve(obj, w.name), range(1, 3)) for w in obj.sdfm.weights], 1)
    np.testing.assert_allclose(got, expected["weights"], atol=1e-5)
    # Onto the exaggerated scan, the first frame's weight of it is about 0.8 / 1.6.
    linear = expected["linear_weights"]
    assert abs(linear[0, 0] - 0.5) < 0.1, linear
    # A folder with a mesh named after no expression is refused, naming the file.
    _write_obj(scans / "grin.obj", read[0], tris)
    assert call(bpy.ops.sdfm.retarget_mesh_sequence, directory=str(folder), actor_expressions_path=str(scans)) == {'CANCELLED'}
    assert "grin.obj" in state.reports.operator_error[1], state.reports.operator_error


def test_retarget_from_another_face_copies_slider_animation(addon, face_model_files):
    import bpy

    a = add_face(bpy, face_model_files["main"])
    for f, v in ((1, 0.0), (10, 1.0), (20, 0.3)):
        a.sdfm.weights["smile"].value = v
        a.sdfm.weights["smile"].keyframe_insert("value", frame=f)
    a.sdfm.weights["blink"].value = 0.7
    a.sdfm.weights["blink"].keyframe_insert("value", frame=5)
    a.sdfm.weights["jaw_open"].value = 0.4  # not animated: its value is copied
    b = add_face(bpy, face_model_files["main"])
    assert bpy.ops.sdfm.random_identity(next_seed=True) == {'FINISHED'}
    zb = z_of(b).copy()
    assert bpy.ops.sdfm.retarget_from_face(source=a.name, frame_offset=5) == {'FINISHED'}
    t = np.linspace(-3, 30, 200)
    for name in ("smile", "blink"):
        np.testing.assert_allclose(_values(_curve(b, name), t + 5), _values(_curve(a, name), t), atol=1e-6)
    assert b.sdfm.weights["jaw_open"].value == pytest.approx(0.4)
    np.testing.assert_array_equal(z_of(b), zb)
    assert not np.allclose(z_of(a), zb)


def _key_sparse(obj, name, keys):
    w = obj.sdfm.weights[name]
    for f, v in keys:
        w.value = v
        w.keyframe_insert("value", frame=f)


def test_edit_expression_changes_only_the_range_and_is_continuous(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    _key_sparse(obj, "smile", [(1, 0.0), (30, 0.9), (100, 1.8), (130, 0.2)])  # Bezier, sparse
    fc = _curve(obj, "smile")
    outside = np.concatenate([np.linspace(-5, 40, 451), np.linspace(80, 140, 601)])
    before_out = _values(fc, outside)
    before_in = _values(fc, range(40, 81))
    assert bpy.ops.sdfm.edit_expression(expression="smile", mode='ADD', amount=0.5, frame_start=40, frame_end=80, ease=8) == {'FINISHED'}
    fc = _curve(obj, "smile")
    np.testing.assert_allclose(_values(fc, outside), before_out, atol=2e-5)  # subframes too
    after = _values(fc, range(40, 81))
    np.testing.assert_allclose(after[8:-8], np.minimum(before_in[8:-8] + 0.5, 2.0), atol=1e-5)
    assert np.all(after <= 2.0 + 1e-6) and np.any(before_in + 0.5 > 2.0)  # clamped to the hard range
    delta = after - before_in  # the edit, frame by frame: 0 at both edges, ramping smoothly
    assert delta[0] == pytest.approx(0, abs=1e-6) and delta[-1] == pytest.approx(0, abs=1e-6)
    assert np.max(np.abs(np.diff(delta))) <= 1.5 * 0.5 / 8 + 1e-5, delta
    # Scale on a slider without animation: the edit becomes its first animation.
    obj.sdfm.weights["blink"].value = 0.6
    assert bpy.ops.sdfm.edit_expression(expression="blink", mode='SCALE', amount=0.5, frame_start=10, frame_end=30, ease=4) == {'FINISHED'}
    blink = _curve(obj, "blink")
    np.testing.assert_allclose(_values(blink, [0, 5, 10, 30, 31, 60]), 0.6, atol=1e-6)
    assert _values(blink, [20])[0] == pytest.approx(0.3, abs=1e-6)
    bpy.context.scene.frame_set(20)
    assert obj.sdfm.weights["blink"].value == pytest.approx(0.3, abs=1e-6)


def test_edit_expression_rejects_unknown_slider_and_empty_range(addon, face_model_files):
    import bpy

    from addon.ui import base
    from addon.core import state

    add_face(bpy, face_model_files["main"])
    assert call(bpy.ops.sdfm.edit_expression, expression="grin", amount=0.5) == {'CANCELLED'}
    assert "grin" in state.reports.operator_error[1]
    assert call(bpy.ops.sdfm.edit_expression, expression="smile", frame_start=20, frame_end=20) == {'CANCELLED'}
    assert "20..20" in state.reports.operator_error[1]


# --- landmark capture -------------------------------------------------------------------------

ONE_HOT = np.eye(4, dtype=np.float32)


@pytest.fixture(scope="module")
def landmark_net(face_model_files):
    """The main model's landmark network, trained on its dataset's projected landmarks into the
    model's companion file (the capture operators' default)."""
    import sdfm.apps
    from addon_helpers import one_torch_thread

    with one_torch_thread():
        net = sdfm.apps.landmark_companion(face_model_files["main"])
        sdfm.apps.train_landmarks(face_model_files["main_dataset"], face_model_files["main"], out=net,
                                  network={"hidden": 64, "layers": 2}, training={"epochs": 80, "batch_size": 16},
                                  device="cpu")
    yield net
    os.remove(net)


def _face_landmarks(face_model_files, obj, weights):
    """The landmarks (frames, 68, 2) of the face's own identity performing `weights`."""
    from addon.core import registry
    verts = native_vertices(face_model_files["api"], face_model_files["main"], z_of(obj), weights)
    side = int(round(np.sqrt(registry.get(obj.sdfm.model_path).vertex_count)))
    lv = landmark_vertices(side)
    return np.stack([project(v, lv) for v in verts])


def _keyed(obj, frames):
    return np.stack([_values(_curve(obj, w.name), frames) for w in obj.sdfm.weights], 1)


def test_capture_landmark_file_keys_the_native_capture(addon, face_model_files, landmark_net, tmp_path, progress):
    import bpy
    import sdfm.apps

    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    lm = _face_landmarks(face_model_files, obj, ONE_HOT)
    lm[2, 36] = np.nan  # a lost point on file frame 7
    path = tmp_path / "take.csv"
    header = "frame," + ",".join(f"x{i},y{i}" for i in range(68))
    rows = [",".join([str(f)] + ["" if np.isnan(x) else f"{x:.4f}" for x in p.ravel()]) for f, p in zip(range(5, 9), lm)]
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    assert bpy.ops.sdfm.capture_landmark_file(filepath=str(path), frame_offset=10) == {'FINISHED'}
    _assert_progress(progress)
    assert any("frame 7" in w and "36" in w for w in state.reports.warnings), state.reports.warnings
    read = sdfm.apps.read_landmarks(path)
    direct = sdfm.apps.capture(face_model_files["main"], read["landmarks"], z_of(obj), landmark_model=landmark_net, device="cpu")
    np.testing.assert_allclose(_keyed(obj, range(15, 19)), np.clip(direct["weights"], -1, 2), atol=1e-5)
    got = _keyed(obj, range(15, 19))
    # the tiny network recovers the one-hot expressions from their own landmarks
    assert (np.argmax(got, axis=1) == np.arange(4)).sum() >= 3, got


def _write_image_sequence(bpy, folder, frames, size=(64, 48)):
    """A tiny PNG sequence (the clip needs real frames for its size)."""
    folder.mkdir()
    img = bpy.data.images.new("frame", *size)
    for f in range(1, frames + 1):
        img.pixels.foreach_set(np.full(size[0] * size[1] * 4, f / frames, np.float32))
        img.filepath_raw = str(folder / f"frame_{f:04d}.png")
        img.file_format = 'PNG'
        img.save()
    bpy.data.images.remove(img)
    return str(folder / "frame_0001.png")


def test_capture_movie_clip_tracks_with_lost_markers(addon, face_model_files, landmark_net, tmp_path, progress):
    import bpy
    import sdfm.apps

    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    lm = _face_landmarks(face_model_files, obj, ONE_HOT)
    w, h = 640, 480
    clip_file = _write_image_sequence(bpy, tmp_path / "clip", 4, size=(w, h))
    clip = bpy.data.movieclips.load(clip_file)
    assert tuple(clip.size) == (w, h) and clip.frame_duration == 4
    tracks = clip.tracking.tracks
    order = np.random.default_rng(0).permutation(68)  # created out of order: the names decide
    for k in order:
        track = tracks.new(name=f"lm_{k:02d}", frame=1)
        for f in range(1, 5):
            if f == 3 and k == 40:
                continue  # no marker: lost on frame 3
            x, y = lm[f - 1, k]
            marker = track.markers.find_frame(f) if f == 1 else track.markers.insert_frame(f, co=(x / w, 1 - y / h))
            marker.co = (x / w, 1 - y / h)
            marker.mute = bool(f == 2 and k == 36)  # disabled on frame 2
    clip.frame_start = 11  # the clip plays from scene frame 11: its frame 1 is keyed there
    assert bpy.ops.sdfm.capture_clip(clip=clip.name) == {'FINISHED'}
    _assert_progress(progress)
    assert any("frame 12" in m and "36" in m for m in state.reports.warnings), state.reports.warnings
    assert any("frame 13" in m and "40" in m for m in state.reports.warnings), state.reports.warnings
    assert len(state.reports.warnings) == 2, state.reports.warnings  # one per frame, naming the clip's markers
    assert len(state.reports.warnings) == 2, state.reports.warnings  # one per frame, naming the clip's markers
    expected = lm.copy()
    expected[1, 36] = np.nan
    expected[2, 40] = np.nan
    direct = sdfm.apps.capture(face_model_files["main"], expected, z_of(obj), landmark_model=landmark_net, device="cpu")
    np.testing.assert_allclose(_keyed(obj, range(11, 15)), np.clip(direct["weights"], -1, 2), atol=1e-4)


def test_clip_tracks_are_ordered_by_their_numbers_or_their_order():
    import types

    from addon.core import apps

    named = [types.SimpleNamespace(name=f"ibug_{k}") for k in reversed(range(68))]
    ordered, how = apps.ordered_tracks(named)
    assert [t.name for t in ordered] == [f"ibug_{k}" for k in range(68)] and "names" in how
    default = [types.SimpleNamespace(name="Track" + (f".{k:03d}" if k else "")) for k in range(68)]
    ordered, how = apps.ordered_tracks(default)  # Blender's own names: Track, Track.001, …
    assert ordered == default and "list order" in how
    with pytest.raises(ValueError, match="69 tracks"):
        apps.ordered_tracks(default + [types.SimpleNamespace(name="extra")])


def test_capture_without_landmark_network_or_with_wrong_tracks_says_why(addon, face_model_files, tmp_path):
    import bpy

    from addon.ui import base
    from addon.core import state

    add_face(bpy, face_model_files["main"])
    clip = bpy.data.movieclips.load(_write_image_sequence(bpy, tmp_path / "clip", 2))
    for k in range(5):
        clip.tracking.tracks.new(name=f"Track.{k}", frame=1)
    assert call(bpy.ops.sdfm.capture_clip, clip=clip.name) == {'CANCELLED'}
    assert "5 tracks" in state.reports.operator_error[1] and "68" in state.reports.operator_error[1]
    path = tmp_path / "lm.json"
    path.write_text('{"landmarks": [' + ",".join(["[" + ",".join(["[1, 2]"] * 68) + "]"]) + "]}")
    missing = str(tmp_path / "nowhere.safetensors")
    assert call(bpy.ops.sdfm.capture_landmark_file, filepath=str(path), landmark_model=missing) == {'CANCELLED'}
    assert "nowhere.safetensors" in state.reports.operator_error[1]


# --- adopt expressions ------------------------------------------------------------------------

def test_adopt_expressions_maps_sliders_by_name_keeping_animation(addon, face_model_files):
    import bpy

    from addon.core import view
    from addon.core import state
    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])  # model: jaw_open, smile, brow_raise, blink
    props = obj.sdfm
    props.weights.clear()
    for name in ("smile", "jaw_open", "grin", "blink"):  # an older list: reordered, one renamed
        props.weights.add().name = name
    _key_sparse(obj, "smile", [(1, 0.0), (12, 0.9)])
    _key_sparse(obj, "grin", [(1, 0.5)])
    props.weights["blink"].value = 0.4
    obj.driver_add('sdfm.weights[1].value').driver.expression = "0.25"  # jaw_open, driven
    bpy.context.scene.frame_set(5)
    level, msg = view.status(obj)
    assert level == 'ERROR' and "grin" in msg
    smile_before = _values(_curve(obj, "smile"), np.linspace(0, 14, 29))
    assert bpy.ops.sdfm.adopt_expressions() == {'FINISHED'}
    assert [w.name for w in props.weights] == ["jaw_open", "smile", "brow_raise", "blink"]
    assert any("grin" in m for m in state.reports.warnings)
    np.testing.assert_allclose(_values(_curve(obj, "smile"), np.linspace(0, 14, 29)), smile_before, atol=1e-6)
    from addon.core import animation
    curves = animation.fcurves(obj)
    assert set(curves) == {"sdfm.weights[1].value"}, set(curves)  # grin's curve dropped, smile moved
    assert [d.data_path for d in obj.animation_data.drivers] == ["sdfm.weights[0].value"]
    bpy.context.scene.frame_set(12)
    assert view.status(obj)[1] == ""
    b = np.array([w.value for w in props.weights], np.float32)
    np.testing.assert_allclose(b, [0.25, 0.9, 0.0, 0.4], atol=1e-6)
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["main"], z_of(obj), b)[0], atol=1e-5)


def test_undo_restores_the_animation_before_an_edit(addon, face_model_files):
    import bpy

    obj = add_face(bpy, face_model_files["main"])
    _key_sparse(obj, "smile", [(1, 0.2), (40, 0.6)])
    bpy.ops.ed.undo_push(message="keyed")
    frames = np.arange(1, 41)
    before = _values(_curve(obj, "smile"), frames)
    assert bpy.ops.sdfm.edit_expression(expression="smile", amount=1.0, frame_start=5, frame_end=35, ease=4) == {'FINISHED'}
    bpy.ops.ed.undo_push(message="edited")
    edited = _values(_curve(obj, "smile"), frames)
    assert not np.allclose(edited, before)
    name = obj.name
    bpy.ops.ed.undo()
    obj = bpy.data.objects[name]
    np.testing.assert_allclose(_values(_curve(obj, "smile"), frames), before, atol=1e-6)
    bpy.ops.ed.redo()
    obj = bpy.data.objects[name]
    np.testing.assert_allclose(_values(_curve(obj, "smile"), frames), edited, atol=1e-6)


def test_adopt_expressions_of_another_model_then_rebuild(addon, face_model_files):
    """A face switched to a model with another expression list and topology: each step says what
    is wrong and the next operator fixes it; nothing raises."""
    import bpy

    from addon.core import handlers, view
    from addon.core import state
    from addon.ui import base
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    _key_sparse(obj, "smile", [(1, 0.0), (9, 1.0)])
    co = mesh_co(obj).copy()
    state.reports.handler_error = None
    obj.sdfm.model_path = face_model_files["other"]  # expressions a, b, c on an 8×8 grid
    bpy.context.scene.frame_set(5)
    assert "differ" in view.status(obj)[1]
    np.testing.assert_array_equal(mesh_co(obj), co)  # the scene is left intact
    assert bpy.ops.sdfm.adopt_expressions() == {'FINISHED'}
    assert [w.name for w in obj.sdfm.weights] == ["a", "b", "c"]
    assert any("jaw_open" in m and "smile" in m for m in state.reports.warnings)
    assert "vertices" in view.status(obj)[1] and obj.animation_data.action is not None
    assert bpy.ops.sdfm.rebuild_mesh() == {'FINISHED'}
    assert view.status(obj)[1] == "" and state.reports.handler_error is None
    b = np.array([w.value for w in obj.sdfm.weights], np.float32)
    np.testing.assert_allclose(mesh_co(obj), native_vertices(face_model_files["api"], face_model_files["other"], z_of(obj), b)[0], atol=1e-5)
