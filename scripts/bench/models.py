"""Throwaway models for the benchmarks: a synthetic grid database (tests/addon_models.py) with 24
expressions and per-vertex albedo, trained for one epoch at the paper's network sizes (n_id 32,
n_exp 256, decoder 256-256-128). Decode speed does not depend on how well the weights are trained."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

EXPRESSIONS = tuple(f"expr{k:02d}" for k in range(24))
PAPER_NET = {"n_id": 32, "n_exp": 256, "decoder_widths": [256, 256, 128]}


def make_model(out_path, grid, subjects=3, seed=0):
    """Trains a grid² -vertex model into `out_path` (the dataset is deleted afterwards)."""
    import addon_models
    import sdfm.model

    out_path = Path(out_path)
    data = addon_models.write_dataset(out_path.with_suffix(".sdfmdata"), expressions=EXPRESSIONS, subjects=subjects, n=grid, seed=seed)
    # No contact loss: the grid's displacements are per-vertex noise (σ 3-4 mm against a vertex
    # spacing of 150 mm / grid), so nearly every vertex "touches" hundreds of others and the pairs
    # grow with the square of the vertex count (2.7 M at grid 100; at grid 222 their loss ran the
    # benchmark out of 24 GB). The decode being timed does not depend on it.
    config = {**PAPER_NET, "epochs": 1, "batch_size": 8, "learning_rate": 1e-5, "device": "cpu", "seed": seed,
              "contact_weight": 0.0}
    try:
        sdfm.model.train(data, out_path, config=config)
    finally:
        Path(data).unlink()
    return out_path


if __name__ == "__main__":
    # python scripts/bench/models.py OUT.sdfm GRID
    print(make_model(sys.argv[1], int(sys.argv[2])))
