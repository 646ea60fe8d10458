#!/usr/bin/env python3
"""The sdfm face model rebuilt in plain PyTorch from the same model file, as a reference for
correctness and speed (issue 11). It reads the safetensors file with numpy alone (the layout is
docs/model-format.md), so nothing of sdfm's Rust code is involved in the reference side.

    python scripts/bench/torch_reference.py check MODEL            # decodes the same as sdfm?
    python scripts/bench/torch_reference.py decode MODEL [--frames 1,1000] [--json]
    python scripts/bench/torch_reference.py train DATASET [--steps 12] [--batch-size 32] [--json]

`decode` times, in this one process, sdfm's decode (Python module sdfm.model; z_id cached as the
slider path does; blendweights → vertices + albedo) against the same network in PyTorch eager
mode, beside the memory-bandwidth floor (decoder weight bytes ÷ read bandwidth measured now);
also sdfm's decode into reused output buffers (`decode(..., out=)`) and the heads' bare `torch.mm`
GEMMs of the same shapes into a fresh and into a preallocated tensor.
`train` times sdfm's training loop (sdfm.model.train) against the same loop written in PyTorch
(same architecture, loss, Adam, batch size and data), as samples per second. Both sides run on
the same libtorch in the same process with the same thread count; compare the ratios, not the
absolute numbers, on a shared machine.
"""

import argparse
import json
import math
import os
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

DTYPES = {"F32": np.float32, "I32": np.int32, "U8": np.uint8}


def settings(meta):
    """A model file's settings as one flat dict: its architecture and its training (version 3
    keeps them apart, version 2 had them in one "config")."""
    if "config" in meta:
        return meta["config"]
    return {**meta["architecture"], **meta["training"]}


def read_tensor_file(path):
    """(name → array memory-mapped from the file, the `sdfm` metadata dict) of an sdfm
    safetensors file (model or dataset)."""
    with open(path, "rb") as fh:
        n = struct.unpack("<Q", fh.read(8))[0]
        header = json.loads(fh.read(n))
    meta = json.loads(header.pop("__metadata__")["sdfm"])
    tensors = {}
    for name, info in header.items():
        start, end = info["data_offsets"]
        dtype = np.dtype(DTYPES[info["dtype"]])
        shape = tuple(info["shape"])
        if end == start:
            tensors[name] = np.zeros(shape, dtype)
        else:
            tensors[name] = np.memmap(path, dtype=dtype, mode="r", offset=8 + n + start, shape=shape)
    return tensors, meta


def lrelu(x, slope):
    return torch.maximum(x, x * slope)


class Residual(torch.nn.Module):
    """x + lrelu(W·x + b); `fc` as in the file's `blocks.i.fc`."""

    def __init__(self, width, slope):
        super().__init__()
        self.slope = slope
        self.fc = torch.nn.Linear(width, width)

    def forward(self, x):
        return x + lrelu(self.fc(x), self.slope)


class Encoder(torch.nn.Module):
    """Input layer, residual layers x + lrelu(Wx + b), μ and log σ² heads (residual.rs)."""

    def __init__(self, in_dim, width, layers, latent, slope, shortcut):
        super().__init__()
        self.slope = slope
        self.input = torch.nn.Linear(in_dim, width)
        self.blocks = torch.nn.ModuleList(Residual(width, slope) for _ in range(layers))
        self.mu = torch.nn.Linear(width, latent)
        self.logvar = torch.nn.Linear(width, latent)
        self.shortcut = torch.nn.Linear(in_dim, latent, bias=False) if shortcut else None

    def trunk(self, x):
        h = lrelu(self.input(x), self.slope)
        for block in self.blocks:
            h = block(h)
        return h

    def _mu(self, x, h):
        return self.mu(h) if self.shortcut is None else self.mu(h) + self.shortcut(x)

    def forward(self, x):
        h = self.trunk(x)
        return self._mu(x, h), self.logvar(h).clamp(-12.0, 6.0)

    def mean(self, x):
        return self._mu(x, self.trunk(x))


class Decoder(torch.nn.Module):
    def __init__(self, n_id, n_exp, widths, vertex_count, has_albedo, slope, shortcuts, bilinear_rank=0):
        super().__init__()
        self.slope = slope
        self.input_id = torch.nn.Linear(n_id, widths[0])
        self.input_exp = torch.nn.Linear(n_exp, widths[0], bias=False)
        self.shortcut_id = torch.nn.Linear(n_id, widths[-1], bias=False) if shortcuts else None
        self.shortcut_exp = torch.nn.Linear(n_exp, widths[-1], bias=False) if shortcuts else None
        self.bilinear_exp = torch.nn.Linear(n_exp, bilinear_rank, bias=False) if bilinear_rank else None
        self.bilinear = torch.nn.Linear(n_id * bilinear_rank, widths[-1], bias=False) if bilinear_rank else None
        self.hidden = torch.nn.ModuleList(torch.nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.geometry = torch.nn.Linear(widths[-1], vertex_count * 3)
        self.albedo = torch.nn.Linear(widths[-1], vertex_count * 3) if has_albedo else None

    def identity_part(self, z_id):
        """W_id·z_id + b, then W_sid·z_id with shortcuts and the bilinear term's identity share
        (W_bil contracted with z_id) with one (decoder.rs): what a face caches."""
        parts = [self.input_id(z_id)]
        if self.shortcut_id is not None:
            parts.append(self.shortcut_id(z_id))
        if self.bilinear is not None:
            last, k = self.bilinear.out_features, self.bilinear_exp.out_features
            w = self.bilinear.weight.reshape(last, -1, k).permute(1, 0, 2).reshape(-1, last * k)
            parts.append(z_id @ w)
        return torch.cat(parts, 1)

    def trunk(self, identity_part, z_exp):
        width = self.input_exp.out_features
        h = lrelu(self.input_exp(z_exp) + identity_part[:, :width], self.slope)
        for fc in self.hidden:
            h = lrelu(fc(h), self.slope)
        last = h.shape[1]
        if self.shortcut_exp is not None:
            h = h + self.shortcut_exp(z_exp) + identity_part[:, width:width + last]
        if self.bilinear is not None:
            k = self.bilinear_exp.out_features
            share = identity_part[:, -last * k:].reshape(identity_part.shape[0], last, k)
            h = h + (share @ self.bilinear_exp(z_exp).unsqueeze(2)).squeeze(2)
        return h


class TorchFaceModel(torch.nn.Module):
    """E_id, E_exp and D with the tensor names of the model file (`net.` prefix dropped)."""

    def __init__(self, config, vertex_count, expression_count, has_albedo):
        super().__init__()
        c = config
        slope, layers = c["leaky_slope"], c["encoder_residual_layers"]
        self.vertex_count, self.has_albedo = vertex_count, has_albedo
        self.identity_dim = vertex_count * 3 * (2 if has_albedo else 1)
        shortcuts = c["linear_shortcuts"]
        self.identity_encoder = Encoder(self.identity_dim, c["n_id"], layers, c["n_id"], slope, shortcuts)
        self.expression_encoder = Encoder(expression_count, c["n_exp"], layers, c["n_exp"], slope, shortcuts)
        self.decoder = Decoder(c["n_id"], c["n_exp"], c["decoder_widths"], vertex_count, has_albedo, slope, shortcuts, c.get("bilinear_rank", 0))
        self.register_buffer("reference", torch.zeros(vertex_count * 3))
        self.register_buffer("mean_albedo", torch.zeros(vertex_count * 3))
        self.geometry_scale, self.albedo_scale = 1.0, 1.0

    @classmethod
    def load(cls, path):
        tensors, meta = read_tensor_file(path)
        m = cls(settings(meta), meta["vertex_count"], len(meta["expressions"]), meta["has_albedo"])
        state = {k[len("net."):]: torch.from_numpy(np.array(v)) for k, v in tensors.items() if k.startswith("net.")}
        state["reference"] = torch.from_numpy(np.array(tensors["mesh.reference"])).reshape(-1)
        if meta["has_albedo"]:
            state["mean_albedo"] = torch.from_numpy(np.array(tensors["mesh.mean_albedo"])).reshape(-1)
        else:
            state["mean_albedo"] = torch.zeros(m.vertex_count * 3)
        m.load_state_dict(state, strict=True)
        norm = meta["normalisation"]
        m.geometry_scale, m.albedo_scale = norm["geometry_scale"], norm["albedo_scale"]
        m.meta = meta
        return m.eval()

    def identity_part(self, z_id):
        """What a face caches (one row)."""
        return self.decoder.identity_part(z_id.reshape(1, -1))

    def decode(self, identity_part, blendweights):
        """(vertices (frames, V, 3), albedo (frames, V, 3) or None) from a cached identity part."""
        h = self.decoder.trunk(identity_part, self.expression_encoder.mean(blendweights))
        frames = blendweights.shape[0]
        vertices = (self.decoder.geometry(h) * self.geometry_scale + self.reference).reshape(frames, -1, 3)
        albedo = None
        if self.decoder.albedo is not None:
            albedo = (self.decoder.albedo(h) * self.albedo_scale + self.mean_albedo).reshape(frames, -1, 3)
        return vertices, albedo

    def decoder_weight_bytes(self):
        """Bytes a decode reads at least once: E_exp and D (the identity encoder is not used)."""
        mods = [self.expression_encoder, self.decoder]
        return sum(p.numel() * p.element_size() for m in mods for p in m.parameters())


def blendweight_frames(expressions, frames, seed):
    """Sparse slider settings in [0, 1], like an animator's (float32, C-contiguous)."""
    rng = np.random.default_rng(seed)
    b = rng.uniform(0, 1, (frames, expressions)) * (rng.uniform(size=(frames, expressions)) < 0.3)
    return np.ascontiguousarray(b, dtype=np.float32)


def check(model_path, frames=4, seed=0, atol=1e-4):
    """Max |sdfm − PyTorch| over vertices and albedo for `frames` random blendweights and a
    sampled identity; raises AssertionError past `atol` (relative to the coordinates' size)."""
    import sdfm.model

    ours = sdfm.model.FaceModel.load(model_path, "cpu")
    ref = TorchFaceModel.load(model_path)
    z = ours.sample_identity(seed)
    b = blendweight_frames(len(ours.expressions), frames, seed)
    v_sdfm, a_sdfm = ours.decode_blendweights(z, b)
    face_vertices = ours.face(z).vertices(b)
    with torch.inference_mode():
        v_ref, a_ref = ref.decode(ref.identity_part(torch.from_numpy(z)), torch.from_numpy(b))
    scale = max(1.0, float(np.abs(v_ref.numpy()).max()))
    diffs = {
        "vertices": float(np.abs(v_sdfm - v_ref.numpy()).max()),
        "face_vertices": float(np.abs(face_vertices - v_ref.numpy()).max()),
    }
    if a_ref is not None:
        diffs["albedo"] = float(np.abs(a_sdfm - a_ref.numpy()).max())
    bad = {k: v for k, v in diffs.items() if v > atol * scale}
    assert not bad, f"sdfm and the PyTorch reference differ past {atol} × {scale:.3g}: {bad}"
    return {"frames": frames, "max_abs_diff": diffs, "coordinate_scale": scale, "atol": atol * scale}


def _time(fn, runs, warmup=1):
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(max(1, runs)):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    samples.sort()
    return {"median_s": samples[len(samples) // 2], "best_s": samples[0], "runs": len(samples)}


def gemm_rate(n=1024, runs=3):
    """Best-of-`runs` float32 GEMM rate (FLOP/s) of this libtorch now: the compute ceiling a
    batched decode (B × w by w × 3V products) cannot beat."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    t = _time(lambda: torch.mm(a, b), runs)
    return 2 * n ** 3 / t["best_s"]


def bench_decode(model_path, frame_counts=(1, 1000), runs=None, seed=0):
    """Decode timings of sdfm and the PyTorch reference, interleaved per frame count so both
    see the same load, with the bandwidth floor of this run."""
    import sdfm
    import sdfm.bench
    import sdfm.model

    ours = sdfm.model.FaceModel.load(model_path, "cpu")
    ref = TorchFaceModel.load(model_path)
    weight_bytes = ref.decoder_weight_bytes()
    # The floor's bandwidth is measured on a buffer as large as the decoder's weights: the same
    # working set sees the same level of the memory hierarchy (this CPU's L3 may hold all of it
    # between decodes). A 1 GiB buffer gives the DRAM rate, for reference.
    bandwidth = sdfm.bench.read_bandwidth(max(8, math.ceil(weight_bytes / 2**20)), 5)
    dram_bandwidth = sdfm.bench.read_bandwidth(1024, 3)
    flops_rate = gemm_rate()
    heads = 2 if ref.has_albedo else 1
    z = ours.sample_identity(seed)
    face = ours.face(z)
    with torch.inference_mode():
        part = ref.identity_part(torch.from_numpy(z))
    rows = []
    for frames in frame_counts:
        b = blendweight_frames(len(ours.expressions), frames, seed + frames)
        bt = torch.from_numpy(b)
        n = runs or (20 if frames == 1 else 3)

        def sdfm_full():
            # The cached face for geometry, the model for albedo would decode the trunk twice;
            # decode() runs both heads from one trunk (its identity part is one 32×256 product).
            return ours.decode_blendweights(z, b)

        def sdfm_geometry():
            return face.vertices(b)

        def torch_full():
            with torch.inference_mode():
                v, a = ref.decode(part, bt)
                # numpy views: the caller of either side gets arrays it can hand to Blender.
                return v.numpy(), None if a is None else a.numpy()

        def torch_geometry():
            with torch.inference_mode():
                h = ref.decoder.trunk(part, ref.expression_encoder.mean(bt))
                return (ref.decoder.geometry(h) * ref.geometry_scale + ref.reference).reshape(frames, -1, 3).numpy()

        # The same decode into buffers the caller keeps (a pipeline decoding batch after batch):
        # no fresh output pages to fault in. First filled here, as a reused buffer would be.
        shape = (frames, ref.vertex_count, 3)
        reuse = (np.empty(shape, np.float32), np.empty(shape, np.float32) if ref.has_albedo else None)
        ours.decode_blendweights(z, b, out=reuse)

        def sdfm_reuse():
            return ours.decode_blendweights(z, b, out=reuse)

        # The heads' bare GEMMs, (frames × w) @ (w × 3V) per head, in this libtorch: into a fresh
        # tensor, and into a preallocated one (`out=`): what any decode of these shapes costs.
        head_weights = [ref.decoder.geometry.weight.detach()] + ([ref.decoder.albedo.weight.detach()] if ref.has_albedo else [])
        h_rand = torch.randn(frames, ref.decoder.geometry.in_features)
        mm_out = [torch.empty(frames, w.shape[0]) for w in head_weights]
        for o, w in zip(mm_out, head_weights):
            torch.mm(h_rand, w.t(), out=o)

        def mm_fresh():
            with torch.inference_mode():
                return [torch.mm(h_rand, w.t()) for w in head_weights]

        def mm_reuse():
            with torch.inference_mode():
                return [torch.mm(h_rand, w.t(), out=o) for o, w in zip(mm_out, head_weights)]

        t = {}
        # Alternate the sides so a burst of load from other users hits all of them.
        for _ in range(2):
            for name, fn in (("sdfm", sdfm_full), ("torch", torch_full), ("sdfm_geometry", sdfm_geometry), ("torch_geometry", torch_geometry),
                             ("sdfm_reuse", sdfm_reuse), ("mm_fresh", mm_fresh), ("mm_out", mm_reuse)):
                r = _time(fn, (n + 1) // 2)
                prev = t.get(name)
                t[name] = r if prev is None else {"median_s": min(prev["median_s"], r["median_s"]), "best_s": min(prev["best_s"], r["best_s"]), "runs": prev["runs"] + r["runs"]}
        out_bytes = frames * ref.vertex_count * 3 * 4 * heads
        head_flops = 2 * frames * ref.decoder.geometry.in_features * ref.vertex_count * 3 * heads
        # Batched decodes also write their output once and are bound by the heads' GEMM.
        floor = max((weight_bytes + (out_bytes if frames > 1 else 0)) / bandwidth, head_flops / flops_rate)
        rows.append({
            "frames": frames,
            "timings": t,
            "weight_bytes": weight_bytes,
            "output_bytes": out_bytes,
            "head_flops": head_flops,
            "floor_weights_s": weight_bytes / bandwidth,
            "floor_weights_output_s": (weight_bytes + out_bytes) / bandwidth,
            "floor_compute_s": head_flops / flops_rate,
            "floor_s": floor,
            "sdfm_over_torch": t["sdfm"]["median_s"] / t["torch"]["median_s"],
            # Best against best: the floor's bandwidth and GEMM rate are best-of-N too.
            "sdfm_over_floor": t["sdfm"]["best_s"] / floor,
            "torch_over_floor": t["torch"]["best_s"] / floor,
            "sdfm_reuse_over_floor": t["sdfm_reuse"]["best_s"] / floor,
            "sdfm_reuse_over_mm_out": t["sdfm_reuse"]["best_s"] / t["mm_out"]["best_s"],
            "sdfm_over_mm_fresh": t["sdfm"]["best_s"] / t["mm_fresh"]["best_s"],
        })
        del reuse, mm_out
    return {
        "model": str(model_path),
        "vertices": ref.vertex_count,
        "expressions": len(ours.expressions),
        "has_albedo": ref.has_albedo,
        "threads": torch.get_num_threads(),
        "sdfm_threads": sdfm.doctor()["threads"],
        "read_bandwidth": bandwidth,
        "dram_bandwidth": dram_bandwidth,
        "gemm_flops": flops_rate,
        "rows": rows,
    }


# ---------------------------------------------------------------------------------------------
# Training: the loop of native/core/src/train/geometry.rs written in PyTorch eager mode.

class MappedDataset:
    """The rows training needs, memory-mapped from a dataset file (docs/dataset-format.md)."""

    def __init__(self, path):
        t, self.meta = read_tensor_file(path)
        self.displacements = t["displacements"].reshape(t["displacements"].shape[0], -1)
        self.albedo = t["albedo_deltas"].reshape(t["albedo_deltas"].shape[0], -1) if "albedo_deltas" in t else None
        self.blendweights = t["blendweights"]
        self.subject = np.asarray(t["subject"])
        self.vertex_count = t["reference"].shape[0]
        train = set(self.meta["splits"]["train"])
        self.train = np.array([i for i, s in enumerate(self.subject) if s in train])
        neutral = {}
        bw = np.asarray(self.blendweights)
        for i, s in enumerate(self.subject):
            if s not in neutral and not bw[i].any():
                neutral[s] = i
        self.neutral = np.array([neutral.get(s, -1) for s in self.subject])

    def normalisation(self):
        def rms(rows):
            acc, n = 0.0, 0
            for i in self.train:
                r = np.asarray(rows[i], np.float64)
                acc += float((r * r).sum())
                n += r.size
            v = math.sqrt(acc / n) if n else 0.0
            return v if v > 1e-12 else 1.0
        return rms(self.displacements), rms(self.albedo) if self.albedo is not None else 1.0


def torch_train_steps(model, data, batch_size, steps, config, seed=0, on_step=None):
    """`steps` Adam steps of the sdfm loss (L1 geometry + L1 albedo + ramped KL); `on_step(k)`
    after each. Returns the losses."""
    gs, als = data.normalisation()
    model.geometry_scale, model.albedo_scale = gs, als
    opt = torch.optim.Adam(model.parameters(), lr=config["learning_rate"], betas=(0.9, 0.999), eps=1e-8)
    rng = np.random.default_rng(seed)
    order = np.empty(0, dtype=np.int64)
    n_id, n_exp = config["n_id"], config["n_exp"]
    dim_sqrt = math.sqrt(model.identity_dim)
    batches_per_epoch = math.ceil(len(data.train) / batch_size)
    losses = []
    for step in range(steps):
        if len(order) < batch_size:
            order = np.concatenate([order, rng.permutation(data.train)])
        batch, order = order[:batch_size], order[batch_size:]
        batch = np.sort(batch)  # mapped rows read in file order
        neutral = data.neutral[batch]
        geo = torch.from_numpy(data.displacements[batch])
        ngeo = torch.from_numpy(data.displacements[neutral])
        bw = torch.from_numpy(np.ascontiguousarray(data.blendweights[batch]))
        x = ngeo / (gs * dim_sqrt)
        if data.albedo is not None:
            alb = torch.from_numpy(data.albedo[batch])
            x = torch.cat([x, torch.from_numpy(data.albedo[neutral]) / (als * dim_sqrt)], 1)
        mu_id, lv_id = model.identity_encoder(x)
        mu_exp, lv_exp = model.expression_encoder(bw)
        eps = torch.randn(len(batch), n_id + n_exp)
        z_id = mu_id + torch.exp(lv_id.clamp(-30, 20) * 0.5) * eps[:, :n_id]
        z_exp = mu_exp + torch.exp(lv_exp.clamp(-30, 20) * 0.5) * eps[:, n_id:]
        h = model.decoder.trunk(model.decoder.identity_part(z_id), z_exp)
        geo_l1 = (model.decoder.geometry(h) - geo / gs).abs().mean()
        kl_id = (0.5 * (lv_id.exp() + mu_id.square() - 1 - lv_id).sum(-1)).mean()
        kl_exp = (0.5 * (lv_exp.exp() + mu_exp.square() - 1 - lv_exp).sum(-1)).mean()
        ramp = min(1.0, (step / batches_per_epoch) / config["kl_warmup_epochs"]) if config["kl_warmup_epochs"] else 1.0
        loss = geo_l1 * config["geometry_weight"] + kl_id * (config["kl_id_weight"] * ramp) + kl_exp * (config["kl_exp_weight"] * ramp)
        if model.decoder.albedo is not None:
            alb_l1 = (model.decoder.albedo(h) - alb / als).abs().mean()
            loss = loss + alb_l1 * config["albedo_weight"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        if on_step:
            on_step(step + 1)
    return losses


def _top_ops(prof, n=8):
    """The `n` aten ops with the most self CPU time: (name, seconds, calls)."""
    rows = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    return [(e.key, e.self_cpu_time_total / 1e6, e.count) for e in rows[:n]]


def bench_train(dataset_path, batch_size=32, steps=12, seed=0, rounds=2, profile=True):
    """Samples/s of sdfm.model.train and of the PyTorch loop on the same data, model and batch
    size, alternated `rounds` times (best round each: the machine is shared). The first step of
    each run (allocation, first touch of the mapping) is not timed. With `profile`, one more
    short run of each under torch.profiler (sdfm's ops run on this process's libtorch, so the
    profiler sees them too) says where the time goes."""
    import sdfm
    import sdfm.model
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    data = MappedDataset(dataset_path)
    train_n = len(data.train)
    epochs = max(1, math.ceil(steps * batch_size / train_n))
    config = {"epochs": epochs, "batch_size": batch_size, "device": "cpu", "seed": seed, "validate_every": 10_000}

    def run_sdfm(cfg):
        marks = []

        def progress(stage, done, total, message):
            if stage == "train":
                marks.append((time.perf_counter(), done))
            return False

        with tempfile.TemporaryDirectory(prefix="sdfm-bench-train-") as tmp:
            report = sdfm.model.train(dataset_path, Path(tmp) / "m.sdfm", config=cfg, progress=progress)
            meta = read_tensor_file(Path(tmp) / "m.sdfm")[1]
        started = [m for m in marks if m[1] >= 1]
        (t0, d0), (t1, d1) = started[0], started[-1]
        return (d1 - d0) * batch_size / (t1 - t0), d1, d1 - d0, report, meta

    def run_torch(meta, n_steps):
        torch.manual_seed(seed)
        model = TorchFaceModel(settings(meta), data.vertex_count, data.blendweights.shape[1], data.albedo is not None)
        model.train()
        stamps = []
        torch_train_steps(model, data, batch_size, n_steps, settings(meta), seed, on_step=lambda k: stamps.append((time.perf_counter(), k)))
        (u0, k0), (u1, k1) = stamps[0], stamps[-1]
        return (k1 - k0) * batch_size / (u1 - u0), k1 - k0

    sdfm_rates, torch_rates = [], []
    for _ in range(rounds):
        rate, total_steps, sdfm_timed, report, meta = run_sdfm(config)
        sdfm_rates.append(rate)
        rate, torch_timed = run_torch(meta, total_steps)
        torch_rates.append(rate)
    result = {
        "dataset": str(dataset_path),
        "vertices": data.vertex_count,
        "train_samples": train_n,
        "has_albedo": data.albedo is not None,
        "batch_size": batch_size,
        "steps": total_steps,
        "rounds": rounds,
        "sdfm_timed_steps": sdfm_timed,
        "torch_timed_steps": torch_timed,
        "threads": torch.get_num_threads(),
        "sdfm_samples_per_s": max(sdfm_rates),
        "torch_samples_per_s": max(torch_rates),
        "sdfm_rounds": sdfm_rates,
        "torch_rounds": torch_rates,
        "sdfm_over_torch": max(sdfm_rates) / max(torch_rates),
        "sdfm_final_loss": report.final_loss,
    }
    if profile:
        short = {**config, "epochs": 1}
        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            run_sdfm(short)
        result["sdfm_profile"] = _top_ops(prof)
        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            run_torch(meta, math.ceil(train_n / batch_size))
        result["torch_profile"] = _top_ops(prof)
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("model")
    c.add_argument("--frames", type=int, default=4)
    d = sub.add_parser("decode")
    d.add_argument("model")
    d.add_argument("--frames", default="1,1000")
    d.add_argument("--runs", type=int, default=None)
    t = sub.add_parser("train")
    t.add_argument("dataset")
    t.add_argument("--batch-size", type=int, default=32)
    t.add_argument("--steps", type=int, default=12)
    for p in (c, d, t):
        p.add_argument("--json", action="store_true")
        p.add_argument("--threads", type=int, default=None, help="torch threads (both sides: one libtorch)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.cmd == "check":
        r = check(args.model, args.frames)
        print(json.dumps(r) if args.json else f"sdfm and PyTorch decode the same: max |diff| {r['max_abs_diff']} (tolerance {r['atol']:.3g})")
    elif args.cmd == "decode":
        r = bench_decode(args.model, [int(f) for f in args.frames.split(",")], args.runs)
        r["check"] = check(args.model)
        if args.json:
            print(json.dumps(r))
        else:
            print(f"{r['vertices']} vertices, {r['threads']} threads, read bandwidth {r['read_bandwidth'] / 1e9:.2f} GB/s, GEMM {r['gemm_flops'] / 1e9:.1f} GFLOP/s")
            for row in r["rows"]:
                t = row["timings"]
                print(f"{row['frames']:>5} frames: sdfm {t['sdfm']['median_s'] * 1e3:8.2f} ms, PyTorch {t['torch']['median_s'] * 1e3:8.2f} ms "
                      f"(sdfm/PyTorch {row['sdfm_over_torch']:.2f}); floor {row['floor_s'] * 1e3:.2f} ms "
                      f"(weights {row['floor_weights_s'] * 1e3:.2f}, +output {row['floor_weights_output_s'] * 1e3:.2f}, GEMM {row['floor_compute_s'] * 1e3:.2f}); "
                      f"best sdfm/floor {row['sdfm_over_floor']:.2f}, PyTorch/floor {row['torch_over_floor']:.2f}")
                print(f"             into reused buffers (decode out=) {t['sdfm_reuse']['median_s'] * 1e3:8.2f} ms (best/floor {row['sdfm_reuse_over_floor']:.2f}); "
                      f"bare head GEMMs torch.mm fresh {t['mm_fresh']['median_s'] * 1e3:.2f} ms, out= {t['mm_out']['median_s'] * 1e3:.2f} ms")
    else:
        r = bench_train(args.dataset, args.batch_size, args.steps)
        print(json.dumps(r) if args.json else
              f"{r['vertices']} vertices, batch {r['batch_size']}: sdfm {r['sdfm_samples_per_s']:.1f} samples/s, PyTorch "
              f"{r['torch_samples_per_s']:.1f} samples/s (sdfm/PyTorch {r['sdfm_over_torch']:.2f})")


if __name__ == "__main__":
    sys.exit(main())
