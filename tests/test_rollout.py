"""Rollouts: returns, masks and recorded episodes against a toy env with known answers."""


import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_envs import ToyEnv

from mafis_jax.data import validate_demonstrations
from mafis_jax.rollout import make_rollout, rollout

E = 16


@pytest.fixture(scope="module")
def env():
    return ToyEnv(discrete=True, num_agents=3, num_actions=4, episode_length=6)


@pytest.fixture(scope="module")
def oracle_run(env):
    return rollout(env, env.oracle_step, (), None, jax.random.key(0), E)


def test_oracle_return_equals_length_and_ends(env, oracle_run):
    demos, stats = oracle_run
    demos = validate_demonstrations(demos.to_numpy(), env)
    lengths = np.asarray(stats.lengths)
    # each episode's end is drawn at reset: terminated at `end` if end <= T, else truncated at T.
    end = np.round(demos.global_state[:, 0, 1] * env.episode_length).astype(int)
    np.testing.assert_array_equal(lengths, np.minimum(end, env.episode_length))
    assert (end <= env.episode_length).any() and (end > env.episode_length).any(), "fixture should mix both ends"
    np.testing.assert_allclose(stats.returns, lengths)  # reward 1 per agent per real step
    np.testing.assert_allclose(stats.returns_24, lengths)  # T=6 < 24
    assert stats.wins is None  # the toy env reports no wins
    np.testing.assert_array_equal(demos.lengths, lengths)
    term = demos.terminated.any(axis=1)
    trunc = demos.truncated.any(axis=1)
    np.testing.assert_array_equal(term, end <= env.episode_length)
    np.testing.assert_array_equal(trunc, end > env.episode_length)
    np.testing.assert_allclose(demos.returns(), stats.returns)


def test_recorded_episode_replays_in_env(env, oracle_run):
    """Replaying the recorded actions from the recorded reset reproduces obs, rewards and flags."""
    demos, _ = oracle_run
    demos = demos.to_numpy()
    e = int(np.argmin(demos.lengths))
    end = int(round(demos.global_state[e, 0, 1] * env.episode_length))
    from toy_envs import ToyState

    s = ToyState(jnp.zeros((), jnp.int32), jnp.asarray(end, jnp.int32))
    L = int(demos.lengths[e])
    for t in range(L):
        s, ts = env.step(jax.random.key(t), s, jnp.asarray(demos.actions[e, t]))
        np.testing.assert_allclose(ts.obs, demos.obs[e, t + 1])
        np.testing.assert_allclose(ts.reward, demos.rewards[e, t])
        assert bool(ts.terminated) == bool(demos.terminated[e, t])
        assert bool(ts.truncated) == bool(demos.truncated[e, t])
    # padding after the end: frozen last obs, zero reward, no flags
    assert not demos.mask[e, L:].any()
    np.testing.assert_allclose(demos.obs[e, L + 1 :], np.broadcast_to(demos.obs[e, L], demos.obs[e, L + 1 :].shape))
    assert (demos.rewards[e, L:] == 0).all()
    assert not demos.terminated[e, L:].any() and not demos.truncated[e, L:].any()


def test_random_policy_expected_return(env):
    """Uniform random available actions earn 1/A_i per agent per step on average."""
    from mafis_jax.data.synthetic import random_demonstrations

    demos = random_demonstrations(env, jax.random.key(1), 512)
    validate_demonstrations(demos, env)
    per_step = demos.returns().sum() / demos.lengths.sum()
    expected = np.mean([1 / 4, 1 / 4, 1 / 3])
    assert abs(per_step - expected) < 0.03, (per_step, expected)
    # every taken action is available (agent 2 has only 3 actions)
    assert (demos.actions[:, :, 2][demos.mask] < 3).all()


def test_record_false_same_stats_and_compiles_once(env, oracle_run):
    _, stats = oracle_run
    calls = []

    def counted_step(params, key, carry, obs, avail, first):
        calls.append(1)  # runs at trace time only
        return env.oracle_step(params, key, carry, obs, avail, first)

    fn = make_rollout(env, counted_step, (), E, record=False)
    demos, stats2 = fn(None, jax.random.key(0))
    fn(None, jax.random.key(5))
    assert demos is None
    assert len(calls) == 1
    chex.assert_trees_all_close(stats, stats2)


def test_recurrent_carry_and_first_flag(env):
    """A carry counting steps (reset by `first`) sees exactly t at step t."""

    def step(params, key, carry, obs, avail, first):
        carry = jnp.where(first, 0, carry + 1)
        t = jnp.round(obs[:, 0] * env.episode_length).astype(jnp.int32)
        ok = jnp.all(t == carry)
        actions = jnp.where(ok, t % jnp.array([4, 4, 3]), 0).astype(jnp.int32)
        return carry, actions

    _, stats = rollout(env, step, lambda: jnp.zeros((), jnp.int32), None, jax.random.key(2), 8)
    np.testing.assert_allclose(stats.returns, stats.lengths)


def test_continuous_rollout():
    env = ToyEnv(discrete=False, num_agents=2, act_dim=2, episode_length=5)
    demos, stats = rollout(env, env.oracle_step, (), None, jax.random.key(3), 4)
    demos = validate_demonstrations(demos.to_numpy(), env)
    assert demos.avail_actions is None and demos.actions.shape == (4, 5, 2, 2)
    np.testing.assert_allclose(stats.returns, 0.0, atol=1e-6)
