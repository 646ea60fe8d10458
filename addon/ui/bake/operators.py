"""Bake to shape keys (with the linear-vs-live error) and to a PC2 point cache; both scan the
scene's frames with progress and Esc to cancel from the UI (base.FrameScanOperator)."""

import bpy
from bpy_extras.io_utils import ExportHelper

from ...core import bake, state
from ..base import FrameScanOperator


class SDFM_OT_bake_shape_keys(FrameScanOperator, bpy.types.Operator):
    """Copy the face with real shape keys (neutral Basis + one key per expression at weight 1)
    and report how far the linear bake departs from the live mesh on the scene's animation"""
    bl_idname = "sdfm.bake_shape_keys"
    bl_label = "Bake Shape Keys"
    verb = "baking shape keys:"

    def finish(self, context, scanned):
        copy, report = bake.to_shape_keys(context, context.active_object, scanned=scanned)
        state.reports.bake = report  # the last shape-key bake's numbers, for the panel and tests
        note = f" ({report['note']})" if report["note"] else ""
        return (f"{copy.name}: linear bake vs live mesh over {report['frames']} frames: max "
                f"{report['max_mm']:.3f} mm, RMS {report['rms_mm']:.3f} mm{note}")

    def invoke(self, context, event):
        return self.start(context) if self.wants_modal() else self.execute(context)


class SDFM_OT_bake_point_cache(FrameScanOperator, ExportHelper, bpy.types.Operator):
    """Bake the live animation over the scene range into a PC2 point cache"""
    bl_idname = "sdfm.bake_point_cache"
    bl_label = "Bake Point Cache"
    filename_ext = ".pc2"
    filter_glob: bpy.props.StringProperty(default="*.pc2", options={'HIDDEN'})
    add_modifier: bpy.props.BoolProperty(name="Add Cached Copy", default=True,
                                         description="Add a copy of the face that plays the cache with a Mesh Cache modifier")
    verb = "baking the point cache:"

    def finish(self, context, scanned):
        r = bake.to_point_cache(context, context.active_object, bpy.path.abspath(self.filepath),
                                add_modifier=self.add_modifier, scanned=scanned)
        return f"{r['frames']} frames of {r['vertices']} vertices written to {r['path']}"

    def execute(self, context):  # after the file browser: modal from the UI
        return self.start(context) if self.wants_modal() else super().execute(context)


CLASSES = (SDFM_OT_bake_shape_keys, SDFM_OT_bake_point_cache)
