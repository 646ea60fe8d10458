"""Update the albedo texture now, or super-resolve it."""

import bpy

from ...core import texture
from ..base import SdfmOperator


class SDFM_OT_update_texture(SdfmOperator, bpy.types.Operator):
    """Write the current albedo into the face's texture (low resolution, or super-resolved)"""
    bl_idname = "sdfm.update_texture"
    bl_label = "Update Texture"
    bl_options = {'REGISTER'}
    needs_face = True
    super_res: bpy.props.BoolProperty(name="Super-resolution", default=False)

    def run(self, context):
        message = texture.update_now(context.active_object, super_res=self.super_res)
        if message:
            raise RuntimeError(message)
        return "texture updated"


CLASSES = (SDFM_OT_update_texture,)
