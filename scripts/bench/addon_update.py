#!/usr/bin/env python3
"""Slider → mesh in headless Blender (issue 11): updates per second through the add-on's real
update path — a slider property change (RNA update → face.update: decode + mesh write +
mesh.update) followed by a depsgraph evaluation (view_layer.update, which also runs the add-on's
depsgraph handler) — against Blender evaluating the equivalent linear shape keys (the add-on's own
bake: neutral + one key per expression from the same decoder) on a copy of the same mesh, one key
value change + depsgraph evaluation per update. Measured alternately in one process.

    python scripts/bench/addon_update.py --model M.sdfm [--updates 60] [--json]
    python scripts/bench/addon_update.py --grid 222          # trains a throwaway 49k-vertex model

Without --model a model is trained for one epoch on a synthetic grid database (--grid² vertices,
24 expressions) at the paper's network sizes (n_id 32, n_exp 256, decoder 256-256-128), without
the contact loss (scripts/bench/models.py says why): the default grid 222 then peaks at 1.6 GB
(docs/benchmarks.md), where it was killed at 24 GB.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "scripts" / "bench")]

def rate(fn, updates):
    """Updates per second of `fn(k)` over `updates` calls (after two untimed ones)."""
    fn(-1)
    fn(-2)
    t = time.perf_counter()
    for k in range(updates):
        fn(k)
    return updates / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--grid", type=int, default=222)
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the two sides (best round each)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import bpy
    import numpy as np

    import addon
    import models
    import sdfm
    from addon.core import bake, face, registry, view

    tmp = tempfile.TemporaryDirectory(prefix="sdfm-bench-")
    model_path = args.model or models.make_model(Path(tmp.name) / "m.sdfm", args.grid)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon.register()
    try:
        context = bpy.context
        context.scene.sdfm.model_path = str(model_path)
        bpy.ops.sdfm.add_face()
        obj = context.active_object
        weights = obj.sdfm.weights
        e = len(weights)
        copy, _ = bake.to_shape_keys(context, obj, frames=[context.scene.frame_current])
        keys = copy.data.shape_keys.key_blocks
        view_layer = context.view_layer
        z = np.asarray(obj.sdfm["z_id"].to_list(), np.float32)
        dec = registry.decoder(obj.sdfm.model_path, z)
        # A different slider and value each update, as when dragging several sliders.
        rng = np.random.default_rng(0)
        values = rng.uniform(0, 1, args.updates + 2).astype(np.float32)

        def slider(k):
            weights[k % e].value = float(values[k])  # RNA update → face.update (decode, write, mesh.update)
            view_layer.update()  # depsgraph: evaluated mesh; the add-on's handler sees nothing new

        def shape_key(k):
            keys[1 + k % e].value = float(values[k])
            view_layer.update()

        def decode_only(k):
            dec.vertices(np.eye(e, dtype=np.float32)[k % e][None] * values[k])

        verts = dec.vertices(np.zeros((1, e), np.float32))[0]

        def write_only(k):
            face.write_vertices(obj, verts)

        r = {"slider": 0.0, "shape_keys": 0.0, "decode": 0.0, "write": 0.0}
        for _ in range(args.rounds):
            for name, fn in (("slider", slider), ("shape_keys", shape_key), ("decode", decode_only), ("write", write_only)):
                r[name] = max(r[name], rate(fn, args.updates))
        # The timed path really moves the evaluated mesh: after one more slider update (write_only
        # left the neutral in the mesh) it matches a fresh decode of the sliders. The value is
        # one no timed update left there (an unchanged slider would not decode again).
        weights[0].value = float(weights[0].value) + 0.5
        view_layer.update()
        b = view.weights(obj)
        dg = context.evaluated_depsgraph_get()
        ev = obj.evaluated_get(dg).data
        got = np.zeros(len(ev.vertices) * 3, np.float32)
        ev.vertices.foreach_get("co", got)
        want = dec.vertices(b[None])[0].ravel()
        assert np.abs(got - want).max() < 1e-3 * max(1.0, np.abs(want).max()), "the evaluated mesh does not follow the sliders"
        result = {
            "vertices": len(obj.data.vertices), "expressions": e, "shape_keys": len(keys) - 1,
            "threads": sdfm.doctor()["threads"], "updates": args.updates, "rounds": args.rounds,
            "slider_updates_per_s": r["slider"], "shape_key_updates_per_s": r["shape_keys"],
            "decode_per_s": r["decode"], "write_per_s": r["write"],
            "slider_over_shape_keys": r["slider"] / r["shape_keys"], "blender": bpy.app.version_string,
        }
        if args.json:
            print(json.dumps(result))
        else:
            print(f"{result['vertices']} vertices, {e} sliders / {result['shape_keys']} shape keys, {result['threads']} threads: "
                  f"slider → mesh {r['slider']:.1f} updates/s, shape keys {r['shape_keys']:.1f} updates/s "
                  f"(ratio {result['slider_over_shape_keys']:.2f}); decode alone {r['decode']:.1f}/s, mesh write alone {r['write']:.1f}/s")
    finally:
        addon.unregister()
        tmp.cleanup()


if __name__ == "__main__":
    main()
