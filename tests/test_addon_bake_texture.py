"""Bakes (shape keys, PC2 point cache) and the live albedo texture."""

import numpy as np
import pytest

from addon_helpers import LIVE_VS_BATCH_MM, add_face, mesh_co, weights


def test_shape_key_bake_matches_live_mesh_at_each_one_hot(addon, face_model_files):
    import bpy

    from addon.ui.bake import operators as bake_ops
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    obj.sdfm.seed = 5
    bpy.ops.sdfm.random_identity()
    w = obj.sdfm.weights
    w[0].keyframe_insert("value", frame=1)
    w[0].value, w[1].value = 0.7, 0.6
    w[0].keyframe_insert("value", frame=4)
    w[1].keyframe_insert("value", frame=4)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 4
    scene.frame_set(1)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.sdfm.bake_shape_keys() == {'FINISHED'}
    copy = bpy.data.objects[f"{obj.name} (shape keys)"]
    keys = copy.data.shape_keys.key_blocks
    assert keys[0].name == "Basis" and [k.name for k in keys[1:]] == [x.name for x in w]
    n = len(w)
    for i in range(n):
        bpy.context.view_layer.objects.active = obj
        bpy.ops.sdfm.one_hot(index=i)
        live = mesh_co(obj)
        key = np.empty(live.size, dtype=np.float32)
        keys[i + 1].data.foreach_get("co", key)
        # The bake decodes a float32 batch, the live mesh one frame in half precision.
        np.testing.assert_allclose(key.reshape(-1, 3), live, atol=LIVE_VS_BATCH_MM)
    bpy.ops.sdfm.reset_expression()
    basis = np.empty(len(copy.data.vertices) * 3, dtype=np.float32)
    keys[0].data.foreach_get("co", basis)
    np.testing.assert_allclose(basis.reshape(-1, 3), mesh_co(obj), atol=LIVE_VS_BATCH_MM)
    r = state.reports.bake
    assert r["frames"] == 4 and r["max_mm"] >= r["rms_mm"] > 0  # a nonlinear model departs from linear
    # The keys carry the sliders' animation.
    ad = copy.data.shape_keys.animation_data
    assert ad is not None and ad.action is not None


def test_point_cache_bake_round_trips(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import bake

    obj = add_face(bpy, face_model_files["main"])
    w = obj.sdfm.weights
    w[2].keyframe_insert("value", frame=1)
    w[2].value = 1.0
    w[2].keyframe_insert("value", frame=3)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 3
    expected = []
    for f in (1, 2, 3):
        scene.frame_set(f)
        expected.append(mesh_co(obj).copy())
    scene.frame_set(2)
    path = str(tmp_path / "face.pc2")
    assert bpy.ops.sdfm.bake_point_cache(filepath=path, add_modifier=True) == {'FINISHED'}
    data, start, rate = bake.read_pc2(path)
    assert start == 1 and data.shape == (3, len(obj.data.vertices), 3)
    np.testing.assert_allclose(data, np.stack(expected), atol=LIVE_VS_BATCH_MM)
    assert scene.frame_current == 2
    copy = bpy.data.objects[f"{obj.name} (point cache)"]
    scene.frame_set(3)
    ev = copy.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    co = np.empty(len(ev.vertices) * 3, dtype=np.float32)
    ev.vertices.foreach_get("co", co)
    np.testing.assert_allclose(co.reshape(-1, 3), expected[2], atol=LIVE_VS_BATCH_MM)


def test_texture_node_image_size_and_expression_dependence(addon, face_model_files):
    import bpy

    from addon.core import texture

    obj = add_face(bpy, face_model_files["main"])
    m = face_model_files["api"].load(face_model_files["main"])
    if not m.has_albedo:
        pytest.skip("the tiny model has no albedo")
    obj.sdfm.texture_size = 64
    bpy.ops.sdfm.update_texture()
    image = texture.node(obj).image
    assert tuple(image.size) == (64, 64)
    px = np.empty(64 * 64 * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    neutral = px.reshape(-1, 4)[:, :3].copy()
    covered = neutral.sum(1) > 0
    assert covered.mean() > 0.5
    # Covered texels carry the per-vertex albedo range; the node feeds the BSDF's Base Color.
    alb = np.asarray(m.face(np.asarray(obj.sdfm["z_id"].to_list(), np.float32)).albedo(weights(obj)[None]))[0]
    assert neutral[covered].min() >= alb.min() - 1e-4 and neutral[covered].max() <= alb.max() + 1e-4
    bpy.ops.sdfm.one_hot(index=0)
    texture.flush()
    image.pixels.foreach_get(px)
    assert np.abs(px.reshape(-1, 4)[:, :3] - neutral).max() > 1e-3
    links = texture.node(obj).outputs["Color"].links
    assert links and links[0].to_socket.name == "Base Color"


def test_packed_texture_survives_save_and_reload(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import texture

    import os
    import shutil

    model = str(tmp_path / ("m" + os.path.splitext(face_model_files["main"])[1]))
    shutil.copy(face_model_files["main"], model)
    obj = add_face(bpy, model)
    if not face_model_files["api"].load(model).has_albedo:
        pytest.skip("the tiny model has no albedo")
    obj.sdfm.texture_size = 32
    obj.sdfm.pack_texture = True
    bpy.ops.sdfm.one_hot(index=1)
    bpy.ops.sdfm.update_texture()
    image = texture.node(obj).image
    px = np.empty(32 * 32 * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    path = str(tmp_path / "packed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert image.packed_file is not None
    os.remove(model)  # nothing can regenerate it: what shows is what was packed
    bpy.ops.wm.open_mainfile(filepath=path)
    image = texture.node(bpy.data.objects["Face"]).image
    assert image.packed_file is not None and tuple(image.size) == (32, 32)
    again = np.empty(32 * 32 * 4, dtype=np.float32)
    image.pixels.foreach_get(again)
    np.testing.assert_allclose(again, px, atol=2e-3)


class Repeat4:
    """A stand-in super-resolution network that repeats texels (4×); `in_worker` records, per
    call, whether it ran off the main thread."""
    low_res = 16

    def __init__(self):
        self.in_worker = []

    def upscale(self, low):
        import threading

        assert low.shape == (16, 16, 3)
        self.in_worker.append(threading.current_thread() is not threading.main_thread())
        return np.kron(low, np.ones((4, 4, 1), np.float32))


def face_with_repeat4(bpy, face_model_files, monkeypatch, tmp_path):
    """A face whose super-resolution network is a Repeat4, with its 16² texture written:
    (the network, the texture image, its pixels)."""
    from addon.core import texture

    network = Repeat4()
    monkeypatch.setattr(texture, "resolver", lambda path: network)
    obj = add_face(bpy, face_model_files["main"])
    if not face_model_files["api"].load(face_model_files["main"]).has_albedo:
        pytest.skip("the tiny model has no albedo")
    obj.sdfm.sr_path = str(tmp_path / "sr.safetensors")
    obj.sdfm.texture_size = 16
    bpy.ops.sdfm.update_texture(super_res=False)
    image = texture.node(obj).image
    low = np.empty(16 * 16 * 4, dtype=np.float32)
    image.pixels.foreach_get(low)
    return network, image, low


def assert_repeated_4x(image, low):
    """`image` is the 16² pixels `low` with each texel repeated 4×4, the right way up."""
    assert tuple(image.size) == (64, 64)
    high = np.empty(64 * 64 * 4, dtype=np.float32)
    image.pixels.foreach_get(high)
    expected = np.kron(low.reshape(16, 16, 4), np.ones((4, 4, 1), np.float32))
    np.testing.assert_allclose(high.reshape(64, 64, 4), expected, atol=1e-6)


def test_super_resolution_path_resizes_and_keeps_orientation(addon, face_model_files, monkeypatch, tmp_path):
    """The add-on's side of super-resolution: the raster at the network's input size, top row
    first into the network, its output (4× here: a stand-in network that repeats texels) into
    the image the right way up. The network itself is tested by the texture branch."""
    import bpy

    _, image, low = face_with_repeat4(bpy, face_model_files, monkeypatch, tmp_path)
    bpy.ops.sdfm.update_texture(super_res=True)
    assert_repeated_4x(image, low)


def test_super_resolution_ui_path_runs_in_a_worker(addon, face_model_files, monkeypatch, tmp_path):
    """Update Texture (super-resolution) invoked from the UI: the network runs in a worker
    thread while the status bar says so, and modal() writes its output into the face's image on
    the main thread, as the synchronous path does."""
    import bpy

    from addon.ui.texture.operators import SDFM_OT_update_texture
    from addon_helpers import drive_modal

    network, image, low = face_with_repeat4(bpy, face_model_files, monkeypatch, tmp_path)
    # modal() lets events pass through while the worker runs.
    result, ctx, reports = drive_modal(SDFM_OT_update_texture, monkeypatch, {"super_res": True},
                                       waiting=({'RUNNING_MODAL'}, {'PASS_THROUGH'}))
    assert result == {'FINISHED'}, reports
    assert network.in_worker == [True]
    assert ctx.workspace.texts == ["sdfm: super-resolving the albedo texture…", None]
    assert reports == [({'INFO'}, "texture super-resolved to 64²")]
    assert_repeated_4x(image, low)


def test_new_face_has_its_albedo_at_once(addon, face_model_files):
    import bpy

    from addon.core import texture

    obj = add_face(bpy, face_model_files["main"])
    if not face_model_files["api"].load(face_model_files["main"]).has_albedo:
        pytest.skip("the tiny model has no albedo")
    image = texture.node(obj).image
    size = obj.sdfm.texture_size
    assert tuple(image.size) == (size, size)
    px = np.empty(size * size * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    assert not np.allclose(rgb, np.array([0.6, 0.45, 0.4], np.float32), atol=1e-3)  # not the placeholder
    assert np.ptp(rgb[rgb.sum(1) > 0], axis=0).max() > 1e-3
