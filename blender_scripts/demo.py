"""The demo job run by `bash scripts/setup.sh`, headless: first what the extension ships, then
that training works.

  1. the shipped head: the extension's built-in model, from scripts/builtin_head.py's cache (built
     once by its recipe where the cache lacks it: 13-23 minutes on this project's 2-core machine);
  2. that head in Blender through the add-on (Add Built-in Head: no training), sliders keyed,
     saved as a .blend;
  3. rendered in Cycles: three sampled identities in four expressions (head/sheet.png);
  4. evaluated on held-out subjects of its own database (the ICT-FaceKit head's rig): the
     non-additive and expression-delta figures against the closed-form models (head_report.md);
  5. a small model trained here on the procedural database, to show that training works, with
     its own report (labelled as such: it is not the shipped head);
  6. that small face's animation exported to USD (validated with usd-core).

Run with the venv's Python (bpy is Blender as a module):  python blender_scripts/demo.py --out DIR
"""

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SDFM = ROOT / "target" / "release" / "sdfm"
sys.path[:0] = [str(ROOT), str(ROOT / "scripts"), str(ROOT / "blender_scripts")]

# The probe families the demo reports (docs/yardstick.md): the combinations a linear rig can only
# add up. The others (single sliders at 0.25-0.75, and beyond [0, 1]) are in docs/builtin-head.md's
# full probe: here they would take the demo past its 3 minutes (the probe's time follows its
# probes: 128 here against 527).
HEAD_FAMILIES = "pairs,three or more"
# The head's named expressions the pictures show, as ARKit weights (the head's slider names).
HEAD_EXPRESSIONS = {
    "neutral": {},
    "smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0, "cheekSquint_L": 0.4, "cheekSquint_R": 0.4},
    "surprise": {"jawOpen": 0.5, "browInnerUp_L": 0.9, "browInnerUp_R": 0.9, "browOuterUp_L": 0.8,
                 "browOuterUp_R": 0.8, "eyeWide_L": 0.7, "eyeWide_R": 0.7},
    "pucker, eyes left": {"mouthPucker": 1.0, "eyeLookOut_L": 0.8, "eyeLookIn_R": 0.8},
}


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--head", choices=["full", "smoke"], default="full",
                   help="the built-in head's scale (scripts/builtin_head.toml): full is what the extension ships")
    p.add_argument("--resolution", type=int, default=256, help="the head's renders, pixels a side")
    p.add_argument("--samples", type=int, default=32, help="the head's renders, Cycles samples (12 leave the skin speckled)")
    p.add_argument("--subjects", type=int, default=24, help="the small training's database")
    p.add_argument("--vertices", type=int, default=2000, help="the small training's database")
    p.add_argument("--epochs", type=int, default=6,
                   help="the small training's epochs (6: ~16 s here, enough to show training work; 10 took 27 s "
                        "and put a fresh clone's first demo at 181 s, 30 took 79 s)")
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def step(title):
    print(f"\n-- {title}", flush=True)
    return time.perf_counter()


def sdfm(*args, capture=False):
    """Runs the sdfm CLI (its progress bars show on the terminal); its stdout when `capture`."""
    cmd = [str(SDFM), *map(str, args)]
    r = subprocess.run(cmd, stdout=subprocess.PIPE if capture else None, text=True)
    if r.returncode != 0:
        raise SystemExit(f"demo: `{' '.join(cmd)}` failed with exit code {r.returncode}")
    return r.stdout


def shipped_head(scale):
    """The cached built-in head of `scale` (built first when the cache lacks it)."""
    import builtin_head as recipe

    settings = recipe.load_recipe(recipe.RECIPE, scale)
    key = recipe.recipe_key(scale, settings, SDFM)
    if recipe.cached_model(key) is None:
        print(f"the {scale} built-in head is not in the cache ({recipe.cache_root() / key}): building it once by "
              "its recipe (scripts/builtin_head.toml; the full head takes 13-23 minutes on a 2-core "
              "machine, and bash scripts/build_extension.sh reuses it)", flush=True)
    return Path(recipe.ensure(scale, SDFM)), settings


def head_in_blender(head, out):
    """Add Built-in Head through the add-on (no training), keyed neutral → smile → surprise, saved:
    the .blend and the seconds to the first face."""
    os.environ["SDFM_BUILTIN_HEAD_DIR"] = str(head.parent)
    import bpy

    import addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon.register()
    t = time.perf_counter()
    bpy.ops.sdfm.add_builtin_head()
    first_face = time.perf_counter() - t
    face = bpy.context.active_object
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 24
    for frame, name in ((1, "neutral"), (12, "smile"), (24, "surprise")):
        values = HEAD_EXPRESSIONS[name]
        for w in face.sdfm.weights:
            w.value = values.get(w.name, 0.0)
            w.keyframe_insert("value", frame=frame)
    scene.frame_set(12)
    blend = out / "shipped_head.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    print(f"'{face.name}': {len(face.data.vertices)} vertices, {len(face.sdfm.weights)} sliders, in the scene "
          f"{first_face:.1f} s after Add Built-in Head; keyed neutral → smile → surprise over frames 1–24; saved {blend.name}")
    addon.unregister()
    return blend, first_face


def render_head(head, out, resolution, samples):
    """The shipped head, three identities × HEAD_EXPRESSIONS, in Cycles: the sheet of the renders as
    they are (head/sheet.png: an identity a row; render_batch's contact sheet beside it draws the
    ground truth over them)."""
    import dataset_index
    import numpy as np
    import render_batch

    from sdfm import apps
    from sdfm.model import FaceModel

    names = list(FaceModel.load(head).expressions)
    weights = np.zeros((len(HEAD_EXPRESSIONS), len(names)), np.float32)
    for row, values in enumerate(HEAD_EXPRESSIONS.values()):
        for name, value in values.items():
            weights[row, names.index(name)] = value
    performance = out / "head_expressions.csv"
    apps.write_performance(performance, weights, names)
    render_batch.main(["--model", str(head), "--out", str(out / "head"), "--identities", "3",
                       "--expressions", "", "--performance", str(performance), "--frame-step", "1",
                       "--resolution", str(resolution), "--samples", str(samples), "--super-resolution", "--no-mask"])
    return dataset_index.contact_sheet(out / "head", columns=len(HEAD_EXPRESSIONS), cell=resolution,
                                       annotate=False, name="sheet.png")


def evaluate_head(head, settings, out):
    """The probe of the shipped head on the test subjects of its own database: the report's path."""
    synth = dict(settings["synth"], texture_size=0)  # the probe compares geometry: no textures
    args = ["synth", "--head", "ict", "--out", out / "head_database"]
    for key, value in synth.items():
        args += [f"--{key.replace('_', '-')}", value]
    sdfm(*args)
    dataset = out / "head_database" / "dataset.sdfmdata"
    command = ["model", "probe", head, dataset, "--split", "test", "--families", HEAD_FAMILIES, "--no-sweeps", "--json"]
    figures = json.loads(sdfm(*command, capture=True))
    # 1.5 GB of geometry that the same command remakes in seconds: not left in out/.
    shutil.rmtree(out / "head_database")
    report = out / "head_report.md"
    said = shlex.join(["sdfm", *map(str, args)]) + "`, then `" + shlex.join(["sdfm", *map(str, command)])
    report.write_text(head_report(figures, said))
    print(report.read_text())
    return report


def cell(interval, digits=3):
    """`value [low, high]`; "–" where the probe has no number (JSON null: e.g. R² of a truth with no
    non-additive part, 0/0)."""
    if None in (interval["value"], interval["low"], interval["high"]):
        return "–"
    return f"{interval['value']:.{digits}f} [{interval['low']:.{digits}f}, {interval['high']:.{digits}f}]"


def verdict(others, key):
    """Which models the head's Δ error (the paired difference `key`) is lower than, higher than,
    and not told apart from."""
    beaten = [m["model"] for m in others if (m[key]["low"] or 0) > 0]
    worse = [m["model"] for m in others if (m[key]["high"] or 0) < 0]
    tied = [m["model"] for m in others if m["model"] not in beaten + worse]
    said = [f"lower than {', '.join(beaten)}" if beaten else "",
            f"higher than {', '.join(worse)}" if worse else "",
            f"not told apart from {', '.join(tied)} (the interval of the difference holds 0)" if tied else ""]
    return "; ".join(x for x in said if x)


def head_report(figures, command):
    """The probe's figures as Markdown: per family, the shipped head beside the closed-form models,
    and which of them its Δ error beats (the paired interval of the difference above 0), over all
    vertices and over those the truth moves."""
    region = figures.get("region")
    where = f"the `{region['name']}` part's vertices" if region else "every vertex of the head (all its parts)"
    lines = ["# The shipped head on held-out subjects of its database\n",
             f"`{command}`\n",
             f"{len(figures['subjects'])} test subjects ({', '.join(figures['subjects'])}), never trained on; truth: "
             f"{figures['truth']}; figures over {where}. Δ error in {figures['unit']}, over all vertices and over "
             f"those the truth moves by more than {figures['moving_threshold']} mm; each cell: value [paired bootstrap "
             f"95 % interval over subjects, {figures['bootstrap']} resamples]. Non-additive R² is 0 for every linear or "
             "bilinear model by construction (docs/yardstick.md).\n"]
    for family in figures["families"]:
        _, *others = family["models"]
        lines += [f"## {family['family']} ({family['probes']} probes per subject; the truth's non-additive part "
                  f"{family['truth_non_additive_rms']['value']:.3f} {figures['unit']} RMS)\n",
                  "| model | Δ error, all | Δ error, moving | non-additive R² | identity-specific R² | its Δ error − the head's: all; moving |",
                  "|---|---|---|---|---|---|"]
        for m in family["models"]:
            minus, moving, identity = m["delta_error_minus_first"], m["delta_error_moving_minus_first"], m["identity_r2"]
            lines.append(f"| {m['model']} | {cell(m['delta_error'], 4)} | {cell(m['delta_error_moving'], 4)} | "
                         f"{cell(m['non_additive_r2'])} | {cell(identity) if identity else '–'} | "
                         f"{f'{cell(minus, 4)}; {cell(moving, 4)}' if minus else '–'} |")
        lines += ["", f"The head's Δ error over all vertices is {verdict(others, 'delta_error_minus_first')}.",
                  f"Over the moving vertices it is {verdict(others, 'delta_error_moving_minus_first')}.", ""]
    return "\n".join(lines)


def train_small(args, out):
    """A small model trained here on the procedural database, with its own report."""
    sdfm("synth", "--subjects", args.subjects, "--vertices", args.vertices, "--texture-size", 128,
         "--dynamic-subjects", 3, "--frames", 40, "--seed", args.seed, "--out", out / "database")
    dataset = out / "database" / "dataset.sdfmdata"
    model = out / "small.sdfm"
    sdfm("train", dataset, "--out", model, "--epochs", args.epochs, "--seed", args.seed)
    sdfm("eval", model, dataset, "--out", out / "report", "--latent-sizes", "4,8,16,32")
    return dataset, model


def export_small(model, out):
    """The small model's face, animated, exported to USD and validated."""
    import bpy

    import addon
    from addon.core import export_usd

    from sdfm import usd

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon.register()
    bpy.context.scene.sdfm.model_path = str(model)
    bpy.ops.sdfm.add_face()
    face = bpy.context.active_object
    face.sdfm.seed = 7
    bpy.ops.sdfm.random_identity()
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 24
    for frame, values in ((1, {}), (12, {"smile": 1.0}), (24, {"jaw_open": 0.8, "brow_raise": 0.6})):
        for w in face.sdfm.weights:
            w.value = values.get(w.name, 0.0)
            w.keyframe_insert("value", frame=frame)
    usd_path = out / "small_face.usdc"
    export_usd.export(bpy.context, face, usd_path, blendshapes=True)
    problems = usd.validate(usd_path)
    print(f"{usd_path.name}: {'valid' if not problems else problems}")
    addon.unregister()
    return usd_path


def main():
    args = parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    times, outputs = {}, {}

    t = step("1/6 the shipped head (the extension's built-in model: no training here)")
    head, settings = shipped_head(args.head)
    print(f"{head}")
    outputs["head"] = str(head)
    times["head"] = time.perf_counter() - t

    t = step("2/6 Add Built-in Head in Blender: sliders keyed, saved")
    blend, first_face = head_in_blender(head, out)
    outputs["blend"] = str(blend)
    times["blender"] = time.perf_counter() - t

    t = step("3/6 render it (Cycles, CPU): three sampled identities, four expressions")
    outputs["head_sheet"] = str(render_head(head, out, args.resolution, args.samples))
    times["render"] = time.perf_counter() - t

    t = step("4/6 evaluate it on held-out subjects of its database, against the closed-form models")
    outputs["head_report"] = str(evaluate_head(head, settings, out))
    times["evaluate head"] = time.perf_counter() - t

    t = step("5/6 training works: a small model trained here (not the shipped head), with its own report")
    _, small = train_small(args, out)
    outputs["small_model"] = str(small)
    outputs["small_report"] = str(out / "report" / "report.md")
    times["small training"] = time.perf_counter() - t

    t = step("6/6 export the small face's animation to USD (validated with usd-core)")
    outputs["usd"] = str(export_small(small, out))
    times["usd"] = time.perf_counter() - t

    summary = {"seconds": {k: round(v, 1) for k, v in times.items()}, "first_face_s": round(first_face, 2), "outputs": outputs}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print("\ndemo finished in {:.0f} s; outputs:".format(sum(times.values())))
    for k, v in outputs.items():
        print(f"  {k:18s} {v}")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
