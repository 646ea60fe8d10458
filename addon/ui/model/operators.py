"""Load Model and Add Demo Face."""

import bpy
from bpy_extras.io_utils import ImportHelper

from ...core import demo, face, identity, registry
from .. import base
from ..base import SdfmOperator, WorkerOperator, guarded_modal


class SDFM_OT_load_model(SdfmOperator, ImportHelper, bpy.types.Operator):
    """Load a face model file; new faces use it"""
    bl_idname = "sdfm.load_model"
    bl_label = "Load Model"
    filter_glob: bpy.props.StringProperty(default="*.sdfm;*.safetensors", options={'HIDDEN'})

    def run(self, context):
        model = registry.get(self.filepath)
        context.scene.sdfm.model_path = self.filepath
        # Faces bound to other models keep decoding with theirs (the registry holds every model).
        return (f"loaded {bpy.path.basename(self.filepath)}: {model.vertex_count} vertices, "
                f"{len(model.expressions)} expressions, unit {model.unit}")


class SDFM_OT_use_model(SdfmOperator, bpy.types.Operator):
    """Use this model file (from the preferences) for new faces"""
    bl_idname = "sdfm.use_model"
    bl_label = "Use Model"
    filepath: bpy.props.StringProperty(subtype='FILE_PATH')

    def run(self, context):
        return SDFM_OT_load_model.run(self, context)


class SDFM_OT_add_demo_face(WorkerOperator, bpy.types.Operator):
    """Synthesize a tiny face database, train a small demo model on it and add a face: shows that
    training works (minutes; Esc cancels). The built-in head needs no training"""
    bl_idname = "sdfm.add_demo_face"
    bl_label = "Add Demo Face (trains a small model)"

    out_dir: bpy.props.StringProperty(name="Folder", subtype='DIR_PATH', default="")

    def _settings(self, context):
        s = context.scene.sdfm
        return (self.out_dir or demo.default_dir(), s.demo_subjects, s.demo_vertices, s.demo_seed, s.demo_epochs)

    def run(self, context):  # synchronous (background mode, scripts)
        path = demo.run(*self._settings(context))
        return _add_face(context, path)

    def invoke(self, context, event):
        if base.in_background():
            return self.execute(context)
        self._state = {"stage": "starting", "done": 0, "total": 0, "message": "", "cancel": False,
                       "result": None, "error": None}
        settings = self._settings(context)
        state = self._state

        def progress(stage, done, total, message=None):
            state.update(stage=stage, done=done, total=total, message=message or "")
            return state["cancel"]

        self.start_worker(context, "sdfm demo", lambda: demo.run(*settings, progress=progress), 0.2)
        wm = context.window_manager
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    @guarded_modal
    def modal(self, context, event):
        state = self._state
        if event.type == 'ESC':
            state["cancel"] = True
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        wm = context.window_manager
        if state["total"]:
            wm.progress_update(100.0 * state["done"] / state["total"])
        text = f"sdfm demo: {state['stage']} {state['done']}/{state['total']} {state['message']}  (Esc cancels)"
        context.workspace.status_text_set(text)
        if self._thread.is_alive():
            return {'RUNNING_MODAL'}
        self.cleanup(context)
        if state["error"]:
            return self._fail(f"demo face failed: {state['error']}")
        try:
            self.report({'INFO'}, _add_face(context, state["result"]))
        except Exception as exc:
            return self._fail(str(exc))
        return {'FINISHED'}


    def cleanup(self, context):
        self._state["cancel"] = True  # a worker still running stops at its next progress call
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)


def _add_face(context, path):
    model = registry.get(path)
    context.scene.sdfm.model_path = path
    obj = face.create(context, path, identity.mean_code(model), name="Demo Face")
    _select(context, obj)
    return f"demo model {path}: face added"


def _select(context, obj):
    for o in context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


CLASSES = (SDFM_OT_load_model, SDFM_OT_use_model, SDFM_OT_add_demo_face)
