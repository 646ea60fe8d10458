"""Loaded face models, cached by file path (reloaded when the file changes), and the identity
decoders (`FaceDecoder`) cached by (model, identity code) so slider updates only run the
expression part of the network."""

import collections
import os

import numpy as np

from . import native

_models = {}        # key -> (mtime, size, model)
_errors = {}        # key -> message of the last failed load
_failed = {}        # key -> (mtime, size): that version of the file failed, do not retry it
_decoders = collections.OrderedDict()  # (key, z bytes) -> FaceDecoder
_DECODER_CACHE = 8
settings = {"device": "auto"}  # set from the preferences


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


def _load(path, device):
    return native.sdfm().model.FaceModel.load(path, device=device)


loader = _load  # an indirection tests can replace (e.g. to make loading fail)


class ModelUnavailable(RuntimeError):
    """The model could not be loaded; the message names the file and the reason."""


def get(path):
    """The model at `path`, loading it (once per file version); raises ModelUnavailable."""
    k = key(path)
    if not k:
        raise ModelUnavailable("no model file set")
    try:
        st = os.stat(k)
    except OSError:
        _forget(k)
        msg = f"model file missing: {k}"
        _errors[k] = msg
        raise ModelUnavailable(msg) from None
    version = (st.st_mtime_ns, st.st_size)
    cached = _models.get(k)
    if cached and cached[:2] == version:
        return cached[2]
    # A file that failed is not read again until it changes: frame changes and depsgraph
    # updates ask for it many times a second, and a bad file can take seconds to refuse.
    if _failed.get(k) == version and k in _errors:
        raise ModelUnavailable(_errors[k])
    _forget(k)
    try:
        model = loader(k, settings["device"])
    except native.MissingNative as exc:
        _errors[k] = str(exc)
        raise ModelUnavailable(str(exc)) from exc
    except Exception as exc:  # SdfmFormatError, SdfmIOError, ...: the message names the file
        msg = f"cannot load model {k}: {exc}"
        _errors[k] = msg
        _failed[k] = version
        raise ModelUnavailable(msg) from exc
    _models[k] = (st.st_mtime_ns, st.st_size, model)
    _errors.pop(k, None)
    _failed.pop(k, None)
    return model


def error(path):
    return _errors.get(key(path))


def loaded_paths():
    return list(_models)


def _forget(k):
    _models.pop(k, None)
    for dk in [dk for dk in _decoders if dk[0] == k]:
        del _decoders[dk]


def clear():
    _models.clear()
    _errors.clear()
    _failed.clear()
    _decoders.clear()


def decoder(path, z_id):
    """The FaceDecoder of identity `z_id` under the model at `path` (cached, LRU)."""
    model = get(path)
    z = np.ascontiguousarray(z_id, dtype=np.float32)
    dk = (key(path), z.tobytes())
    face = _decoders.get(dk)
    if face is None:
        face = model.face(z)
        _decoders[dk] = face
        while len(_decoders) > _DECODER_CACHE:
            _decoders.popitem(last=False)
    else:
        _decoders.move_to_end(dk)
    return face
