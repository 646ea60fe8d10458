"""The identity picker: sampled identities of a face's model, each with a picture (its neutral
face from the front, shaded, in its own albedo where the model has one) in a Blender preview
icon (`bpy.utils.previews`). Choosing one is the operator `sdfm.pick_identity`.

The pictures are drawn here, in numpy, from the decoded mesh: no render engine and no scene, so
they cost a decode and a few milliseconds each, and are cached by model file and seed."""

import numpy as np

PICKS = 8  # identities the picker offers
SIZE = 96  # pixels of a picture's side
BACKGROUND = (0.16, 0.16, 0.16, 1.0)
_LIGHT = (np.array([0.35, 0.45, 1.0]) / np.linalg.norm([0.35, 0.45, 1.0])).astype(np.float32)


def page_seeds(start):
    """The seeds the picker offers from seed `start` (Object.sdfm.picker_start) on."""
    return list(range(start, start + PICKS))


def picture(model, code, size=SIZE):
    """RGBA float32 (size, size, 4), bottom row first (Blender's pixel order): the neutral face
    of identity `code`, seen along −Z of the model's space (+Y up, CONVENTIONS), Lambert-shaded.
    Points of the surface under a pixel apart are splatted, and the nearest wins a pixel."""
    e = len(model.expressions)
    decoder = model.face(np.asarray(code, np.float32))
    neutral = np.zeros((1, e), np.float32)
    v = np.asarray(decoder.vertices(neutral)[0], np.float32)
    albedo = np.asarray(decoder.albedo(neutral)[0], np.float32) if model.has_albedo else np.full_like(v, 0.6)
    tris = np.asarray(model.triangles, np.int64)
    shade = 0.25 + 0.75 * np.clip(_vertex_normals(v, tris) @ _LIGHT, 0.0, 1.0)
    colour = np.clip(albedo * shade[:, None], 0.0, 1.0) ** (1 / 2.2)  # linear → display
    # Pixel coordinates: the face's x/y bounds, centred, with a margin; y up is row up.
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    scale = (size - 4) / max(float((hi - lo).max()), 1e-9)
    xy = (v[:, :2] - (lo + hi) / 2) * scale + size / 2
    # The vertices, and points inside the triangles too large for their corners to cover.
    weights, tri_of = _triangle_samples(xy, tris)
    corners = tris[tri_of]
    p_xy = np.concatenate([xy, np.einsum("nk,nkd->nd", weights, xy[corners])])
    p_z = np.concatenate([v[:, 2], np.einsum("nk,nk->n", weights, v[corners, 2])])
    p_rgb = np.concatenate([colour, np.einsum("nk,nkc->nc", weights, colour[corners])])
    col, row = np.floor(p_xy[:, 0]).astype(np.int64), np.floor(p_xy[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < size) & (row >= 0) & (row < size)
    order = np.argsort(p_z[inside], kind="stable")  # nearest (largest z) written last, so it wins
    pixels = np.empty((size, size, 4), np.float32)
    pixels[:] = BACKGROUND
    pixel = (row[inside] * size + col[inside])[order]
    flat = pixels.reshape(-1, 4)
    flat[pixel, :3] = p_rgb[inside][order]
    return pixels


def _vertex_normals(v, tris):
    n = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, tris[:, k], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


def _triangle_samples(xy, tris):
    """Barycentric sample points, under a pixel apart, of the triangles with an edge longer than
    2/3 of a pixel (smaller ones are covered by their corners): (weights (N, 3), the triangle
    of each point). Triangles are grouped by their grid level."""
    edges = np.stack([np.linalg.norm(xy[tris[:, a]] - xy[tris[:, b]], axis=1) for a, b in ((0, 1), (1, 2), (2, 0))], axis=1)
    levels = np.clip(np.ceil(edges.max(axis=1) * 1.5), 1, 32).astype(np.int64)
    all_weights, all_tris = [np.zeros((0, 3), np.float32)], [np.zeros(0, np.int64)]
    for level in np.unique(levels[levels > 1]):
        i, j = np.meshgrid(np.arange(level + 1), np.arange(level + 1), indexing="ij")
        keep = i + j <= level
        grid = (np.stack([i[keep], j[keep], level - i[keep] - j[keep]], axis=1) / level).astype(np.float32)
        members = np.flatnonzero(levels == level)
        all_weights.append(np.tile(grid, (len(members), 1)))
        all_tris.append(np.repeat(members, len(grid)))
    return np.concatenate(all_weights), np.concatenate(all_tris)


def icons(model_key, model, seeds):
    """Preview icon ids of the pictures of `seeds` under the model loaded from `model_key`,
    drawn on first use and kept (a changed model file is a new key's version: `registry`
    reloads it, and the pictures are redrawn)."""
    from . import state

    gallery = state.identity_gallery
    if gallery.previews is None:
        import bpy.utils.previews
        gallery.previews = bpy.utils.previews.new()
    out = []
    for seed in seeds:
        name = f"{hash((model_key, id(model))) & 0xFFFFFFFF:08x}-{seed}"
        preview = gallery.previews.get(name)
        if preview is None:
            from .identity import random_code
            preview = gallery.previews.new(name)
            preview.image_size = (SIZE, SIZE)
            preview.image_pixels_float = picture(model, random_code(model, seed)).ravel()
        out.append(preview.icon_id)
    return out


def release():
    """Frees the preview collection (the add-on's unregister)."""
    from . import state

    gallery = state.identity_gallery
    if gallery.previews is not None:
        import bpy.utils.previews
        bpy.utils.previews.remove(gallery.previews)
        gallery.previews = None
