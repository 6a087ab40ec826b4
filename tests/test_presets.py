"""mafis_jax.presets: the repo's preset files and the installed-package fallback agree."""

import pytest

from mafis_jax import presets


@pytest.mark.parametrize("env_id", ["mpe/simple_spread", "mamujoco/ant_2x4"])
def test_fallback_equals_preset_file(env_id, tmp_path, monkeypatch):
    from_file = presets.load_preset(env_id)
    assert (presets.PRESET_DIR / f"{presets.task_name(env_id)}.py").is_file()
    monkeypatch.setattr(presets, "PRESET_DIR", tmp_path)  # as in a non-editable install
    assert presets.load_preset(env_id) == from_file


def test_unknown_task_lists_presets(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="no preset for task 'mpe/nope'.*mpe_simple_spread"):
        presets.load_preset("mpe/nope")
    monkeypatch.setattr(presets, "PRESET_DIR", tmp_path)
    with pytest.raises(ValueError, match="mamujoco_ant_2x4"):
        presets.load_preset("mpe/nope")


def test_preset_file_without_preset_is_an_error(tmp_path, monkeypatch):
    (tmp_path / "mpe_simple_spread.py").write_text("X = 1\n")
    monkeypatch.setattr(presets, "PRESET_DIR", tmp_path)
    with pytest.raises(ValueError, match="must define PRESET"):
        presets.load_preset("mpe/simple_spread")


def test_make_algo_unknown_method():
    with pytest.raises(ValueError, match="unknown method 'gail'"):
        presets.make_algo("gail", None, None)
