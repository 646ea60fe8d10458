"""Batch renders of synthesized faces, with one JSON sidecar per image (identity, blendweights,
camera intrinsics and pose, 2D landmarks) so the renders can train other tools.

Run with the venv's Python (bpy is Blender as a module):
    python blender_scripts/render_batch.py --model MODEL --identities 4 --out out/renders
or inside Blender:  blender -b -P blender_scripts/render_batch.py -- --model MODEL ...

Outputs per image NAME: NAME.png, NAME.json (the sidecar), with --exr NAME.exr (multilayer:
the combined image plus the Depth (camera distance along the view axis, in metres) and Normal
(world space) passes), with --usd NAME.usdc (the face mesh at those blendweights, canonical
space and model unit, with its albedo texture under textures/).

Sidecar fields: image, model, identity_seed, z_id, expression, blendweights {name: value},
camera {intrinsics {fx, fy, cx, cy, width, height} in pixels, world_to_camera (4×4, Blender
world: Z up, metres), convention}, face_to_world (4×4: model space and unit → Blender world),
engine, samples; landmarks_2d ([[x, y]] pixels from the top-left, in landmark_layout order, e.g.
ibug68) when the model carries landmark vertices; exr and usd when written.

Render farms: --shard i/n takes every n-th job from i (deterministic); a rerun skips images whose
sidecar exists (sidecars are written last, atomically), so a crashed job resumes where it stopped.
Every shard refreshes contact_sheet.png from the images present.
"""

import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
import job_args  # noqa: E402  (beside this script, also under `blender -P`)


def parse_args(argv=None):
    p, argv = job_args.parser(__doc__, argv)
    p.add_argument("--expressions", default="neutral,one-hot",
                   help="comma list of: neutral, one-hot (each expression at 1), or expression names")
    p.add_argument("--random-combinations", type=int, default=0, help="extra random blendweight vectors per identity")
    p.add_argument("--combination-seed", type=int, default=0)
    p.add_argument("--engine", choices=["CYCLES", "WORKBENCH", "EEVEE"], default="CYCLES",
                   help="Cycles on the CPU by default; Workbench for quick previews; EEVEE only on GPU machines")
    p.add_argument("--device", default="auto", help="sdfm decode device: auto, cpu or cuda")
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--exr", action="store_true", help="also write a multilayer EXR with depth and normal passes")
    p.add_argument("--usd", choices=["usdc", "usda"], help="also write each face as USD (mesh, albedo texture, metadata)")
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

    from addon.core import blender_compat

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    try:
        blender_compat.set_engine(scene, args.engine)
    except ValueError as exc:
        raise SystemExit(f"error: --engine {args.engine}: {exc}") from None
    scene.render.resolution_x = scene.render.resolution_y = args.resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.film_transparent = False
    if args.engine == "CYCLES":
        scene.cycles.device = "CPU"
        scene.cycles.samples = args.samples
        scene.cycles.use_denoising = False
    elif args.engine == "WORKBENCH":
        scene.display.shading.light = "STUDIO"
        scene.display.shading.color_type = "TEXTURE"  # the albedo, not the material's flat colour
    world = bpy.data.worlds.new("Studio")
    background = blender_compat.use_nodes(world).nodes["Background"]
    background.inputs["Color"].default_value = (0.05, 0.05, 0.06, 1.0)
    background.inputs["Strength"].default_value = 0.6
    scene.world = world
    if args.exr:
        scene.view_layers[0].use_pass_z = True
        scene.view_layers[0].use_pass_normal = True
    return scene


def save_render(scene, path, exr=False):
    """Saves the last render result to `path` atomically, as PNG or as a multilayer EXR with
    every enabled pass (one render, two files)."""
    import bpy

    from addon.core import blender_compat

    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    with blender_compat.multilayer_exr(scene.render.image_settings) if exr else contextlib.nullcontext():
        bpy.data.images["Render Result"].save_render(str(tmp), scene=scene)
    os.replace(tmp, path)


def add_light_rig(scene, center, size):
    """Key, fill and rim area lights around the face (studio three-point rig)."""
    import bpy
    from mathutils import Vector

    for name, offset, energy in (("Key", (0.8, -1.2, 0.6), 25.0), ("Fill", (-1.0, -1.0, 0.1), 8.0),
                                 ("Rim", (0.0, 1.2, 0.8), 15.0)):
        light = bpy.data.lights.new(name, "AREA")
        light.size = size
        light.energy = energy * size * size * 5  # W; ∝ size² keeps the irradiance as the rig scales
        obj = bpy.data.objects.new(name, light)
        obj.location = center + Vector(offset) * size * 2.5
        obj.rotation_euler = (center - obj.location).to_track_quat("-Z", "Y").to_euler()
        scene.collection.objects.link(obj)


def frame_camera(scene, face):
    """A camera in front of the face (−Y in Blender, i.e. +Z canonical) framing its bounds."""
    import bpy
    from mathutils import Vector

    bpy.context.view_layer.update()  # matrix_world of a new object is stale until then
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
    """Pinhole intrinsics in pixels and the world→camera matrix (square images: the sensor
    width spans the image width)."""
    w, h = scene.render.resolution_x, scene.render.resolution_y
    fx = cam.data.lens / cam.data.sensor_width * w
    return {
        "intrinsics": {"fx": fx, "fy": fx, "cx": w / 2.0, "cy": h / 2.0, "width": w, "height": h},
        "world_to_camera": [list(row) for row in cam.matrix_world.inverted()],
        "convention": "Blender camera: looks down -Z, +Y up; pixel (x, y) = (cx + fx·X/-Z, cy - fy·Y/-Z), "
                      "origin at the top-left corner of the top-left pixel; world is Blender's (Z up, metres)",
    }


def project(camera, points_world):
    """Pixel positions (N, 2) of world points through `camera` (camera_metadata's dict)."""
    import numpy as np

    k = camera["intrinsics"]
    p = np.c_[points_world, np.ones(len(points_world))] @ np.asarray(camera["world_to_camera"]).T
    depth = -p[:, 2]
    return np.stack([k["cx"] + k["fx"] * p[:, 0] / depth, k["cy"] - k["fy"] * p[:, 1] / depth], 1)


def world_vertices(face, indices):
    """World positions (N, 3) of the face mesh's vertices `indices` (as evaluated: the live
    decode, shape keys and modifiers applied)."""
    import numpy as np

    from addon.core import live

    local = live.evaluated_vertices(face)[np.asarray(indices)]
    m = np.asarray(face.matrix_world)
    return local @ m[:3, :3].T + m[:3, 3]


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
    from addon.core import export_usd
    from addon.core import face as face_core
    from addon.core import native, registry, texture

    native.sdfm().refuse_overwriting_inputs([("--model", args.model)], [("--out", args.out)])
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
        seconds = []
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
            t_render = time.perf_counter()
            bpy.ops.render.render()
            seconds.append(time.perf_counter() - t_render)
            save_render(scene, args.out / f"{name}.png")
            camera = camera_metadata(scene, cam)
            sidecar = {
                "image": f"{name}.png",
                "model": str(args.model),
                "identity_seed": seed,
                "z_id": [float(x) for x in model.sample_identity(seed)],
                "expression": label,
                "blendweights": dict(zip(model.expressions, map(float, b))),
                "camera": camera,
                "face_to_world": [list(row) for row in face.matrix_world],
                "engine": args.engine,
                "samples": args.samples,
            }
            if model.landmark_vertices is not None:
                sidecar["landmark_layout"] = model.landmark_layout
                sidecar["landmarks_2d"] = project(camera, world_vertices(face, model.landmark_vertices)).tolist()
            if args.exr:
                save_render(scene, args.out / f"{name}.exr", exr=True)
                sidecar["exr"] = f"{name}.exr"
            if args.usd:
                usd_path = args.out / f"{name}.{args.usd}"
                export_usd.export(bpy.context, face, usd_path, frames=[scene.frame_current],
                                  metadata={"identity_seed": seed, "blendweights": sidecar["blendweights"],
                                            "image": sidecar["image"]})
                sidecar["usd"] = usd_path.name
            write_json(args.out / f"{name}.json", sidecar)
            done = k + 1
            eta = (time.perf_counter() - started) / done * (len(todo) - done)
            print(f"[{done}/{len(todo)}] {name}.png {time.perf_counter() - t0:.1f}s, ETA {eta:.0f}s", flush=True)
        sheet = contact_sheet(args.out)
        print(f"render_batch: outputs in {args.out.resolve()}" + (f", contact sheet {sheet.name}" if sheet else ""))
        return {"rendered": len(seconds), "render_seconds": seconds}
    finally:
        addon.unregister()


if __name__ == "__main__":
    main()
