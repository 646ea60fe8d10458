"""Update the albedo texture now, or super-resolve it (in a worker thread in the UI, so the
interface stays responsive while the network runs)."""

import bpy

from ...core import texture
from .. import base
from ..base import WorkerOperator, guarded_modal


class SDFM_OT_update_texture(WorkerOperator, bpy.types.Operator):
    """Write the current albedo into the face's texture (low resolution, or super-resolved)"""
    bl_idname = "sdfm.update_texture"
    bl_label = "Update Texture"
    needs_face = True
    super_res: bpy.props.BoolProperty(name="Super-resolution", default=False)

    def run(self, context):
        message = texture.update_now(context.active_object, super_res=self.super_res)
        if message:
            raise RuntimeError(message)
        return "texture updated"

    def invoke(self, context, event):
        if not self.super_res or base.in_background():
            return self.execute(context)
        try:
            prepared = texture.prepare(context.active_object, super_res=True)
            if isinstance(prepared, str):
                raise RuntimeError(prepared)
            self._image_name = prepared[0].name
            obj = context.active_object
            sr = texture.resolver(obj.sdfm.sr_path)
        except Exception as exc:
            return self._fail(str(exc))
        low, size = prepared[1], prepared[2]
        self._state = {"result": None, "error": None}
        self.start_worker(context, "sdfm super-resolution", lambda: texture.super_resolve_with(sr, low, size), 0.1)
        context.workspace.status_text_set("sdfm: super-resolving the albedo texture…")
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    @guarded_modal
    def modal(self, context, event):
        if event.type != 'TIMER' or self._thread.is_alive():
            return {'PASS_THROUGH'}
        self.cleanup(context)
        if self._state["error"]:
            return self._fail(f"super-resolution failed: {self._state['error']}")
        image = bpy.data.images.get(self._image_name)
        if image is None:
            return self._fail("the texture image was removed while super-resolving")
        rgb, size = self._state["result"]
        texture.write_image(image, rgb, size)
        self.report({'INFO'}, f"texture super-resolved to {size}²")
        return {'FINISHED'}


    def cleanup(self, context):
        context.window_manager.event_timer_remove(self._timer)
        context.workspace.status_text_set(None)


CLASSES = (SDFM_OT_update_texture,)
