"""Reading a face: which objects are faces, their sliders and status, and the resolved view
(model, identity code, decoder, unit) that texture, bake, export and the applications are
handed instead of each re-deriving it from the object.

Below core/face.py (which builds and updates faces) and core/texture.py, so neither imports the
other for these."""

import bpy
import numpy as np

from . import identity, registry, state

UNIT_TO_METRES = {"mm": 0.001, "cm": 0.01, "m": 1.0}


def is_face(obj):
    return obj is not None and obj.type == 'MESH' and getattr(obj, "sdfm", None) is not None and obj.sdfm.is_face


def faces(scene=None):
    objects = scene.objects if scene is not None else bpy.data.objects
    return [o for o in objects if is_face(o)]


def uid(obj):
    return obj.original.session_uid if hasattr(obj, "original") else obj.session_uid


def status(obj):
    """(level, message) of the face: level is 'INFO', 'WARNING' or 'ERROR'."""
    return state.faces.status.get(uid(obj), ('INFO', ""))


def set_status(obj, level, message):
    state.faces.status[uid(obj)] = (level, message)


def metres_per_unit(unit):
    try:
        return UNIT_TO_METRES[unit]
    except KeyError:
        hint = (" (the dataset was built without a unit: pick the unit in Add Face's dialog, or rebuild it "
                "with `sdfm dataset build … --unit mm`, or `unit = \"mm\"` in its manifest, and train again)"
                ) if unit == "unknown" else ""
        raise ValueError(f"model unit '{unit}' is not one of mm, cm, m{hint}") from None


def face_unit(model, props):
    """The unit of the face's vertex data: the model's, or where the model says "unknown" the
    one chosen when the face was added (Add Face's unit option, kept in `props.unit`)."""
    return model.unit if model.unit in UNIT_TO_METRES or props.unit not in UNIT_TO_METRES else props.unit


def weights(obj, depsgraph=None):
    """The face's blendweights (float32, model order). With a depsgraph, the evaluated values
    (animation, drivers and NLA applied), which is what rendering must show."""
    src = obj.evaluated_get(depsgraph) if depsgraph is not None else obj
    items = src.sdfm.weights
    b = np.zeros(len(items), dtype=np.float32)
    items.foreach_get("value", b)
    muted = np.zeros(len(items), dtype=bool)
    items.foreach_get("mute", muted)
    b[muted] = 0.0
    return b


def evaluated_props(obj, depsgraph=None):
    return (obj.evaluated_get(depsgraph) if depsgraph is not None else obj).sdfm


def check(obj, model):
    """Why the face cannot be decoded with `model`, or None."""
    names = [w.name for w in obj.sdfm.weights]
    if names != list(model.expressions):
        extra = [n for n in names if n not in model.expressions][:3]
        missing = [n for n in model.expressions if n not in names][:3]
        detail = f"sliders not in the model: {extra}; model expressions without a slider: {missing}" \
            if extra or missing else "same names in a different order"
        return (f"the model's {len(model.expressions)} expressions differ from the face's "
                f"{len(names)} sliders ({detail}); sliders left as they are, mesh not updated")
    n = len(obj.data.vertices)
    if n != model.vertex_count:
        return (f"mesh '{obj.data.name}' has {n} vertices but the model has {model.vertex_count}: "
                "the mesh was edited (or the model file is another model), so it cannot follow the "
                "model; Rebuild Mesh restores the model's topology")
    return None


def identity_for(obj, model, depsgraph=None):
    """The face's identity code, checked against the model's n_id (a code from another model,
    or one edited by hand, must not reach the decoder)."""
    # The code is an ID property, never animated, and the evaluated copy keeps a stale one until
    # something tags the object: a script's `obj.sdfm["z_id"] = …` must count at the next update.
    # Only a mix (whose factor animates) is read from the evaluated copy.
    original = obj.original if hasattr(obj, "original") else obj
    props = original.sdfm if not original.sdfm.mix_identities else evaluated_props(obj, depsgraph)
    z = identity.current(props)
    if z.shape != (model.n_id,) or not np.isfinite(z).all():
        raise ValueError(f"the face's identity code has {z.size} values but the model's codes have "
                         f"{model.n_id}" if z.shape != (model.n_id,) else "the face's identity code is not finite")
    return z


class FaceView:
    """One face resolved once: its object, model path and the canonical key it is cached under,
    model (checked against the face's sliders and mesh), identity code, the identity's cached
    decoder and the unit of its vertex data. Build it with `resolve()`; it reads the sliders when
    asked (`weights`), so it stays right while they move."""

    __slots__ = ("obj", "path", "key", "model", "z", "decoder", "unit")

    def __init__(self, obj, path, key, model, z, decoder, unit):
        self.obj, self.path, self.key, self.model = obj, path, key, model
        self.z, self.decoder, self.unit = z, decoder, unit

    def weights(self, depsgraph=None):
        return weights(self.obj, depsgraph)

    def decoder_for(self, z):
        """The cached decoder of another identity under the same model (an animated identity)."""
        return registry.decoder_by_key(self.key, self.model, z)

    def vertices(self, b=None, depsgraph=None):
        """Vertices (V, 3) for the face's current (or the given) blendweights (E,); the decoder
        makes them float32 (the one conversion)."""
        return self.decoder.vertices(self.weights(depsgraph) if b is None else b)[0]

    def offsets(self, rest, b=None, depsgraph=None):
        """Vertices minus `rest` (V, 3, a mesh's rest positions), subtracted in the decode."""
        return self.decoder.offsets(self.weights(depsgraph) if b is None else b, rest)[0]

    def metres_per_unit(self):
        return metres_per_unit(self.unit)


def model_of(obj):
    """The model face `obj` is bound to (loaded once per file version); raises
    registry.ModelUnavailable naming the file and the reason."""
    return registry.get(obj.sdfm.model_path)


def resolve(obj, depsgraph=None, checked=True):
    """The FaceView of face `obj`; raises registry.ModelUnavailable or ValueError (naming what is
    wrong) when the face cannot be decoded. `checked=False` skips the sliders/mesh check (Rebuild
    Mesh replaces a mesh that no longer matches)."""
    path = obj.sdfm.model_path
    key = registry.key(path)  # once per change: the view keeps it for the decoder and the signature
    model = registry.get_by_key(key)
    if checked:
        problem = check(obj, model)
        if problem:
            raise ValueError(problem)
    z = identity_for(obj, model, depsgraph) if checked else identity.current(evaluated_props(obj, depsgraph))
    return FaceView(obj, path, key, model, z, registry.decoder_by_key(key, model, z), face_unit(model, obj.sdfm))
