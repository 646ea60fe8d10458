"""Identity codes on faces: where they are stored (ID-property float arrays, so any n_id fits and
they are saved, undone and animated-by-mix like any data), mixing two stored identities, and
the random / mean / encode sources."""

import numpy as np

CODE_KEY = "z_id"  # on `obj.sdfm` (current identity) and on each stored identity item


def get_code(group, key=CODE_KEY):
    """The float32 code stored under `key` on a property group, or None."""
    value = group.get(key)
    if value is None:
        return None
    return np.asarray(value.to_list() if hasattr(value, "to_list") else value, dtype=np.float32)


def set_code(group, code, key=CODE_KEY):
    group[key] = [float(x) for x in np.asarray(code, dtype=np.float32).ravel()]


def stored(props, name):
    item = props.identities.get(name)
    return None if item is None else get_code(item)


def mix(a, b, factor):
    """Linear interpolation of two codes (the latent space is Gaussian: a straight path stays in
    the region the decoder was trained on)."""
    return ((1.0 - factor) * a + factor * b).astype(np.float32)


def current(props):
    """The identity the face shows: the mix of two stored identities when mixing is on, else its
    own code. Raises ValueError when a needed code is missing."""
    if props.mix_identities:
        a, b = stored(props, props.mix_a), stored(props, props.mix_b)
        if a is None or b is None:
            missing = props.mix_a if a is None else props.mix_b
            raise ValueError(f"stored identity '{missing}' to mix does not exist")
        if a.shape != b.shape:
            raise ValueError(f"stored identities '{props.mix_a}' and '{props.mix_b}' have different sizes")
        return mix(a, b, props.mix_factor)
    code = get_code(props)
    if code is None:
        raise ValueError("the face has no identity code")
    return code


def random_code(model, seed):
    return np.asarray(model.sample_identity(int(seed)), dtype=np.float32)


def mean_code(model):
    return np.asarray(model.mean_identity(), dtype=np.float32)


def canonical_vertices(source, face):
    """The vertices of mesh object `source` as placed and shown in the scene (evaluated: shape
    keys, modifiers and a face's live offsets applied), expressed in the face's local space,
    which is the model's canonical space (the face transform holds the axis and unit
    conversion, CONVENTIONS)."""
    from . import live

    co = live.evaluated_vertices(source)
    m = np.array(face.matrix_world.inverted() @ source.matrix_world, dtype=np.float64)
    co = co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    return np.ascontiguousarray(co, dtype=np.float32)


def encode(model, source, face):
    """z_id of mesh object `source` (in correspondence with the model's topology)."""
    verts = canonical_vertices(source, face)
    if verts.shape[0] != model.vertex_count:
        raise ValueError(f"mesh '{source.name}' has {verts.shape[0]} vertices but the model has "
                         f"{model.vertex_count}: encoding needs a mesh in correspondence with the model")
    return np.asarray(model.encode_identity(verts), dtype=np.float32)
