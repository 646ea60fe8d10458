"""Texture settings and actions."""

import bpy

from ..base import FaceSubPanel


class SDFM_PT_texture(FaceSubPanel, bpy.types.Panel):
    bl_label = "Texture"
    bl_options = {'DEFAULT_CLOSED'}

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
