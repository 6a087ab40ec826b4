"""The gymnasium_robotics evaluation feeds a global-obs policy the reference's state() + one-hot
id and sends each agent's action to its own actuators: checked against Gymnasium's
single-agent env driven by our env's action -> ctrl map (a few steps, MuJoCo C only)."""

import gymnasium
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from mafis_jax.experts.reference_eval import evaluate_in_reference
from mafis_jax.policy import Policy

ENV_ID = "mamujoco/halfcheetah_2x3"
STEPS = 25


def _linear_policy(obs_mode="global"):
    """a_i = tanh(W_i obs_i): depends on the state and on the one-hot id (W differs per agent)."""
    env = envs.make(ENV_ID, obs_mode="global")
    w = np.random.default_rng(0).normal(0, 0.3, (env.num_agents, env.act_dim, env.obs_size)).astype(np.float32)

    def step_fn(params, key, carry, obs, avail, first):
        return carry, jnp.tanh(jnp.einsum("nao,no->na", params, obs))

    return env, w, Policy(env_id=ENV_ID, params=jnp.asarray(w), step_fn=step_fn,
                          info={"env_options": {"obs_mode": obs_mode}})


def test_reference_eval_matches_single_agent_gymnasium():
    env, w, policy = _linear_policy()
    result = evaluate_in_reference(policy, episodes=2, seed=3, max_steps=STEPS)
    want = []
    single = gymnasium.make("HalfCheetah-v5")
    for e in range(2):
        obs, _ = single.reset(seed=3 + e)
        ret = 0.0
        for _ in range(STEPS):
            o = np.concatenate([np.broadcast_to(obs, (2, obs.shape[0])), np.eye(2)], 1).astype(np.float32)
            a = np.tanh(np.einsum("nao,no->na", w, o))
            obs, r, *_ = single.step(np.asarray(env.ctrl(jnp.asarray(a)), np.float64))
            ret += r
        want.append(ret)
    np.testing.assert_allclose(result["returns"], want, rtol=1e-4, atol=1e-4)
    assert result["num_episodes"] == 2 and result["length_mean"] == STEPS
    assert abs(result["return_mean"] - np.mean(want)) < 1e-3


def test_reference_eval_refuses_local_obs():
    _, _, policy = _linear_policy(obs_mode="local")
    with pytest.raises(ValueError, match="obs_mode='global'"):
        evaluate_in_reference(policy, episodes=1, max_steps=1)
