"""blender_scripts/render_batch.py: sidecars, deterministic shards, resume, contact sheet."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _render(model, out, *extra):
    sys.path.insert(0, str(ROOT / "blender_scripts"))
    import render_batch

    render_batch.main(["--model", str(model), "--out", str(out), "--identities", "2", "--expressions", "neutral,one-hot",
                       "--resolution", "48", "--samples", "2", *extra])


def test_shards_sidecars_resume_and_contact_sheet(face_model_files, tmp_path, capsys):
    model = face_model_files["main"]
    import sdfm.model

    expressions = sdfm.model.FaceModel.load(model).expressions
    total = 2 * (1 + len(expressions))
    _render(model, tmp_path, "--shard", "0/2")
    first = sorted(p.name for p in tmp_path.glob("*.json"))
    _render(model, tmp_path, "--shard", "1/2")
    both = sorted(p.name for p in tmp_path.glob("*.json"))
    assert len(first) == total // 2 and len(both) == total and set(first) < set(both)
    for p in tmp_path.glob("*.json"):
        side = json.loads(p.read_text())
        assert (tmp_path / side["image"]).exists()
        assert set(side["blendweights"]) == set(expressions)
        assert len(side["z_id"]) > 0 and side["identity_seed"] in (0, 1)
        cam = side["camera"]
        assert cam["intrinsics"]["width"] == 48 and len(cam["world_to_camera"]) == 4
    assert (tmp_path / "contact_sheet.png").exists()
    capsys.readouterr()
    _render(model, tmp_path, "--shard", "0/2")  # rerun: everything of the shard is done
    assert f"{total // 2} done, 0 to render" in capsys.readouterr().out
    assert not list(tmp_path.glob(".*"))  # no temporaries left behind
