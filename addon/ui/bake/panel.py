"""Bakes that let the face leave the add-on."""

import bpy

from ...core import face
from ..base import SdfmPanel
from . import operators


class SDFM_PT_bake(SdfmPanel, bpy.types.Panel):
    bl_label = "Bake"
    bl_parent_id = "SDFM_PT_face"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return face.is_face(context.active_object)

    def draw(self, context):
        layout = self.layout
        layout.operator("sdfm.bake_shape_keys", icon='SHAPEKEY_DATA')
        r = operators.last_report
        if r:
            layout.label(text=f"linear vs live: max {r['max_mm']:.3f} mm, RMS {r['rms_mm']:.3f} mm")
        layout.operator("sdfm.bake_point_cache", icon='FILE_CACHE')


CLASSES = (SDFM_PT_bake,)
