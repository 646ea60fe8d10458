"""The dataset around a batch's images: manifest.jsonl (one line per image: its sidecar, with the
paths of its files) and contact_sheet.png (every image with its class mask tinted over it and
its landmarks drawn: green seen, red hidden). Both are rebuilt from the sidecars present, so any
process can write them once the chunks are done (the farm templates' last step)."""

import json
import math
import os

import numpy as np

import ground_truth

MANIFEST = "manifest.jsonl"
SHEET = "contact_sheet.png"
# Mask tint per class id (linear RGB); background untinted.
PALETTE = np.array([[0, 0, 0], [0.9, 0.6, 0.4], [0.9, 0.3, 0.1], [0.1, 0.4, 1.0], [0.1, 0.8, 1.0], [0.5, 0.2, 0.0],
                    [0.7, 0.4, 0.0], [0.9, 0.0, 0.3], [0.6, 0.0, 0.6], [0.2, 0.0, 0.1], [0.3, 0.8, 0.3]], np.float32)


def sidecars(out_dir):
    """Every finished image's sidecar (the JSON files written last), sorted by name."""
    return sorted(p for p in out_dir.glob("*.json") if not p.name.startswith("."))


def write_manifest(out_dir):
    """manifest.jsonl: one JSON object per image (its sidecar), written atomically; the count."""
    paths = sidecars(out_dir)
    tmp = out_dir / f".{MANIFEST}.tmp"
    with open(tmp, "w") as fh:
        for p in paths:
            fh.write(json.dumps(json.loads(p.read_text()), separators=(",", ":")) + "\n")
    os.replace(tmp, out_dir / MANIFEST)
    return len(paths)


def read_manifest(path):
    """The manifest's records; a bad line raises ValueError naming the file and line."""
    records = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: line {n}: {exc}") from None
    return records


def annotated(out_dir, side):
    """The image of sidecar `side` with its mask tinted (40 %) and landmarks drawn, top row first."""
    rgba = ground_truth.load_rgba(out_dir / side["image"])
    h, w = rgba.shape[:2]
    if "mask" in side:
        ids = ground_truth.read_gray_png(out_dir / side["mask"])
        tinted = ids > 0
        rgba[tinted, :3] = 0.6 * rgba[tinted, :3] + 0.4 * PALETTE[np.minimum(ids[tinted], len(PALETTE) - 1)]
    lm = side.get("landmarks", {})
    dot = max(1, w // 128)
    for (x, y), seen in zip(lm.get("image", []), lm.get("visible", [])):
        xi, yi = int(math.floor(x)), int(math.floor(y))
        rgba[max(yi - dot, 0):yi + dot + 1, max(xi - dot, 0):xi + dot + 1, :3] = (0, 1, 0) if seen else (1, 0, 0)
    return rgba


def contact_sheet(out_dir, columns=8, cell=128, annotate=True, name=SHEET):
    """Tiles every image of the batch, annotated (masks tinted, landmarks drawn) or as rendered,
    into `name` in the batch's folder; its path, or None."""
    import bpy

    sides = [json.loads(p.read_text()) for p in sidecars(out_dir)]
    if not sides:
        return None
    rows = math.ceil(len(sides) / columns)
    sheet = np.ones((rows * cell, columns * cell, 4), np.float32)
    for k, side in enumerate(sides):
        px = annotated(out_dir, side) if annotate else ground_truth.load_rgba(out_dir / side["image"])
        h, w = px.shape[:2]
        ys = (np.arange(cell) * h / cell).astype(int)
        xs = (np.arange(cell) * w / cell).astype(int)
        r, c = k // columns, k % columns
        sheet[r * cell:(r + 1) * cell, c * cell:(c + 1) * cell] = px[ys][:, xs]
    out = bpy.data.images.new("contact_sheet", columns * cell, rows * cell, alpha=True)
    out.pixels.foreach_set(np.ascontiguousarray(sheet[::-1]).ravel())  # Blender: bottom row first
    target = out_dir / name
    tmp = out_dir / f".{name}.tmp.png"
    out.filepath_raw = str(tmp)
    out.file_format = "PNG"
    out.save()
    os.replace(tmp, target)
    bpy.data.images.remove(out)
    return target
