"""A Live Link Face capture drives a face whose model has ARKit's names (in ICT-FaceKit's
spelling, as the built-in head's models carry them) with no name map (issue 34, item 3)."""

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
