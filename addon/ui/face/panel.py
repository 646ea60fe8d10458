"""The sidebar's Face tab: native status, model, add faces, and the active face's status."""

import bpy

from ...core import builtin_head, native, registry, view
from ...preferences import ADDON
from ..base import SdfmPanel, draw_status, _wrap


def _names_differ(obj):
    """The face's sliders are not the loaded model's expression list (a model with another list)."""
    try:
        model = view.model_of(obj)
    except registry.ModelUnavailable:
        return False
    return [w.name for w in obj.sdfm.weights] != list(model.expressions)


class SDFM_PT_face(SdfmPanel, bpy.types.Panel):
    bl_label = "Semantic Deep Face"

    def draw(self, context):
        layout = self.layout
        ok, message = native.status()
        if not ok:
            box = layout.box()
            for i, line in enumerate(_wrap(message, 48)):
                box.label(text=line, icon='ERROR' if i == 0 else 'BLANK1')
            box.operator("preferences.addon_show", text="Open Preferences").module = ADDON
        scene = context.scene.sdfm
        layout.operator("sdfm.add_builtin_head", icon='USER')
        if not builtin_head.is_shipped():
            layout.label(text="This zip was built without the built-in head", icon='INFO')
        col = layout.column(align=True)
        col.prop(scene, "model_path", text="")
        row = col.row(align=True)
        row.operator("sdfm.load_model", icon='FILE_FOLDER')
        row.operator("sdfm.add_face", icon='USER')
        prefs = context.preferences.addons.get(ADDON)
        for item in (prefs.preferences.model_files if prefs is not None else ()):
            if item.path:
                col.operator("sdfm.use_model", text=bpy.path.basename(item.path), icon='FILE').filepath = item.path
        err = registry.error(scene.model_path) if scene.model_path else None
        if err:
            layout.label(text=err[:80], icon='ERROR')
        box = layout.box()
        box.operator("sdfm.add_demo_face", icon='EXPERIMENTAL')
        row = box.row(align=True)
        row.prop(scene, "demo_subjects")
        row.prop(scene, "demo_vertices")
        row.prop(scene, "demo_epochs")
        obj = context.active_object
        if view.is_face(obj):
            layout.separator()
            layout.label(text=f"{obj.name}: {bpy.path.basename(obj.sdfm.model_path)}", icon='MESH_DATA')
            draw_status(layout, obj)
            if _names_differ(obj):
                layout.operator("sdfm.adopt_expressions", icon='SORTALPHA')
            row = layout.row(align=True)
            row.operator("sdfm.reload_model", icon='FILE_REFRESH')
            row.operator("sdfm.rebuild_mesh", icon='MOD_REMESH')


CLASSES = (SDFM_PT_face,)
