"""The app handlers that keep faces live: frame changes (also while rendering `-a`), driver and
other depsgraph changes, undo/redo (re-decode from the restored sliders) and file load (re-bind
models by path). Each is wrapped so that no exception escapes into Blender."""

import functools
import traceback

import bpy
from bpy.app.handlers import persistent

from . import builtin_head, face, registry, state, texture, view


def record_error(where, exc):
    """Keeps (where, message) of an exception a handler or callback swallowed: state.reports."""
    state.reports.handler_error = (where, f"{type(exc).__name__}: {exc}")


def never_raise(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            record_error(fn.__name__, exc)
            print(f"sdfm: {fn.__name__} failed:\n{traceback.format_exc()}")
            return None
    return wrapper


def _scene_and_depsgraph(args):
    scene = args[0] if args and isinstance(args[0], bpy.types.Scene) else None
    dg = args[1] if len(args) > 1 and isinstance(args[1], bpy.types.Depsgraph) else None
    return scene, dg


def update_all(scene=None, depsgraph=None, force=False):
    for obj in view.faces(scene):
        face.update(obj, depsgraph, force=force)


@persistent
@never_raise
def on_frame_change(*args):
    scene, dg = _scene_and_depsgraph(args)
    update_all(scene, dg)


@persistent
@never_raise
def on_depsgraph_update(*args):
    # Drivers and other indirect changes reach the sliders without an RNA update callback;
    # update() compares against what each mesh was decoded from, so our own mesh.update()
    # coming back through here does nothing.
    if face.is_suspended():
        return
    scene, dg = _scene_and_depsgraph(args)
    update_all(scene, dg)


@persistent
@never_raise
def on_undo_redo(*args):
    # The restored mesh may not match the restored sliders (and Python caches hold no pointers
    # into the old data): re-decode every face from what undo restored.
    face.forget_all()
    update_all(force=True)


@persistent
@never_raise
def on_load(*args):
    """Re-binds each face to its model by path; a missing model is reported and the mesh kept.
    A built-in head saved where the extension lived elsewhere binds to this extension's."""
    state.reset()
    for scene in bpy.data.scenes:
        builtin_head.rebind(scene.sdfm)
    for obj in view.faces():
        builtin_head.rebind(obj.sdfm)
        try:
            view.model_of(obj)
        except registry.ModelUnavailable as exc:
            view.set_status(obj, 'ERROR', f"{exc}; the mesh keeps its last shape")
            continue
        face.update(obj, force=True)
    texture.flush()  # generated textures are not saved unless packed: regenerate them


@persistent
@never_raise
def on_save(*args):
    """Packs the albedo of faces that ask for it, so the .blend carries its textures."""
    for obj in view.faces():
        if obj.sdfm.pack_texture:
            texture.pack(obj)


@persistent
@never_raise
def on_render_init(*args):
    texture.set_rendering(True)
    scene, dg = _scene_and_depsgraph(args)
    for obj in view.faces(scene):
        texture.request(obj, dg)


@persistent
@never_raise
def on_render_done(*args):
    texture.set_rendering(False)


HANDLERS = (
    ("frame_change_post", on_frame_change),
    ("depsgraph_update_post", on_depsgraph_update),
    ("undo_post", on_undo_redo),
    ("redo_post", on_undo_redo),
    ("load_post", on_load),
    ("save_pre", on_save),
    ("render_init", on_render_init),
    ("render_complete", on_render_done),
    ("render_cancel", on_render_done),
)


def register():
    for name, fn in HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        for old in [h for h in handlers if getattr(h, "__name__", None) == fn.__name__
                    and getattr(h, "__module__", None) == fn.__module__]:
            handlers.remove(old)  # idempotent, also across add-on reloads
        handlers.append(fn)


def unregister():
    texture.stop_timer()
    for name, fn in HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        for old in [h for h in handlers if getattr(h, "__name__", None) == fn.__name__
                    and getattr(h, "__module__", None) == fn.__module__]:
            handlers.remove(old)
