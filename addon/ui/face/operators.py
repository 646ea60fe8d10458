"""Add Built-in Head, Add Face, Add Face from File (also what dropping a .sdfm onto the 3D Viewport runs), Rebuild
Mesh, Reload Model."""

import os

import bpy

from ...core import blender_compat, builtin_head, face, identity, registry, view
from .. import base
from ..base import SdfmOperator, _wrap
from ..model.operators import _select

UNKNOWN_UNIT_MESSAGE = (
    "This model's file does not say which unit its vertex data is in (its dataset was built without "
    "a manifest unit or --unit). Pick the unit the scans were measured in: it sets the face's scale "
    "in the scene, and the millimetres that bakes and exports report. A human face is about 150 mm "
    "wide, so a face 150 units wide is in mm.")


class ModelUnit:
    """The `unit` option of the verbs that add a face: for a model whose unit is "unknown", the
    unit its vertex data is in; invoked from the UI, a dialog asks for it when the model needs it."""
    unit: bpy.props.EnumProperty(
        name="Unit", default='MODEL', options={'SKIP_SAVE'},
        description="The unit of the model's vertex data, for a model whose file says it is unknown",
        items=(('MODEL', "Model's Unit", "The unit the model file states"),
               ('mm', "Millimetres", ""), ('cm', "Centimetres", ""), ('m', "Metres", "")))

    def chosen_unit(self):
        return None if self.unit == 'MODEL' else self.unit

    def model_paths(self, context):  # overridden: the model files this verb adds faces of
        raise NotImplementedError

    def unit_unknown(self, context):
        """Whether a model to be added says its unit is "unknown"."""
        try:
            return any(registry.get(p).unit not in view.UNIT_TO_METRES for p in self.model_paths(context))
        except Exception:  # an unreadable model: execute() reports it
            return False

    def ask_unit_or_execute(self, context):
        """invoke(): a dialog with the unit (millimetres preselected) when a model needs it."""
        if self.unit == 'MODEL' and self.unit_unknown(context) and not base.in_background():
            self.unit = 'mm'
            return context.window_manager.invoke_props_dialog(self, width=420)
        return self.execute(context)

    def draw(self, context):
        """The dialog (and the redo panel): the unit only where a model needs it, or while the
        file browser has not chosen the file yet."""
        layout = self.layout
        if self.unit_unknown(context):
            col = layout.column(align=True)
            for i, line in enumerate(_wrap(UNKNOWN_UNIT_MESSAGE, 64)):
                col.label(text=line, icon='QUESTION' if i == 0 else 'BLANK1')
            layout.prop(self, "unit")
        elif not any(self.model_paths(context)):
            layout.prop(self, "unit")
        else:
            layout.label(text="The model file states its unit")


class SDFM_OT_add_builtin_head(SdfmOperator, bpy.types.Operator):
    """Add the built-in head (the trained ICT-FaceKit model shipped with the extension; no
    training) at the 3D cursor: mean identity, neutral expression, its parts and materials"""
    bl_idname = "sdfm.add_builtin_head"
    bl_label = "Add Built-in Head"

    def run(self, context):
        path = builtin_head.require()
        model = registry.get(path)
        context.scene.sdfm.model_path = path
        obj = face.create(context, path, identity.mean_code(model), name=builtin_head.FACE_NAME)
        # Renders (and Super-resolve) lift its albedo with the shipped network.
        obj.sdfm.sr_path = builtin_head.companion_path()
        _select(context, obj)
        return f"added {obj.name} ({model.vertex_count} vertices, {len(model.expressions)} expressions)"


class SDFM_OT_add_face(ModelUnit, SdfmOperator, bpy.types.Operator):
    """Add a face of the scene's model (mean identity, neutral expression) at the 3D cursor"""
    bl_idname = "sdfm.add_face"
    bl_label = "Add Face"

    def model_paths(self, context):
        return [context.scene.sdfm.model_path]

    def run(self, context):
        path = context.scene.sdfm.model_path
        model = registry.get(path)
        obj = face.create(context, path, identity.mean_code(model), unit=self.chosen_unit())
        _select(context, obj)
        return f"added {obj.name}"

    def invoke(self, context, event):
        return self.ask_unit_or_execute(context)


class SDFM_OT_add_face_from_file(ModelUnit, SdfmOperator, bpy.types.Operator):
    """Load a face model file and add a face of it (mean identity) at the 3D cursor; dropping
    .sdfm files onto the 3D Viewport runs this, one face per file"""
    bl_idname = "sdfm.add_face_from_file"
    bl_label = "Add Face from File"
    filepath: bpy.props.StringProperty(subtype='FILE_PATH', options={'SKIP_SAVE'})
    directory: bpy.props.StringProperty(subtype='DIR_PATH', options={'SKIP_SAVE', 'HIDDEN'})
    files: bpy.props.CollectionProperty(type=bpy.types.OperatorFileListElement, options={'SKIP_SAVE', 'HIDDEN'})
    filter_glob: bpy.props.StringProperty(default="*.sdfm", options={'HIDDEN'})

    def paths(self):
        if self.directory and len(self.files):
            return [os.path.join(self.directory, f.name) for f in self.files if f.name]
        return [self.filepath] if self.filepath else []

    def model_paths(self, context):
        return self.paths()

    def run(self, context):
        paths = self.paths()
        if not paths:
            raise ValueError("no .sdfm file given")
        added = []
        for path in paths:
            model = registry.get(path)  # ModelUnavailable names the file and the reason
            context.scene.sdfm.model_path = path
            obj = face.create(context, path, identity.mean_code(model),
                              name=bpy.path.display_name_from_filepath(path) or None,
                              unit=None if model.unit in view.UNIT_TO_METRES else self.chosen_unit())
            added.append(obj)
        _select(context, added[-1])
        return f"added {', '.join(o.name for o in added)}"

    def invoke(self, context, event):
        if self.paths():  # a drop (or a caller) gave the files: no file browser
            return self.ask_unit_or_execute(context)
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}


class SDFM_OT_rebuild_mesh(SdfmOperator, bpy.types.Operator):
    """Replace the face's (edited) mesh by the model's topology; sliders and animation stay"""
    bl_idname = "sdfm.rebuild_mesh"
    bl_label = "Rebuild Mesh"
    needs_face = True

    def run(self, context):
        face.rebuild_mesh(context.active_object)
        return "mesh rebuilt from the model"


class SDFM_OT_reload_model(SdfmOperator, bpy.types.Operator):
    """Load the face's model file again (after it was moved back or replaced)"""
    bl_idname = "sdfm.reload_model"
    bl_label = "Reload Model"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        view.model_of(obj)
        face.update(obj, force=True)
        level, message = view.status(obj)
        if level == 'ERROR':
            raise RuntimeError(message)
        return "model loaded"


CLASSES = (SDFM_OT_add_builtin_head, SDFM_OT_add_face, SDFM_OT_add_face_from_file, SDFM_OT_rebuild_mesh, SDFM_OT_reload_model)

_FileHandler = blender_compat.file_handler_base()
if _FileHandler is not None:
    class SDFM_FH_face_model(_FileHandler):
        """Dropping .sdfm files onto the 3D Viewport adds a face of each."""
        bl_idname = "SDFM_FH_face_model"
        bl_label = "sdfm face model"
        bl_import_operator = SDFM_OT_add_face_from_file.bl_idname
        bl_file_extensions = ".sdfm"

        @classmethod
        def poll_drop(cls, context):
            return context.area is not None and context.area.type == 'VIEW_3D'

    CLASSES += (SDFM_FH_face_model,)
