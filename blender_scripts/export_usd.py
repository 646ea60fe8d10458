"""USD export of a batch of sampled faces, each with an expression animation: one .usdc/.usda per
identity (time-sampled points, normals and extents, UVs, the albedo texture of the first frame
beside it under textures/, metadata with the identity seed, z_id and the blendweights of every frame), optionally
with the linear bake as UsdSkel blend shapes.

The animation (--animation sweep) raises each expression in turn: for expression k, frames
start + k·n … start + k·n + n − 1 carry weight sin(π·j/(n − 1)), j = 0 … n − 1 (n =
--frames-per-expression), every other weight 0; --animation neutral exports one neutral frame.

Run with the venv's Python (bpy is Blender as a module):
    python blender_scripts/export_usd.py --model MODEL --identities 4 --out out/usd
or inside Blender:  blender -b -P blender_scripts/export_usd.py -- --model MODEL ...
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
import job_args  # noqa: E402  (beside this script, also under `blender -P`)


def parse_args(argv=None):
    p, argv = job_args.parser(__doc__, argv)
    p.add_argument("--animation", choices=["sweep", "neutral"], default="sweep")
    p.add_argument("--frames-per-expression", type=int, default=12)
    p.add_argument("--fps", type=float, default=24.0)
    p.add_argument("--format", choices=["usdc", "usda"], default="usdc")
    p.add_argument("--blendshapes", action="store_true", help="also write the linear bake as UsdSkel blend shapes")
    args = p.parse_args(argv)
    if args.frames_per_expression < 2:
        p.error(f"--frames-per-expression must be at least 2, got {args.frames_per_expression}")
    return args


def animation(expression_count, kind, frames_per_expression):
    """Blendweights (T, E) float32 of the animation (see the module doc)."""
    import numpy as np

    if kind == "neutral":
        return np.zeros((1, expression_count), np.float32)
    n = frames_per_expression
    ramp = np.sin(np.pi * np.arange(n) / (n - 1))
    out = np.zeros((expression_count * n, expression_count), np.float32)
    for k in range(expression_count):
        out[k * n:(k + 1) * n, k] = ramp
    return out


def key_weights(face, weights, start_frame):
    """Keys every slider at every frame, so the export reads exactly these values (the live
    decode is suspended meanwhile: one decode per slider change is not needed)."""
    from addon.core import face as face_core

    face_core.suspend()
    try:
        for f, row in enumerate(weights):
            for slider, value in zip(face.sdfm.weights, row):
                slider.value = float(value)
                slider.keyframe_insert("value", frame=start_frame + f)
    finally:
        face_core.resume()


def main(argv=None):
    args = parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import bpy

    import addon
    from addon.core import export_usd
    from addon.core import face as face_core
    from addon.core import registry, texture

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = round(args.fps), round(args.fps) / args.fps
    addon.register()
    written = []
    try:
        model_path = str(args.model.resolve())
        model = registry.get(model_path)
        weights = animation(len(model.expressions), args.animation, args.frames_per_expression)
        scene.frame_start, scene.frame_end = 1, len(weights)
        for k in range(args.identities):
            seed = args.identity_seed + k
            face = face_core.create(bpy.context, model_path, model.sample_identity(seed), name=f"id{seed:04d}")
            face.sdfm.seed = seed
            key_weights(face, weights, scene.frame_start)
            scene.frame_set(scene.frame_start)
            face_core.update(face, bpy.context.evaluated_depsgraph_get(), force=True)
            texture.update_now(face)  # the texture written is the albedo at the first frame
            path = args.out / f"id{seed:04d}.{args.format}"
            info = export_usd.export(bpy.context, face, path, blendshapes=args.blendshapes, metadata={
                "identity_seed": seed, "animation": args.animation, "blendweights": weights})
            written.append(info)
            print(f"[{k + 1}/{args.identities}] {path.name}: {info['frames']} frames, {info['vertices']} vertices", flush=True)
            mesh = face.data
            bpy.data.objects.remove(face)
            bpy.data.meshes.remove(mesh)
        print(f"export_usd: {len(written)} files in {args.out.resolve()}")
        return written
    finally:
        addon.unregister()


if __name__ == "__main__":
    main()
