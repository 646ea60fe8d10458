"""sdfm: Semantic Deep Face Models in Blender. One explicit registration list; register() and
unregister() are idempotent (safe to call twice, and after a failed half-registration)."""

import bpy

from . import preferences
from .core import blender_compat, handlers, identity_gallery, registry, state
from .ui.apps import operators as apps_ops, panel as apps_panel
from .ui.bake import operators as bake_ops, panel as bake_panel
from .ui.export import operators as export_ops
from .ui.expression import operators as expression_ops, panel as expression_panel, properties as expression_props
from .ui.face import operators as face_ops, panel as face_panel, properties as face_props
from .ui.identity import operators as identity_ops, panel as identity_panel, properties as identity_props
from .ui.model import operators as model_ops, properties as model_props
from .ui.texture import operators as texture_ops, panel as texture_panel

# Order matters: property groups before the groups that hold them, parent panels before children.
CLASSES = (
    *expression_props.CLASSES, *identity_props.CLASSES, *face_props.CLASSES, *model_props.CLASSES,
    *preferences.CLASSES,
    *model_ops.CLASSES, *face_ops.CLASSES, *identity_ops.CLASSES, *expression_ops.CLASSES,
    *texture_ops.CLASSES, *bake_ops.CLASSES, *export_ops.CLASSES, *apps_ops.CLASSES,
    *face_panel.CLASSES, *identity_panel.CLASSES, *expression_panel.CLASSES, *texture_panel.CLASSES,
    *bake_panel.CLASSES, *apps_panel.CLASSES,
)
POINTERS = ((bpy.types.Object, "sdfm", face_props.SDFM_PG_face), (bpy.types.Scene, "sdfm", model_props.SDFM_PG_scene))


def _registered(cls):
    return getattr(cls, "is_registered", False)


def register():
    unregister()  # idempotent: a second register replaces the first cleanly
    blender_compat.unregister_at_exit(unregister)  # also a half-finished registration
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    for owner, attr, group in POINTERS:
        setattr(owner, attr, bpy.props.PointerProperty(type=group, override={'LIBRARY_OVERRIDABLE'}))
    handlers.register()
    bpy.types.TOPBAR_MT_file_export.append(export_ops.menu_entry)
    bpy.types.ASSETBROWSER_MT_context_menu.append(expression_ops.asset_browser_menu)
    prefs = preferences.preferences()
    if prefs is not None:
        registry.set_device(prefs.device)
        preferences.apply_threads(prefs.threads)
    preferences.ensure_on_path(preferences.torch_target_dir(prefs, create=False))


def unregister():
    blender_compat.cancel_unregister_at_exit(unregister)
    handlers.unregister()
    for menu, entry in ((bpy.types.TOPBAR_MT_file_export, export_ops.menu_entry),
                        (bpy.types.ASSETBROWSER_MT_context_menu, expression_ops.asset_browser_menu)):
        try:
            menu.remove(entry)
        except (AttributeError, ValueError):
            pass
    for owner, attr, _ in POINTERS:
        if attr in owner.bl_rna.properties and hasattr(owner, attr):
            try:
                delattr(owner, attr)
            except (AttributeError, RuntimeError):
                pass
    for cls in reversed(CLASSES):
        if _registered(cls):
            bpy.utils.unregister_class(cls)
    identity_gallery.release()
    state.reset(unregistering=True)
