"""blender_scripts/render_batch.py's ground truth (blender_scripts/ground_truth.py): class-id masks
against the rendered image, landmarks and their visibility against the mask and the depth pass,
head pose and gaze against what was drawn, the albedo pass, and re-rendering from a sidecar."""

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "blender_scripts")]
SIZE = 64


def _render(model, out, *extra):
    import render_batch

    return render_batch.main(["--model", str(model), "--out", str(out), "--resolution", str(SIZE), "--samples", "1",
                              *extra])


@pytest.fixture(scope="module")
def template_model(tmp_path_factory):
    """A model of the built-in database's head (its topology, UVs, cut-open eyes and mouth, iBUG
    landmark vertices), trained for two epochs: the shape matters here, not the fit."""
    import sdfm.model
    import sdfm.synth
    from addon_helpers import one_torch_thread
    from addon_models import TINY_CONFIG

    out = tmp_path_factory.mktemp("template_model")
    data = sdfm.synth.generate(out, subjects=4, vertices=1500, texture_size=0, dynamic_subjects=0, frames_per_subject=0)
    with one_torch_thread():
        sdfm.model.train(data.path, out / "head.sdfm", config={**TINY_CONFIG, "epochs": 2})
    return out / "head.sdfm"


@pytest.fixture(scope="module")
def varied(template_model, tmp_path_factory):
    """Two identities × (neutral, jaw_open) × 2 views with pose, camera and light drawn, EXR passes."""
    out = tmp_path_factory.mktemp("ground_truth")
    _render(template_model, out, "--identities", "2", "--expressions", "neutral,jaw_open", "--views", "2",
            "--vary", "all", "--variety-seed", "3", "--exr")
    return out, [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]


def _depth(out, side):
    import exr_files

    planes, _ = exr_files.read(out / side["exr"])
    return planes, next(planes[n] for n in planes if n.endswith("Depth.Z"))


def test_masks_are_class_ids_aligned_with_the_render(varied):
    import ground_truth

    out, sides = varied
    assert len(sides) == 8
    classes_seen = set()
    for side in sides:
        assert side["classes"] == list(ground_truth.CLASSES) and side["classes"][0] == "background"
        mask = ground_truth.read_gray_png(out / side["mask"])
        assert mask.dtype == np.uint8 and mask.shape == (SIZE, SIZE)
        assert set(np.unique(mask)) <= set(range(len(ground_truth.CLASSES)))
        assert {0, ground_truth.CLASS_ID["skin"]} <= set(np.unique(mask))
        # Background in the mask is where the render saw nothing (the depth pass's "infinitely far"),
        # away from the silhouette (the depth pass takes a jittered sample, the mask the centre) and
        # but for the caps over the head's cut-open eyes and mouth, which the render sees through.
        _, depth = _depth(out, side)
        face = mask > 0
        calm = np.ones_like(face)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                calm &= np.roll(np.roll(face, dy, 0), dx, 1) == face
        assert calm.mean() > 0.5
        capped = np.isin(mask, [ground_truth.CLASS_ID[c] for c in ("right_eye", "left_eye", "mouth_interior")])
        np.testing.assert_array_equal(face[calm & ~capped], (depth < 1e3)[calm & ~capped])
        classes_seen.update(np.unique(mask).tolist())
    assert classes_seen == set(range(len(ground_truth.CLASSES)))  # the head has every class, the open mouth too


def test_visible_landmarks_lie_in_their_class_and_hidden_ones_behind_the_surface(varied):
    import ground_truth

    out, sides = varied
    seen_total = hidden_total = 0
    for side in sides:
        lm = side["landmarks"]
        assert lm["names"][68:] == ["right_pupil", "left_pupil"] and len(lm["image"]) == 70
        assert lm["classes"] == list(ground_truth.LANDMARK_CLASSES)
        np.testing.assert_allclose(side["landmarks_2d"], np.array(lm["image"])[:68])
        mask = ground_truth.read_gray_png(out / side["mask"])
        _, depth = _depth(out, side)
        cam = np.array(lm["camera"])
        # Camera and world coordinates agree with the recorded camera, and project to the image points.
        world = np.array(lm["world"])
        np.testing.assert_allclose(ground_truth.to_camera(side["camera"], world), cam, atol=1e-9)
        k = side["camera"]["intrinsics"]
        np.testing.assert_allclose(np.array(lm["image"]), np.stack([k["cx"] + k["fx"] * cam[:, 0] / -cam[:, 2],
                                                                     k["cy"] - k["fy"] * cam[:, 1] / -cam[:, 2]], 1), atol=1e-6)
        size = side["scene"]["head_size"]
        for (x, y), seen, inside, name, z in zip(lm["image"], lm["visible"], lm["in_image"], lm["classes"], cam[:, 2]):
            if not inside:
                continue
            # Within 2 pixels: at 64² this head's lips are about a pixel thick, between pixel centres.
            xi, yi = int(np.floor(x)), int(np.floor(y))
            around = mask[max(yi - 2, 0):yi + 3, max(xi - 2, 0):xi + 3]
            if seen and (around == 0).any():  # on the silhouette: the pixel centres may all miss the face
                assert (around > 0).any(), f"{side['image']}: {name} landmark at {x:.1f},{y:.1f} sees no face"
            elif seen:
                seen_total += 1
                assert ground_truth.CLASS_ID[name] in around, f"{side['image']}: {name} landmark at {x:.1f},{y:.1f} sees {around}"
            else:
                hidden_total += 1
                # Something of the face is nearer than the landmark along its ray.
                assert depth[max(yi - 2, 0):yi + 3, max(xi - 2, 0):xi + 3].min() < -z - 0.005 * size
    assert seen_total > 8 * 70 * 0.4 and hidden_total > 0  # the poses turn some landmarks away


def test_head_pose_gaze_and_albedo_pass(varied):
    out, sides = varied
    for side in sides:
        pose = side["head_pose"]
        r = np.array(pose["rotation"])
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-5)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-5)
        # The drawn head rotation is the camera-space yaw, pitch and roll (the camera looks at it).
        np.testing.assert_allclose(pose["yaw_pitch_roll_degrees"], side["scene"]["head_rotation_degrees"], atol=1e-3)
        # The head's origin is in front of the camera at about the drawn distance.
        assert -pose["translation"][2] == pytest.approx(side["scene"]["camera_distance"], rel=0.5)
        for eye in ("right_eye", "left_eye"):
            g = side["gaze"][eye]
            np.testing.assert_allclose(g["direction_camera"], r @ [0, 0, 1], atol=1e-6)
            assert np.linalg.norm(g["direction_world"]) == pytest.approx(1.0)
        pupils = np.array(side["landmarks"]["world"])[68:]
        np.testing.assert_allclose([side["gaze"]["right_eye"]["origin_world"], side["gaze"]["left_eye"]["origin_world"]], pupils)
        planes, depth = _depth(out, side)
        albedo = np.stack([planes[next(n for n in planes if n.endswith((f"Diffuse Color.{c}", f"DiffCol.{c}")))]
                           for c in "RGB"], -1)
        assert albedo[depth < 1e3].mean() > 0.05 and albedo[depth > 1e3].max() == 0.0
    drawn = {tuple(s["scene"]["head_rotation_degrees"]) for s in sides}
    assert len(drawn) == len(sides)  # every image its own draw
    assert {s["scene"]["lighting"]["kind"] for s in sides} <= {"rig", "sky"}


def test_an_image_renders_again_from_its_sidecar_alone(varied, tmp_path):
    import bpy

    import ground_truth
    import render_batch

    out, sides = varied
    side = sides[3]
    render_batch.main(["--from-sidecar", str(out / side["image"].replace(".png", ".json")), "--out", str(tmp_path)])
    again = json.loads((tmp_path / side["image"].replace(".png", ".json")).read_text())
    assert again == side
    np.testing.assert_array_equal(ground_truth.read_gray_png(tmp_path / side["mask"]), ground_truth.read_gray_png(out / side["mask"]))

    def pixels(path):
        img = bpy.data.images.load(str(path), check_existing=False)
        px = np.array(img.pixels[:])
        bpy.data.images.remove(img)
        return px

    assert np.abs(pixels(tmp_path / side["image"]) - pixels(out / side["image"])).max() < 2 / 255


def test_triangle_classes_on_the_built_in_template():
    """The labels from the landmark contours on the synth template (the head the built-in
    database is made of): every class there, in sensible proportions and places."""
    import ground_truth
    from sdfm import synth

    t = synth.template(3000)
    model = SimpleNamespace(triangles=t["triangles"], uvs=t["uvs"], triangle_uvs=t["triangles"],
                            landmark_vertices=t["landmark_vertices"], landmark_layout="ibug68")
    labels = ground_truth.triangle_classes(model)
    share = {name: float((labels == k).mean()) for k, name in enumerate(ground_truth.CLASSES)}
    assert share["background"] == 0 and share["skin"] > 0.4
    for name in ("nose", "right_eye", "left_eye", "right_brow", "left_brow", "upper_lip", "lower_lip"):
        assert 0 < share[name] < 0.1, (name, share)
    assert 0.1 < share["neck"] < 0.4  # the template runs down the neck
    # The cut-open mouth has no triangles inside its inner contour (the mask's caps cover it).
    assert share["mouth_interior"] < 0.01
    centroid = t["vertices"][t["triangles"]].mean(1)
    y = {name: np.median(centroid[labels == k, 1]) for k, name in enumerate(ground_truth.CLASSES) if share[name] > 0}
    assert y["neck"] < y["lower_lip"] < y["upper_lip"] < y["nose"] < y["right_eye"] < y["right_brow"]
    x = {name: np.median(centroid[labels == ground_truth.CLASS_ID[name], 0]) for name in ("right_eye", "left_eye")}
    assert x["right_eye"] < 0 < x["left_eye"]  # the subject's right is at −x (canonical space)
