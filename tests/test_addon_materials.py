"""The head's parts: a model trained on a dataset whose source records parts keeps them (Python,
`sdfm model info`), and its face in Blender gets a physically based material per kind of part,
each polygon its part's, rendered in Cycles and EEVEE, in the add-on and in render_batch.py.

The model with parts is a 14² grid face whose triangles are cut into ICT's part names
(addon_models.grid_parts): training on the 26,719-vertex ICT head would take minutes here."""

import sys
from pathlib import Path

import numpy as np
import pytest

from addon_helpers import add_face, one_torch_thread
from addon_models import GRID_PART_NAMES, TINY_CONFIG, grid_parts, write_dataset
from conftest import run_sdfm

ROOT = Path(__file__).resolve().parent.parent
N = 14


@pytest.fixture(scope="module")
def parted_model(tmp_path_factory):
    import sdfm.model

    out = tmp_path_factory.mktemp("parted")
    path = out / "parted.sdfm"
    data = write_dataset(out / "parted.sdfmdata", subjects=4, n=N, parts=grid_parts(N))
    with one_torch_thread():
        sdfm.model.train(data, path, config={**TINY_CONFIG, "epochs": 1})
    return path


def test_a_model_keeps_its_datasets_parts_and_one_without_has_one_skin_part(parted_model, face_model_files):
    import sdfm.model

    model = sdfm.model.FaceModel.load(parted_model)
    assert model.parts == grid_parts(N)
    plain = sdfm.model.FaceModel.load(face_model_files["main"])
    t = len(plain.triangles)
    assert plain.parts == [{"name": "skin", "vertices": [0, plain.vertex_count], "polygons": [0, t], "triangles": [0, t]}]
    info = run_sdfm("model", "info", parted_model)
    assert info.returncode == 0, info.stderr
    assert f"parts ({len(GRID_PART_NAMES)}): face (vertices 0..19, triangles 0..33)" in info.stdout
    assert "parts: none recorded (one skin part" in run_sdfm("model", "info", face_model_files["main"]).stdout


def _bsdf(material):
    return next(n for n in material.node_tree.nodes if n.type == 'BSDF_PRINCIPLED')


def _material_indices(mesh):
    index = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", index)
    return index


def test_a_face_with_parts_gets_a_material_per_kind_and_each_polygon_its_parts(addon, parted_model, face_model_files):
    import bpy

    from addon.core import face as face_core
    from addon.core import materials, texture

    obj = add_face(bpy, str(parted_model))
    kinds = [m["sdfm_part_kind"] for m in obj.data.materials]
    assert kinds == list(materials.KINDS)  # the grid's parts have one of each kind
    index = _material_indices(obj.data)
    for part in grid_parts(N):
        start, end = part["triangles"]
        assert (index[start:end] == kinds.index(materials.kind_of(part["name"]))).all(), part["name"]
    by_kind = dict(zip(kinds, obj.data.materials))

    skin = _bsdf(by_kind["skin"])
    assert skin.subsurface_method in ("RANDOM_WALK_SKIN", "RANDOM_WALK")
    assert skin.inputs["Subsurface Weight"].default_value == 1.0
    assert tuple(skin.inputs["Subsurface Radius"].default_value)[0] > tuple(skin.inputs["Subsurface Radius"].default_value)[2]
    albedo = texture.node(obj)  # the node texture.py writes is the skin's, feeding its base colour
    assert albedo.id_data == by_kind["skin"].node_tree and skin.inputs["Base Color"].links[0].from_node == albedo
    eye = _bsdf(by_kind["eye"])
    assert eye.inputs["Coat IOR"].default_value == pytest.approx(materials.CORNEA_IOR)
    assert eye.inputs["Coat Weight"].default_value == 1.0 and eye.inputs["Base Color"].is_linked
    assert materials.set_iris_colour(obj, (0.1, 0.3, 0.5))
    assert tuple(by_kind["eye"].node_tree.nodes[materials.IRIS_NODE].outputs[0].default_value)[:3] == pytest.approx((0.1, 0.3, 0.5))
    for kind in ("tear_film", "eye_occlusion", "eyelashes"):  # see-through: alpha, dithered in EEVEE
        mat = by_kind[kind]
        assert _bsdf(mat).inputs["Alpha"].is_linked or _bsdf(mat).inputs["Alpha"].default_value < 0.5, kind
        assert mat.surface_render_method == 'DITHERED', kind
    assert _bsdf(by_kind["teeth"]).inputs["Subsurface Weight"].default_value > 0.0
    assert max(tuple(_bsdf(by_kind["mouth"]).inputs["Base Color"].default_value)[:3]) < 0.1
    assert min(tuple(_bsdf(by_kind["teeth"]).inputs["Base Color"].default_value)[:3]) > 0.6

    # Rebuilding the mesh keeps the parts' materials on their polygons.
    face_core.rebuild_mesh(obj)
    assert (_material_indices(obj.data) == index).all() and len(obj.data.materials) == len(kinds)

    # A model without parts keeps its one material.
    plain = add_face(bpy, face_model_files["main"])
    assert len(plain.data.materials) == 1 and texture.node(plain) is not None
    assert not _material_indices(plain.data).any()


def test_bad_part_ranges_are_refused_naming_the_part():
    sys.path.insert(0, str(ROOT))
    from addon.core import materials

    kinds, index = materials.slot_layout([{"name": "teeth", "triangles": [2, 4]}, {"name": "strange", "triangles": [4, 5]}], 6)
    assert kinds == ["skin", "teeth"] and index.tolist() == [0, 0, 1, 1, 0, 0]
    with pytest.raises(ValueError, match=r"part 'teeth': triangles \[2, 9\)"):
        materials.slot_layout([{"name": "teeth", "triangles": [2, 9]}], 6)


def _scene_for(bpy, engine, tmp_path):
    """test_addon_render's camera, light and tiny Cycles settings, in `engine`."""
    from test_addon_render import _render_setup

    from addon.core import blender_compat

    scene = _render_setup(bpy, tmp_path)
    blender_compat.set_engine(scene, engine)
    scene.eevee.taa_render_samples = 1
    scene.render.filepath = str(tmp_path / f"{engine.lower()}.png")
    return scene


# EEVEE renders through software OpenGL (Mesa's llvmpipe, its own LLVM); a later import of
# triton (torch.optim's Adam imports torch._dynamo, which imports it: tests/test_bench.py) in the
# same process then segfaults. So the EEVEE frame renders in a pytest of its own.
ISOLATED = "SDFM_TEST_ISOLATED_RENDER"


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_a_face_with_parts_renders_a_frame(addon, parted_model, engine, tmp_path):
    import os
    import subprocess
    import sys

    if engine == "EEVEE" and not os.environ.get(ISOLATED):
        node = f"{__file__}::test_a_face_with_parts_renders_a_frame[EEVEE]"
        r = subprocess.run([sys.executable, "-m", "pytest", node, "-q", "-p", "no:cacheprovider"],
                           env={**os.environ, ISOLATED: "1"}, capture_output=True, text=True, timeout=1200)
        assert r.returncode == 0 and "1 passed" in r.stdout, (r.stdout[-3000:], r.stderr[-2000:])
        return
    import bpy

    add_face(bpy, str(parted_model))
    scene = _scene_for(bpy, engine, tmp_path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(scene.render.filepath)
    side = scene.render.resolution_x
    pixels = np.array(image.pixels[:]).reshape(side, side, 4)[..., :3]
    assert np.isfinite(pixels).all() and pixels.std() > 0.01  # the face, lit, against the background


def test_render_batch_gives_its_faces_the_parts_materials(parted_model, tmp_path):
    import bpy

    sys.path.insert(0, str(ROOT / "blender_scripts"))
    import render_batch

    from addon.core import materials

    done = render_batch.main(["--model", str(parted_model), "--out", str(tmp_path), "--identities", "1",
                              "--expressions", "neutral", "--resolution", "32", "--samples", "1", "--no-mask"])
    assert done["rendered"] == 1 and (tmp_path / "id0000_neutral.png").exists()
    face = bpy.data.objects["id0"]  # the last identity's face stays in the scene
    assert [m["sdfm_part_kind"] for m in face.data.materials] == list(materials.KINDS)


def test_the_masks_label_eye_and_mouth_parts_by_part():
    import types

    sys.path.insert(0, str(ROOT / "blender_scripts"))
    import ground_truth

    assert [ground_truth.part_class(n) for n in ("eyeball_left", "eyelashes_right", "eye_socket_left", "teeth",
                                                  "gums_and_tongue", "mouth_socket", "face", "head_and_neck")] == \
        ["left_eye", "right_eye", "left_eye", "mouth_interior", "mouth_interior", "mouth_interior", None, None]
    t = 2 * (N - 1) ** 2
    model = types.SimpleNamespace(triangles=np.zeros((t, 3), np.int32), uvs=np.zeros((0, 2), np.float32),
                                  triangle_uvs=np.zeros((0, 3), np.int32), landmark_vertices=None,
                                  landmark_layout=None, parts=grid_parts(N))
    labels = ground_truth.triangle_classes(model)
    for part in grid_parts(N):
        start, end = part["triangles"]
        want = ground_truth.part_class(part["name"]) or "skin"
        assert (labels[start:end] == ground_truth.CLASS_ID[want]).all(), part["name"]
