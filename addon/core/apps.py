"""The applications (§4.3) on a face in the scene, through sdfm.apps: retargeting a performance
(file, fitted mesh sequence, or another face's sliders) onto the face's sliders with its identity
kept, editing a slider's animation over a frame range, and 2D-landmark capture from a landmark
file or a Movie Clip's tracking markers. Results become keyframes on the sliders; every problem
with a frame is a warning naming the frame, never an exception."""

import os
import re

import numpy as np

from . import animation, face, native, registry, view

IBUG68 = 68


def _apps():
    return native.sdfm().apps


def _device():
    return registry.device()


def require_matching(obj):
    """The face's model, after checking the face can be decoded with it (same expressions,
    same vertex count)."""
    return view.resolve(obj).model


def refresh(context, obj):
    """Re-evaluates the current frame so the sliders and the mesh show the new keys."""
    context.scene.frame_set(context.scene.frame_current)
    face.update(obj, force=True)


# --- retarget ---------------------------------------------------------------------------------

def key_performance(obj, names, frames, weights, offset, step=None):
    """Keys a performance (named columns) on the face at `frames` + `offset`. Returns
    (keyed frames, warnings)."""
    frames = np.asarray(frames, dtype=np.int64) + int(offset)
    keyed, unknown = animation.key_weights(obj, list(names), frames, weights, step)
    warnings = []
    if unknown:
        warnings.append(f"columns with no slider on {obj.name} (ignored): {', '.join(unknown)}")
    untouched = [w.name for w in obj.sdfm.weights if w.name not in set(names)]
    if untouched:
        warnings.append(f"sliders not in the performance (left as they were): {', '.join(untouched)}")
    if not keyed:
        raise ValueError(f"none of the performance's columns ({', '.join(list(names)[:5])}) names a slider of {obj.name}")
    return frames, warnings


def read_performance(path):
    """(expression names, frames, weights (frames, E), fps) of a CSV/JSON performance."""
    p = _apps().read_performance(path)
    return list(p["expressions"]), np.asarray(p["frames"], dtype=np.int64), np.asarray(p["weights"], dtype=np.float32), p["fps"]


def read_arkit(path, obj, fps, map_path=None, timecode_fps=60.0):
    """(expression names, frames from 0 at `fps`, weights, warnings) of an ARKit capture (Live
    Link Face CSV) mapped onto the face's sliders by name or by the `map_path` table
    (docs/arkit.md)."""
    names = [w.name for w in obj.sdfm.weights]
    p = _apps().read_arkit(path, names, fps, map_path=map_path or None, timecode_fps=timecode_fps)
    return (list(p["expressions"]), np.asarray(p["frames"], dtype=np.int64),
            np.asarray(p["weights"], dtype=np.float32), list(p["warnings"]))


def mesh_sequence_files(folder):
    """The OBJ/PLY files of a mesh sequence folder in frame order (frame_2 before frame_10): the
    native reader's rule (`sdfm.apps.mesh_sequence_files`), the one `sdfm retarget` follows."""
    if not os.path.isdir(folder):
        raise ValueError(f"mesh sequence folder not found: {folder}")
    paths, _frames = _apps().mesh_sequence_files(folder)
    return paths


def read_mesh_vertices(path):
    return np.ascontiguousarray(native.sdfm().dataset.read_mesh(path)["vertices"], dtype=np.float32)


def read_sequence_frame(path, vertex_count, label):
    """Vertices of one frame of a mesh sequence, or an empty array (which the fit interpolates)
    and a warning naming the file and `label` when it is unreadable or not in correspondence."""
    name = os.path.basename(path)
    try:
        verts = read_mesh_vertices(path)
    except Exception as exc:  # SdfmFormatError, SdfmIOError: the message names the file
        return np.zeros((0, 3), np.float32), f"{label} ({name}): unreadable ({exc}); interpolated"
    if verts.shape[0] != vertex_count:
        return verts, (f"{label} ({name}): {verts.shape[0]} vertices, the model has {vertex_count} "
                       "(not in correspondence); interpolated")
    return verts, None


def fit_sequence(obj, meshes, neutral=None, actor_expressions=None):
    """Blendweights (frames, E) of a mesh sequence in correspondence with the face's model, for
    the sequence's own identity (its `neutral`, default the first frame), to key onto `obj` (a
    retarget: a model trained on least-squares weights keys the fit onto `actor_expressions`,
    a folder of the actor's scanned expressions, unrefined); frames with the wrong vertex count
    are interpolated with a warning. Returns (weights, warnings, RMS residuals)."""
    r = _apps().fit(obj.sdfm.model_path, meshes, neutral=neutral, actor_expressions=actor_expressions or None,
                    retarget=True, device=_device())
    return np.asarray(r["weights"], dtype=np.float32), list(r["warnings"]), np.asarray(r["residuals"]["refined"])


_FIT_FRAME = re.compile(r"^warning: frame (\d+): ")


def renumber_fit_warnings(warnings, offset):
    """The fit numbers a sequence's frames from 0: its warnings name scene frames instead; its
    vertex-count warnings are left out, read_sequence_frame's name the file as well."""
    out = []
    for w in warnings:
        if "vertices, the model has" in w:
            continue
        out.append(_FIT_FRAME.sub(lambda m: f"frame {int(m.group(1)) + offset}: ", w))
    return out


def copy_animation(src, dst, offset=0):
    """Copies `src`'s slider animation onto `dst`'s sliders of the same names (keyframes with
    handles and interpolation, moved by `offset` frames); unanimated sliders copy their value.
    `dst` keeps its identity. Returns (copied names, source names with no slider, warnings)."""
    curves = animation.weight_curves(src)
    index = {w.name: i for i, w in enumerate(dst.sdfm.weights)}
    copied, unknown = [], []
    for w in src.sdfm.weights:
        i = index.get(w.name)
        if i is None:
            unknown.append(w.name)
            continue
        fc = curves.get(w.name)
        if fc is None:
            old = animation.weight_fcurve(dst, i)
            if old is not None:
                animation.remove_curve(dst, old)
            dst.sdfm.weights[i].value = w.value
        else:
            animation.copy_curve(fc, animation.weight_fcurve(dst, i, create=True), offset)
        dst.sdfm.weights[i].mute = w.mute
        copied.append(w.name)
    warnings = []
    if unknown:
        warnings.append(f"{src.name}'s sliders with no slider on {dst.name} (not copied): {', '.join(unknown)}")
    if not copied:
        raise ValueError(f"{src.name} and {dst.name} share no expression names")
    if src.animation_data is not None and (src.animation_data.drivers or src.animation_data.nla_tracks):
        warnings.append(f"{src.name}'s drivers and NLA strips are not copied, only its action's keyframes")
    return copied, unknown, warnings


# --- edit -------------------------------------------------------------------------------------

def edit_range(obj, expression, start, end, add=None, scale=None, ease=8.0):
    """Adds `add` to (or scales by `scale`) slider `expression` over frames start..end with
    smoothstep ramps `ease` frames long, on its F-curve (made from its value if it has none),
    clamped to the hard range. The curve is split exactly at `start` and `end`, so every time
    outside the range keeps its value. Returns warnings."""
    names = [w.name for w in obj.sdfm.weights]
    if expression not in names:
        raise ValueError(f"'{expression}' is not a slider of {obj.name} (sliders: {', '.join(names[:8])})")
    start, end = int(start), int(end)
    if ease < 1.0:
        raise ValueError(f"ease {ease:g} is shorter than a frame: the edit would jump at the range's edges")
    if end <= start:
        raise ValueError(f"frame range {start}..{end} is empty: the end must come after the start")
    i = names.index(expression)
    warnings = []
    fc = animation.weight_fcurve(obj, i)
    if fc is None:  # a constant slider: the edit becomes its first animation
        value = obj.sdfm.weights[i].value
        fc = animation.weight_fcurve(obj, i, create=True)
        animation.add_keys(fc, [start], [value])
    if len(fc.modifiers):
        warnings.append(f"'{expression}' has F-curve modifiers: the edit is applied under them")
    frames = np.arange(start, end + 1)
    original = np.array([fc.evaluate(float(f)) for f in frames], dtype=np.float32)
    edited = _apps().edit(original[:, None], [expression], expression, add=add, scale=scale,
                          start=0, end=len(frames) - 1, ease=float(ease))[:, 0]
    for f in (start, end):
        if not animation.split_at(fc, f):
            raise ValueError(f"'{expression}' has an eased (non-Bezier) segment at frame {f}: "
                             "set that key's interpolation to Bezier, Linear or Constant first")
    animation.remove_keys(fc, start, end, inclusive=False)
    inner = frames[1:-1]
    animation.add_keys(fc, inner, edited[1:-1])
    # The ramps run linearly from the edge keys; the edge keys keep their outer halves.
    animation.key_at(fc, start).interpolation = 'LINEAR'
    fc.update()
    ad = obj.animation_data
    if ad is not None and (ad.nla_tracks or any(d.data_path == fc.data_path for d in ad.drivers)):
        warnings.append(f"'{expression}' also has NLA strips or a driver: the edit is on the active action only")
    return warnings


# --- landmark capture -------------------------------------------------------------------------

def read_landmarks(path):
    """(frames, landmarks (frames, 68, 2) in pixels, NaN = lost) of a CSV/JSON landmark file."""
    t = _apps().read_landmarks(path)
    return np.asarray(t["frames"], dtype=np.int64), np.asarray(t["landmarks"], dtype=np.float32)


def _track_index(name):
    m = re.search(r"(\d+)\D*$", name)
    return int(m.group(1)) if m else None


def ordered_tracks(tracks):
    """The 68 tracks in iBUG order: by the number in their names when those are exactly 0..67
    (e.g. '36', 'lm_36'), else in list order when there are exactly 68. Returns (tracks, how)."""
    tracks = list(tracks)
    by_number = {}
    for t in tracks:
        k = _track_index(t.name)
        if k is not None and 0 <= k < IBUG68 and k not in by_number:
            by_number[k] = t
    if len(by_number) == IBUG68 and len(tracks) == IBUG68:
        return [by_number[k] for k in range(IBUG68)], "by the numbers in their names"
    if len(tracks) == IBUG68:
        return tracks, "in list order (names are not the numbers 0..67)"
    raise ValueError(f"the clip has {len(tracks)} tracks; landmark capture needs the 68 iBUG points "
                     "(docs/landmarks.md), as 68 tracks named 0..67 or in that order")


def clip_landmarks(clip, tracking_object=None):
    """Landmarks (frames, 68, 2) in pixels (x right, y down) of a Movie Clip's 68 tracks, over
    the frames any track has a marker on. A marker that is missing or disabled on a frame
    (a lost track) is NaN there. Returns (scene frames, landmarks, warnings, the scene frames
    those warnings name)."""
    obj = tracking_object or clip.tracking.objects.active
    tracks, how = ordered_tracks(obj.tracks)
    w, h = clip.size
    if not w or not h:
        raise ValueError(f"movie clip '{clip.name}' has no frames to take the image size from ({clip.filepath})")
    observed = []
    for t in tracks:
        observed.append({int(m.frame): (m.co[0], m.co[1]) for m in t.markers if not m.mute})
    marked = set().union(*observed)
    if not marked:
        raise ValueError(f"movie clip '{clip.name}': the 68 tracks have no enabled markers")
    clip_frames = np.arange(min(marked), max(marked) + 1)
    lm = np.full((len(clip_frames), IBUG68, 2), np.nan, dtype=np.float32)
    lost = {}
    for k, obs in enumerate(observed):
        for r, f in enumerate(clip_frames):
            co = obs.get(int(f))
            if co is None:
                lost.setdefault(int(f), []).append(k)
            else:
                lm[r, k] = (co[0] * w, (1.0 - co[1]) * h)
    # Markers are stored in clip frames; the clip starts playing at scene frame `frame_start`.
    scene_frames = clip_frames + clip.frame_start - 1
    warnings = [f"clip '{clip.name}': tracks taken {how}"] if "list order" in how else []
    for f, ks in sorted(lost.items()):
        what = "every marker lost" if len(ks) == IBUG68 else f"markers {', '.join(map(str, ks[:10]))}{'…' if len(ks) > 10 else ''} lost or disabled"
        warnings.append(f"clip '{clip.name}' frame {f + clip.frame_start - 1}: {what}; interpolated")
    return scene_frames, lm, warnings, sorted(f + clip.frame_start - 1 for f in lost)


_NATIVE_FRAME = re.compile(r"^warning: landmarks frame (-?\d+): landmarks [\d, ]+ lost; ")


def capture(obj, frames, landmarks, landmark_model="", reported=()):
    """Landmarks → z_exp → blendweights of each frame for the face's own identity (the native
    capture fits the blendweights that explain each captured frame). The capture's warnings
    about lost points on the frames in `reported` (already named by the caller, e.g. with the
    clip's markers) are left out. Returns (weights (frames, E), warnings)."""
    z = view.resolve(obj).z
    net = landmark_model or _apps().landmark_companion(obj.sdfm.model_path)
    if not os.path.isfile(net):
        raise ValueError(f"landmark network not found: {net} (train it with "
                         f"`sdfm train-landmarks DATASET --model {obj.sdfm.model_path}`, or set its path)")
    r = _apps().capture(obj.sdfm.model_path, landmarks, z, landmark_model=net, fit_weights=True,
                        device=_device(), frames=frames)
    reported = {int(f) for f in reported}
    warnings = [w for w in r["warnings"] if not ((m := _NATIVE_FRAME.match(w)) and int(m.group(1)) in reported)]
    return np.asarray(r["weights"], dtype=np.float32), warnings
