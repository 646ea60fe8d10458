"""Hostile model files in Blender (issue #25): a failed load is not retried until the file
changes, a FIFO as model path does not hang, and Add Face with a model of unit 'unknown' says
how to fix it and leaves nothing behind, or takes the unit chosen in its dialog; no failed
operator leaves data-blocks behind."""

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

    from addon.core import registry, view
    from addon.core import state

    obj = add_face(bpy, face_model_files["main"])
    registry.clear()  # earlier tests may have tried the corrupt file
    calls = _counting_loader(monkeypatch)
    corrupt = face_model_files["corrupt"]
    obj.sdfm.model_path = corrupt
    for frame in range(2, 8):
        bpy.context.scene.frame_set(frame)
        obj.sdfm.weights[0].value = frame / 10
    level, msg = view.status(obj)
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


class UnknownUnit:
    """A model whose file says its unit is "unknown" (what `sdfm dataset build FOLDER` gives
    without a manifest unit or --unit)."""

    def __init__(self, model):
        self._model = model

    unit = "unknown"

    def __getattr__(self, name):
        return getattr(self._model, name)


def _unit_unknown_models(monkeypatch):
    from addon.core import registry

    real = registry.loader
    monkeypatch.setattr(registry, "loader", lambda path, device: UnknownUnit(real(path, device)))
    registry.clear()


def _data_counts(bpy):
    return {kind: len(getattr(bpy.data, kind)) for kind in ("objects", "meshes", "materials", "images", "node_groups", "actions")}


def test_add_face_with_unit_unknown_explains_and_leaves_no_debris(addon, face_model_files, monkeypatch):
    import bpy

    from addon.core import state

    _unit_unknown_models(monkeypatch)
    objects, meshes = len(bpy.data.objects), len(bpy.data.meshes)
    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    assert call(bpy.ops.sdfm.add_face) == {'CANCELLED'}
    msg = state.reports.operator_error[1]
    assert "unknown" in msg and "--unit" in msg, msg
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == (objects, meshes), "Add Face left a half-built face"


def test_add_face_takes_the_unit_chosen_for_a_unit_unknown_model(addon, face_model_files, monkeypatch):
    """The unit option (asked by Add Face's dialog) sets the face's scale and what bakes report."""
    import bpy

    from addon.core import bake

    _unit_unknown_models(monkeypatch)
    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    assert call(bpy.ops.sdfm.add_face, unit='cm') == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.sdfm.unit == "cm" and tuple(round(s, 6) for s in obj.scale) == (0.01, 0.01, 0.01)
    obj.sdfm.weights[0].value = 0.8
    copy, report = bake.to_shape_keys(bpy.context, obj, frames=[1])
    assert report["max_mm"] >= 0.0 and copy is not None  # the bake converts with the chosen unit
    assert call(bpy.ops.sdfm.add_face_from_file, filepath=face_model_files["main"], unit='mm') == {'FINISHED'}
    assert bpy.context.active_object.sdfm.unit == "mm"


def test_unit_option_is_refused_for_a_model_that_knows_its_unit(addon, face_model_files):
    import bpy

    from addon.core import registry, state

    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    before = _data_counts(bpy)
    assert call(bpy.ops.sdfm.add_face, unit='m') == {'CANCELLED'}
    known = registry.get(face_model_files["main"]).unit
    assert f"the model's unit is {known}" in state.reports.operator_error[1]
    assert _data_counts(bpy) == before


def test_add_face_dialog_asks_only_when_the_model_does_not_say(addon, face_model_files, monkeypatch):
    """Invoked from the UI, Add Face opens its unit dialog (millimetres preselected) for a model
    of unit "unknown", and runs at once for one that knows its unit."""
    import types

    import bpy

    from addon.ui import base
    from addon.ui.face import operators

    dialogs = []
    context = types.SimpleNamespace(
        scene=bpy.context.scene,
        window_manager=types.SimpleNamespace(invoke_props_dialog=lambda op, width: dialogs.append(op.unit) or {'RUNNING_MODAL'}))
    monkeypatch.setattr(base, "in_background", lambda: False)
    op = types.SimpleNamespace(unit='MODEL', execute=lambda ctx: {'FINISHED'},
                               model_paths=lambda ctx: [face_model_files["main"]])
    op.unit_unknown = types.MethodType(operators.ModelUnit.unit_unknown, op)
    class Layout:
        def __init__(self):
            self.items = []

        def column(self, align=False):
            return self

        def label(self, text="", icon='NONE'):
            self.items.append(("label", text))

        def prop(self, data, name, **kwargs):
            self.items.append(("prop", name))

    def drawn():
        op.layout = Layout()
        operators.ModelUnit.draw(op, context)
        return op.layout.items

    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    assert operators.ModelUnit.ask_unit_or_execute(op, context) == {'FINISHED'} and dialogs == []
    assert ("prop", "unit") not in drawn()  # the redo panel offers no unit for a model that states one
    _unit_unknown_models(monkeypatch)
    assert operators.ModelUnit.ask_unit_or_execute(op, context) == {'RUNNING_MODAL'} and dialogs == ['mm']
    items = drawn()
    assert ("prop", "unit") in items and "does not say which unit" in " ".join(text for kind, text in items if kind == "label")


def test_failed_add_face_leaves_no_material_image_or_node_group(addon, face_model_files, monkeypatch):
    """A failure late in Add Face (after the material, its image and the live node group were
    made) removes them with the object and mesh."""
    import bpy

    from addon.core import state, texture

    def broken_flush(*args, **kwargs):
        raise RuntimeError("texture flush failed on purpose")

    monkeypatch.setattr(texture, "flush", broken_flush)
    bpy.context.scene.sdfm.model_path = face_model_files["main"]
    before = _data_counts(bpy)
    assert call(bpy.ops.sdfm.add_face) == {'CANCELLED'}
    assert "on purpose" in state.reports.operator_error[1]
    assert _data_counts(bpy) == before, "Add Face left data-blocks behind"


def test_failed_bake_leaves_no_half_made_copy(addon, face_model_files, monkeypatch):
    """Every operator runs through SdfmOperator.run(): what a failed bake made is removed."""
    import bpy

    from addon.core import bake

    obj = add_face(bpy, face_model_files["main"])
    before = _data_counts(bpy)

    def broken(*args, **kwargs):
        raise RuntimeError("animation copy failed on purpose")

    monkeypatch.setattr(bake, "_copy_weight_animation", broken)
    bpy.context.view_layer.objects.active = obj
    assert call(bpy.ops.sdfm.bake_shape_keys) == {'CANCELLED'}
    assert _data_counts(bpy) == before, "Bake Shape Keys left a half-made copy"


def test_a_model_without_the_checksum_loads_with_a_warning_in_the_ui(addon, face_model_files, tmp_path):
    """Issue 37: a model file from before sdfm's whole-file checksum loads, and both the operator's
    report and the face's status name it as unverified; a tampered one is refused naming the file."""
    import bpy

    import tensor_files
    from addon.core import state, view

    legacy = tmp_path / "legacy.sdfm"
    with open(face_model_files["main"], "rb") as f:
        good = f.read()
    legacy.write_bytes(tensor_files.without_checksum(good))
    assert call(bpy.ops.sdfm.load_model, filepath=str(legacy)) == {'FINISHED'}
    assert any("unverified" in w and str(legacy) in w for w in state.reports.warnings), state.reports.warnings
    obj = add_face(bpy, str(legacy))
    level, msg = view.status(obj)
    assert level == 'WARNING' and "unverified" in msg, (level, msg)
    tampered = tmp_path / "tampered.sdfm"
    tampered.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))
    assert call(bpy.ops.sdfm.load_model, filepath=str(tampered)) == {'CANCELLED'}
    assert str(tampered) in state.reports.operator_error[1] and "corrupt" in state.reports.operator_error[1]
