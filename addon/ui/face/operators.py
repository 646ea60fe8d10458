"""Add Face, Add Face from File (also what dropping a .sdfm onto the 3D Viewport runs), Rebuild
Mesh, Reload Model."""

import os

import bpy

from ...core import blender_compat, face, identity, registry
from ..base import SdfmOperator
from ..model.operators import _select


class SDFM_OT_add_face(SdfmOperator, bpy.types.Operator):
    """Add a face of the scene's model (mean identity, neutral expression) at the 3D cursor"""
    bl_idname = "sdfm.add_face"
    bl_label = "Add Face"

    def run(self, context):
        path = context.scene.sdfm.model_path
        model = registry.get(path)
        obj = face.create(context, path, identity.mean_code(model))
        _select(context, obj)
        return f"added {obj.name}"


class SDFM_OT_add_face_from_file(SdfmOperator, bpy.types.Operator):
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

    def run(self, context):
        paths = self.paths()
        if not paths:
            raise ValueError("no .sdfm file given")
        added = []
        for path in paths:
            registry.get(path)  # ModelUnavailable names the file and the reason
            context.scene.sdfm.model_path = path
            obj = face.create(context, path, identity.mean_code(registry.get(path)),
                              name=bpy.path.display_name_from_filepath(path) or None)
            added.append(obj)
        _select(context, added[-1])
        return f"added {', '.join(o.name for o in added)}"

    def invoke(self, context, event):
        if self.paths():  # a drop (or a caller) gave the files: no file browser
            return self.execute(context)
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
        registry.get(obj.sdfm.model_path)
        face.update(obj, force=True)
        level, message = face.status(obj)
        if level == 'ERROR':
            raise RuntimeError(message)
        return "model loaded"


CLASSES = (SDFM_OT_add_face, SDFM_OT_add_face_from_file, SDFM_OT_rebuild_mesh, SDFM_OT_reload_model)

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
