"""The demo face: synthesizes a tiny database with sdfm.synth and trains a small model on it, so a
first try needs no data. Runs in a worker thread (UI) or inline (background mode)."""

import os

from . import native

# A model sized for the tiny demo database (minutes on a laptop CPU, not hours): fewer latent
# dimensions and a narrower decoder than the paper's n_id=32, n_exp=256.
DEMO_CONFIG = {"n_id": 16, "n_exp": 32, "decoder_widths": [128, 128], "batch_size": 16}


def run(out_dir, subjects, vertices, seed, epochs=60, progress=None):
    """Writes `out_dir`/dataset and `out_dir`/demo.sdfm; returns the model path. `progress` is
    `callable(stage, done, total, message)`; returning True cancels (both the synthesizer and
    training report through the native Python progress adapter, native/python/src/progress.rs)."""
    sdfm = native.sdfm()
    try:
        import sdfm.synth  # noqa: F401  (a submodule: not imported by `import sdfm`)
    except ImportError as exc:
        raise native.MissingNative(f"this sdfm {sdfm.__version__} has no face synthesizer (sdfm.synth: {exc}); "
                                   "Add Demo Face needs an sdfm build that includes it") from exc
    os.makedirs(out_dir, exist_ok=True)

    synth = sdfm.synth.generate(os.path.join(out_dir, "dataset"), subjects=subjects, vertices=vertices,
                                texture_size=64, seed=seed, dynamic_subjects=min(2, subjects),
                                frames_per_subject=30, progress=progress)
    dataset = synth.path  # the dataset file written (sdfm.reports.SynthSummary)
    model_path = os.path.join(out_dir, "demo.sdfm")
    sdfm.model.train(dataset, model_path, config={**DEMO_CONFIG, "epochs": int(epochs), "seed": int(seed)},
                     progress=progress)
    return model_path


def default_dir():
    import bpy
    try:
        base = bpy.utils.extension_path_user(__package__.rsplit(".", 1)[0], path="demo", create=True)
    except Exception:  # not installed as an extension (tests, add-on from a folder)
        base = os.path.join(bpy.utils.user_resource('DATAFILES', path="sdfm", create=True), "demo")
    return base
