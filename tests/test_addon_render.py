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

    from addon.core import handlers, view
    from addon.core import state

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
        from addon.core import live
        seen[scene_.frame_current] = live.decoded_vertices(obj)
        px = np.empty(len(image.pixels), dtype=np.float32)
        image.pixels.foreach_get(px)
        albedo[scene_.frame_current] = px

    bpy.app.handlers.render_post.append(record)
    try:
        state.reports.handler_error = None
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
    assert state.reports.handler_error is None and view.status(obj)[0] == 'INFO'


RENDER_SAVED = r"""
import sys
sys.path[:0] = [{root!r}, {tests!r}]
import bpy
import addon
addon.register()                      # enabled at startup, as in `blender -b face.blend -a`
bpy.ops.wm.open_mainfile(filepath={blend!r})
bpy.ops.render.render(animation=True)
print("RENDERED")
"""


def test_saved_file_renders_animation_in_fresh_process(addon, face_model_files, tmp_path):
    """What `blender -b face.blend -a` does: a fresh process opens the file (load_post re-binds
    the model by path) and renders each frame with its own mesh."""
    import subprocess
    import sys
    from pathlib import Path

    import bpy

    obj = add_face(bpy, face_model_files["main"])
    scene = _render_setup(bpy, tmp_path)
    for i in range(len(obj.sdfm.weights)):
        obj.sdfm.weights[i].keyframe_insert("value", frame=1)
        obj.sdfm.weights[i].value = 2.0
        obj.sdfm.weights[i].keyframe_insert("value", frame=2)
    scene.frame_start, scene.frame_end = 1, 2
    scene.render.filepath = str(tmp_path / "cli_")
    blend = str(tmp_path / "face.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    root = Path(__file__).resolve().parent.parent
    script = RENDER_SAVED.format(root=str(root), tests=str(root / "tests"), blend=blend)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0 and "RENDERED" in r.stdout, (r.stdout[-2000:], r.stderr[-2000:])
    frames = sorted(tmp_path.glob("cli_*.png"))
    assert len(frames) == 2
    a, b = (np.array(bpy.data.images.load(str(p)).pixels[:]) for p in frames)
    assert np.abs(a - b).max() > 0.01
