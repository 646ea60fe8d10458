"""A contact sheet of ICT-FaceKit identities and expressions in the add-on's part materials
(addon/core/materials.py: skin with subsurface scattering, eyes with iris and cornea, teeth,
gums and tongue, mouth socket, lashes), rendered in Cycles from the meshes of an
`sdfm synth --head ict` dataset directly: no trained model is needed. Columns are identities,
rows expressions (ICT's truth is linear, so an expression of several shapes is the identity's
neutral plus the sum of each shape's weighted offset from it). The skin shows each identity's own
albedo texture when the dataset has them (`--texture-size`: synth/head_albedo.rs's skin, pores,
freckles, lips and brows); without textures each column gets a flat skin tone. Each identity gets
an iris colour of its own.

    sdfm synth --head ict --subjects 4 --texture-size 1024 --dynamic-subjects 0 --seed 3 --out out/ict
    python blender_scripts/ict_contact_sheet.py --dataset out/ict/dataset.sdfmdata --out docs/ict-head-contact-sheet.png
"""

import argparse
import json
import os
import sys
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

# Rows: (label, {expression: weight}).
EXPRESSIONS = (
    ("neutral", {}),
    ("smile", {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0, "cheekSquint_L": 0.5, "cheekSquint_R": 0.5}),
    ("surprise", {"jawOpen": 0.55, "browInnerUp_L": 1.0, "browInnerUp_R": 1.0, "browOuterUp_L": 1.0,
                  "browOuterUp_R": 1.0, "eyeWide_L": 0.8, "eyeWide_R": 0.8}),
)
# Linear RGB skin albedos from light to dark (for a dataset without textures) and iris colours,
# one per column.
SKIN_TONES = ((0.7, 0.5, 0.42), (0.5, 0.33, 0.24), (0.32, 0.19, 0.12), (0.18, 0.1, 0.065))
IRIS_COLOURS = ((0.12, 0.2, 0.32), (0.16, 0.09, 0.04), (0.06, 0.035, 0.02), (0.15, 0.14, 0.06))


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", type=Path, required=True, help="an `sdfm synth --head ict` dataset file")
    p.add_argument("--out", type=Path, required=True, help="the contact sheet (PNG)")
    p.add_argument("--identities", type=int, default=4, help="columns: the dataset's first N subjects")
    p.add_argument("--cell", type=int, default=192, help="tile side in pixels")
    p.add_argument("--samples", type=int, default=32, help="Cycles samples per tile (denoised)")
    return p.parse_args(argv)


def read_dataset(path):
    """(metadata, tensors) of a dataset file: its safetensors header's JSON and each tensor as a
    read-only memory map (docs/dataset-format.md)."""
    dtypes = {"F32": np.float32, "I32": np.int32, "U8": np.uint8}
    with open(path, "rb") as fh:
        n = int.from_bytes(fh.read(8), "little")
        header = json.loads(fh.read(n))
    meta = json.loads(header.pop("__metadata__")["sdfm"])
    tensors = {name: np.memmap(path, dtype=dtypes[t["dtype"]], mode="r", offset=8 + n + t["data_offsets"][0],
                               shape=tuple(t["shape"])) for name, t in header.items() if t["dtype"] in dtypes}
    return meta, tensors


def skin_image(name, tensors, subject, fallback):
    """The identity's face texture as a Blender image (the dataset stores sRGB 8-bit, top row
    first), or a flat `fallback` tone when the dataset has none for it."""
    import bpy

    if "textures" in tensors:
        owners = [int(tensors["subject"][i]) for i in tensors["texture_sample"]]
        if subject in owners:
            rgb = np.asarray(tensors["textures"][owners.index(subject)], np.float32) / 255.0
            k = rgb.shape[0]
            image = bpy.data.images.new(name, k, k, alpha=False)
            rgba = np.ones((k, k, 4), np.float32)
            rgba[..., :3] = rgb[::-1]  # Blender: bottom row first
            image.pixels.foreach_set(rgba.ravel())
            return image
    image = bpy.data.images.new(name, 4, 4, alpha=False, float_buffer=True)
    image.generated_color = (*fallback, 1.0)
    return image


def shapes(meta, tensors, subject):
    """Vertex positions (V, 3) of `subject` in each EXPRESSIONS row: its neutral plus the weighted
    offsets of its one-hot samples."""
    names = meta["expressions"]
    weights, subjects = tensors["blendweights"], tensors["subject"]
    mine = np.nonzero(subjects == subject)[0]
    neutral = next(i for i in mine if not weights[i].any())
    reference = np.asarray(tensors["reference"])
    base = reference + tensors["displacements"][neutral]
    out = []
    for label, mix in EXPRESSIONS:
        v = base.copy()
        for name, w in mix.items():
            e = names.index(name)
            sample = next(i for i in mine if weights[i, e] == 1.0 and np.count_nonzero(weights[i]) == 1)
            v += w * (tensors["displacements"][sample] - tensors["displacements"][neutral])
        out.append((label, v.astype(np.float32)))
    return out


def main(argv=None):
    args = parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import bpy

    import render_batch
    import variety
    from addon.core import face as face_core
    from addon.core import materials

    meta, tensors = read_dataset(args.dataset)
    parts = meta.get("source", {}).get("head", {}).get("parts")
    if not parts:
        raise SystemExit(f"error: --dataset {args.dataset}: its metadata 'source.head.parts' is missing: "
                         "not an `sdfm synth --head` dataset")
    head = types.SimpleNamespace(triangles=np.asarray(tensors["triangles"]), uvs=np.asarray(tensors["uvs"]),
                                 triangle_uvs=np.asarray(tensors["triangle_uvs"]), parts=parts)
    face_part = next(p for p in parts if p["name"] == "face")
    scene = render_batch.setup_scene(argparse.Namespace(engine="CYCLES", resolution=args.cell, samples=args.samples, exr=False))
    scene.cycles.use_denoising = True
    columns, rows = args.identities, len(EXPRESSIONS)
    sheet = np.ones((rows * args.cell, columns * args.cell, 3), np.float32)
    tmp = args.out.with_name(f".{args.out.stem}.tile.png")
    for s in range(columns):
        for r, (label, vertices) in enumerate(shapes(meta, tensors, s)):
            mesh = face_core.build_mesh(f"s{s}_{label}", head, vertices)
            obj = bpy.data.objects.new(mesh.name, mesh)
            scene.collection.objects.link(obj)
            face_core.apply_convention(obj, meta["unit"])
            image = skin_image(f"{obj.name} albedo", tensors, s, SKIN_TONES[s % len(SKIN_TONES)])
            materials.build(obj, head, image)
            materials.set_iris_colour(obj, IRIS_COLOURS[s % len(IRIS_COLOURS)])
            bpy.context.view_layer.update()
            m = np.asarray(obj.matrix_world)
            world = vertices[face_part["vertices"][0]:face_part["vertices"][1]] @ m[:3, :3].T + m[:3, 3]
            lo, hi = world.min(0), world.max(0)
            centre, size = list((lo + hi) / 2), float((hi - lo)[[0, 2]].max())
            variety.place_camera(scene.camera, centre, size, 85.0, 0.85)
            variety.light(scene, centre, size, variety.DEFAULT["lighting"])
            bpy.ops.render.render()
            render_batch.save_render(scene, tmp)
            tile = bpy.data.images.load(str(tmp))
            px = np.array(tile.pixels[:], np.float32).reshape(args.cell, args.cell, 4)[::-1, :, :3]  # top row first
            bpy.data.images.remove(tile)
            sheet[r * args.cell:(r + 1) * args.cell, s * args.cell:(s + 1) * args.cell] = px
            render_batch.discard(obj)
            print(f"ict_contact_sheet: identity {s} {label}", flush=True)
    os.remove(tmp)
    out = bpy.data.images.new("ict contact sheet", columns * args.cell, rows * args.cell, alpha=False)
    rgba = np.ones((rows * args.cell, columns * args.cell, 4), np.float32)
    rgba[..., :3] = sheet
    out.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())  # Blender: bottom row first
    partial = args.out.with_name(f".{args.out.stem}.tmp.png")
    out.filepath_raw = str(partial)
    out.file_format = "PNG"
    out.save()  # the tiles' pixels as they are: they went through the view transform once
    os.replace(partial, args.out)
    print(f"ict_contact_sheet: {args.out} ({columns}×{rows} tiles of {args.cell}², {args.out.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
