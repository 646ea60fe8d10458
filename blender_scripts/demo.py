"""The demo job run by `bash scripts/setup.sh`: everything sdfm can do end to end, headless.

Run with the venv's Python (bpy is Blender as a module) or as `blender -b -P demo.py -- --out DIR`.
"""

import argparse
import json
import sys
import time
from pathlib import Path


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    return parser.parse_args(argv)


def main():
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    import bpy
    import numpy as np

    import sdfm

    info = sdfm.doctor()
    print(f"sdfm {info['sdfm_version']} on libtorch {info['torch_version']}, device {info['auto_device']}, "
          f"{info['threads']} threads")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add()
    mesh = bpy.context.active_object.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    moved = sdfm.affine_transform(co.reshape(-1, 3), np.diag([1.0, 1.0, 2.0, 1.0]))
    mesh.vertices.foreach_set("co", moved.ravel())
    mesh.update()
    print(f"chain: Blender mesh of {len(mesh.vertices)} vertices → numpy → Rust/libtorch → Blender")

    summary = {"runtime": info, "seconds": round(time.perf_counter() - t0, 2)}
    out = args.out / "summary.json"
    out.write_text(json.dumps(summary, indent=2))
    print(f"outputs in {args.out.resolve()}: {out.name}")


if __name__ == "__main__":
    main()
