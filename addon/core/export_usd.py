"""USD export of a face: the live (nonlinear) animation as time-sampled points over a frame range,
the current albedo texture beside the layer, and optionally the linear bake as UsdSkel blend
shapes. The stage stays in the model's canonical space and unit (upAxis Y, metersPerUnit), like
every sdfm file; only Blender objects carry the Z-up conversion (CONVENTIONS)."""

import os
from pathlib import Path

import bpy
import numpy as np

from . import bake, native, texture, view


def save_texture(obj, folder, stem):
    """Writes the face's albedo image as PNG (sRGB) into `folder`; returns its path or None."""
    node = texture.node(obj)
    if node is None or node.image is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{stem}_albedo.png"
    tmp = folder / f".{stem}_albedo.tmp.png"
    image = node.image.copy()
    try:
        image.filepath_raw = str(tmp)
        image.file_format = 'PNG'
        image.save()
    finally:
        bpy.data.images.remove(image)
    os.replace(tmp, target)
    return target


def export(context, obj, path, frames=None, blendshapes=False, with_texture=True, metadata=None, scanned=None):
    """Exports `obj` (a face) over `frames` (default: the scene range) to `path` (.usda/.usdc);
    `metadata` adds entries to the layer's sdfm metadata; `scanned` is the frames'
    (blendweights, identities) when a bake.FrameScan already read them."""
    textures = Path(path).parent / "textures"
    bake.refuse_overwriting_inputs(obj, path, textures / f"{Path(path).stem}_albedo.png")
    face_view = view.resolve(obj)
    model = face_view.model
    scene = context.scene
    frames = bake.scene_frames(scene, frames)
    bs, zs = scanned if scanned is not None else bake.animation_weights(scene, obj, frames)
    verts = bake.decode_frames(face_view, bs, zs)
    path = Path(path)
    tex = save_texture(obj, path.parent / "textures", path.stem) if with_texture else None
    rig = None
    if blendshapes:
        neutral, deltas = bake.linear_basis(face_view)
        rig = {"names": list(model.expressions), "neutral": neutral, "deltas": deltas, "weights": bs}
    fps = scene.render.fps / scene.render.fps_base
    meta = {"model": obj.sdfm.model_path, "identity_seed": int(obj.sdfm.seed),
            "z_id": [float(x) for x in face_view.z], "expressions": ",".join(model.expressions), **(metadata or {})}
    native.sdfm()  # raises MissingNative with the fix when sdfm is not installed
    from sdfm import usd

    usd.write_face(path, verts, model.triangles, uvs=model.uvs, triangle_uvs=model.triangle_uvs,
                                 unit=face_view.unit, fps=fps, start_frame=frames[0], texture=tex,
                                 name=bpy.path.clean_name(obj.name) or "Face", blendshapes=rig, metadata=meta)
    return {"path": str(path), "frames": len(frames), "vertices": int(verts.shape[1]), "texture": str(tex) if tex else None}
