"""Add Face, Rebuild Mesh, Reload Model."""

import bpy

from ...core import face, identity, registry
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


CLASSES = (SDFM_OT_add_face, SDFM_OT_rebuild_mesh, SDFM_OT_reload_model)
