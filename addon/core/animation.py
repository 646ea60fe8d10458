"""The sliders' animation as F-curves: finding and creating them (legacy or slotted actions, through
blender_compat), writing sampled blendweights as keyframes, and splitting a curve exactly at a frame so
an edit of a range leaves every frame outside it unchanged."""

import bpy
import numpy as np

from .blender_compat import action_curves, action_slot


def path_of(index):
    """The data path of slider `index` (what keyframe_insert on `sdfm.weights[i]` writes)."""
    return f"sdfm.weights[{index}].value"


def _curves_of(action, slot):
    curves = action_curves(action, slot)
    return list(curves) if curves is not None else []


def all_curve_collections(obj):
    """Every F-curve collection that animates `obj`: the active action, the NLA strips' actions
    and the drivers."""
    ad = obj.animation_data
    if ad is None:
        return []
    out = []
    if ad.action is not None:
        out.append(action_curves(ad.action, action_slot(ad)))
    for track in ad.nla_tracks:
        for strip in track.strips:
            if strip.action is not None and strip.action != ad.action:
                out.append(action_curves(strip.action, action_slot(strip)))
    out.append(ad.drivers)
    return [c for c in out if c is not None]


def fcurves(obj):
    """The object's action F-curves by data path."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return {}
    return {fc.data_path: fc for fc in _curves_of(ad.action, action_slot(ad))}


def weight_fcurve(obj, index, create=False):
    """The F-curve of slider `index` (by index path, or the name path a user may have typed);
    with `create`, a new empty one if there is none (made by keying the slider and removing the
    key: that works on every supported Blender, slotted actions or not)."""
    curves = fcurves(obj)
    name = obj.sdfm.weights[index].name
    fc = curves.get(path_of(index)) or curves.get(f'sdfm.weights["{name}"].value')
    if fc is None and create:
        obj.sdfm.weights[index].keyframe_insert("value", frame=bpy.context.scene.frame_current)
        fc = fcurves(obj)[path_of(index)]
        remove_keys(fc, -np.inf, np.inf)
    return fc


def remove_curve(obj, fc):
    """Removes one of the object's action F-curves (the slider then keeps its plain value)."""
    ad = obj.animation_data
    curves = action_curves(ad.action, action_slot(ad))
    curves.remove(fc)


def weight_curves(obj):
    """{slider name: F-curve} for the sliders that are animated."""
    out = {}
    for i, w in enumerate(obj.sdfm.weights):
        fc = weight_fcurve(obj, i)
        if fc is not None:
            out[w.name] = fc
    return out


def remove_keys(fc, lo, hi, inclusive=True):
    """Removes the keyframes with lo <= frame <= hi (or lo < frame < hi)."""
    points = fc.keyframe_points
    frames = [kp.co[0] for kp in points]
    # By index, last first: removing shifts the later keys, so held references would go stale.
    for i in reversed(range(len(frames))):
        if lo <= frames[i] <= hi if inclusive else lo < frames[i] < hi:
            points.remove(points[i], fast=True)


def add_keys(fc, frames, values, interpolation='LINEAR'):
    """Adds keyframes (frames, values) in one block; the samples are exact, so LINEAR (no
    overshoot between per-frame samples) is the default."""
    frames = np.asarray(frames, dtype=np.float32)
    values = np.asarray(values, dtype=np.float32)
    points = fc.keyframe_points
    start = len(points)
    points.add(len(frames))
    # One foreach_set per attribute over the whole curve, not RNA access per key (a take of
    # 1000 frames × 50 sliders is 50,000 keys).
    n = len(points)
    co = np.empty(2 * n, dtype=np.float32)
    points.foreach_get("co", co)
    co[2 * start:] = np.stack([frames, values], axis=1).ravel()
    kinds = np.empty(n, dtype=np.int32)
    points.foreach_get("interpolation", kinds)
    kinds[start:] = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[interpolation].value
    for attr in ("handle_left", "handle_right"):
        h = np.empty(2 * n, dtype=np.float32)
        points.foreach_get(attr, h)
        h[2 * start:] = co[2 * start:]
        points.foreach_set(attr, h)
    points.foreach_set("co", co)
    points.foreach_set("interpolation", kinds)
    fc.update()


def key_weights(obj, names, frames, weights, step=None):
    """Writes `weights` (frames, len(names)) as keyframes on the sliders named `names` at
    `frames`, replacing the keys those sliders had within the written span; `step()` is called
    per column. Returns (keyed slider names, source names with no slider)."""
    weights = np.asarray(weights, dtype=np.float32)
    frames = np.asarray(frames, dtype=np.float64)
    index = {w.name: i for i, w in enumerate(obj.sdfm.weights)}
    keyed, unknown = [], []
    lo, hi = float(frames.min()), float(frames.max())
    for col, name in enumerate(names):
        i = index.get(name)
        if i is None:
            unknown.append(name)
            continue
        values = np.clip(weights[:, col], -1.0, 2.0)  # the sliders' hard range
        fc = weight_fcurve(obj, i, create=True)
        remove_keys(fc, lo, hi)
        add_keys(fc, frames, values)
        keyed.append(name)
        if step is not None:
            step()
    return keyed, unknown


def copy_curve(src, dst, offset=0.0):
    """Replaces `dst`'s keyframes by `src`'s (positions, handles, interpolation, easing), moved
    by `offset` frames; extrapolation follows."""
    remove_keys(dst, -np.inf, np.inf)
    n = len(src.keyframe_points)
    dst.keyframe_points.add(n)
    shift = np.array([offset, 0.0])
    for a, b in zip(src.keyframe_points, dst.keyframe_points):
        b.co = np.asarray(a.co) + shift
        b.handle_left_type, b.handle_right_type = a.handle_left_type, a.handle_right_type
        b.handle_left = np.asarray(a.handle_left) + shift
        b.handle_right = np.asarray(a.handle_right) + shift
        b.interpolation, b.easing = a.interpolation, a.easing
        b.back, b.amplitude, b.period = a.back, a.amplitude, a.period
        b.type = a.type
    dst.extrapolation = src.extrapolation
    dst.update()


# --- exact splitting --------------------------------------------------------------------------

def _freeze(kp):
    """FREE handles keep their positions when the curve recalculates handles."""
    kp.handle_left_type = 'FREE'
    kp.handle_right_type = 'FREE'


def key_at(fc, frame):
    for kp in fc.keyframe_points:
        if abs(kp.co[0] - frame) < 1e-4:
            return kp
    return None


def split_at(fc, frame):
    """Makes sure a keyframe sits at `frame` without changing the curve's value at any time.
    Blender's own insertion subdivides a Bezier segment exactly (de Casteljau); linear and
    constant segments split trivially, extrapolated ends continue as they were. The new key and
    its neighbours get FREE handles so later handle recalculation (when the keys between them
    change) cannot move them. Returns False for an eased (SINE, BOUNCE, …) segment, which cannot
    be split exactly, True otherwise."""
    kp = key_at(fc, frame)
    if kp is not None:
        _freeze(kp)
        return True
    points = sorted(fc.keyframe_points, key=lambda kp: kp.co[0])
    before = [kp for kp in points if kp.co[0] < frame]
    after = [kp for kp in points if kp.co[0] > frame]
    if before and after:
        interpolation = before[-1].interpolation
        if interpolation not in ('BEZIER', 'LINEAR', 'CONSTANT'):
            return False
    else:  # beyond the keys: the extrapolation, held or continued linearly
        interpolation = 'LINEAR' if fc.extrapolation == 'LINEAR' else 'CONSTANT'
        if not after:  # the last key's segment toward the new key continues the extrapolation
            before[-1].interpolation = interpolation
    for kp in before[-1:] + after[:1]:
        _freeze(kp)
    value = float(fc.evaluate(frame))
    # insert() reallocates the key array: keys are found again by frame, never held across it.
    fc.keyframe_points.insert(frame, value)
    kp = key_at(fc, frame)
    _freeze(kp)
    kp.interpolation = interpolation
    return True
