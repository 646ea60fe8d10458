"""Face objects: building the mesh from a model (reading a face's sliders, identity and status is
core/view.py's, imported from there by every caller), and the one update path that decodes vertices (FaceDecoder.vertices, identity cached) into the mesh.
Vertex data stays in the model's canonical space and units; the object transform (rotation
X +90°, unit → metres) is the only place the Blender convention is applied (CONVENTIONS). The
decoded vertices reach the evaluated mesh through core/live.py (an offset attribute and a
modifier), so shape keys, modifiers and Blender's exporters stack on them."""

import math
import re

import bpy
import numpy as np

from . import identity, live, materials, registry, state, texture, view
from .cleanup import removing_new_data_on_error

UV_LAYER = "UVMap"
_faces = state.faces  # this module owns it (core/view.py writes the status)


def forget_all():
    """After undo, redo or file load every mesh is re-decoded from its restored sliders."""
    _faces.signature.clear()
    _faces.status.clear()


def suspend():
    """Pauses live updates (a bake scans frames itself); each call needs one resume()."""
    _faces.suspended += 1


def resume():
    _faces.suspended -= 1


def is_suspended():
    return _faces.suspended > 0


def apply_convention(obj, unit):
    """Canonical (+Y up, looking +Z, model units) → Blender (Z up, metres), on the transform."""
    obj.rotation_mode = 'XYZ'
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    s = view.metres_per_unit(unit)
    obj.scale = (s, s, s)


def build_mesh(name, model, vertices):
    """A mesh with the model's triangles, per-corner UVs and smooth shading (no Python loops)."""
    tris = np.ascontiguousarray(model.triangles, dtype=np.int32)
    n_v, n_f = vertices.shape[0], tris.shape[0]
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(n_v)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    mesh.loops.add(3 * n_f)
    mesh.loops.foreach_set("vertex_index", tris.ravel())
    mesh.polygons.add(n_f)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * n_f, 3, dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(n_f, dtype=bool))
    uvs = np.asarray(model.uvs, dtype=np.float32)
    tri_uvs = np.asarray(model.triangle_uvs, dtype=np.int32)
    if uvs.size and tri_uvs.shape == tris.shape:
        layer = mesh.uv_layers.new(name=UV_LAYER)
        layer.data.foreach_set("uv", uvs[tri_uvs.ravel()].ravel())
    mesh.update(calc_edges=True)
    mesh.validate(clean_customdata=False)
    return mesh


def set_rest_positions(mesh, vertices):
    """Writes a mesh's own vertex positions (one memcpy into the position attribute)."""
    flat = np.ascontiguousarray(vertices, dtype=np.float32).ravel()
    position = mesh.attributes.get("position")
    if position is not None and position.data_type == 'FLOAT_VECTOR':
        position.data.foreach_set("vector", flat)
    else:
        mesh.vertices.foreach_set("co", flat)
    mesh.update()


def write_vertices(obj, vertices):
    """Shows decoded `vertices` as the face's live shape (core/live.py)."""
    problem = live.ensure(obj)
    if problem:
        raise ValueError(problem)
    live.write(obj, vertices)


def update(obj, depsgraph=None, force=False):
    """Re-decodes the face's mesh if its sliders, identity or model changed. Never raises: a
    problem becomes the face's status and the mesh keeps its last shape. Returns True if the
    mesh was written."""
    if _faces.updating or _faces.suspended or not view.is_face(obj):
        return False
    obj = obj.original if hasattr(obj, "original") else obj
    if obj.mode == 'EDIT':
        view.set_status(obj, 'WARNING', "in Edit Mode: live updates paused")
        return False
    _faces.updating = True
    try:
        try:
            face_view = view.resolve(obj, depsgraph)
        except (registry.ModelUnavailable, ValueError) as exc:  # or sliders/mesh not the model's, a bad code
            # Forgotten, so that setting the last good code or slider back re-decodes and clears
            # the status (the signature would match and leave the error showing).
            _faces.signature.pop(view.uid(obj), None)
            unavailable = isinstance(exc, registry.ModelUnavailable)
            view.set_status(obj, 'ERROR', f"{exc}; the mesh keeps its last shape" if unavailable else str(exc))
            return False
        problem = live.ensure(obj)
        if problem:  # linked without an override: what its library saved is all there is
            view.set_status(obj, 'INFO', problem)
            return False
        b = face_view.weights(depsgraph)
        sig = (face_view.key, id(face_view.model), face_view.z.tobytes(), b.tobytes())
        uid = view.uid(obj)
        if not force and _faces.signature.get(uid) == sig:
            return False
        live.write_offsets(obj, face_view.offsets(live.rest_positions(obj.data), b))
        _faces.signature[uid] = sig
        said = registry.warnings_by_key(face_view.key)  # e.g. a model file loaded unverified
        view.set_status(obj, 'WARNING' if said else 'INFO', said[0] if said else "")
        texture.request(obj, depsgraph)
        return True
    except Exception as exc:  # a native error must not escape into Blender's handler loop
        _faces.signature.pop(view.uid(obj), None)
        view.set_status(obj, 'ERROR', f"update failed: {exc}")
        return False
    finally:
        _faces.updating = False


def set_weights_silently(obj, values):
    """Writes all sliders at once with one update afterwards (not one decode per slider)."""
    _faces.updating = True
    try:
        obj.sdfm.weights.foreach_set("value", np.asarray(values, dtype=np.float32))
    finally:
        _faces.updating = False
    update(obj)


def create(context, model_path, z_id, name=None, unit=None):
    """A new face object of the model at `model_path` with identity `z_id`, at the 3D cursor.
    `unit`: the unit of the model's vertex data where the model file says "unknown" (one of
    mm, cm, m); a model that knows its unit must not be given another."""
    model = registry.get(model_path)
    unit = creation_unit(model, unit)  # before anything is created
    z = np.asarray(z_id, dtype=np.float32)
    b = np.zeros(len(model.expressions), dtype=np.float32)
    verts = registry.decoder(model_path, z).vertices(b[None, :])[0]
    name = name or "Face"
    with removing_new_data_on_error():  # half-built: object, mesh, material, image, node group
        mesh = build_mesh(name, model, verts)
        return _set_up(context, bpy.data.objects.new(name, mesh), model, model_path, z, unit)


def creation_unit(model, unit=None):
    """The unit a new face of `model` gets: the model's, or `unit` where the model says
    "unknown". Raises ValueError saying how to choose one."""
    if unit is None or unit == model.unit:
        view.metres_per_unit(model.unit)
        return model.unit
    if model.unit in view.UNIT_TO_METRES:
        raise ValueError(f"the model's unit is {model.unit}: the unit option ({unit}) is only for models "
                         "whose unit is unknown")
    view.metres_per_unit(unit)
    return unit


def _set_up(context, obj, model, model_path, z, unit):
    """Links a new face object and gives it the model's settings, sliders and material."""
    context.collection.objects.link(obj)
    apply_convention(obj, unit)
    obj.location = context.scene.cursor.location
    # The frame handlers write mesh data while a render job evaluates frames: Blender's
    # documented way to keep the UI from drawing that data meanwhile is to lock the interface.
    context.scene.render.use_lock_interface = True
    props = obj.sdfm
    props.is_face = True
    props.model_path = model_path
    props.unit = unit
    for expression in model.expressions:
        props.weights.add().name = expression
    identity.set_code(props, z)
    texture.setup_material(obj, model)
    _faces.signature.pop(view.uid(obj), None)
    update(obj, force=True)
    texture.request(obj)
    texture.flush()  # the low-resolution albedo at once, not a timer tick later
    return obj


def rebuild_mesh(obj):
    """Replaces an edited face mesh by the model's topology (the object, sliders and animation
    stay)."""
    face_view = view.resolve(obj, checked=False)
    old = obj.data
    mesh = build_mesh(old.name, face_view.model, face_view.vertices())
    for mat in old.materials:
        mesh.materials.append(mat)
    if materials.has_parts(face_view.model):
        materials.assign(mesh, face_view.model)
    obj.data = mesh
    if old.users == 0:
        bpy.data.meshes.remove(old)
    update(obj, force=True)


_WEIGHT_PATH = re.compile(r'^sdfm\.weights\[(\d+|"(?:[^"\\]|\\.)*")\]\.(value|mute)$')


def adopt_expressions(obj, model):
    """Maps the face's sliders by name onto `model`'s expression list: sliders of matching names
    keep their value, mute and animation (F-curves, NLA strips' actions and drivers, re-indexed),
    the others are dropped with their animation, the model's new expressions get sliders at 0.
    Returns (dropped names, added names)."""
    from . import animation

    old = [(w.name, w.value, w.mute) for w in obj.sdfm.weights]
    old_names = [n for n, _, _ in old]
    new_names = list(model.expressions)
    new_index = {n: i for i, n in enumerate(new_names)}
    dropped = [n for n in old_names if n not in new_index]
    added = [n for n in new_names if n not in old_names]
    for curves in animation.all_curve_collections(obj):
        for fc in list(curves):
            m = _WEIGHT_PATH.match(fc.data_path)
            if m is None:
                continue
            key, attr = m.group(1), m.group(2)
            name = old_names[int(key)] if key.isdigit() and int(key) < len(old_names) else key.strip('"')
            if name not in new_index:
                curves.remove(fc)
            elif key.isdigit():
                fc.data_path = f"sdfm.weights[{new_index[name]}].{attr}"
    _faces.updating = True  # one decode at the end, not one per slider
    try:
        props = obj.sdfm
        props.weights.clear()
        kept = {n: (v, mu) for n, v, mu in old}
        for name in new_names:
            w = props.weights.add()
            w.name = name
            w.value, w.mute = kept.get(name, (0.0, False))
        props.active_weight = min(props.active_weight, max(len(new_names) - 1, 0))
    finally:
        _faces.updating = False
    _faces.signature.pop(view.uid(obj), None)
    update(obj, force=True)
    return dropped, added
