#!/usr/bin/env python3
"""sdfm training speed on a (large) dataset without running a whole epoch: sdfm.model.train is
cancelled through its progress callback after --steps steps; time per step (first step not
timed) extrapolates to an epoch. Prints JSON with the start-up time (opening the mapping,
normalisation, building the model), steps/s, samples/s, the epoch estimate and this process's
memory (peak RSS, and resident anonymous vs file-backed pages at the end: the dataset is
memory-mapped, so its pages are file-backed and reclaimable, not copies).

    /usr/bin/time -v python scripts/bench/train_steps.py DATASET --steps 20 [--batch-size 32]
"""

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path


def status_kb(field):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--batch-size", type=int, default=32)
    args = ap.parse_args()
    import sdfm
    import sdfm.dataset
    import sdfm.errors
    import sdfm.model

    info = sdfm.dataset.info(args.dataset)
    marks = []
    t_start = time.perf_counter()

    def progress(stage, done, total, message):
        if stage == "train":
            marks.append((time.perf_counter(), done, total))
            return done >= args.steps
        return False

    config = {"epochs": 1, "batch_size": args.batch_size, "device": "cpu", "seed": 0}
    with tempfile.TemporaryDirectory(prefix="sdfm-bench-paper-") as tmp:
        try:
            sdfm.model.train(args.dataset, Path(tmp) / "m.sdfm", config=config, progress=progress)
            cancelled = False
        except sdfm.errors.SdfmCancelled:
            cancelled = True
    started = [m for m in marks if m[1] >= 1]
    (t0, d0, total), (t1, d1, _) = started[0], started[-1]
    step_s = (t1 - t0) / (d1 - d0)
    print(json.dumps({
        "dataset": args.dataset, "dataset_bytes": info.size_bytes, "samples": info.samples,
        "vertices": info.vertices, "batch_size": args.batch_size, "threads": sdfm.doctor()["threads"],
        "cancelled_after_steps": d1 if cancelled else None, "steps_per_epoch": total,
        "startup_s": marks[0][0] - t_start, "timed_steps": d1 - d0, "step_s": step_s,
        "samples_per_s": args.batch_size / step_s, "epoch_estimate_s": step_s * total,
        "peak_rss_kb": status_kb("VmHWM"), "rss_anon_kb": status_kb("RssAnon"), "rss_file_kb": status_kb("RssFile"),
    }))


if __name__ == "__main__":
    sys.exit(main())
