"""The Apps panel: retargeting, editing and landmark capture on the active face."""

import bpy

from ..base import FaceSubPanel


class SDFM_PT_apps(FaceSubPanel, bpy.types.Panel):
    bl_label = "Apps"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        col.label(text="Retarget", icon='ARMATURE_DATA')
        col.operator("sdfm.retarget_performance", text="Performance File", icon='FILE')
        col.operator("sdfm.import_arkit", text="ARKit Capture (Live Link Face)", icon='OUTLINER_OB_CAMERA')
        col.operator("sdfm.retarget_mesh_sequence", text="Mesh Sequence", icon='FILE_FOLDER')
        col.operator("sdfm.retarget_from_face", text="From Another Face", icon='USER')
        col = layout.column(align=True)
        col.label(text="Edit", icon='GRAPH')
        col.operator("sdfm.edit_expression", icon='IPO_EASE_IN_OUT')
        col = layout.column(align=True)
        col.label(text="Landmark Capture", icon='TRACKER')
        col.operator("sdfm.capture_landmark_file", text="Landmark File", icon='FILE')
        col.operator("sdfm.capture_clip", text="Movie Clip Tracks", icon='SEQUENCE')


CLASSES = (SDFM_PT_apps,)
