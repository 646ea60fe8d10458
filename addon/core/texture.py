"""The face's albedo texture: the material with its Image Texture node, a per-model texel map
(which triangle and barycentric weights each texel takes, computed once, vectorised) so a
low-resolution update is one gather, throttled updates through bpy.app.timers, and the 1024²
super-resolution on demand and before rendering."""

import time

import bpy
import numpy as np

from . import identity, native, registry

NODE_NAME = "sdfm Albedo"
INTERVAL = 0.2        # seconds between throttled texture updates
_maps = {}            # (model key, size) -> (texel index, corner vertex ids (N,3), barycentrics (N,3))
_dirty = {}           # object name -> None
_last_run = 0.0
rendering = False     # set by render handlers: textures then update synchronously


def setup_material(obj, model):
    size = obj.sdfm.texture_size
    image = bpy.data.images.new(f"{obj.name} albedo", size, size, alpha=False, float_buffer=True)
    image.generated_color = (0.6, 0.45, 0.4, 1.0)
    mat = bpy.data.materials.new(f"{obj.name} skin")
    if bpy.app.version < (5, 0, 0):  # always node-based from 5.0 on
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    bsdf = next((n for n in nodes if n.type == 'BSDF_PRINCIPLED'), None) or nodes.new("ShaderNodeBsdfPrincipled")
    tex = nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = NODE_NAME
    tex.image = image
    tex.location = (bsdf.location.x - 350, bsdf.location.y)
    mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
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


def texel_map(model, size):
    """For each covered texel of a `size`² image (bottom row first, as Blender stores pixels):
    its flat index, the triangle's 3 vertex ids and barycentric weights. Uncovered texels next
    to the UV islands borrow their neighbour's sample (a few pixels of dilation, so mip-maps
    and bilinear filtering do not bleed black into seams)."""
    k = (id(model), size)
    if k in _maps:
        return _maps[k]
    uvs = np.asarray(model.uvs, dtype=np.float64)
    tri_uv = np.asarray(model.triangle_uvs, dtype=np.int64)
    tris = np.asarray(model.triangles, dtype=np.int64)
    p = uvs[tri_uv] * size - 0.5                       # (F, 3, 2) texel-centre coordinates
    lo = np.clip(np.ceil(p.min(axis=1)), 0, size - 1).astype(np.int64)
    hi = np.clip(np.floor(p.max(axis=1)), 0, size - 1).astype(np.int64)
    ext = np.maximum(hi - lo + 1, 0)
    ext[(p.max(axis=1) < 0).any(axis=1) | (p.min(axis=1) > size - 1).any(axis=1)] = 0
    counts = ext[:, 0] * ext[:, 1]
    tri = np.repeat(np.arange(len(tris)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    x = lo[tri, 0] + local % np.maximum(ext[tri, 0], 1)
    y = lo[tri, 1] + local // np.maximum(ext[tri, 0], 1)
    a, b, c = p[tri, 0], p[tri, 1], p[tri, 2]
    v0, v1 = b - a, c - a
    d = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    ok = np.abs(d) > 1e-12
    dx, dy = x - a[:, 0], y - a[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        w1 = (dx * v1[:, 1] - v1[:, 0] * dy) / d
        w2 = (v0[:, 0] * dy - dx * v0[:, 1]) / d
    w0 = 1 - w1 - w2
    inside = ok & (w0 >= -1e-6) & (w1 >= -1e-6) & (w2 >= -1e-6)
    texel = (y * size + x)[inside]
    bary = np.stack([w0, w1, w2], axis=1)[inside]
    corner = tris[tri[inside]]
    texel, first = np.unique(texel, return_index=True)
    owner = np.full(size * size, -1, dtype=np.int64)
    owner[texel] = np.arange(len(texel))
    bary, corner = bary[first], corner[first]
    grid = owner.reshape(size, size)
    for _ in range(4):  # dilation
        for shift, axis in ((1, 0), (-1, 0), (1, 1), (-1, 1)):
            moved = np.roll(grid, shift, axis=axis)
            grid = np.where((grid < 0) & (moved >= 0), moved, grid)
    owner = grid.ravel()
    texel = np.nonzero(owner >= 0)[0]
    src = owner[texel]
    result = (texel, corner[src].astype(np.int64), bary[src].astype(np.float32))
    _maps[k] = result
    return result


def low_res(model, albedo, size):
    """Per-vertex albedo (V, 3) → (size·size, 3) linear RGB, bottom row first."""
    texel, corner, bary = texel_map(model, size)
    out = np.zeros((size * size, 3), dtype=np.float32)
    out[texel] = np.einsum("nk,nkc->nc", bary, albedo[corner])
    return out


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


def face_albedo(obj, depsgraph=None):
    from . import face
    props = obj.sdfm
    model = registry.get(props.model_path)
    if not model.has_albedo:
        return model, None
    z = identity.current(face.evaluated_props(obj, depsgraph))
    b = face.weights(obj, depsgraph)
    return model, np.asarray(registry.decoder(props.model_path, z).albedo(b[None, :])[0], dtype=np.float32)


def prepare(obj, depsgraph=None, super_res=False):
    """The main-thread part of an update: (image, low-res rgb bottom row first, size), or a
    message saying why there is nothing to do."""
    tex = node(obj)
    if tex is None or tex.image is None:
        return "the face's material has no sdfm Albedo image node"
    model, albedo = face_albedo(obj, depsgraph)
    if albedo is None:
        return "the model has no albedo: texture left as it is"
    size = obj.sdfm.texture_size
    if super_res:
        size = int(getattr(resolver(obj.sdfm.sr_path), "low_res", size))
    return tex.image, low_res(model, albedo, size), size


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


_resolvers = {}  # SR file path -> sdfm.texture.SuperResolver


def resolver(path):
    """The super-resolution network of file `path` (cached). Follows the texture branch's
    `SuperResolver::load(path, device)` / `upscale(low)` (native/core/src/texture/sr_file.rs)."""
    path = bpy.path.abspath(path)
    if path not in _resolvers:
        tex = getattr(native.sdfm(), "texture", None)
        if tex is None:
            import importlib
            tex = importlib.import_module("sdfm.texture")
        if not hasattr(tex, "SuperResolver"):
            raise RuntimeError("this sdfm has no sdfm.texture.SuperResolver: super-resolution unavailable")
        _resolvers[path] = tex.SuperResolver.load(path, device=registry.settings["device"])
    return _resolvers[path]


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
    if rendering:
        from . import face
        try:
            msg = update_now(obj, depsgraph, super_res=bool(obj.sdfm.sr_path))
            if msg:
                face.set_status(obj, 'WARNING', msg)
        except Exception as exc:
            face.set_status(obj, 'ERROR', f"texture update failed: {exc}")
        return
    _dirty[obj.name] = None
    if not bpy.app.background and not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=INTERVAL)


def flush(super_res=False):
    """Runs every pending texture update now (background mode, before rendering, tests)."""
    from . import face
    names = list(_dirty)
    _dirty.clear()
    for name in names:
        obj = bpy.data.objects.get(name)
        if obj is None or not face.is_face(obj):
            continue
        try:
            msg = update_now(obj, super_res=super_res and bool(obj.sdfm.sr_path))
            if msg:
                face.set_status(obj, 'WARNING', msg)
        except Exception as exc:
            face.set_status(obj, 'ERROR', f"texture update failed: {exc}")


def _tick():
    global _last_run
    try:
        now = time.monotonic()
        if now - _last_run >= INTERVAL:
            _last_run = now
            flush()
    except Exception as exc:  # a timer that raises is unregistered by Blender: never raise
        print(f"sdfm: texture timer: {exc}")
    return INTERVAL if _dirty else None


def clear():
    _maps.clear()
    _dirty.clear()
    _resolvers.clear()
