"""Batch renders of synthesized faces, with one JSON sidecar per image (identity, blendweights,
camera intrinsics and pose, 2D landmarks) so the renders can train other tools.

Run with the venv's Python (bpy is Blender as a module):
    python blender_scripts/render_batch.py --model MODEL --identities 4 --out out/renders
or inside Blender:  blender -b -P blender_scripts/render_batch.py -- --model MODEL ...

Render farms: --shard i/n takes every n-th job from i (deterministic); a rerun skips images whose
sidecar exists (sidecars are written last, atomically), so a crashed job resumes where it stopped.
Every shard refreshes contact_sheet.png from the images present.
"""

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv=None):
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, type=Path, help="sdfm model file")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--identities", type=int, default=4, help="identities sampled from the identity latent space")
    p.add_argument("--identity-seed", type=int, default=0, help="seed of the first identity (then +1, +2, …)")
    p.add_argument("--expressions", default="neutral,one-hot",
                   help="comma list of: neutral, one-hot (each expression at 1), or expression names")
    p.add_argument("--random-combinations", type=int, default=0, help="extra random blendweight vectors per identity")
    p.add_argument("--combination-seed", type=int, default=0)
    p.add_argument("--engine", choices=["CYCLES", "WORKBENCH", "BLENDER_EEVEE_NEXT", "BLENDER_EEVEE"], default="CYCLES",
                   help="Cycles on the CPU by default; EEVEE only on GPU machines")
    p.add_argument("--device", default="auto", help="sdfm decode device: auto, cpu or cuda")
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--exr", action="store_true", help="also write a multilayer EXR with depth and normal passes")
    p.add_argument("--super-resolution", action="store_true", help="1024² super-resolved albedo (when the model has one)")
    p.add_argument("--shard", default="0/1", help="i/n: this process renders jobs i, i+n, i+2n, …")
    p.add_argument("--limit", type=int, default=0, help="render at most this many new images (0: all)")
    args = p.parse_args(argv)
    try:
        i, n = (int(x) for x in args.shard.split("/"))
        assert n >= 1 and 0 <= i < n
    except (ValueError, AssertionError):
        p.error(f"--shard must be i/n with 0 <= i < n, got {args.shard!r}")
    args.shard_index, args.shard_count = i, n
    return args


def jobs(expressions, args):
    """The whole job list, in a fixed order: (name, identity seed, blendweights, label)."""
    import numpy as np

    e = len(expressions)
    vectors = []
    for item in (s.strip() for s in args.expressions.split(",") if s.strip()):
        if item == "neutral":
            vectors.append(("neutral", np.zeros(e, np.float32)))
        elif item == "one-hot":
            vectors.extend((name, np.eye(e, dtype=np.float32)[k]) for k, name in enumerate(expressions))
        elif item in expressions:
            vectors.append((item, np.eye(e, dtype=np.float32)[expressions.index(item)]))
        else:
            raise SystemExit(f"error: --expressions: '{item}' is not neutral, one-hot or one of the model's "
                             f"expressions ({', '.join(expressions)})")
    rng = np.random.default_rng(args.combination_seed)
    out = []
    for k in range(args.identities):
        seed = args.identity_seed + k
        combos = [(f"combo{c:02d}", (rng.random(e) < 3.0 / e) * rng.random(e)) for c in range(args.random_combinations)]
        for label, b in vectors + combos:
            out.append((f"id{seed:04d}_{label}", seed, np.asarray(b, np.float32), label))
    return out


def setup_scene(args):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = args.engine
    scene.render.resolution_x = scene.render.resolution_y = args.resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.film_transparent = False
    if args.engine == "CYCLES":
        scene.cycles.device = "CPU"
        scene.cycles.samples = args.samples
        scene.cycles.use_denoising = False
    world = bpy.data.worlds.new("Studio")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.05, 0.06, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
    scene.world = world
    if args.exr:
        scene.view_layers[0].use_pass_z = True
        scene.view_layers[0].use_pass_normal = True
    return scene


def add_light_rig(scene, center, size):
    """Key, fill and rim area lights around the face (studio three-point rig)."""
    import bpy
    from mathutils import Vector

    for name, offset, energy in (("Key", (0.8, -1.2, 0.6), 60.0), ("Fill", (-1.0, -1.0, 0.1), 20.0),
                                 ("Rim", (0.0, 1.2, 0.8), 35.0)):
        light = bpy.data.lights.new(name, "AREA")
        light.size = size
        light.energy = energy * size * size * 40
        obj = bpy.data.objects.new(name, light)
        obj.location = center + Vector(offset) * size * 2.5
        obj.rotation_euler = (center - obj.location).to_track_quat("-Z", "Y").to_euler()
        scene.collection.objects.link(obj)


def frame_camera(scene, face):
    """A camera in front of the face (−Y in Blender, i.e. +Z canonical) framing its bounds."""
    import bpy
    from mathutils import Vector

    corners = [face.matrix_world @ Vector(c) for c in face.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    center, size = (lo + hi) / 2, max(hi - lo)
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 85.0
    cam = bpy.data.objects.new("Camera", cam_data)
    half_fov = math.atan(cam_data.sensor_width / (2 * cam_data.lens))
    distance = 0.65 * size / math.tan(half_fov)
    cam.location = center + Vector((0.0, -distance, 0.0))
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam_data.clip_start, cam_data.clip_end = distance * 0.05, distance * 10
    return cam, center, size


def camera_metadata(scene, cam):
    w, h = scene.render.resolution_x, scene.render.resolution_y
    fx = cam.data.lens / cam.data.sensor_width * w
    return {
        "intrinsics": {"fx": fx, "fy": fx, "cx": w / 2.0, "cy": h / 2.0, "width": w, "height": h},
        "world_to_camera": [list(row) for row in cam.matrix_world.inverted()],
        "convention": "Blender camera: looks down -Z, +Y up; pixels from the top-left",
    }


def project(scene, cam, face, vertex_indices):
    """Pixel positions (top-left origin) of the evaluated face's vertices."""
    from bpy_extras.object_utils import world_to_camera_view

    mesh = face.data
    w, h = scene.render.resolution_x, scene.render.resolution_y
    out = []
    for i in vertex_indices:
        p = world_to_camera_view(scene, cam, face.matrix_world @ mesh.vertices[int(i)].co)
        out.append([p.x * w, (1.0 - p.y) * h])
    return out


def render_to(scene, path):
    """Renders the current frame to `path` atomically (temporary name, then rename)."""
    import bpy

    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    scene.render.filepath = str(tmp)
    bpy.ops.render.render(write_still=True)
    os.replace(tmp, path)


def write_json(path, data):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def contact_sheet(out_dir, columns=8, cell=128):
    """Tiles every PNG of the job into contact_sheet.png (numpy; Blender's image API for I/O)."""
    import bpy
    import numpy as np

    pngs = sorted(p for p in out_dir.glob("*.png") if p.name != "contact_sheet.png" and not p.name.startswith("."))
    if not pngs:
        return None
    rows = math.ceil(len(pngs) / columns)
    sheet = np.ones((rows * cell, columns * cell, 4), np.float32)
    for k, p in enumerate(pngs):
        img = bpy.data.images.load(str(p), check_existing=False)
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(h, w, 4)
        ys = (np.arange(cell) * h / cell).astype(int)
        xs = (np.arange(cell) * w / cell).astype(int)
        r, c = rows - 1 - k // columns, k % columns  # Blender images are stored bottom row first
        sheet[r * cell:(r + 1) * cell, c * cell:(c + 1) * cell] = px[ys][:, xs]
        bpy.data.images.remove(img)
    out = bpy.data.images.new("contact_sheet", columns * cell, rows * cell, alpha=True)
    out.pixels.foreach_set(sheet.ravel())
    target = out_dir / "contact_sheet.png"
    tmp = out_dir / ".contact_sheet.tmp.png"
    out.filepath_raw = str(tmp)
    out.file_format = "PNG"
    out.save()
    os.replace(tmp, target)
    bpy.data.images.remove(out)
    return target


def main(argv=None):
    args = parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import bpy
    import numpy as np

    import addon
    from addon.core import face as face_core
    from addon.core import registry, texture

    args.out.mkdir(parents=True, exist_ok=True)
    scene = setup_scene(args)
    addon.register()
    try:
        model = registry.get(str(args.model.resolve()))
        all_jobs = jobs(list(model.expressions), args)
        mine = [j for k, j in enumerate(all_jobs) if k % args.shard_count == args.shard_index]
        todo = [j for j in mine if not (args.out / f"{j[0]}.json").exists()]
        print(f"render_batch: {len(all_jobs)} jobs, shard {args.shard} has {len(mine)}, {len(mine) - len(todo)} done, "
              f"{len(todo)} to render with {args.engine} at {args.resolution}²", flush=True)
        if args.limit:
            todo = todo[:args.limit]
        landmark_vertices = model.metadata.get("landmark_vertices") if isinstance(model.metadata, dict) else None
        face, cam, current_seed, started = None, None, None, time.perf_counter()
        for k, (name, seed, b, label) in enumerate(todo):
            t0 = time.perf_counter()
            if seed != current_seed:
                if face is not None:
                    bpy.data.objects.remove(face)
                face = face_core.create(bpy.context, str(args.model.resolve()), model.sample_identity(seed), name=f"id{seed}")
                if cam is None:
                    cam, center, size = frame_camera(scene, face)
                    add_light_rig(scene, center, size)
                current_seed = seed
            face_core.set_weights_silently(face, b)
            texture.update_now(face, super_res=args.super_resolution)
            render_to(scene, args.out / f"{name}.png")
            sidecar = {
                "image": f"{name}.png",
                "model": str(args.model),
                "identity_seed": seed,
                "z_id": [float(x) for x in model.sample_identity(seed)],
                "expression": label,
                "blendweights": dict(zip(model.expressions, map(float, b))),
                "camera": camera_metadata(scene, cam),
                "engine": args.engine,
                "samples": args.samples,
            }
            if landmark_vertices:
                sidecar["landmarks_2d"] = project(scene, cam, face, landmark_vertices)
            if args.exr:
                scene.render.image_settings.file_format = "OPEN_EXR_MULTILAYER"
                render_to(scene, args.out / f"{name}.exr")
                scene.render.image_settings.file_format = "PNG"
                sidecar["exr"] = f"{name}.exr"
            write_json(args.out / f"{name}.json", sidecar)
            done = k + 1
            eta = (time.perf_counter() - started) / done * (len(todo) - done)
            print(f"[{done}/{len(todo)}] {name}.png {time.perf_counter() - t0:.1f}s, ETA {eta:.0f}s", flush=True)
        sheet = contact_sheet(args.out)
        print(f"render_batch: outputs in {args.out.resolve()}" + (f", contact sheet {sheet.name}" if sheet else ""))
    finally:
        addon.unregister()


if __name__ == "__main__":
    main()
