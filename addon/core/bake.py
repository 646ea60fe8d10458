"""Bakes that let a face leave the add-on: a copy with real shape keys (the identity's neutral
as Basis, one key per expression at weight 1, the sliders' animation copied onto the keys) with
the linear-vs-nonlinear error on the current animation, and a PC2 point cache of the live
animation (read by Blender's Mesh Cache modifier and most DCCs) for render farms."""

import os
import struct
import tempfile

import bpy
import numpy as np

from . import animation, face, identity, live, native, view


class FrameScan:
    """Reads the blendweights and identity codes of `obj` at each of `frames` (evaluated:
    F-curves, drivers and NLA), a few frames per step() so a modal operator can show progress
    and stop on Esc; the live decode is suspended meanwhile and restore() (always called, also
    on cancel) resets the current frame."""

    def __init__(self, scene, obj, frames):
        self.scene, self.obj, self.frames = scene, obj, list(frames)
        self.bs, self.zs = [], []
        self._current = scene.frame_current, scene.frame_subframe
        self._suspended = True
        face.suspend()

    @property
    def done(self):
        return len(self.bs)

    @property
    def finished(self):
        return self.done >= len(self.frames)

    def step(self, count=1):
        for f in self.frames[self.done:self.done + count]:
            self.scene.frame_set(int(f))
            dg = bpy.context.evaluated_depsgraph_get()
            self.bs.append(view.weights(self.obj, dg))
            self.zs.append(identity.current(view.evaluated_props(self.obj, dg)))

    def restore(self):
        if self._suspended:
            self._suspended = False
            face.resume()
            self.scene.frame_set(self._current[0], subframe=self._current[1])

    def result(self):
        return np.stack(self.bs), np.stack(self.zs)


def animation_weights(scene, obj, frames):
    """Blendweights and identity codes of `obj` at each frame, scanned in one go (FrameScan)."""
    scan = FrameScan(scene, obj, frames)
    try:
        scan.step(len(scan.frames))
    finally:
        scan.restore()
    return scan.result()


def scene_frames(scene, frames=None):
    return list(range(scene.frame_start, scene.frame_end + 1)) if frames is None else list(frames)


def decode_frames(face_view, bs, zs):
    """Live (nonlinear) vertices for each frame: (frames, V, 3)."""
    same = np.all(zs == zs[:1], axis=1)
    if same.all():  # one identity: one batched decoder call
        return np.asarray(face_view.decoder_for(zs[0]).vertices(bs), dtype=np.float32)
    out = np.empty((len(bs), face_view.model.vertex_count, 3), dtype=np.float32)
    for i in range(len(bs)):
        out[i] = face_view.decoder_for(zs[i]).vertices(bs[i:i + 1])[0]
    return out


def linear_basis(face_view):
    """Neutral (V, 3) and per-expression deltas (E, V, 3) at weight 1 for the face's identity."""
    e = len(face_view.model.expressions)
    # One batch (neutral, then a frame per expression): a single frame alone would take the
    # half-precision slider decode, and the deltas would carry its rounding.
    frames = np.asarray(face_view.decoder.vertices(np.vstack([np.zeros((1, e), np.float32), np.eye(e, dtype=np.float32)])))
    return frames[0], frames[1:] - frames[:1]


def to_shape_keys(context, obj, frames=None, scanned=None):
    """A copy of the face with shape keys; returns (copy, report dict). The report compares the
    linear bake to the live mesh over `frames` (default: the scene's frame range) in mm;
    `scanned` is their (blendweights, identities) when a FrameScan already read them."""
    face_view = view.resolve(obj)
    model = face_view.model
    scene = context.scene
    z = face_view.z
    neutral, deltas = linear_basis(face_view)
    mesh = obj.data.copy()
    mesh.name = f"{obj.data.name} shape keys"
    copy = bpy.data.objects.new(f"{obj.name} (shape keys)", mesh)
    copy.matrix_world = obj.matrix_world
    for coll in obj.users_collection:
        coll.objects.link(copy)
    if mesh.shape_keys is not None:  # the user's correctives: relative to the live face's rest shape
        copy.shape_key_clear()
    if live.OFFSET in mesh.attributes:
        mesh.attributes.remove(mesh.attributes[live.OFFSET])
    face.set_rest_positions(mesh, neutral)
    copy.shape_key_add(name="Basis", from_mix=False)
    for name, delta in zip(model.expressions, deltas):
        key = copy.shape_key_add(name=name, from_mix=False)
        key.slider_min, key.slider_max = -1.0, 2.0
        key.data.foreach_set("co", (neutral + delta).ravel())
    mesh.update()
    _copy_weight_animation(obj, copy, model.expressions)

    frames = scene_frames(scene, frames)
    bs, zs = scanned if scanned is not None else animation_weights(scene, obj, frames)
    live_frames = decode_frames(face_view, bs, zs)
    linear = neutral[None] + np.einsum("fe,evc->fvc", bs, deltas)
    if not np.all(zs == z[None]):
        note = "identity is animated: the bake uses the current frame's identity"
    else:
        note = ""
    dist = np.linalg.norm(live_frames - linear, axis=2) * face_view.metres_per_unit() * 1000.0
    report = {"frames": len(frames), "max_mm": float(dist.max()), "rms_mm": float(np.sqrt((dist ** 2).mean())),
              "note": note}
    return copy, report


def _copy_weight_animation(src, dst, names):
    """Sets the keys' current values and, where the sliders are animated, keyframes each key at
    the slider's keyframes (values sampled from the slider's evaluated curve)."""
    keys = dst.data.shape_keys.key_blocks
    for w in src.sdfm.weights:
        keys[w.name].value = w.value
        keys[w.name].mute = w.mute
    fcurves = animation.fcurves(src)
    for i, name in enumerate(names):
        fc = fcurves.get(f'sdfm.weights[{i}].value') or fcurves.get(f'sdfm.weights["{name}"].value')
        if fc is None:
            continue
        for kp in fc.keyframe_points:
            keys[name].value = kp.co[1]
            keys[name].keyframe_insert("value", frame=kp.co[0])


def refuse_overwriting_inputs(obj, *outputs):
    """Raises sdfm's SdfmValueError naming both when an output path is a file the face reads (its
    model, super-resolution file, the open .blend) or lies inside such a folder: every file an
    operator writes goes through it before any work (sdfm.refuse_overwriting_inputs)."""
    props = obj.sdfm
    inputs = [("model", bpy.path.abspath(props.model_path) if props.model_path else ""),
              ("super-resolution file", bpy.path.abspath(props.sr_path) if props.sr_path else ""),
              ("open .blend file", bpy.data.filepath)]
    native.sdfm().refuse_overwriting_inputs(inputs, [("output", p) for p in outputs])


def write_pc2(path, frames_vertices, start_frame, sample_rate=1.0):
    """A PC2 point cache (header 'POINTCACHE2', version 1, points, start, rate, samples; then
    float32 xyz per point per sample), written to a temporary file and renamed into place."""
    data = np.ascontiguousarray(frames_vertices, dtype="<f4")
    n_frames, n_points = data.shape[0], data.shape[1]
    header = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, n_points, float(start_frame), float(sample_rate), n_frames)
    folder = os.path.dirname(os.path.abspath(path)) or "."
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".sdfm-", suffix=".pc2.tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(header)
            fh.write(data.tobytes())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_pc2(path):
    with open(path, "rb") as fh:
        head = fh.read(32)
        if len(head) != 32 or head[:12] != b"POINTCACHE2\0":
            raise ValueError(f"{path}: not a PC2 point cache")
        _, version, n_points, start, rate, n_frames = struct.unpack("<12siiffi", head)
        data = np.frombuffer(fh.read(), dtype="<f4")
    if data.size != n_frames * n_points * 3:
        raise ValueError(f"{path}: expected {n_frames}×{n_points} points, found {data.size // 3}")
    return data.reshape(n_frames, n_points, 3), start, rate


def to_point_cache(context, obj, path, frames=None, add_modifier=False, scanned=None):
    """Bakes the live animation over `frames` (default: the scene range) into a PC2 file in the
    mesh's local coordinates; optionally adds a Mesh Cache modifier to a copy reading it.
    `scanned`: as for to_shape_keys."""
    refuse_overwriting_inputs(obj, path)
    face_view = view.resolve(obj)
    scene = context.scene
    frames = scene_frames(scene, frames)
    bs, zs = scanned if scanned is not None else animation_weights(scene, obj, frames)
    verts = decode_frames(face_view, bs, zs)
    write_pc2(path, verts, frames[0])
    copy = None
    if add_modifier:
        mesh = obj.data.copy()
        copy = bpy.data.objects.new(f"{obj.name} (point cache)", mesh)
        copy.matrix_world = obj.matrix_world
        for coll in obj.users_collection:
            coll.objects.link(copy)
        mod = copy.modifiers.new("sdfm cache", 'MESH_CACHE')
        mod.cache_format = 'PC2'
        mod.filepath = path
        mod.frame_start = frames[0]
    return {"frames": len(frames), "vertices": verts.shape[1], "path": path, "copy": copy}
