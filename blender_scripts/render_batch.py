"""Batch renders of synthesized faces with the ground truth a face tracker trains on, one JSON
sidecar per image; docs/synthetic-data.md is the reference (fields, classes, ranges, farms).

Run with the venv's Python (bpy is Blender as a module):
    python blender_scripts/render_batch.py --model MODEL --identities 4 --out out/renders
or inside Blender:  blender -b -P blender_scripts/render_batch.py -- --model MODEL ...

Per image NAME: NAME.png, NAME_mask.png (8-bit class ids, table in the sidecar; --no-mask skips
it), NAME.json (the sidecar: identity, blendweights, scene (head pose, camera, lighting as drawn),
camera intrinsics and pose, landmarks 2D/3D with visibility, head pose, gaze), with --exr NAME.exr
(multilayer: combined, Depth, Normal, Diffuse Color = albedo), with --usd NAME.usdc (the face mesh at
those blendweights). A batch's manifest.jsonl and contact_sheet.png come last (dataset_index.py).

Jobs: the job list is identities × expressions × views, fixed by the arguments; --count N keeps
its first N images; --tasks RANGE renders image numbers 1..N like frames ("1-50", "51-100,107");
--shard i/n every n-th of those. A rerun skips images whose sidecar exists (written last,
atomically), so a killed chunk resumes where it stopped. --from-sidecar re-renders one image
from its sidecar alone.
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
import variety  # noqa: E402

SIDECAR_VERSION = 2


def parse_args(argv=None):
    p, argv = job_args.parser(__doc__, argv, model_required=False)
    p.add_argument("--expressions", default="neutral,one-hot",
                   help="comma list of: neutral, one-hot (each expression at 1), or expression names")
    p.add_argument("--random-combinations", type=int, default=0, help="extra random blendweight vectors per identity")
    p.add_argument("--combination-seed", type=int, default=0)
    p.add_argument("--performance", type=Path, help="also every --frame-step-th frame of this performance "
                   "(CSV/JSON, sdfm.apps.read_performance) as expressions")
    p.add_argument("--arkit", type=Path, help="also every --frame-step-th frame of this ARKit capture (docs/arkit.md)")
    p.add_argument("--arkit-map", type=Path, help="name map CSV for --arkit (arkit,expression; docs/arkit.md)")
    p.add_argument("--arkit-fps", type=float, default=30.0, help="frame rate --arkit is resampled to")
    p.add_argument("--frame-step", type=int, default=10)
    p.add_argument("--views", type=int, default=1, help="views (head pose, camera, light draws) of each face")
    p.add_argument("--vary", default="", help="comma list of what is drawn per image: pose, camera, light (or all)")
    p.add_argument("--variety-seed", type=int, default=0)
    p.add_argument("--count", type=int, default=0, help="images in the job: the first N of the job list "
                   "(identities grow to fill it); 0: identities × expressions × views")
    p.add_argument("--engine", choices=["CYCLES", "WORKBENCH", "EEVEE"], default="CYCLES",
                   help="Cycles on the CPU by default; Workbench for quick previews; EEVEE only on GPU machines")
    p.add_argument("--device", default="auto", help="sdfm decode device: auto, cpu or cuda")
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--no-mask", action="store_true", help="skip the class-id mask render")
    p.add_argument("--exr", action="store_true", help="also write a multilayer EXR with depth, normal and albedo passes")
    p.add_argument("--usd", choices=["usdc", "usda"], help="also write each face as USD (mesh, albedo texture, metadata)")
    p.add_argument("--super-resolution", action="store_true", help="1024² super-resolved albedo (when the model has one)")
    p.add_argument("--tasks", default="", help="image numbers (1-based, inclusive ranges like frames): '1-50,60'")
    p.add_argument("--shard", default="0/1", help="i/n: this process renders jobs i, i+n, i+2n, …")
    p.add_argument("--limit", type=int, default=0, help="render at most this many new images (0: all)")
    p.add_argument("--from-sidecar", type=Path, help="re-render the image of this sidecar (its settings, into --out)")
    p.add_argument("--finalize", choices=["auto", "yes", "no", "only"], default="auto",
                   help="write manifest.jsonl and contact_sheet.png: auto = when this run covers the whole job")
    args = p.parse_args(argv)
    if args.model is None and args.from_sidecar is None and args.finalize != "only":
        p.error("--model is required (or --from-sidecar, or --finalize only)")
    try:
        i, n = (int(x) for x in args.shard.split("/"))
        assert n >= 1 and 0 <= i < n
    except (ValueError, AssertionError):
        p.error(f"--shard must be i/n with 0 <= i < n, got {args.shard!r}")
    args.shard_index, args.shard_count = i, n
    try:
        args.task_numbers = parse_tasks(args.tasks) if args.tasks else None
    except ValueError as exc:
        p.error(f"--tasks {args.tasks!r}: {exc}")
    vary = {v.strip() for v in args.vary.split(",") if v.strip()}
    args.vary = set(variety.ASPECTS) if "all" in vary else vary
    if args.vary - set(variety.ASPECTS):
        p.error(f"--vary: {', '.join(sorted(args.vary - set(variety.ASPECTS)))} not one of {', '.join(variety.ASPECTS)}, all")
    if args.views < 1 or args.frame_step < 1 or args.count < 0:
        p.error("--views and --frame-step must be at least 1, --count at least 0")
    return args


def parse_tasks(text):
    """Image numbers of an OpenJD/frame-style range list ("1-50", "1-9:2", "3,7"), as a set."""
    numbers = set()
    for part in text.split(","):
        part = part.strip()
        body, _, step = part.partition(":")
        first, _, last = body.partition("-")
        try:
            a, b, k = int(first), int(last or first), int(step or 1)
        except ValueError:
            raise ValueError(f"'{part}' is not N, A-B or A-B:STEP") from None
        if a < 1 or b < a or k < 1:
            raise ValueError(f"'{part}': image numbers start at 1 and ranges go up")
        numbers.update(range(a, b + 1, k))
    return numbers


def expression_vectors(expressions, args):
    """(label, blendweights) per expression of a face, in a fixed order (before random ones)."""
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
    for flag, path in (("perf", args.performance), ("arkit", args.arkit)):
        if path is None:
            continue
        from sdfm import apps

        try:
            take = (apps.read_performance(path) if flag == "perf"
                    else apps.read_arkit(path, expressions, fps=args.arkit_fps, map_path=args.arkit_map))
        except Exception as exc:  # sdfm's errors name the file and the field
            raise SystemExit(f"error: --{'performance' if flag == 'perf' else 'arkit'} {path}: {exc}") from None
        names = list(take["expressions"])
        weights = np.asarray(take["weights"], np.float32)
        columns = [names.index(x) if x in names else -1 for x in expressions]
        for row in range(0, len(weights), args.frame_step):
            b = np.array([weights[row, c] if c >= 0 else 0.0 for c in columns], np.float32)
            vectors.append((f"{flag}{int(take['frames'][row]):05d}", b))
    return vectors


def jobs(expressions, args):
    """The whole job list, in a fixed order: dicts of number (1-based), name, identity_seed,
    blendweights, expression label, view and scene (variety.sample)."""
    import numpy as np

    vectors = expression_vectors(expressions, args)
    e = len(expressions)
    per_identity = (len(vectors) + args.random_combinations) * args.views
    identities = math.ceil(args.count / per_identity) if args.count else args.identities
    rng = np.random.default_rng(args.combination_seed)
    out = []
    for k in range(identities):
        seed = args.identity_seed + k
        combos = [(f"combo{c:02d}", (rng.random(e) < 3.0 / e) * rng.random(e)) for c in range(args.random_combinations)]
        for label, b in vectors + combos:
            for view in range(args.views):
                number = len(out) + 1
                name = f"id{seed:04d}_{label}" + (f"_v{view}" if args.views > 1 else "")
                out.append({"number": number, "name": name, "identity_seed": seed, "label": label, "view": view,
                            "blendweights": np.asarray(b, np.float32),
                            "scene": variety.sample(args.variety_seed, number, view, args.vary)})
    return out[:args.count] if args.count else out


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
    scene.world = bpy.data.worlds.new("Studio")
    blender_compat.use_nodes(scene.world)
    if args.exr:
        layer = scene.view_layers[0]
        layer.use_pass_z = layer.use_pass_normal = True
        layer.use_pass_diffuse_color = True  # Cycles' DiffCol: the surface albedo, unlit
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene


def save_render(scene, path, exr=False):
    """Saves the last render result to `path` atomically, as PNG (or the scene's format) or as a
    multilayer EXR with every enabled pass (one render, two files)."""
    import bpy

    from addon.core import blender_compat

    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    with blender_compat.multilayer_exr(scene.render.image_settings) if exr else contextlib.nullcontext():
        bpy.data.images["Render Result"].save_render(str(tmp), scene=scene)
    os.replace(tmp, path)


def head_bounds(face):
    """(centre, size) of the face's bounding box in the world, as it is now."""
    import bpy
    from mathutils import Vector

    bpy.context.view_layer.update()  # matrix_world of a new object is stale until then
    corners = [face.matrix_world @ Vector(c) for c in face.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    return list((lo + hi) / 2), float(max(hi - lo))


def camera_metadata(scene, cam):
    """Pinhole intrinsics in pixels and the world→camera matrix (square images: the sensor
    width spans the image width)."""
    w, h = scene.render.resolution_x, scene.render.resolution_y
    fx = cam.data.lens / cam.data.sensor_width * w
    return {
        "intrinsics": {"fx": fx, "fy": fx, "cx": w / 2.0, "cy": h / 2.0, "width": w, "height": h},
        "lens_mm": cam.data.lens, "sensor_width_mm": cam.data.sensor_width,
        "world_to_camera": [list(row) for row in cam.matrix_world.inverted()],
        "convention": "Blender camera: looks down -Z, +Y up; pixel (x, y) = (cx + fx·X/-Z, cy - fy·Y/-Z), "
                      "origin at the top-left corner of the top-left pixel; world is Blender's (Z up, metres)",
    }


def project(camera, points_world):
    """Pixel positions (N, 2) of world points through `camera` (camera_metadata's dict)."""
    import numpy as np

    import ground_truth

    k = camera["intrinsics"]
    p = ground_truth.to_camera(camera, points_world)
    depth = -p[:, 2]
    return np.stack([k["cx"] + k["fx"] * p[:, 0] / depth, k["cy"] - k["fy"] * p[:, 1] / depth], 1)


def world_vertices(face, indices=None):
    """World positions (N, 3) of the face mesh's vertices `indices` (all without; as evaluated:
    the live decode, shape keys and modifiers applied)."""
    import numpy as np

    from addon.core import live

    local = live.evaluated_vertices(face)
    if indices is not None:
        local = local[np.asarray(indices)]
    m = np.asarray(face.matrix_world)
    return local @ m[:3, :3].T + m[:3, 3]


def write_json(path, data):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def job_from_sidecar(path):
    """(render arguments, the job) recorded in a sidecar, to render its image again."""
    import numpy as np

    try:
        side = json.loads(path.read_text())
        render = side["render"]
        job = {"number": side["job"]["number"], "name": Path(side["image"]).stem, "identity_seed": side["identity_seed"],
               "label": side["expression"], "view": side["job"]["view"], "scene": side["scene"],
               "z_id": np.asarray(side["z_id"], np.float32)}
        names = list(side["blendweights"])
        return side, render, job, names
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"error: --from-sidecar {path}: not a render_batch sidecar ({type(exc).__name__}: {exc})") from None


def discard(face):
    """Removes a face object with its mesh, materials and their images (a chunk makes many)."""
    import bpy

    mesh = face.data
    materials = [m for m in mesh.materials if m is not None]
    images = {n.image for m in materials if m.node_tree for n in m.node_tree.nodes if n.type == 'TEX_IMAGE' and n.image}
    bpy.data.objects.remove(face)
    bpy.data.meshes.remove(mesh)
    for m in materials:
        bpy.data.materials.remove(m)
    for image in images:
        bpy.data.images.remove(image)


def super_resolution_companion(model_path, model):
    """The super-resolution network the model file names (beside it), for --super-resolution."""
    name = model.metadata.get("super_resolution")
    path = Path(model_path).resolve().parent / name if name else None
    if path is None or not path.is_file():
        raise SystemExit(f"error: --super-resolution: {model_path} "
                         + (f"names the companion {name}, which is not beside it" if name else
                            "names no super-resolution companion (sdfm train-albedo --model MODEL writes one)"))
    return str(path)


class Renderer:
    """One Blender scene rendering one job after another: the face of the current identity,
    its labels and the mask caps are kept between images of that identity."""

    def __init__(self, args, model, scene):
        import ground_truth

        self.args, self.model, self.scene = args, model, scene
        self.cam = scene.camera
        self.labels = ground_truth.triangle_classes(model)
        self.has_landmarks = model.landmark_vertices is not None and model.landmark_layout == "ibug68"
        self.caps = ground_truth.caps_object(scene)  # degenerate (at the origin) without landmarks
        self.face = self.face_seed = None

    def face_for(self, job):
        """The face of the job's identity (made when the identity changes) and its upright state."""
        import bpy

        import ground_truth
        from addon.core import face as face_core

        key = (job["identity_seed"], job["z_id"].tobytes() if "z_id" in job else None)
        if key != self.face_seed:
            if self.face is not None:
                discard(self.face)
            z = job["z_id"] if "z_id" in job else self.model.sample_identity(job["identity_seed"])
            self.z = [float(x) for x in z]
            self.face = face_core.create(bpy.context, str(self.args.model.resolve()), z, name=f"id{job['identity_seed']}")
            if self.args.super_resolution:
                self.face.sdfm.sr_path = super_resolution_companion(self.args.model, self.model)
            ground_truth.label_face(self.face, self.labels)
            self.center, self.size = head_bounds(self.face)  # updates matrix_world, stale until then
            self.upright = self.face.matrix_world.copy()
            self.face_seed = key
        return self.face

    def landmarks(self, face, camera, face_to_world):
        """The sidecar's landmark fields (2D, 3D, visibility, classes) and gaze; moves the mask's
        caps onto the eye and lip contours."""
        import bpy

        import ground_truth

        lm_world = ground_truth.landmarks_world(world_vertices(face), self.model.landmark_vertices)
        camera_position = self.cam.matrix_world.translation
        ground_truth.update_caps(self.caps, lm_world, camera_position, 0.01 * self.size)
        bpy.context.view_layer.update()
        face_only = [ground_truth.bvh_of(face, bpy.context.evaluated_depsgraph_get())]  # the caps only fill holes
        image = project(camera, lm_world)
        w = self.args.resolution
        return {
            "landmark_layout": self.model.landmark_layout,
            "landmarks_2d": image[:68].tolist(),  # version-1 field: the 68 iBUG points
            "landmarks": {
                "names": ground_truth.LANDMARK_NAMES, "classes": ground_truth.LANDMARK_CLASSES,
                "image": image.tolist(), "world": lm_world.tolist(),
                "camera": ground_truth.to_camera(camera, lm_world).tolist(),
                "visible": ground_truth.visibility(face_only, camera_position, lm_world, tolerance=0.01 * self.size),
                "in_image": [bool(0 <= x < w and 0 <= y < w) for x, y in image],
            },
            "gaze": ground_truth.gaze(camera, face_to_world, lm_world[68:70]),
        }

    def render(self, job, blendweights):
        """Renders one job's files and returns its sidecar (written last)."""
        import bpy
        import numpy as np

        import ground_truth
        from addon.core import export_usd
        from addon.core import face as face_core
        from addon.core import texture

        args, model, scene = self.args, self.model, self.scene
        out, name = args.out, job["name"]
        face = self.face_for(job)
        face_core.set_weights_silently(face, blendweights)
        texture.update_now(face, super_res=args.super_resolution)
        drawn = job["scene"]
        variety.pose_face(face, self.upright, self.center, drawn["head_rotation_degrees"])
        distance = variety.place_camera(self.cam, self.center, self.size, drawn["lens_mm"], drawn["framing"])
        variety.light(scene, self.center, self.size, drawn["lighting"])
        bpy.context.view_layer.update()
        camera = camera_metadata(scene, self.cam)
        face_to_world = np.asarray(face.matrix_world)
        sidecar = {
            "format": "sdfm-render", "version": SIDECAR_VERSION,
            "image": f"{name}.png", "model": str(args.model),
            "job": {"number": job["number"], "view": job["view"], "variety_seed": args.variety_seed,
                    "vary": sorted(args.vary), "combination_seed": args.combination_seed},
            "identity_seed": job["identity_seed"], "z_id": self.z, "expression": job["label"],
            "blendweights": dict(zip(model.expressions, map(float, blendweights))),
            "scene": {**drawn, "head_center": self.center, "head_size": self.size, "camera_distance": distance},
            "camera": camera, "face_to_world": face_to_world.tolist(),
            "render": {"engine": args.engine, "samples": args.samples, "resolution": args.resolution,
                       "exr": args.exr, "mask": not args.no_mask, "usd": args.usd,
                       "super_resolution": args.super_resolution},
            "engine": args.engine, "samples": args.samples,
            "head_pose": ground_truth.head_pose(camera, face_to_world),
        }
        if self.has_landmarks:
            sidecar.update(self.landmarks(face, camera, face_to_world))
        t_render = time.perf_counter()
        bpy.ops.render.render()
        self.render_seconds = time.perf_counter() - t_render  # the beauty render alone
        save_render(scene, out / f"{name}.png")
        if args.exr:
            save_render(scene, out / f"{name}.exr", exr=True)
            sidecar["exr"] = f"{name}.exr"
            sidecar["exr_passes"] = {"depth": "Depth.Z (metres along the view axis)", "normal": "Normal.XYZ (world)",
                                     "albedo": "Diffuse Color.RGB (DiffCol in older Blenders; linear)"}
        if not args.no_mask:
            ground_truth.render_mask(scene, self.caps, out / f"{name}_mask.png", save_render)
            sidecar["mask"] = f"{name}_mask.png"
            sidecar["classes"] = list(ground_truth.CLASSES)
        if args.usd:
            usd_path = out / f"{name}.{args.usd}"
            export_usd.export(bpy.context, face, usd_path, frames=[scene.frame_current],
                              metadata={"identity_seed": job["identity_seed"], "blendweights": sidecar["blendweights"],
                                        "image": sidecar["image"]})
            sidecar["usd"] = usd_path.name
        write_json(out / f"{name}.json", sidecar)
        return sidecar


def finalize(out):
    import dataset_index

    count = dataset_index.write_manifest(out)
    sheet = dataset_index.contact_sheet(out)
    print(f"render_batch: {count} images in {out.resolve() / dataset_index.MANIFEST}"
          + (f", contact sheet {sheet.name}" if sheet else ""), flush=True)


def main(argv=None):
    args = parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import bpy
    import numpy as np

    import addon
    from addon.core import native, registry

    recorded = None
    if args.from_sidecar is not None:
        recorded, render, job, names = job_from_sidecar(args.from_sidecar)
        args.model = args.model or Path(recorded["model"])
        args.engine, args.samples, args.resolution = render["engine"], render["samples"], render["resolution"]
        args.exr, args.no_mask, args.usd = render["exr"], not render["mask"], render["usd"]
        args.super_resolution = render["super_resolution"]
        args.variety_seed, args.vary = recorded["job"]["variety_seed"], set(recorded["job"]["vary"])
        args.combination_seed = recorded["job"]["combination_seed"]
    native.sdfm().refuse_overwriting_inputs(
        [("--model", args.model), ("--from-sidecar", args.from_sidecar), ("--performance", args.performance),
         ("--arkit", args.arkit), ("--arkit-map", args.arkit_map)],
        [("--out", args.out)])
    args.out.mkdir(parents=True, exist_ok=True)
    if args.finalize == "only":
        setup_scene(args)
        finalize(args.out)
        return {"rendered": 0, "render_seconds": []}
    scene = setup_scene(args)
    addon.register()
    try:
        model = registry.get(str(args.model.resolve()))
        # Ground truth (landmarks, USD points) from the float32 decode, not the live mesh's
        # half-precision one (within 0.013 mm, docs/live-mesh.md).
        model.half_precision_one_frame = False
        if recorded is not None:
            if names != list(model.expressions):
                raise SystemExit(f"error: --from-sidecar {args.from_sidecar}: its blendweights name {names}, "
                                 f"the model {args.model} has {list(model.expressions)}")
            job["blendweights"] = np.array([recorded["blendweights"][n] for n in names], np.float32)
            todo, all_jobs, mine = [job], [job], [job]
        else:
            all_jobs = jobs(list(model.expressions), args)
            chosen = [j for j in all_jobs if args.task_numbers is None or j["number"] in args.task_numbers]
            mine = [j for k, j in enumerate(chosen) if k % args.shard_count == args.shard_index]
            todo = [j for j in mine if not (args.out / f"{j['name']}.json").exists()]
        print(f"render_batch: {len(all_jobs)} jobs, {'tasks ' + args.tasks + ' ' if args.tasks else ''}shard {args.shard} "
              f"has {len(mine)}, {len(mine) - len(todo)} done, {len(todo)} to render with {args.engine} at "
              f"{args.resolution}²", flush=True)
        if args.limit:
            todo = todo[:args.limit]
        renderer = Renderer(args, model, scene)
        seconds, image_seconds, started = [], [], time.perf_counter()
        for k, job in enumerate(todo):
            t0 = time.perf_counter()
            renderer.render(job, job["blendweights"])
            seconds.append(renderer.render_seconds)
            image_seconds.append(time.perf_counter() - t0)
            eta = (time.perf_counter() - started) / (k + 1) * (len(todo) - k - 1)
            print(f"[{k + 1}/{len(todo)}] {job['name']}.png {image_seconds[-1]:.1f}s, ETA {eta:.0f}s", flush=True)
        whole = args.task_numbers is None and args.shard_count == 1 and recorded is None
        if args.finalize == "yes" or (args.finalize == "auto" and whole):
            finalize(args.out)
        return {"rendered": len(seconds), "render_seconds": seconds, "image_seconds": image_seconds,
                "names": [j["name"] for j in todo]}
    finally:
        addon.unregister()


if __name__ == "__main__":
    main()
