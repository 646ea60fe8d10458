"""A Live Link Face capture drives a face whose model has ARKit's names (in ICT-FaceKit's
spelling, as the built-in head's models carry them) with no name map (issue 34, item 3): keyed in
headless Blender onto a small model trained with such names, and read onto the 57 expression
names of a database on the built-in head (no trained head ships yet), whose sliders all group."""

import numpy as np
import pytest

from addon_helpers import add_face
from test_addon_habits import write_live_link_face_csv


@pytest.fixture(scope="module")
def ict_named_model(tmp_path_factory):
    from addon_models import train_ict_named

    return str(train_ict_named(tmp_path_factory.mktemp("ict_named")))


def test_live_link_face_drives_an_arkit_named_model_with_no_map(addon, ict_named_model, tmp_path):
    import bpy

    from addon.core import state

    obj = add_face(bpy, ict_named_model)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start = 1
    capture = write_live_link_face_csv(tmp_path / "MySlate_2_iPhone.csv")  # jawOpen 0 → 1, mouthSmileLeft 0.5
    assert bpy.ops.sdfm.import_arkit(filepath=str(capture)) == {'FINISHED'}
    ignored = [w for w in state.reports.warnings if "columns ignored" in w]
    assert len(ignored) == 1, state.reports.warnings
    # Named once: the shapes the model lacks (tongueOut, cheekPuff, …), not those it has.
    assert "tongueOut" in ignored[0] and "cheekPuff" in ignored[0] and "HeadYaw" in ignored[0]
    assert not any(f"{n}," in ignored[0] or ignored[0].endswith(n + ")") for n in ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "browInnerUp"))
    w = obj.sdfm.weights
    for frame, jaw in ((1, 0.0), (13, 0.5), (25, 1.0)):
        scene.frame_set(frame)
        assert w["jawOpen"].value == pytest.approx(jaw, abs=1e-3)
        assert w["mouthSmile_L"].value == pytest.approx(0.5, abs=1e-4)
    # browInnerUp (one ARKit column) keys both of ICT's sides; PupilDilate_L (not ARKit) is left alone.
    assert all(obj.animation_data.action is not None and w[n].value == pytest.approx(0.0) for n in ("browInnerUp_L", "browInnerUp_R"))
    from addon.core import animation
    keyed = set(animation.weight_curves(obj))
    assert keyed == {"jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_L", "browInnerUp_R"}, keyed


@pytest.fixture(scope="module")
def built_in_head_expressions(tmp_path_factory):
    """The expression names of a one-subject database on the built-in ICT head (its 57)."""
    import sdfm.dataset
    import sdfm.synth

    out = tmp_path_factory.mktemp("ict_head")
    sdfm.synth.generate(out, subjects=1, texture_size=0, dynamic_subjects=0, head="ict")
    return list(sdfm.dataset.info(out / "dataset.sdfmdata").expressions)


def test_live_link_face_reaches_every_arkit_shape_the_built_in_head_has(built_in_head_expressions, tmp_path):
    import sdfm.apps

    names = built_in_head_expressions
    assert len(names) == 57
    capture = write_live_link_face_csv(tmp_path / "take.csv", seconds=0.1)
    p = sdfm.apps.read_arkit(capture, names, fps=60.0)
    # 51 of ARKit's 52 shapes reach the head (browInnerUp and cheekPuff each both sides): 53
    # expressions, all of ICT's ARKit shapes; tongueOut, which ICT lacks, is named once.
    assert len(p["expressions"]) == 53 and set(p["expressions"]) == set(names) - {"PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R"}
    [warning] = p["warnings"]
    assert "no expression of the model (add them to a name map): tongueOut" in warning, warning
    jaw, smile = p["expressions"].index("jawOpen"), p["expressions"].index("mouthSmile_L")
    np.testing.assert_allclose(np.asarray(p["weights"])[:, smile], 0.5, atol=1e-6)
    assert np.asarray(p["weights"])[-1, jaw] == pytest.approx(1.0)


def test_the_built_in_heads_sliders_all_have_a_group(addon, built_in_head_expressions):
    from addon.core import expression_groups

    groups = dict(expression_groups.grouped(built_in_head_expressions))
    assert "Other" not in groups and sum(map(len, groups.values())) == 57
    assert {g: len(m) for g, m in groups.items()} == {"Brows": 6, "Eyes": 16, "Cheeks": 6, "Nose": 2, "Jaw": 4, "Mouth": 23}
