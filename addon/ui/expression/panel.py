"""The blendweight list: filterable like the shape-key list, with per-row solo and reset."""

import bpy

from ..base import FaceSubPanel


class SDFM_UL_weights(bpy.types.UIList):
    # The default filter_items filters by name (the search field under the list) and sorts.
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        sub = row.row(align=True)
        sub.active = not item.mute
        sub.prop(item, "value", text=item.name, slider=True)
        row.prop(item, "mute", text="", emboss=False, icon='CHECKBOX_DEHLT' if item.mute else 'CHECKBOX_HLT')
        op = row.operator("sdfm.solo_expression", text="", icon='SOLO_ON', emboss=False)
        op.index = index
        op = row.operator("sdfm.one_hot", text="", icon='KEYTYPE_KEYFRAME_VEC', emboss=False)
        op.index = index


class SDFM_PT_expression(FaceSubPanel, bpy.types.Panel):
    bl_label = "Expression"

    def draw(self, context):
        props = context.active_object.sdfm
        layout = self.layout
        layout.template_list("SDFM_UL_weights", "", props, "weights", props, "active_weight", rows=6)
        row = layout.row(align=True)
        row.operator("sdfm.reset_expression", text="Reset", icon='LOOP_BACK')
        row.operator("sdfm.one_hot", text="One-hot").index = -1
        row = layout.row(align=True)
        row.operator("sdfm.random_expression", text="Random", icon='RNDCURVE')
        row.prop(props, "expression_seed", text="Seed")


CLASSES = (SDFM_UL_weights, SDFM_PT_expression)
