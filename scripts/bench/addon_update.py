#!/usr/bin/env python3
"""Slider → mesh in headless Blender (issue 11): updates per second through the add-on's real
update path — a slider property change (RNA update → face.update: decode + mesh write +
mesh.update) followed by a depsgraph evaluation (view_layer.update, which also runs the add-on's
depsgraph handler) — against Blender evaluating the equivalent linear shape keys (the add-on's own
bake: neutral + one key per expression from the same decoder) on a copy of the same mesh, one key
value change + depsgraph evaluation per update. Measured alternately in one process.

    python scripts/bench/addon_update.py --model M.sdfm [--updates 60] [--json]
    python scripts/bench/addon_update.py --grid 222          # trains a throwaway 49k-vertex model
    python scripts/bench/addon_update.py --model M.sdfm --load --threads 1,2

--load starts two busy processes of its own (one spinning a core, one streaming 256 MB copies
through memory: the loaded machine of issue 34) and measures every round twice, quiet (both
stopped with SIGSTOP) and loaded (SIGCONT), so the two figures come from one process, side by
side; --threads measures each libtorch thread count in turn (sdfm.set_threads). The 1-minute
load average is recorded before and after.

Without --model a model is trained for one epoch on a synthetic grid database (--grid² vertices,
24 expressions) at the paper's network sizes (n_id 32, n_exp 256, decoder 256-256-128), without
the contact loss (scripts/bench/models.py says why): the default grid 222 then peaks at 1.6 GB
(docs/benchmarks.md), where it was killed at 24 GB.
"""

import argparse
import contextlib
import itertools
import json
import os
import signal
import subprocess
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


SPIN = "while True: pass"
# 2 × 256 MB, far past the L3: every copy streams through memory.
STREAM = "import numpy as np\na = np.ones(1 << 26, np.float32); b = np.empty_like(a)\nwhile True: np.copyto(b, a)"


@contextlib.contextmanager
def busy_processes(wanted):
    """The loaded machine: one process spinning, one streaming memory; yields a function that
    runs (True) or stops (False) them both. Nothing is started when not `wanted`."""
    procs = [subprocess.Popen([sys.executable, "-c", code]) for code in (SPIN, STREAM)] if wanted else []
    running = [True]

    def set_running(on):
        if on == running[0]:
            return
        running[0] = on
        for p in procs:
            p.send_signal(signal.SIGCONT if on else signal.SIGSTOP)
        if on:
            time.sleep(0.5)  # the streamer's arrays are allocated and it is copying again

    try:
        if procs:
            time.sleep(1.0)  # the streamer's first copy (page faults) is behind it
        yield set_running
    finally:
        for p in procs:
            p.send_signal(signal.SIGCONT)
            p.kill()
            p.wait()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--grid", type=int, default=222)
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the two sides (best round each)")
    ap.add_argument("--load", action="store_true", help="also measure with two busy processes of its own running (see above)")
    ap.add_argument("--threads", default=None, help="comma-separated libtorch thread counts to measure in turn (default: as set)")
    ap.add_argument("--precision", default=None,
                    help="comma-separated one-frame decode precisions to measure in turn, of full and half (default: the add-on's)")
    ap.add_argument("--json", action="store_true", help="the result as one JSON object, alone on stdout")
    args = ap.parse_args()
    json_out = None
    if args.json:
        # Blender writes its reports ("Info: added Face") to the C stdout: they go to stderr, so
        # that stdout carries the JSON alone.
        sys.stdout.flush()
        json_out = os.fdopen(os.dup(1), "w")
        os.dup2(2, 1)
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
        # A different slider and a new value each update, as when dragging several sliders. The
        # values never repeat across rounds: a slider set to the value it already has decodes
        # nothing (the add-on's signature matches), which would time a skipped update.
        step = itertools.count(1)

        def new_value():
            return 0.05 + 0.9 * ((next(step) * 0.6180339887498949) % 1.0)

        def slider(k):
            weights[k % e].value = new_value()  # RNA update → face.update (decode, write, mesh.update)
            view_layer.update()  # depsgraph: evaluated mesh; the add-on's handler sees nothing new

        def shape_key(k):
            keys[1 + k % e].value = new_value()
            view_layer.update()

        def decode_only(k):
            dec.vertices(np.eye(e, dtype=np.float32)[k % e][None] * new_value())

        verts = dec.vertices(np.zeros((1, e), np.float32))[0]

        def write_only(k):
            face.write_vertices(obj, verts)

        model = registry.get(obj.sdfm.model_path)
        thread_counts = [int(t) for t in args.threads.split(",")] if args.threads else [sdfm.doctor()["threads"]]
        precisions = args.precision.split(",") if args.precision else ["half" if model.half_precision_one_frame else "full"]
        if set(precisions) - {"full", "half"}:
            ap.error(f"--precision {args.precision}: expected full and/or half")
        loads = [False, True] if args.load else [False]
        sides = (("slider", slider), ("shape_keys", shape_key), ("decode", decode_only), ("write", write_only))
        conditions = [(load, t, p) for load in loads for t in thread_counts for p in precisions]
        rates = {c: {name: 0.0 for name, _ in sides} for c in conditions}
        load_before = os.getloadavg()[0]
        with busy_processes(args.load) as set_running:
            for _ in range(args.rounds):
                for load, t, p in conditions:
                    set_running(load)
                    sdfm.set_threads(t)
                    model.half_precision_one_frame = p == "half"
                    for name, fn in sides:
                        rates[load, t, p][name] = max(rates[load, t, p][name], rate(fn, args.updates))
        load_after = os.getloadavg()[0]
        sdfm.set_threads(thread_counts[0])
        model.half_precision_one_frame = precisions[0] == "half"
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
        runs = [{"loaded": load, "threads": t, "precision": p,
                 "slider_updates_per_s": r["slider"], "shape_key_updates_per_s": r["shape_keys"],
                 "decode_per_s": r["decode"], "write_per_s": r["write"],
                 "slider_over_shape_keys": r["slider"] / r["shape_keys"]} for (load, t, p), r in rates.items()]
        # The first run's figures at the top level, as before --load and --threads.
        result = {
            "vertices": len(obj.data.vertices), "expressions": e, "shape_keys": len(keys) - 1,
            "updates": args.updates, "rounds": args.rounds, **runs[0], "runs": runs,
            "load_average_before": load_before, "load_average_after": load_after, "blender": bpy.app.version_string,
        }
        if json_out is not None:
            print(json.dumps(result), file=json_out, flush=True)
        else:
            print(f"{result['vertices']} vertices, {e} sliders / {result['shape_keys']} shape keys; "
                  f"1-min load average {load_before:.2f} → {load_after:.2f}")
            for run in runs:
                print(f"  {'loaded' if run['loaded'] else 'quiet '}, {run['threads']} threads, {run['precision']}: slider → mesh {run['slider_updates_per_s']:.1f} updates/s, "
                      f"shape keys {run['shape_key_updates_per_s']:.1f} (ratio {run['slider_over_shape_keys']:.2f}); "
                      f"decode alone {run['decode_per_s']:.1f}/s, mesh write alone {run['write_per_s']:.1f}/s")
    finally:
        addon.unregister()
        tmp.cleanup()


if __name__ == "__main__":
    main()
