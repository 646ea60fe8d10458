"""The face's albedo texture: the material with its Image Texture node, a per-model texel map
(which triangle and barycentric weights each texel takes, computed once, vectorised) so a
low-resolution update is one gather, throttled updates through bpy.app.timers, and the 1024²
super-resolution on demand and before rendering."""

import time

import bpy
import numpy as np

from . import materials, native, registry, state, view
from .blender_compat import use_nodes
from .materials import NODE_NAME
INTERVAL = 0.2  # seconds between throttled texture updates
_textures = state.textures  # this module owns it


def set_rendering(active):
    """Render handlers say when a render starts and ends: textures then update synchronously."""
    _textures.rendering = bool(active)


def setup_material(obj, model):
    """The face's albedo image and its materials: for a model that records the head's parts a
    physically based material per kind of part (core/materials.py), the skin's fed by the
    image; otherwise one material whose Principled BSDF takes the image as base colour."""
    size = obj.sdfm.texture_size
    image = bpy.data.images.new(f"{obj.name} albedo", size, size, alpha=False, float_buffer=True)
    image.generated_color = (0.6, 0.45, 0.4, 1.0)
    if materials.has_parts(model):
        materials.build(obj, model, image)
        return image
    mat = bpy.data.materials.new(f"{obj.name} skin")
    nodes = use_nodes(mat).nodes
    bsdf = next((n for n in nodes if n.type == 'BSDF_PRINCIPLED'), None) or nodes.new("ShaderNodeBsdfPrincipled")
    materials.albedo_node(mat.node_tree, bsdf, image)
    obj.data.materials.append(mat)
    return image


def node(obj):
    for slot in obj.material_slots:
        mat = slot.material
        if mat is not None and mat.node_tree is not None:
            found = mat.node_tree.nodes.get(NODE_NAME)
            if found is not None:
                return found
    return None


def low_res(model, albedo, size):
    """Per-vertex albedo (V, 3) → (size·size, 3) linear RGB, bottom row first: rasterised by
    sdfm.texture (barycentric inside triangles, gutters dilated so seams show no rims), from the
    skin's triangles where the model has parts."""
    from sdfm import texture as sdfm_texture

    triangles, triangle_uvs = model.triangles, model.triangle_uvs
    if materials.has_parts(model):  # the image is the skin's: ICT's eyeballs share its UV tile
        skin = materials.skin_triangles(model)
        triangles, triangle_uvs = triangles[skin], triangle_uvs[skin]
    image, _ = sdfm_texture.rasterize_albedo(albedo, model.uvs, triangle_uvs, triangles, size, gutter=4)
    return from_top_first(image).reshape(-1, 3)


def from_top_first(rgb):
    """sdfm images are stored top row first (CONVENTIONS); Blender's pixels start at the
    bottom. The only flip in the add-on."""
    return np.ascontiguousarray(np.asarray(rgb, dtype=np.float32)[::-1])


def write_image(image, rgb_bottom_first, size):
    if image.size[0] != size or image.size[1] != size:
        image.scale(size, size)
    rgba = np.ones((size * size, 4), dtype=np.float32)
    rgba[:, :3] = np.clip(rgb_bottom_first.reshape(-1, 3), 0.0, 1.0)
    image.pixels.foreach_set(rgba.ravel())
    image.update()


def face_albedo(face_view, depsgraph=None):
    """Per-vertex albedo (V, 3) of the face for its (evaluated) sliders, or None for a
    geometry-only model."""
    if not face_view.model.has_albedo:
        return None
    b = face_view.weights(depsgraph)
    return np.asarray(face_view.decoder.albedo(b[None, :])[0], dtype=np.float32)


def prepare(obj, depsgraph=None, super_res=False):
    """The main-thread part of an update: (image, low-res rgb bottom row first, size), or a
    message saying why there is nothing to do."""
    tex = node(obj)
    if tex is None or tex.image is None:
        return "the face's material has no sdfm Albedo image node"
    face_view = view.resolve(obj, depsgraph, checked=False)
    albedo = face_albedo(face_view, depsgraph)
    if albedo is None:
        return "the model has no albedo: texture left as it is"
    size = obj.sdfm.texture_size
    if super_res and obj.sdfm.sr_path:
        size = int(getattr(resolver(obj.sdfm.sr_path), "low_res", size))
    return tex.image, low_res(face_view.model, albedo, size), size


def update_now(obj, depsgraph=None, super_res=False):
    """Writes the face's albedo into its texture node's image; returns a message ('' if done)."""
    prepared = prepare(obj, depsgraph, super_res)
    if isinstance(prepared, str):
        return prepared
    image, rgb, size = prepared
    if super_res:
        rgb, size = super_resolve(obj, rgb, size)
    write_image(image, rgb, size)
    return ""


def resolver(path):
    """The super-resolution network of file `path` (cached): sdfm.texture.SuperResolver."""
    path = bpy.path.abspath(path)
    resolvers = _textures.resolvers
    if path not in resolvers:
        tex = getattr(native.sdfm(), "texture", None)
        if tex is None:
            import importlib
            tex = importlib.import_module("sdfm.texture")
        if not hasattr(tex, "SuperResolver"):
            raise RuntimeError("this sdfm has no sdfm.texture.SuperResolver: super-resolution unavailable")
        resolvers[path] = tex.SuperResolver(path, device=registry.device())
    return resolvers[path]


def super_resolve(obj, rgb_bottom_first, size):
    """The low-resolution texture through the super-resolution network of `sr_path`; returns
    (rgb bottom row first, side)."""
    if not obj.sdfm.sr_path:
        raise ValueError("no super-resolution file set for this face")
    return super_resolve_with(resolver(obj.sdfm.sr_path), rgb_bottom_first, size)


def super_resolve_with(sr, rgb_bottom_first, size):
    """Runs network `sr` on a low-res texture; no bpy access, so it may run in a worker thread."""
    low = np.ascontiguousarray(rgb_bottom_first.reshape(size, size, 3)[::-1])  # sdfm: top row first
    high = np.asarray(sr.upscale(low), dtype=np.float32)
    return from_top_first(high).reshape(-1, 3), high.shape[0]


def pack(obj):
    """Packs the face's albedo image into the .blend (as float EXR: albedo is linear)."""
    tex = node(obj)
    if tex is None or tex.image is None:
        return
    image = tex.image
    image.file_format = 'OPEN_EXR'
    image.pack()


def request(obj, depsgraph=None):
    """Asks for a texture update of `obj`. While rendering it happens at once, from the render
    depsgraph's evaluated sliders (super-resolved when the face has a network); otherwise it
    is throttled through a timer (background mode: on `flush()`)."""
    if node(obj) is None:
        return
    if _textures.rendering:
        _update_reporting(obj, depsgraph, super_res=bool(obj.sdfm.sr_path))
        return
    _textures.dirty[obj.name] = None
    if not bpy.app.background and not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=INTERVAL)


def flush(super_res=False):
    """Runs every pending texture update now (background mode, before rendering, tests)."""
    names = list(_textures.dirty)
    _textures.dirty.clear()
    for name in names:
        obj = bpy.data.objects.get(name)
        if obj is None or not view.is_face(obj):
            continue
        _update_reporting(obj, super_res=super_res and bool(obj.sdfm.sr_path))


def _update_reporting(obj, depsgraph=None, super_res=False):
    """update_now with its message or failure as the face's status (never raises)."""
    try:
        msg = update_now(obj, depsgraph, super_res=super_res)
        if msg:
            view.set_status(obj, 'WARNING', msg)
    except Exception as exc:
        view.set_status(obj, 'ERROR', f"texture update failed: {exc}")


def _tick():
    try:
        now = time.monotonic()
        if now - _textures.last_run >= INTERVAL:
            _textures.last_run = now
            flush()
    except Exception as exc:  # a timer that raises is unregistered by Blender: never raise
        print(f"sdfm: texture timer: {exc}")
    return INTERVAL if _textures.dirty else None


def stop_timer():
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)
