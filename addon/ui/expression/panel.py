"""The sliders in collapsible groups (brows, eyes, cheeks, nose, jaw, mouth, tongue, other:
core/expression_groups.py), the whole list filterable like the shape-key list, per-row solo and
one-hot; and the face poses (pose assets) to save, apply and blend."""

import bpy

from ...core import expression_groups, poses
from ..base import FaceSubPanel


def slider_row(layout, item, index):
    """One slider: value, mute, solo and one-hot (the grouped rows and the list's rows)."""
    row = layout.row(align=True)
    sub = row.row(align=True)
    sub.active = not item.mute
    sub.prop(item, "value", text=item.name, slider=True)
    row.prop(item, "mute", text="", emboss=False, icon='CHECKBOX_DEHLT' if item.mute else 'CHECKBOX_HLT')
    op = row.operator("sdfm.solo_expression", text="", icon='SOLO_ON', emboss=False)
    op.index = index
    op = row.operator("sdfm.one_hot", text="", icon='KEYTYPE_KEYFRAME_VEC', emboss=False)
    op.index = index


class SDFM_UL_weights(bpy.types.UIList):
    # The default filter_items filters by name (the search field under the list) and sorts.
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        slider_row(layout, item, index)


class SDFM_PT_expression(FaceSubPanel, bpy.types.Panel):
    bl_label = "Expression"

    def draw(self, context):
        props = context.active_object.sdfm
        layout = self.layout
        row = layout.row(align=True)
        row.operator("sdfm.reset_expression", text="Reset", icon='LOOP_BACK')
        row.operator("sdfm.one_hot", text="One-hot").index = -1
        row = layout.row(align=True)
        row.operator("sdfm.random_expression", text="Random", icon='RNDCURVE')
        row.prop(props, "expression_seed", text="Seed")
        weights = props.weights
        for group, members in expression_groups.grouped([w.name for w in weights]):
            # layout.panel (4.1+): a collapsible sub-panel whose open state Blender keeps per region.
            header, body = layout.panel(f"sdfm_expression_{group.lower()}", default_closed=False)
            header.label(text=f"{group} ({len(members)})")
            if body is not None:
                for i in members:
                    slider_row(body, weights[i], i)
        header, body = layout.panel("sdfm_expression_all", default_closed=True)
        header.label(text=f"All Sliders ({len(weights)})")
        if body is not None:
            body.template_list("SDFM_UL_weights", "", props, "weights", props, "active_weight", rows=6)


class SDFM_PT_face_poses(FaceSubPanel, bpy.types.Panel):
    """Face poses of this file (pose assets; the Asset Browser and the viewport's asset shelf list
    them too, with those of the asset libraries)."""
    bl_label = "Poses"
    bl_parent_id = "SDFM_PT_expression"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.operator("sdfm.save_face_pose", text="Save Pose Asset", icon='ASSET_MANAGER')
        for action in poses.poses_in_file():
            row = layout.row(align=True)
            row.label(text=action.name, icon='ACTION')
            row.operator("sdfm.apply_face_pose", text="Apply").pose = action.name
            row.operator("sdfm.blend_face_pose", text="Blend").pose = action.name


CLASSES = (SDFM_UL_weights, SDFM_PT_expression, SDFM_PT_face_poses)
