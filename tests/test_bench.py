"""The benchmark reference (scripts/bench/torch_reference.py): the plain-PyTorch rebuild of a
model file decodes what sdfm decodes, its check notices a difference, its training loop runs,
and the read-bandwidth binding. No timings are asserted."""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts" / "bench"))

import addon_models  # noqa: E402
import torch_reference  # noqa: E402

CONFIG = {"n_id": 8, "n_exp": 16, "decoder_widths": [32, 24], "batch_size": 8, "epochs": 2, "device": "cpu", "seed": 0}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    import sdfm.model
    import torch

    out = tmp_path_factory.mktemp("bench")
    data = addon_models.write_dataset(out / "d.sdfmdata", subjects=4, n=9)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        sdfm.model.train(data, out / "m.sdfm", config=CONFIG)
    finally:
        torch.set_num_threads(threads)
    return data, out / "m.sdfm"


def test_reference_decodes_what_sdfm_decodes(tiny):
    r = torch_reference.check(tiny[1], frames=3)
    assert set(r["max_abs_diff"]) == {"vertices", "face_vertices", "albedo"}
    assert max(r["max_abs_diff"].values()) <= r["atol"]


def test_check_fails_when_the_reference_differs(tiny, monkeypatch):
    decode = torch_reference.TorchFaceModel.decode

    def off(self, part, b):
        v, a = decode(self, part, b)
        return v + 1e-2 * self.geometry_scale, a

    monkeypatch.setattr(torch_reference.TorchFaceModel, "decode", off)
    with pytest.raises(AssertionError, match="differ"):
        torch_reference.check(tiny[1], frames=2)


def test_decode_benchmark_times_every_path_of_the_same_shapes(tiny):
    r = torch_reference.bench_decode(tiny[1], frame_counts=(1, 3), runs=1)
    assert [row["frames"] for row in r["rows"]] == [1, 3]
    for row in r["rows"]:
        assert set(row["timings"]) == {"sdfm", "torch", "sdfm_geometry", "torch_geometry", "sdfm_reuse", "mm_fresh", "mm_out"}
        assert all(t["best_s"] > 0 for t in row["timings"].values())
        assert row["sdfm_reuse_over_mm_out"] > 0 and row["sdfm_reuse_over_floor"] > 0


def test_reference_loads_every_tensor_of_the_file(tiny):
    tensors, meta = torch_reference.read_tensor_file(tiny[1])
    m = torch_reference.TorchFaceModel.load(tiny[1])
    names = {"net." + k for k in m.state_dict() if k not in ("reference", "mean_albedo")}
    assert names == {k for k in tensors if k.startswith("net.")}
    assert np.array_equal(m.reference.numpy(), np.asarray(tensors["mesh.reference"]).ravel())


def test_torch_training_loop_reduces_the_loss(tiny):
    import torch

    data = torch_reference.MappedDataset(tiny[0])
    _, meta = torch_reference.read_tensor_file(tiny[1])
    torch.manual_seed(0)
    model = torch_reference.TorchFaceModel(torch_reference.settings(meta), data.vertex_count, data.blendweights.shape[1], True)
    config = {**torch_reference.settings(meta), "learning_rate": 3e-3}
    losses = torch_reference.torch_train_steps(model, data, 8, 40, config)
    assert len(losses) == 40 and np.isfinite(losses).all()
    assert np.mean(losses[-5:]) < np.mean(losses[:5])


def test_read_bandwidth():
    import sdfm.bench
    from sdfm.errors import SdfmValueError

    b = sdfm.bench.read_bandwidth(4, 1)
    assert np.isfinite(b) and b > 1e8
    with pytest.raises(SdfmValueError, match="megabytes"):
        sdfm.bench.read_bandwidth(0)
