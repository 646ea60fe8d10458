"""Rendering an animation (what `blender -b file.blend -a` runs) shows each frame's decoded mesh."""

import numpy as np

from addon_helpers import add_face


def _render_setup(bpy, tmp_path):
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 1
    scene.cycles.device = 'CPU'
    scene.render.resolution_x = scene.render.resolution_y = 24
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = str(tmp_path / "frame_")
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (0, -0.6, 0)
    cam.rotation_euler = (np.pi / 2, 0, 0)
    scene.camera = cam
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", 'SUN'))
    scene.collection.objects.link(light)
    light.rotation_euler = (np.pi / 3, 0, 0)
    return scene


def test_render_animation_evaluates_each_frame(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import face, handlers

    obj = add_face(bpy, face_model_files["main"])
    scene = _render_setup(bpy, tmp_path)
    w = obj.sdfm.weights
    for i in range(len(w)):
        w[i].value = 0.0
        w[i].keyframe_insert("value", frame=1)
        w[i].value = 2.0
        w[i].keyframe_insert("value", frame=2)
    scene.frame_start, scene.frame_end = 1, 3
    seen, albedo = {}, {}
    from addon.core import texture
    image = texture.node(obj).image
    obj.sdfm.texture_size = 32

    def record(scene_, *args):
        co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
        obj.data.vertices.foreach_get("co", co)
        seen[scene_.frame_current] = co
        px = np.empty(len(image.pixels), dtype=np.float32)
        image.pixels.foreach_get(px)
        albedo[scene_.frame_current] = px

    bpy.app.handlers.render_post.append(record)
    try:
        handlers.last_error = None
        scene.frame_set(1)
        bpy.ops.render.render(animation=True)
    finally:
        bpy.app.handlers.render_post.remove(record)
    assert sorted(seen) == [1, 2, 3]
    assert not np.allclose(seen[1], seen[2], atol=1e-3)
    np.testing.assert_allclose(seen[2], seen[3], atol=1e-6)  # held after the last key
    if face_model_files["api"].load(face_model_files["main"]).has_albedo:  # the texture follows too
        assert np.abs(albedo[1] - albedo[2]).max() > 1e-3
        np.testing.assert_allclose(albedo[2], albedo[3], atol=1e-6)
    images = sorted(tmp_path.glob("frame_*.png"))
    assert len(images) == 3
    a, b = (bpy.data.images.load(str(p)) for p in images[:2])
    pa, pb = np.array(a.pixels[:]), np.array(b.pixels[:])
    assert np.abs(pa - pb).max() > 0.01  # the rendered face changed with its sliders
    assert handlers.last_error is None and face.status(obj)[0] == 'INFO'
