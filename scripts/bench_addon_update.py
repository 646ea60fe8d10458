#!/usr/bin/env python3
"""Slider → mesh latency of the add-on in headless Blender: trains a throwaway model (1 epoch) on
a synthetic database of --grid² vertices, adds a face, and times (a) FaceDecoder.vertices alone
and (b) the whole update a slider change runs (decode + foreach_set + mesh.update), printing
their ratio. Paper-like network sizes: n_id 32, n_exp 256, decoder 256-256-128.

    python scripts/bench_addon_update.py --grid 142      # ~20k vertices
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=142)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    import bpy
    import numpy as np

    import addon
    import addon_models
    import sdfm.model
    from addon.core import face, registry

    out = Path(tempfile.mkdtemp(prefix="sdfm-bench-"))
    data = addon_models.write_dataset(out / "d.sdfmdata", subjects=3, n=args.grid)
    config = {"n_id": 32, "n_exp": 256, "decoder_widths": [256, 256, 128], "epochs": 1, "batch_size": 8, "learning_rate": 1e-5,
              "device": "cpu"}
    sdfm.model.train(data, out / "m.sdfm", config=config)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon.register()
    bpy.context.scene.sdfm.model_path = str(out / "m.sdfm")
    bpy.ops.sdfm.add_face()
    obj = bpy.context.active_object
    z = np.asarray(obj.sdfm["z_id"].to_list(), np.float32)
    dec = registry.decoder(obj.sdfm.model_path, z)
    rng = np.random.default_rng(0)
    bs = rng.uniform(0, 1, (args.repeats, len(obj.sdfm.weights))).astype(np.float32)
    t = time.perf_counter()
    for b in bs:
        dec.vertices(b[None])
    decode = (time.perf_counter() - t) / args.repeats
    t = time.perf_counter()
    for b in bs:
        obj.sdfm.weights[0].value = float(b[0])  # RNA update → face.update
    full = (time.perf_counter() - t) / args.repeats
    print(f"{len(obj.data.vertices)} vertices, {len(obj.sdfm.weights)} expressions, "
          f"{sdfm.doctor()['threads']} threads: decode {decode * 1e3:.2f} ms, slider update {full * 1e3:.2f} ms "
          f"(update/decode {full / decode:.2f})")
    addon.unregister()


if __name__ == "__main__":
    main()
