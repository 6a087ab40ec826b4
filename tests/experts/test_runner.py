"""Expert runs end to end on a tiny MAPPO config: resume is exact, load_policy opens the run,
collect writes demonstrations whose recorded return matches a fresh evaluation."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

from envs import make
from mafis_jax import checkpoint, load_policy
from mafis_jax.data import load_demonstrations_with_meta
from mafis_jax.experts.cli import collect
from mafis_jax.experts.core import Learner, PPOConfig
from mafis_jax.experts.runner import ENV_STATE_DIR, make_expert, train_expert
from mafis_jax.rollout import rollout

ENV_ID = "mpe/simple_spread"
CFG = PPOConfig(num_envs=8, num_steps=25, total_timesteps=8 * 25 * 4, chunk_updates=2, update_epochs=2,
                num_minibatches=2, hidden=(16, 16))


def _train(run_dir, **kw):
    return train_expert(run_dir, env_id=ENV_ID, env_options={}, algo_name="mappo", cfg=CFG, seed=0,
                        num_seeds=2, eval_episodes=8, log=lambda *_: None, **kw)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("expert")
    result = _train(d)
    assert result is not None and result["updates"] == 4
    return d


def _state(d):
    """The run's shipped checkpoint: the Learner stacked over seeds."""
    env = make(ENV_ID)
    algo = make_expert("mappo", CFG, env)
    keys = jax.random.split(jax.random.key(0), 2)
    return checkpoint.restore_checkpoint(d, jax.eval_shape(jax.vmap(algo.init), keys).learner)


def _assert_same(a, b):
    jax.tree.map(lambda x, y: np.testing.assert_array_equal(np.asarray(x), np.asarray(y)), a, b)


def test_resume_is_exact(tmp_path, run_dir):
    d = tmp_path / "resumed"
    assert _train(d, max_chunks=1) is None
    assert checkpoint.latest_step(d) == 2
    result = _train(d)
    assert result["updates"] == 4
    a, b = _state(run_dir), _state(d)
    _assert_same(a.actor, b.actor)
    _assert_same(a.critic, b.critic)
    assert json.loads((d / "eval.json").read_text())["eval"] == json.loads((run_dir / "eval.json").read_text())["eval"]


def test_shipped_checkpoint_holds_only_the_learner(run_dir):
    raw = checkpoint.restore_checkpoint(run_dir, None)  # the saved tree, as stored
    assert set(raw) == {f.name for f in dataclasses.fields(Learner)}, set(raw)
    assert checkpoint.latest_step(run_dir / ENV_STATE_DIR) == checkpoint.latest_step(run_dir)


def test_resume_without_env_state_re_resets_deterministically(tmp_path, run_dir):
    """No env checkpoint: the learner resumes, the envs restart from resume_key(learner); the
    same interrupted run resumed twice gives the same result, and it differs from the exact
    resume (the episodes in flight were dropped)."""
    first = tmp_path / "first"
    assert _train(first, max_chunks=1, env_checkpoint=False) is None
    assert checkpoint.latest_step(first / ENV_STATE_DIR) is None
    second = tmp_path / "second"
    shutil.copytree(first, second)
    logs = []
    for d in (first, second):
        assert train_expert(d, env_id=ENV_ID, env_options={}, algo_name="mappo", cfg=CFG, seed=0, num_seeds=2,
                            eval_episodes=8, log=logs.append, env_checkpoint=False)["updates"] == 4
    assert any("not bitwise" in line for line in logs), logs
    a, b, exact = _state(first), _state(second), _state(run_dir)
    _assert_same(a.actor, b.actor)
    assert not np.array_equal(np.asarray(jax.tree.leaves(a.actor)[0]), np.asarray(jax.tree.leaves(exact.actor)[0]))


def test_existing_run_with_other_settings_refuses(run_dir):
    with pytest.raises(ValueError, match="run"):
        train_expert(run_dir, env_id=ENV_ID, env_options={}, algo_name="mappo", cfg=CFG, seed=1,
                     num_seeds=2, eval_episodes=8, log=lambda *_: None)


def test_load_policy_and_eval_json(run_dir):
    policy = load_policy(run_dir)
    assert policy.env_id == ENV_ID
    result = json.loads((run_dir / "eval.json").read_text())
    env = make(ENV_ID)
    _, stats = rollout(env, policy.step_fn, policy.init_carry_fn, policy.params, jax.random.key(10_000), 8, record=False)
    np.testing.assert_allclose(float(np.mean(stats.returns)), result["eval"]["return_mean"], rtol=1e-5)
    assert result["policy_seed"] == int(np.argmax([e["return_mean"] for e in result["eval_per_seed"]]))
    # host-side act: int actions in range for one env
    _, ts = env.reset(jax.random.key(0))
    a = np.asarray(policy.act(jax.random.key(1), ts.obs, ts.avail_actions))
    assert a.shape == (3,) and a.dtype == np.int32 and (0 <= a).all() and (a < 5).all()


def test_collect_meta_matches_fresh_rollout(tmp_path, run_dir):
    out = tmp_path / "demos.h5"
    meta = collect(run_dir, 6, out, seed=3)
    env = make(ENV_ID)
    demos, meta2 = load_demonstrations_with_meta(out, env)
    assert meta2 == {**meta, "num_episodes": 6, "max_steps": 25}
    assert demos.num_episodes == 6 and demos.max_steps == 25 and demos.truncated[:, -1].all()
    np.testing.assert_allclose(demos.returns().mean(), meta["expert_return_mean"], rtol=1e-5)
    np.testing.assert_allclose(demos.returns(24).mean(), meta["expert_return_24_mean"], rtol=1e-5)
    for k in ("env_id", "expert", "expert_step", "seed", "package_version", "obs_mode", "env_version"):
        assert k in meta2
    # same seed, same file contents
    out2 = tmp_path / "again.h5"
    collect(run_dir, 6, out2, seed=3)
    demos2, _ = load_demonstrations_with_meta(out2, env)
    np.testing.assert_array_equal(demos.obs, demos2.obs)
