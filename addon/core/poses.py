"""Face poses as Blender's pose library keeps them: a pose asset is an Action marked as an asset
that holds one key per slider at one frame (the pose library's armature poses hold one key per
bone channel the same way). Its F-curves animate `sdfm.weights["name"].value` — the slider's name,
not its index — so a pose saved on one face applies to any face whose model has those
expressions. Applying sets the sliders to the pose; blending moves them a factor of the way
there, as the pose library's blend does; with auto-keying on, the changed sliders are keyed at
the current frame, as the pose library keys bones."""

import re

import bpy
import numpy as np

from . import face, view
from .blender_compat import action_first_curves, asset_local_id, new_action_curves

TAG = "sdfm face pose"
_SLIDER_PATH = re.compile(r'^sdfm\.weights\["((?:[^"\\]|\\.)*)"\]\.value$')


def slider_path(name):
    """The data path of the slider named `name` (the name form animation.weight_fcurve reads)."""
    return f'sdfm.weights["{bpy.utils.escape_identifier(name)}"].value'


def save(obj, name, frame):
    """A new pose asset named `name` holding the face's slider values (one key each at `frame`)."""
    action = bpy.data.actions.new(name)
    # actions.new() gives a user and asset_mark() another (the pose library clears the first).
    action.user_clear()
    curves = new_action_curves(action, obj)
    for w in obj.sdfm.weights:
        fc = curves.new(slider_path(w.name), index=0)
        fc.keyframe_points.insert(frame, float(w.value), options={'FAST'})
    action.asset_mark()
    action.asset_data.description = f"sdfm face pose: {len(obj.sdfm.weights)} sliders of {obj.name}"
    action.asset_data.tags.new(TAG, skip_if_exists=True)
    return action


def values_of(action):
    """{slider name: value} of a pose action; empty if it animates no sdfm slider."""
    curves = action_first_curves(action)
    out = {}
    for fc in curves if curves is not None else ():
        m = _SLIDER_PATH.match(fc.data_path)
        if m and len(fc.keyframe_points):
            out[bpy.utils.unescape_identifier(m.group(1))] = float(fc.evaluate(fc.keyframe_points[0].co[0]))
    return out


# Side suffixes a mirrored pose swaps: ICT-FaceKit's, ARKit's, snake case and Blender's bones'.
_SIDES = (("_L", "_R"), ("Left", "Right"), ("_left", "_right"), (".L", ".R"))


def mirrored_name(name):
    """The expression on the other side (`eyeBlink_L` ↔ `eyeBlink_R`, `mouthSmileLeft` ↔
    `mouthSmileRight`, `smile_left` ↔ `smile_right`); a name with no side is its own mirror."""
    for left, right in _SIDES:
        if name.endswith(left):
            return name[: -len(left)] + right
        if name.endswith(right):
            return name[: -len(right)] + left
    return name


def flipped(pose):
    """The pose mirrored left to right, as the pose library's Apply Pose Flipped."""
    return {mirrored_name(name): value for name, value in pose.items()}


def is_face_pose(action):
    return isinstance(action, bpy.types.Action) and bool(values_of(action))


def apply(context, obj, pose, factor=1.0, start=None, key=True):
    """Moves the face's sliders `factor` of the way from `start` (their values now by default) to
    `pose` ({name: value}; 1: the pose's values), keyed at the current frame where auto-keying
    is on (and `key`). Returns the pose's names the face lacks."""
    weights = obj.sdfm.weights
    index = {w.name: i for i, w in enumerate(weights)}
    current = view.weights(obj) if start is None else np.asarray(start, np.float32)
    target = current.copy()
    for name, value in pose.items():
        if name in index:
            target[index[name]] = value
    moved = current + np.float32(factor) * (target - current)
    face.set_weights_silently(obj, np.clip(moved, -1.0, 2.0))  # the sliders' hard range
    if key and context.scene.tool_settings.use_keyframe_insert_auto:
        frame = context.scene.frame_current
        for name in pose:
            if name in index:
                weights[index[name]].keyframe_insert("value", frame=frame)
    return [name for name in pose if name not in index]


def from_context(context, name=""):
    """{slider name: value} and the name of the pose an operator applies: the Action `name` of
    this file, else the Asset Browser's active asset (this file's, or read from its library
    file). Raises ValueError saying what is missing or wrong."""
    if name:
        action = bpy.data.actions.get(name)
        if action is None:
            raise ValueError(f"no pose asset named {name!r} in this file")
        return _checked(action), action.name
    action = asset_local_id(context)
    if action is not None:
        return _checked(action), action.name
    asset = getattr(context, "asset", None)
    if asset is None:
        raise ValueError("no pose given: pick a face pose in the Asset Browser or name one")
    if asset.id_type != 'ACTION' or not asset.full_library_path:
        raise ValueError(f"asset {asset.name!r} is not an Action in a library file")
    with bpy.types.BlendData.temp_data() as temp:
        with temp.libraries.load(asset.full_library_path) as (_, data_to):
            data_to.actions = [asset.name]
        return _checked(data_to.actions[0]), asset.name


def _checked(action):
    if not isinstance(action, bpy.types.Action):
        raise ValueError(f"{action.name!r} is not an Action")
    values = values_of(action)
    if not values:
        raise ValueError(f"action {action.name!r} is not a face pose (it keys no sdfm slider)")
    return values


def poses_in_file():
    """This file's face pose assets, by name."""
    return sorted((a for a in bpy.data.actions if a.asset_data is not None and is_face_pose(a)), key=lambda a: a.name)
