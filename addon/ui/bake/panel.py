"""Bakes that let the face leave the add-on."""

import bpy

from ...core import state
from ..base import FaceSubPanel


class SDFM_PT_bake(FaceSubPanel, bpy.types.Panel):
    bl_label = "Bake"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.operator("sdfm.bake_shape_keys", icon='SHAPEKEY_DATA')
        r = state.reports.bake
        if r:
            layout.label(text=f"linear vs live: max {r['max_mm']:.3f} mm, RMS {r['rms_mm']:.3f} mm")
        layout.operator("sdfm.bake_point_cache", icon='FILE_CACHE')
        layout.operator("sdfm.export_usd", icon='EXPORT')


CLASSES = (SDFM_PT_bake,)
