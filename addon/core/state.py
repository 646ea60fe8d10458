"""The add-on's runtime state: everything it keeps between calls that is not saved in the .blend.
One object per concern, each written only by the module named beside it (others call that
module's functions); `reset()` clears it, from unregister() and when a file is loaded.

Why one place: the caches and flags used to be module globals in eight files, written across
modules and cleared by four functions that had to be called in the right combination."""

import collections


class FaceState:
    """Owner: core/view.py (status) and core/face.py (the rest)."""

    def __init__(self):
        self.clear()

    def clear(self):
        self.status = {}       # object session_uid -> (level, message) shown in the panel
        self.signature = {}    # object session_uid -> what the mesh was last decoded from
        self.updating = False  # re-entrancy guard: mesh.update() inside a handler must not recurse
        self.suspended = 0     # >0 while a bake scans frames itself


class TextureState:
    """Owner: core/texture.py."""

    def __init__(self):
        self.clear()

    def clear(self):
        self.dirty = {}         # object name -> None: waiting for a throttled texture update
        self.last_run = 0.0     # time.monotonic() of the last throttled update
        self.rendering = False  # between render_init and render_complete: update synchronously
        self.resolvers = {}     # super-resolution file path -> sdfm.texture.SuperResolver


class ModelState:
    """Owner: core/registry.py. Models are caches of files (reloaded when a file changes), so a
    file load keeps them; unregister drops them."""

    def __init__(self):
        self.clear()

    def clear(self):
        self.models = {}    # key -> (mtime, size, model)
        self.errors = {}    # key -> message of the last failed load
        self.failed = {}    # key -> (mtime, size): that version of the file failed, do not retry it
        self.warnings = {}  # key -> what loading the cached version warned (an unverified file)
        self.unreported = []  # load warnings no operator has reported yet
        self.decoders = collections.OrderedDict()  # (key, z bytes) -> FaceDecoder, LRU
        self.device = getattr(self, "device", "auto")  # the preference (register() sets it): kept


class NativeState:
    """Owner: core/native.py. The import of sdfm, kept across file loads like the models."""

    def __init__(self):
        self.clear()

    def clear(self):
        self.module = None  # the imported sdfm package
        self.state = None   # (state, message) of the last look


class Reports:
    """What the last failure or bake said, for the UI and tests. Owners: core/handlers.py
    (handler_error), ui/base.py (operator_error, warnings), ui/bake/operators.py (bake)."""

    def __init__(self):
        self.clear()

    def clear(self):
        self.handler_error = None   # (handler name, message) of the last exception a handler swallowed
        self.operator_error = None  # (operator bl_idname, message) of the last failed operator
        self.warnings = []          # warnings the last operator reported
        self.bake = None            # the last shape-key bake's numbers


class InstallState:
    """Owner: preferences.py: the PyTorch install running in a background process."""

    def __init__(self):
        self.clear()

    def clear(self):
        self.running, self.line, self.done, self.total, self.rc = False, "", 0, 0, None


class IdentityGalleryState:
    """Owner: core/identity_gallery.py: the identity picker's preview icons (a
    bpy.utils.previews collection, which unregister frees through identity_gallery.release();
    pictures of model files, so a file load keeps them)."""

    def __init__(self):
        self.previews = None


faces = FaceState()
textures = TextureState()
models = ModelState()
native = NativeState()
reports = Reports()
install = InstallState()
identity_gallery = IdentityGalleryState()


def reset(unregistering=False):
    """Forgets what was derived from the open file: face status and decode signatures, pending
    texture updates, super-resolution networks. Unregistering also forgets the loaded models,
    the sdfm import, the install's progress and the reports."""
    for concern in (faces, textures) + ((models, native, install, reports) if unregistering else ()):
        concern.clear()
