#!/usr/bin/env python3
"""A synthetic-face dataset as a SLURM array through submitit: one array task per chunk of image
numbers (Blender starts once per chunk), then one job writing the manifest and contact sheet.
The same chunks as blender_scripts/farm/slurm/render_array.sbatch, from Python:

    python blender_scripts/farm/submit_slurm.py --count 1000 --chunk 50 --logs logs/ \\
        --partition gpu -- --model face.sdfm --out /scratch/faces --vary all

Arguments after `--` go to render_batch.py (--model and --out are required; --count, --tasks and
--finalize are this script's). `--cluster local` runs the chunks as local processes (submitit's
LocalExecutor), `debug` in this process; the default lets submitit pick SLURM where sbatch is.
"""

import argparse
import sys
from pathlib import Path

RENDER_BATCH = Path(__file__).resolve().parent.parent / "render_batch.py"


def chunk_ranges(count, size):
    """The image-number ranges ("1-50", "51-100", …) of `count` images in chunks of `size`."""
    return [f"{a}-{min(a + size - 1, count)}" for a in range(1, count + 1, size)]


def render_command(python, render_args, count):
    return [python, str(RENDER_BATCH), *render_args, "--count", str(count)]


def submit(executor, render_args, count, chunk, python=sys.executable):
    """Submits the chunks as one array, waits for none; (array jobs, manifest job). Under SLURM
    the manifest job waits for the array (afterok); elsewhere it is submitted once they finish."""
    import submitit

    ranges = chunk_ranges(count, chunk)
    command = submitit.helpers.CommandFunction(render_command(python, render_args, count) + ["--finalize", "no"])
    array = executor.map_array(command, ["--tasks"] * len(ranges), ranges)
    after = {"dependency": "afterok:" + ":".join(j.job_id for j in array)}
    if isinstance(executor, submitit.AutoExecutor) and executor.cluster == "slurm":
        executor.update_parameters(slurm_additional_parameters=after)
    elif isinstance(executor, submitit.SlurmExecutor):
        executor.update_parameters(additional_parameters=after)
    else:
        for job in array:
            job.result()  # raises with the chunk's log when it failed
    finalize = submitit.helpers.CommandFunction(render_command(python, render_args, count) + ["--finalize", "only"])
    return array, executor.submit(finalize)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    ours, render_args = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, required=True, help="images in the dataset")
    ap.add_argument("--chunk", type=int, default=50, help="images per array task")
    ap.add_argument("--logs", type=Path, default=Path("sdfm-faces-logs"), help="submitit's folder (logs, pickles)")
    ap.add_argument("--cluster", choices=["slurm", "local", "debug"], help="default: SLURM where available")
    ap.add_argument("--partition", help="SLURM partition")
    ap.add_argument("--cpus", type=int, default=8, help="cores per chunk")
    ap.add_argument("--timeout-min", type=int, default=240)
    ap.add_argument("--python", default=sys.executable, help="a Python with bpy and sdfm on the nodes")
    args = ap.parse_args(ours)
    if "--model" not in render_args or "--out" not in render_args:
        ap.error("render_batch.py's --model and --out go after `--`")
    if args.count < 1 or args.chunk < 1:
        ap.error("--count and --chunk must be at least 1")
    import submitit

    executor = submitit.AutoExecutor(folder=args.logs, cluster=args.cluster)
    executor.update_parameters(name="sdfm-faces", cpus_per_task=args.cpus, timeout_min=args.timeout_min,
                               **({"slurm_partition": args.partition} if args.partition else {}))
    array, manifest = submit(executor, render_args, args.count, args.chunk, args.python)
    print(f"submitted {len(array)} chunks ({', '.join(j.job_id for j in array[:3])}{', …' if len(array) > 3 else ''}) "
          f"and the manifest job {manifest.job_id}; logs in {args.logs}")
    return array, manifest


if __name__ == "__main__":
    main()
