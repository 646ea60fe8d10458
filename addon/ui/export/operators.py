"""Export the face's animation to USD."""

import bpy
from bpy_extras.io_utils import ExportHelper

from ...core import export_usd
from ..base import FrameScanOperator


class SDFM_OT_export_usd(FrameScanOperator, ExportHelper, bpy.types.Operator):
    """Export the active face's live animation over the scene range to USD (time-sampled points,
    UVs, albedo texture, optional blend-shape rig); from the UI with progress, Esc cancels"""
    bl_idname = "sdfm.export_usd"
    bl_label = "Export Face (USD)"
    bl_options = {'REGISTER'}  # writes a file, changes no data: nothing to undo
    verb = "exporting USD:"
    filename_ext = ".usdc"
    filter_glob: bpy.props.StringProperty(default="*.usd;*.usda;*.usdc", options={'HIDDEN'})
    blendshapes: bpy.props.BoolProperty(name="Blend-Shape Rig", default=False,
                                        description="Also write the linear bake as UsdSkel blend shapes with animated weights")
    texture: bpy.props.BoolProperty(name="Albedo Texture", default=True)

    def finish(self, context, scanned):
        r = export_usd.export(context, context.active_object, bpy.path.abspath(self.filepath),
                              blendshapes=self.blendshapes, with_texture=self.texture, scanned=scanned)
        return f"{r['frames']} frames of {r['vertices']} vertices written to {r['path']}"

    def execute(self, context):  # after the file browser: modal from the UI
        return self.start(context) if self.wants_modal() else super().execute(context)


def menu_entry(self, context):
    self.layout.operator(SDFM_OT_export_usd.bl_idname, text="sdfm Face (.usd)")


CLASSES = (SDFM_OT_export_usd,)
