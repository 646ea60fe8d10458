#!/usr/bin/env python3
"""Throughput of synthetic-face datasets (docs/benchmarks.md, "Synthetic datasets"): images per
minute per core of blender_scripts/render_batch.py with its ground truth (mask render, landmarks,
visibility) at --resolution (512²) for Cycles at its default samples and for Workbench, and what a
chunk costs against the images' own render time and against one process per image — all in one
run, each as a fresh process (what a farm task is), so the ratios compare like with like.

    nice -n 10 python scripts/bench/farm.py                       # chunk of 50, 3 single-image processes
    nice -n 10 python scripts/bench/farm.py --chunk 10 --engines WORKBENCH

Trains a throwaway model (1 epoch) on a synthetic --grid² vertex face unless --model is given.
Prints the machine's load average beside the figures: the ratios are what to read on a loaded one.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RENDER_BATCH = ROOT / "blender_scripts" / "render_batch.py"


def run_chunk(model, out, engine, resolution, first, last, extra=()):
    """Runs one render_batch process over image numbers first..last; (wall seconds, its summary)."""
    summary = out / f".summary-{engine}-{first}.json"
    code = (f"import sys, json; sys.path.insert(0, {str(RENDER_BATCH.parent)!r}); import render_batch; "
            f"s = render_batch.main(sys.argv[1:]); open({str(summary)!r}, 'w').write(json.dumps(s))")
    args = ["--model", str(model), "--out", str(out), "--engine", engine, "--resolution", str(resolution),
            "--count", str(last), "--expressions", "neutral,one-hot", "--random-combinations", "8", "--vary", "all",
            "--tasks", f"{first}-{last}", "--finalize", "no", *extra]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, *args], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return wall, json.loads(summary.read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, help="a model file (default: a throwaway one)")
    ap.add_argument("--grid", type=int, default=45)
    ap.add_argument("--chunk", type=int, default=50, help="images in the chunk")
    ap.add_argument("--singles", type=int, default=3, help="one-image processes timed per engine")
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--engines", default="CYCLES,WORKBENCH")
    ap.add_argument("--render-args", default="", help="more render_batch.py flags, e.g. '--no-mask'")
    args = ap.parse_args()
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    cores = len(os.sched_getaffinity(0))
    out = Path(tempfile.mkdtemp(prefix="sdfm-bench-farm-"))
    model = args.model
    if model is None:
        import addon_models

        model = addon_models.throwaway_model(out, args.grid)
    extra = args.render_args.split()
    load_before = os.getloadavg()
    rows = []
    for engine in args.engines.split(","):
        folder = out / engine
        folder.mkdir()
        wall, summary = run_chunk(model, folder, engine, args.resolution, 1, args.chunk, extra)
        render = sum(summary["render_seconds"])
        image = sum(summary["image_seconds"])
        singles = []
        for k in range(args.singles):
            number = args.chunk + 1 + k
            single_wall, _ = run_chunk(model, folder, engine, args.resolution, number, number, extra)
            singles.append(single_wall)
        per_single = statistics.median(singles)
        rows.append((engine, wall, render, image, per_single))
        print(f"{engine}: chunk of {args.chunk} in {wall:.1f} s wall ({wall / args.chunk:.2f} s/image; "
              f"beauty renders {render:.1f} s, whole images with ground truth {image:.1f} s); "
              f"one process per image {per_single:.2f} s (median of {len(singles)}: "
              f"{', '.join(f'{s:.2f}' for s in singles)})", flush=True)
    load_after = os.getloadavg()
    print(f"\n{args.resolution}², {' '.join(extra) or 'with masks'}, {cores} cores, load average {load_before[0]:.1f} before / {load_after[0]:.1f} after "
          f"(1 min), {os.cpu_count()} CPUs on the machine")
    print("| engine | images/min/core (chunk) | chunk / its beauty renders | chunk / its images' own time | "
          "one process per image / chunk, per image |")
    print("|---|---|---|---|---|")
    for engine, wall, render, image, per_single in rows:
        print(f"| {engine} | {args.chunk / wall * 60 / cores:.2f} | {wall / render:.2f}× | {wall / image:.2f}× | "
              f"{per_single / (wall / args.chunk):.2f}× |")
    print(f"outputs under {out} (delete when done)")


if __name__ == "__main__":
    main()
