#!/usr/bin/env python3
"""Seconds per image of blender_scripts/render_batch.py's default scene (studio rig, albedo
texture, 512², Cycles on the CPU at its default samples), with Workbench measured in the same
run for comparison. Trains a throwaway model (1 epoch) on a synthetic --grid² vertex face unless
--model is given. Times only bpy.ops.render.render (render_batch reports them); the first image of
each engine is a warm-up and is left out.

    nice -n 10 python scripts/bench/render.py            # --grid 45: ~2k vertices
"""

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "blender_scripts")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path, help="a model file (default: a throwaway one)")
    ap.add_argument("--grid", type=int, default=45)
    ap.add_argument("--images", type=int, default=4, help="timed images per engine (after one warm-up)")
    ap.add_argument("--resolution", type=int, default=512)
    args = ap.parse_args()
    import render_batch

    out = Path(tempfile.mkdtemp(prefix="sdfm-bench-render-"))
    model = args.model
    if model is None:
        import addon_models

        model = addon_models.throwaway_model(out, args.grid)
    samples = render_batch.parse_args(["--model", str(model), "--out", str(out)]).samples
    results = {}
    for engine in ("CYCLES", "WORKBENCH"):
        summary = render_batch.main([
            "--model", str(model), "--out", str(out / engine), "--engine", engine, "--resolution", str(args.resolution),
            "--identities", "2", "--expressions", "neutral,one-hot", "--limit", str(args.images + 1)])
        timed = summary["render_seconds"][1:]
        results[engine] = statistics.median(timed)
        print(f"{engine}: {results[engine]:.2f} s/image (median of {len(timed)}; all: "
              f"{', '.join(f'{s:.2f}' for s in timed)})", flush=True)
    print(f"\n{args.resolution}² default scene, Cycles CPU at {samples} samples: {results['CYCLES']:.2f} s/image; "
          f"Workbench {results['WORKBENCH']:.2f} s/image; Cycles/Workbench = {results['CYCLES'] / results['WORKBENCH']:.1f}×")
    print(f"outputs under {out} (delete when done)")


if __name__ == "__main__":
    main()
