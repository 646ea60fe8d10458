"""Blender operators that write files never write over what the face reads (issue 37): Bake
Point Cache and Export USD pointed at the face's model file are refused naming both, and the
model stays byte-identical."""

from pathlib import Path

from addon_helpers import add_face, call


def test_bake_and_export_onto_the_model_file_are_refused(addon, face_model_files, tmp_path):
    import bpy

    from addon.core import state

    model = Path(face_model_files["main"])
    before = model.read_bytes()
    obj = add_face(bpy, str(model))
    bpy.context.view_layer.objects.active = obj
    for op, kwargs in ((bpy.ops.sdfm.bake_point_cache, {}), (bpy.ops.sdfm.export_usd, {})):
        assert call(op, filepath=str(model), **kwargs) == {'CANCELLED'}
        message = state.reports.operator_error[1]
        assert "never writes over its input" in message and str(model) in message, message
        assert model.read_bytes() == before
    # A path inside the model's folder is fine (the folder is not an input); another file too.
    assert bpy.ops.sdfm.bake_point_cache(filepath=str(tmp_path / "face.pc2")) == {'FINISHED'}
