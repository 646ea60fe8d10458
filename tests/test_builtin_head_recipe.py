"""The built-in head's recipe (scripts/builtin_head.py): its cache key follows the recipe's
settings, the sdfm version and the ICT asset; the cache is written by one rename, so a reader
never sees half a build; a bad recipe is refused naming the file, the key and the value."""

from pathlib import Path

import pytest

from conftest import script_module


@pytest.fixture(scope="module")
def recipe():
    return script_module("builtin_head")


def test_the_committed_recipe_has_both_scales_with_fixed_seeds(recipe):
    for scale in recipe.SCALES:
        settings = recipe.load_recipe(recipe.RECIPE, scale)
        assert all("seed" in settings[step] for step in recipe.STEPS)
        assert settings["train"]["contact_weight"] == 0.0  # docs/builtin-head.md says why


def test_the_key_changes_with_the_settings_the_version_the_asset_and_the_contents_and_only_then(recipe):
    settings = recipe.load_recipe(recipe.RECIPE, "smoke")
    key = recipe.cache_key("smoke", settings, "sdfm 0.1.0", "ab" * 32)
    assert key.startswith("smoke-")
    assert recipe.cache_key("smoke", {**settings}, "sdfm 0.1.0", "ab" * 32) == key  # unchanged: no retraining
    changed = {**settings, "train": {**settings["train"], "epochs": 2}}
    others = {recipe.cache_key("smoke", changed, "sdfm 0.1.0", "ab" * 32),
              recipe.cache_key("smoke", settings, "sdfm 0.2.0", "ab" * 32),
              recipe.cache_key("smoke", settings, "sdfm 0.1.0", "cd" * 32),
              recipe.cache_key("full", settings, "sdfm 0.1.0", "ab" * 32),
              recipe.cache_key("smoke", settings, "sdfm 0.1.0", "ab" * 32, truth="ef" * 32),
              recipe.cache_key("smoke", settings, "sdfm 0.1.0", "ab" * 32, contents=recipe.HEAD_CONTENTS + 1)}
    assert key not in others and len(others) == 6


def test_the_cache_follows_sdfm_cache_dir_then_xdg(recipe, monkeypatch, tmp_path):
    monkeypatch.setenv("SDFM_CACHE_DIR", str(tmp_path / "mine"))
    assert recipe.cache_root() == tmp_path / "mine" / "builtin-head"
    monkeypatch.delenv("SDFM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert recipe.cache_root() == tmp_path / "xdg" / "sdfm" / "builtin-head"


def _built(folder):
    folder.mkdir()
    (folder / "builtin-head.sdfm").write_bytes(b"model")
    (folder / "builtin-head.sr.safetensors").write_bytes(b"companion")
    return folder


def test_a_build_appears_in_one_rename_or_not_at_all(recipe, tmp_path):
    root = tmp_path / "cache"
    half = tmp_path / "half"
    half.mkdir()
    (half / "builtin-head.sdfm").write_bytes(b"model without its companion")
    with pytest.raises(FileNotFoundError, match="builtin-head.sr.safetensors"):
        recipe.publish(half, "smoke-0", root)
    assert recipe.cached_model("smoke-0", root) is None and not (root / "smoke-0").exists()
    path = recipe.publish(_built(tmp_path / "b1"), "smoke-0", root)
    assert path == root / "smoke-0" / "builtin-head.sdfm" and recipe.cached_model("smoke-0", root) == path
    assert not (tmp_path / "b1").exists()  # moved, not copied
    # A second build of the same key (another process) leaves the first in place.
    second = _built(tmp_path / "b2")
    (second / "builtin-head.sdfm").write_bytes(b"other")
    assert recipe.publish(second, "smoke-0", root) == path
    assert path.read_bytes() == b"model" and not second.exists()


def test_a_bad_recipe_is_refused_naming_the_file_the_key_and_the_value(recipe, tmp_path):
    bad = tmp_path / "recipe.toml"
    bad.write_text("[full.synth]\nseed = 1\nvertices = 3000\n[full.train]\nseed = 0\n[full.albedo]\nseed = 0\n")
    with pytest.raises(recipe.RecipeError, match=r"recipe.toml: \[full.synth\] key 'vertices' = 3000"):
        recipe.load_recipe(bad, "full")
    bad.write_text("[full.synth]\nseed = 1\n[full.train]\nepochs = 1\n[full.albedo]\nseed = 0\n")
    with pytest.raises(recipe.RecipeError, match=r"\[full.train\] has no seed"):
        recipe.load_recipe(bad, "full")
    with pytest.raises(recipe.RecipeError, match=r"no \[smoke\] scale"):
        recipe.load_recipe(bad, "smoke")


def test_keep_work_keeps_the_runs_database_and_refuses_a_folder_that_exists(recipe, monkeypatch, tmp_path):
    from conftest import SDFM_BIN

    monkeypatch.setenv("SDFM_CACHE_DIR", str(tmp_path / "cache"))

    def build(sdfm, settings, work, out_dir):  # the four commands' files, without running them
        (Path(work) / "db").mkdir()
        (Path(work) / "db" / "dataset.sdfmdata").write_bytes(b"database")
        (Path(out_dir) / "builtin-head.sdfm").write_bytes(b"model")
        (Path(out_dir) / "builtin-head.sr.safetensors").write_bytes(b"companion")

    monkeypatch.setattr(recipe, "build", build)
    work = tmp_path / "work"
    path = recipe.ensure("smoke", sdfm=SDFM_BIN, keep_work=work)
    assert path.read_bytes() == b"model" and (work / "db" / "dataset.sdfmdata").is_file()
    with pytest.raises(FileExistsError):
        recipe.ensure("smoke", sdfm=SDFM_BIN, force=True, keep_work=work)
