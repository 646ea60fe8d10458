"""Expression presets: reset, one-hot, solo, random plausible (seeded); face poses as pose assets
(save, apply, blend: core/poses.py)."""

import bpy
import numpy as np

from ...core import face, poses, view
from .. import base
from ..base import SdfmOperator, guarded_modal


def random_plausible(n, seed):
    """A sparse expression like those a face makes: 1–3 expressions at 0.3–1, the rest 0."""
    rng = np.random.default_rng(seed)
    b = np.zeros(n, dtype=np.float32)
    k = int(rng.integers(1, min(3, n) + 1))
    b[rng.choice(n, size=k, replace=False)] = rng.uniform(0.3, 1.0, size=k)
    return b


class SDFM_OT_reset_expression(SdfmOperator, bpy.types.Operator):
    """Set every blendweight to 0 (neutral)"""
    bl_idname = "sdfm.reset_expression"
    bl_label = "Reset Expression"
    needs_face = True

    def run(self, context):
        obj = context.active_object
        face.set_weights_silently(obj, np.zeros(len(obj.sdfm.weights)))


class SDFM_OT_one_hot(SdfmOperator, bpy.types.Operator):
    """Only this expression, at weight 1"""
    bl_idname = "sdfm.one_hot"
    bl_label = "One-hot Expression"
    needs_face = True
    index: bpy.props.IntProperty(name="Expression", default=-1, description="-1: the active one")

    def run(self, context):
        obj = context.active_object
        i = obj.sdfm.active_weight if self.index < 0 else self.index
        n = len(obj.sdfm.weights)
        if not 0 <= i < n:
            raise ValueError(f"expression index {i} out of range (0..{n - 1})")
        b = np.zeros(n, dtype=np.float32)
        b[i] = 1.0
        face.set_weights_silently(obj, b)


class SDFM_OT_solo(SdfmOperator, bpy.types.Operator):
    """Keep only this expression's weight, zero the others"""
    bl_idname = "sdfm.solo_expression"
    bl_label = "Solo Expression"
    needs_face = True
    index: bpy.props.IntProperty(name="Expression", default=0)

    def run(self, context):
        obj = context.active_object
        b = view.weights(obj)
        keep = np.zeros_like(b)
        keep[self.index] = b[self.index]
        face.set_weights_silently(obj, keep)


class SDFM_OT_random_expression(SdfmOperator, bpy.types.Operator):
    """A random plausible expression from the face's expression seed"""
    bl_idname = "sdfm.random_expression"
    bl_label = "Random Expression"
    needs_face = True
    next_seed: bpy.props.BoolProperty(name="Next Seed", default=True)

    def run(self, context):
        obj = context.active_object
        if self.next_seed:
            obj.sdfm.expression_seed += 1
        face.set_weights_silently(obj, random_plausible(len(obj.sdfm.weights), obj.sdfm.expression_seed))
        return f"expression seed {obj.sdfm.expression_seed}"


class SDFM_OT_save_face_pose(SdfmOperator, bpy.types.Operator):
    """Save the face's slider values as a pose asset (an Action marked as an asset, one key per
    slider at the current frame), as the pose library saves an armature's pose"""
    bl_idname = "sdfm.save_face_pose"
    bl_label = "Save Face Pose"
    needs_face = True
    name: bpy.props.StringProperty(name="Name", default="Face Pose")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def run(self, context):
        action = poses.save(context.active_object, self.name or "Face Pose", context.scene.frame_current)
        return f"saved pose asset {action.name}"


class _FacePoseUser(SdfmOperator):
    """Applies a face pose asset by `factor` (core/poses.py); the pose is named or the Asset
    Browser's active one."""
    needs_face = True
    pose: bpy.props.StringProperty(name="Pose", description="A face pose Action of this file; empty: the Asset Browser's active asset")
    flipped: bpy.props.BoolProperty(name="Flipped", default=False,
                                    description="Mirror the pose: left sliders take the right ones' values and back")

    def run(self, context):
        values, name = poses.from_context(context, self.pose)
        values = poses.flipped(values) if self.flipped else values
        lacking = poses.apply(context, context.active_object, values, self.factor)
        if lacking:
            self.warn([f"pose {name}: the face has no slider {', '.join(lacking)}"])
        return f"pose {name} at {self.factor:g}"


class SDFM_OT_apply_face_pose(_FacePoseUser, bpy.types.Operator):
    """Set the face's sliders to a face pose asset's values (keyed where auto-keying is on)"""
    bl_idname = "sdfm.apply_face_pose"
    bl_label = "Apply Face Pose"
    factor: bpy.props.FloatProperty(name="Factor", default=1.0, min=0.0, max=1.0, subtype='FACTOR',
                                    description="How far toward the pose the sliders move (1: the pose's values)")


class SDFM_OT_blend_face_pose(_FacePoseUser, bpy.types.Operator):
    """Move the face's sliders part of the way to a face pose asset's values, as the pose
    library's Blend Pose: from the UI, drag left and right to blend, click or Enter to keep,
    right-click or Esc to go back; from scripts, at Factor (keyed where auto-keying is on)"""
    bl_idname = "sdfm.blend_face_pose"
    bl_label = "Blend Face Pose"
    factor: bpy.props.FloatProperty(name="Factor", default=0.5, min=0.0, max=1.0, subtype='FACTOR',
                                    description="How far toward the pose the sliders move")
    DRAG_PIXELS = 300  # mouse travel from factor 0 to 1

    def invoke(self, context, event):
        if base.in_background() or event is None:
            return self.execute(context)
        try:
            values, self._name = poses.from_context(context, self.pose)
        except ValueError as exc:
            return self._fail(str(exc))
        self._pose = poses.flipped(values) if self.flipped else values
        obj = context.active_object
        self._start = view.weights(obj)
        self._x0 = event.mouse_x - self.factor * self.DRAG_PIXELS
        poses.apply(context, obj, self._pose, self.factor, start=self._start, key=False)
        context.window_manager.modal_handler_add(self)
        self._status(context)
        return {'RUNNING_MODAL'}

    def _status(self, context):
        context.workspace.status_text_set(f"Blend face pose {self._name}: {self.factor:.0%} "
                                          "(drag; click/Enter keeps, right-click/Esc cancels)")

    def cleanup(self, context):
        context.workspace.status_text_set(None)

    @guarded_modal
    def modal(self, context, event):
        obj = context.active_object
        if event.type == 'MOUSEMOVE':
            self.factor = min(max((event.mouse_x - self._x0) / self.DRAG_PIXELS, 0.0), 1.0)
            poses.apply(context, obj, self._pose, self.factor, start=self._start, key=False)
            self._status(context)
            return {'RUNNING_MODAL'}
        if event.type in {'LEFTMOUSE', 'RET', 'NUMPAD_ENTER'} and event.value == 'PRESS':
            self.cleanup(context)
            lacking = poses.apply(context, obj, self._pose, self.factor, start=self._start)
            if lacking:
                self.warn([f"pose {self._name}: the face has no slider {', '.join(lacking)}"])
            return {'FINISHED'}
        if event.type in {'RIGHTMOUSE', 'ESC'} and event.value == 'PRESS':
            self.cleanup(context)
            face.set_weights_silently(obj, self._start)
            return {'CANCELLED'}
        return {'RUNNING_MODAL'}


def asset_browser_menu(self, context):
    """The Asset Browser's context menu on a face pose (an Action asset) while a face is active."""
    asset = getattr(context, "asset", None)
    if asset is None or asset.id_type != 'ACTION' or not view.is_face(getattr(context, "active_object", None)):
        return
    layout = self.layout
    layout.separator()
    for op, text in ((SDFM_OT_apply_face_pose, "Apply Face Pose"), (SDFM_OT_blend_face_pose, "Blend Face Pose")):
        layout.operator(op.bl_idname, text=text).flipped = False
        layout.operator(op.bl_idname, text=f"{text} Flipped").flipped = True


class VIEW3D_AST_sdfm_face_poses(bpy.types.AssetShelf):
    """The face poses at the bottom of the 3D Viewport while a face is active, as the pose
    library's shelf shows armature poses: click to apply, drag to blend."""
    bl_space_type = 'VIEW_3D'
    bl_activate_operator = "SDFM_OT_apply_face_pose"
    bl_drag_operator = "SDFM_OT_blend_face_pose"

    @classmethod
    def poll(cls, context):
        return view.is_face(getattr(context, "active_object", None))

    @classmethod
    def asset_poll(cls, asset):
        return asset.id_type == 'ACTION' and poses.TAG in {tag.name for tag in asset.metadata.tags}


CLASSES = (SDFM_OT_reset_expression, SDFM_OT_one_hot, SDFM_OT_solo, SDFM_OT_random_expression,
           SDFM_OT_save_face_pose, SDFM_OT_apply_face_pose, SDFM_OT_blend_face_pose, VIEW3D_AST_sdfm_face_poses)
