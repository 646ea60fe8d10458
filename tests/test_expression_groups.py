"""The sliders' groups (addon/core/expression_groups.py), without Blender: the module imports no
bpy, so it is loaded from its file (importing the add-on package would import bpy)."""

import importlib.util
from pathlib import Path

import pytest

from test_addon_habits import ARKIT

MODULE = Path(__file__).resolve().parent.parent / "addon" / "core" / "expression_groups.py"


@pytest.fixture(scope="module")
def groups():
    spec = importlib.util.spec_from_file_location("sdfm_expression_groups", MODULE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def ict_spelling(name):
    """ARKit's name as ICT-FaceKit (the built-in head) spells it: sides as _L/_R."""
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        if name.endswith(side):
            return name[: -len(side)] + suffix
    return name


def test_arkit_and_ict_names_all_have_a_group(groups):
    ict_extra = ["PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R", "browInnerUp_L", "cheekPuff_R"]
    names = ARKIT + [ict_spelling(n) for n in ARKIT] + ict_extra
    assert [n for n in names if groups.group_of(n) == groups.OTHER] == []
    expected = {"browInnerUp": "Brows", "browDown_L": "Brows", "eyeBlink_L": "Eyes", "eyeLookInRight": "Eyes",
                "PupilDilate_R": "Eyes", "cheekPuff": "Cheeks", "cheekSquint_L": "Cheeks", "cheekRaiser_R": "Cheeks",
                "noseSneer_L": "Nose", "jawOpen": "Jaw", "jawLeft": "Jaw", "mouthSmile_L": "Mouth",
                "mouthClose": "Mouth", "mouthRollLower": "Mouth", "tongueOut": "Tongue", "EyeBlinkLeft": "Eyes"}
    assert {n: groups.group_of(n) for n in expected} == expected


def test_the_procedural_databases_names_fit_by_their_words(groups):
    import sdfm.synth

    got = {n: groups.group_of(n) for n in sdfm.synth.EXPRESSIONS}
    assert len(got) == 23 and groups.OTHER not in got.values(), got
    for name, group in {"smile": "Mouth", "pucker": "Mouth", "lips_press": "Mouth", "lip_upper_raise": "Mouth",
                        "eye_blink": "Eyes", "eye_squint": "Eyes", "cheek_suck": "Cheeks", "brow_inner_up": "Brows",
                        "nose_wrinkle": "Nose", "jaw_right": "Jaw", "mouth_left": "Mouth"}.items():
        assert got[name] == group, name


def test_grouped_keeps_the_panel_order_and_the_models_order_and_puts_the_rest_in_other(groups):
    names = ["expr00", "tongueOut", "smile", "jawOpen", "blink", "mouthClose", "browInnerUp", "expr01"]
    assert groups.grouped(names) == [("Brows", [6]), ("Eyes", [4]), ("Jaw", [3]), ("Mouth", [2, 5]),
                                     ("Tongue", [1]), ("Other", [0, 7])]
    assert groups.grouped([]) == []
    assert groups.ORDER[-1] == groups.OTHER and len(groups.ORDER) == 8
