"""Loaded face models, cached by file path (reloaded when the file changes), and the identity
decoders (`FaceDecoder`) cached by (model, identity code) so slider updates only run the
expression part of the network."""

import os
import warnings

import numpy as np

from . import native, state

_DECODER_CACHE = 8
_cache = state.models  # this module owns it


def device():
    """The device models load on ("auto", "cpu" or "cuda"), from the preferences."""
    return _cache.device


def set_device(name):
    """A new device preference: models are reloaded on it when next used."""
    _cache.device = name
    clear()


def key(path):
    """Canonical cache key of a model path ('' for none); Blender '//' paths are resolved."""
    if not path:
        return ""
    try:
        import bpy
        path = bpy.path.abspath(path)
    except Exception:
        pass
    return os.path.realpath(os.path.expanduser(path))


def _load(path, device_name):
    model = native.sdfm().model.FaceModel.load(path, device=device_name)
    # The live mesh decodes one frame per slider change, reading the whole geometry head: in half
    # precision that is half the bytes, faster quiet and loaded (docs/benchmarks.md, "Slider →
    # mesh in Blender"); bakes and exports decode batches, which stay float32.
    model.half_precision_one_frame = True
    return model


def _loading(k):
    """`loader(k, device)`, and what it warned (sdfm.errors.SdfmWarning: a model file without
    sdfm's checksum loads unverified), also printed to the console."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = loader(k, _cache.device)
    said = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    for text in said:
        print(f"sdfm: warning: {text}")
    return model, said


def warnings_by_key(k):
    """What loading the model at canonical path `k` warned ([] for none, or one not loaded)."""
    return _cache.warnings.get(k, [])


def take_unreported():
    """The load warnings since the last call: an operator reports them (ui/base.py)."""
    said, _cache.unreported = _cache.unreported, []
    return said


loader = _load  # an indirection tests can replace (e.g. to make loading fail)


class ModelUnavailable(RuntimeError):
    """The model could not be loaded; the message names the file and the reason."""


def get(path):
    """The model at `path`, loading it (once per file version); raises ModelUnavailable."""
    return get_by_key(key(path))


def get_by_key(k):
    """`get` for a path already made canonical by `key` (the slider path resolves it once)."""
    if not k:
        raise ModelUnavailable("no model file set")
    try:
        st = os.stat(k)
    except OSError:
        _forget(k)
        msg = f"model file missing: {k}"
        _cache.errors[k] = msg
        raise ModelUnavailable(msg) from None
    version = (st.st_mtime_ns, st.st_size)
    cached = _cache.models.get(k)
    if cached and cached[:2] == version:
        return cached[2]
    # A file that failed is not read again until it changes: frame changes and depsgraph
    # updates ask for it many times a second, and a bad file can take seconds to refuse.
    if _cache.failed.get(k) == version and k in _cache.errors:
        raise ModelUnavailable(_cache.errors[k])
    _forget(k)
    try:
        model, said = _loading(k)
    except native.MissingNative as exc:
        _cache.errors[k] = str(exc)
        raise ModelUnavailable(str(exc)) from exc
    except Exception as exc:  # SdfmFormatError, SdfmIOError, ...: the message names the file
        msg = f"cannot load model {k}: {exc}"
        _cache.errors[k] = msg
        _cache.failed[k] = version
        raise ModelUnavailable(msg) from exc
    _cache.models[k] = (st.st_mtime_ns, st.st_size, model)
    _cache.warnings[k] = said
    _cache.unreported.extend(said)
    _cache.errors.pop(k, None)
    _cache.failed.pop(k, None)
    return model


def error(path):
    return _cache.errors.get(key(path))


def loaded_paths():
    return list(_cache.models)


def _forget(k):
    _cache.models.pop(k, None)
    _cache.warnings.pop(k, None)
    for dk in [dk for dk in _cache.decoders if dk[0] == k]:
        del _cache.decoders[dk]


def clear():
    """Forgets every loaded model, failure and decoder (the device preference stays)."""
    _cache.clear()


def decoder(path, z_id):
    """The FaceDecoder of identity `z_id` under the model at `path` (cached, LRU)."""
    k = key(path)
    return decoder_by_key(k, get_by_key(k), z_id)


def decoder_by_key(k, model, z_id):
    """`decoder` for the model already loaded from canonical path `k` (no second key or stat)."""
    z = np.ascontiguousarray(z_id, dtype=np.float32)
    dk = (k, z.tobytes())
    decoders = _cache.decoders
    face = decoders.get(dk)
    if face is None:
        face = model.face(z)
        decoders[dk] = face
        while len(decoders) > _DECODER_CACHE:
            decoders.popitem(last=False)
    else:
        decoders.move_to_end(dk)
    return face
