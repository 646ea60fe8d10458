"""The demo job run by `bash scripts/setup.sh`: sdfm end to end, headless, in a few minutes on
2 cores — synthesize the built-in database, train a small model, evaluate it against the linear
baselines, open it in Blender through the add-on (a face with animated sliders), render a
preview sheet, export USD.

Run with the venv's Python (bpy is Blender as a module):  python blender_scripts/demo.py --out DIR
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SDFM = ROOT / "target" / "release" / "sdfm"


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--subjects", type=int, default=24)
    p.add_argument("--vertices", type=int, default=2000)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def step(title):
    print(f"\n-- {title}", flush=True)
    return time.perf_counter()


def sdfm(*args):
    """Runs the sdfm CLI (its progress bars show on the terminal)."""
    cmd = [str(SDFM), *map(str, args)]
    r = subprocess.run(cmd)
    if r.returncode != 0:
        raise SystemExit(f"demo: `{' '.join(cmd)}` failed with exit code {r.returncode}")


def main():
    args = parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    times = {}

    t = step("1/6 synthesize the built-in database (procedural nonlinear face rig)")
    sdfm("synth", "--subjects", args.subjects, "--vertices", args.vertices, "--texture-size", 128,
         "--dynamic-subjects", 3, "--frames", 40, "--seed", args.seed, "--out", out / "database")
    dataset = out / "database" / "dataset.sdfmdata"
    times["synthesize"] = time.perf_counter() - t

    t = step("2/6 train the semantic deep face model")
    model = out / "face.sdfm"
    sdfm("train", dataset, "--out", model, "--epochs", args.epochs, "--seed", args.seed)
    times["train"] = time.perf_counter() - t

    t = step("3/6 evaluate against the linear baselines (report.md with figures)")
    sdfm("eval", model, dataset, "--out", out / "report", "--latent-sizes", "4,8,16,32")
    times["evaluate"] = time.perf_counter() - t

    t = step("4/6 open the model in Blender: a face with animated blendweight sliders")
    sys.path.insert(0, str(ROOT))
    import bpy

    import addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon.register()
    scene = bpy.context.scene
    scene.sdfm.model_path = str(model)
    bpy.ops.sdfm.add_face()
    face = bpy.context.active_object
    face.sdfm.seed = 7
    bpy.ops.sdfm.random_identity()
    names = [w.name for w in face.sdfm.weights]
    scene.frame_start, scene.frame_end = 1, 24
    for frame, values in ((1, {}), (12, {"smile": 1.0}), (24, {"jaw_open": 0.8, "brow_raise": 0.6})):
        for w in face.sdfm.weights:
            w.value = values.get(w.name, 0.0)
            w.keyframe_insert("value", frame=frame)
    scene.frame_set(12)
    blend = out / "demo_face.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    print(f"face '{face.name}' with {len(face.data.vertices)} vertices and {len(names)} sliders, animated over "
          f"frames 1–24; saved {blend.name}")
    times["blender"] = time.perf_counter() - t

    t = step("5/6 export the animation to USD (validated with usd-core)")
    from addon.core import export_usd

    from sdfm import usd

    usd_path = out / "demo_face.usdc"
    export_usd.export(bpy.context, face, usd_path, blendshapes=True)
    problems = usd.validate(usd_path)
    print(f"{usd_path.name}: {'valid' if not problems else problems}")
    addon.unregister()
    times["usd"] = time.perf_counter() - t

    t = step("6/6 render a preview sheet (Cycles, CPU)")
    sys.path.insert(0, str(ROOT / "blender_scripts"))
    import render_batch

    render_batch.main(["--model", str(model), "--out", str(out / "renders"), "--identities", "3",
                       "--expressions", "neutral,smile,jaw_open,pucker", "--resolution", "192", "--samples", "8"])
    times["render"] = time.perf_counter() - t

    summary = {"seconds": {k: round(v, 1) for k, v in times.items()}, "outputs": {
        "dataset": str(dataset), "model": str(model), "report": str(out / "report" / "report.md"),
        "blend": str(blend), "usd": str(usd_path), "contact_sheet": str(out / "renders" / "contact_sheet.png")}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print("\ndemo finished in {:.0f} s; outputs:".format(sum(times.values())))
    for k, v in summary["outputs"].items():
        print(f"  {k:14s} {v}")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
