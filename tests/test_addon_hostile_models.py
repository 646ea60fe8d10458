"""Hostile model files in Blender (issue #25): a failed load is not retried until the file
changes, a FIFO as model path does not hang, and Add Face with a model of unit 'unknown' says
how to fix it and leaves nothing behind."""

import os
import time

from addon_helpers import add_face, call


def _counting_loader(monkeypatch):
    from addon.core import registry

    calls = []
    real = registry.loader

    def counting(path, device):
        calls.append(path)
        return real(path, device)

    monkeypatch.setattr(registry, "loader", counting)
    return calls


def test_failed_load_is_remembered_until_the_file_changes(addon, face_model_files, monkeypatch):
    import bpy

    from addon.core import face, registry

    obj = add_face(bpy, face_model_files["main"])
    registry.clear()  # earlier tests may have tried the corrupt file
    calls = _counting_loader(monkeypatch)
    corrupt = face_model_files["corrupt"]
    obj.sdfm.model_path = corrupt
    for frame in range(2, 8):
        bpy.context.scene.frame_set(frame)
        obj.sdfm.weights[0].value = frame / 10
    level, msg = face.status(obj)
    assert level == 'ERROR' and corrupt in msg
    assert calls.count(registry.key(corrupt)) == 1, f"the bad file was read {calls.count(registry.key(corrupt))} times"
    # A new version of the file (another mtime) is tried again.
    st = os.stat(corrupt)
    os.utime(corrupt, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    bpy.context.scene.frame_set(9)
    assert calls.count(registry.key(corrupt)) == 2


def test_fifo_model_path_is_refused_without_blocking(addon, tmp_path):
    from addon.core import registry

    fifo = str(tmp_path / "pipe.sdfm")
    os.mkfifo(fifo)
    start = time.monotonic()
    try:
        registry.get(fifo)
    except registry.ModelUnavailable as exc:
        assert "pipe.sdfm" in str(exc) and "FIFO" in str(exc)
    else:
        raise AssertionError("a FIFO loaded as a model")
    assert time.monotonic() - start < 60, "guard only: the open must not block on the FIFO"


def test_add_face_with_unit_unknown_explains_and_leaves_no_debris(addon, face_model_files, monkeypatch):
    import bpy

    from addon.core import registry
    from addon.ui import base

    real = registry.loader

    class UnknownUnit:
        def __init__(self, model):
            self._model = model

        unit = "unknown"

        def __getattr__(self, name):
            return getattr(self._model, name)

    monkeypatch.setattr(registry, "loader", lambda path, device: UnknownUnit(real(path, device)))
    registry.clear()
    objects, meshes = len(bpy.data.objects), len(bpy.data.meshes)
    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    assert call(bpy.ops.sdfm.add_face) == {'CANCELLED'}
    msg = base.last_error[1]
    assert "unknown" in msg and "--unit" in msg, msg
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == (objects, meshes), "Add Face left a half-built face"
