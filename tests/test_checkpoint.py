"""Run-directory files: orbax checkpoints (atomic, typed keys, stacked seeds) and config.json."""

import json

import flax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mafis_jax import checkpoint as ckpt


@flax.struct.dataclass
class _State:
    params: dict
    step: jax.Array
    key: jax.Array


def _state(seed: int) -> _State:
    key = jax.random.key(seed)
    w = jax.random.normal(key, (3, 4))
    return _State(params={"w": w, "b": jnp.arange(4.0)}, step=jnp.asarray(seed), key=key)


def test_save_restore_roundtrip_with_typed_keys(tmp_path):
    state = _state(7)
    assert ckpt.latest_step(tmp_path) is None
    ckpt.save_checkpoint(tmp_path, 10, state)
    ckpt.save_checkpoint(tmp_path, 20, _state(8))
    assert ckpt.all_steps(tmp_path) == [10, 20]
    assert ckpt.latest_step(tmp_path) == 20
    # concrete target, explicit step
    restored = ckpt.restore_checkpoint(tmp_path, _state(0), step=10)
    assert isinstance(restored, _State)
    np.testing.assert_array_equal(restored.params["w"], state.params["w"])
    assert int(restored.step) == 7
    assert jax.dtypes.issubdtype(restored.key.dtype, jax.dtypes.prng_key)
    np.testing.assert_array_equal(jax.random.key_data(restored.key), jax.random.key_data(state.key))
    # the restored key draws the same numbers
    np.testing.assert_array_equal(
        jax.random.normal(restored.key, (2,)), jax.random.normal(state.key, (2,))
    )
    # abstract target (eval_shape), latest step
    latest = ckpt.restore_checkpoint(tmp_path, jax.eval_shape(lambda: _state(0)))
    assert int(latest.step) == 8


def test_raw_restore_returns_the_saved_tree_quietly(tmp_path, caplog):
    state = _state(3)
    ckpt.save_checkpoint(tmp_path, 5, state)
    with caplog.at_level("WARNING"):
        raw = ckpt.restore_checkpoint(tmp_path, None)
    assert not [r for r in caplog.records if "could not be restored" in r.getMessage()]
    np.testing.assert_array_equal(raw["params"]["w"], state.params["w"])
    np.testing.assert_array_equal(raw["key"], jax.random.key_data(state.key))


def test_restore_errors_name_the_problem(tmp_path):
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint"):
        ckpt.restore_checkpoint(tmp_path, _state(0))
    ckpt.save_checkpoint(tmp_path, 5, _state(1))
    with pytest.raises(ckpt.CheckpointError, match="step 6"):
        ckpt.restore_checkpoint(tmp_path, _state(0), step=6)
    with pytest.raises(ValueError, match="already has a checkpoint at step 5"):
        ckpt.save_checkpoint(tmp_path, 5, _state(1))
    bad = {"other": jnp.zeros(2)}
    with pytest.raises(ValueError):
        ckpt.restore_checkpoint(tmp_path, bad)


def test_incomplete_checkpoint_is_ignored(tmp_path):
    ckpt.save_checkpoint(tmp_path, 1, _state(1))
    # a save interrupted mid-way leaves only orbax's temporary directory behind
    (tmp_path / ckpt.CHECKPOINT_DIR / "2.orbax-checkpoint-tmp-123").mkdir()
    assert ckpt.latest_step(tmp_path) == 1
    assert int(ckpt.restore_checkpoint(tmp_path, _state(0)).step) == 1


def test_max_to_keep(tmp_path):
    for step in range(4):
        ckpt.save_checkpoint(tmp_path, step, _state(step), max_to_keep=2)
    assert ckpt.all_steps(tmp_path) == [2, 3]


def test_config_roundtrip_and_atomicity(tmp_path):
    config = {"algo": "mafis", "run": {"num_seeds": 2}, "spec": {"num_agents": 3}}
    ckpt.write_config(tmp_path, config)
    assert ckpt.read_config(tmp_path) == config
    assert json.loads((tmp_path / "config.json").read_text()) == config
    assert not list(tmp_path.glob(".config.*"))  # no temporary file left behind
    with pytest.raises(ValueError):
        ckpt.write_config(tmp_path, {"x": float("nan")})
    assert ckpt.read_config(tmp_path) == config  # a failed write keeps the old file
    with pytest.raises(ckpt.CheckpointError, match="no config.json"):
        ckpt.read_config(tmp_path / "missing")


def test_restore_params_for_policy_slices_a_seed(tmp_path):
    states = [_state(s) for s in (3, 4)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *states)
    ckpt.write_config(tmp_path, {"algo": "mafis", "run": {"num_seeds": 2}})
    ckpt.save_checkpoint(tmp_path, 100, stacked)
    single = jax.eval_shape(lambda: _state(0))
    for seed in (0, 1):
        got = ckpt.restore_params_for_policy(tmp_path, single, seed=seed)
        np.testing.assert_array_equal(got.params["w"], states[seed].params["w"])
        np.testing.assert_array_equal(
            jax.random.key_data(got.key), jax.random.key_data(states[seed].key)
        )
    raw = ckpt.restore_params_for_policy(tmp_path, None, seed=1)
    np.testing.assert_array_equal(raw["params"]["b"], np.arange(4.0))
    with pytest.raises(ValueError, match="seed 2 out of range"):
        ckpt.restore_params_for_policy(tmp_path, single, seed=2)
