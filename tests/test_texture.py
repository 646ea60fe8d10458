"""sdfm.texture: UV rasterisation, PNG/EXR colour spaces, training and applying the albedo
super-resolution from Python (tiny sizes: a few seconds on 2 cores)."""

import json

import numpy as np
import pytest

import sdfm
from sdfm import texture

from conftest import run_sdfm


def grid(n, lo=0.05, hi=0.95):
    """An n×n quad grid over [lo, hi]² in UV; vertex i sits at uvs[i]."""
    t = np.linspace(lo, hi, n + 1, dtype=np.float32)
    u, v = np.meshgrid(t, t)
    uvs = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float32)
    idx = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    return uvs, tris


def test_linear_field_is_reproduced_and_v_points_up():
    uvs, tris = grid(4)
    albedo = np.stack([0.2 + 0.6 * uvs[:, 0], 0.1 + 0.8 * uvs[:, 1], np.full(len(uvs), 0.5)], 1).astype(np.float32)
    image, coverage = texture.rasterize_albedo(albedo, uvs, tris, tris, 32, gutter=0)
    assert image.shape == (32, 32, 3) and image.dtype == np.float32 and coverage.dtype == bool
    ys, xs = np.nonzero(coverage)
    u = (xs + 0.5) / 32
    v = 1.0 - (ys + 0.5) / 32  # row 0 is the top: v close to 1
    np.testing.assert_allclose(image[ys, xs, 0], 0.2 + 0.6 * u, atol=1e-5)
    np.testing.assert_allclose(image[ys, xs, 1], 0.1 + 0.8 * v, atol=1e-5)
    assert not coverage[0, 0] and image[0, 0].sum() == 0.0
    filled, _ = texture.rasterize_albedo(albedo, uvs, tris, tris, 32)
    assert (filled > 0).all(), "gutters filled by dilation"


def test_png_is_srgb_and_exr_is_linear(tmp_path):
    img = np.full((4, 5, 3), 0.18, np.float32)
    texture.write_image(tmp_path / "a.png", img)
    raw = (tmp_path / "a.png").read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    back = texture.read_image(tmp_path / "a.png")
    assert abs(float(back[0, 0, 0]) - 0.18) < 0.003
    texture.write_image(tmp_path / "a.exr", img, exr_precision="float")
    np.testing.assert_array_equal(texture.read_image(tmp_path / "a.exr"), img)
    with pytest.raises(sdfm.errors.SdfmValueError):
        texture.write_image(tmp_path / "a.bmp", img)
    with pytest.raises(sdfm.errors.SdfmValueError):
        texture.write_image(tmp_path / "b.exr", img, exr_precision="double")


def test_train_apply_and_write_textures(tmp_path):
    uvs, tris = grid(8)
    rng = np.random.default_rng(0)
    n, size = 2, 32
    albedos = rng.uniform(0.2, 0.8, (n, len(uvs), 3)).astype(np.float32)
    textures = np.stack([texture.rasterize_albedo(a, uvs, tris, tris, size)[0] for a in albedos])
    config = {
        "generator": {"base_channels": 4, "max_channels": 8, "downsamplings": 2, "residual_blocks": 1},
        "discriminator": {"base_channels": 4, "max_channels": 8, "layers": 2},
        "low_res": 8,
        "crop": 16,
        "steps": 2,
        "seed": 3,
    }
    out = tmp_path / "sr.safetensors"
    losses = texture.train_albedo(albedos, textures, uvs, tris, tris, out, config=config, device="cpu")
    assert len(losses) == 2 and all(np.isfinite(l.l1) and np.isfinite(l.critic) for l in losses)
    sr = texture.SuperResolver(out, device="cpu")
    assert sr.metadata["perceptual_loss"] is False and sr.metadata["seed"] == 3
    assert sr.metadata["target_size"] == size and sr.metadata["low_res"] == 8
    tex = sr.texture(albedos[0], uvs, tris, tris)
    assert tex.shape == (size, size, 3) and tex.min() >= 0.0 and tex.max() <= 1.0
    assert sr.upscale(np.full((8, 8, 3), 0.5, np.float32)).shape == (size, size, 3)
    texture.write_image(tmp_path / "t.png", tex)
    texture.write_image(tmp_path / "t.exr", tex)
    np.testing.assert_allclose(texture.read_image(tmp_path / "t.exr"), tex, atol=1e-3)
    with pytest.raises(sdfm.errors.SdfmFormatError):
        texture.SuperResolver(tmp_path / "t.png")


def test_bench_texture_cli_prints_time_and_parameters():
    r = run_sdfm("bench-texture", "--size", "64", "--low-res", "16", "--reps", "1", timeout=120)
    assert r.returncode == 0, r.stderr
    assert "parameters" in r.stdout and "s per texture" in r.stdout
