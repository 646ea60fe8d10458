"""Texture settings and actions."""

import bpy

from ...core import face
from ..base import SdfmPanel


class SDFM_PT_texture(SdfmPanel, bpy.types.Panel):
    bl_label = "Texture"
    bl_parent_id = "SDFM_PT_face"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return face.is_face(context.active_object)

    def draw(self, context):
        props = context.active_object.sdfm
        layout = self.layout
        layout.prop(props, "texture_size")
        layout.prop(props, "sr_path")
        layout.prop(props, "pack_texture")
        row = layout.row(align=True)
        row.operator("sdfm.update_texture", text="Update").super_res = False
        sub = row.row(align=True)
        sub.enabled = bool(props.sr_path)
        sub.operator("sdfm.update_texture", text="Super-resolve 1024²").super_res = True


CLASSES = (SDFM_PT_texture,)
