"""Continuous PPO with a Gaussian policy: a *centralized* expert acting on the joint action.

The actor reads every agent's observation (``obs.reshape(-1)``, f32[n * o]) and outputs a
diagonal Gaussian over the joint action f32[n * act_dim] (state-independent log-std).
Demonstrations still record each agent's own observation and action, as the issue allows.
Raw Gaussian samples are scored; the env gets them clipped to the action box.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from mafis_jax.experts.core import PolicyModel, PPOConfig, make_ppo
from mafis_jax.initializers import orthogonal

__all__ = ["make_gaussian_model", "make_continuous_ppo"]

class _Actor(nn.Module):
    hidden: tuple[int, ...]
    out: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.tanh(nn.Dense(h, kernel_init=orthogonal(jnp.sqrt(2.0)))(x))
        mean = nn.Dense(self.out, kernel_init=orthogonal(0.01))(x)
        log_std = self.param("log_std", nn.initializers.constant(-0.5), (self.out,))
        return mean, log_std


def make_gaussian_model(env, hidden: tuple[int, ...]) -> PolicyModel:
    """Joint Gaussian actor for a Box action space; logp/entropy have k = 1 factor."""
    if env.num_actions is not None:
        raise ValueError(f"{env.id}: continuous PPO needs a Box action space, got {env.action_space}")
    n, d = env.num_agents, env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    net = _Actor(hidden, n * d)

    def init(key, obs, gs):
        return net.init(key, obs.reshape(-1))

    def log_prob(params, obs, gs, avail, raw):
        mean, log_std = net.apply(params, obs.reshape(-1))
        z = (raw.reshape(-1) - mean) / jnp.exp(log_std)
        logp = jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi))
        ent = jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e))
        return logp[None], ent[None]

    def sample(params, key, obs, gs, avail):
        mean, log_std = net.apply(params, obs.reshape(-1))
        raw = (mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)).reshape(n, d)
        return raw, log_prob(params, obs, gs, avail, raw)[0]

    def mode(params, obs, gs, avail):
        return net.apply(params, obs.reshape(-1))[0].reshape(n, d)

    return PolicyModel(
        init=init, sample=sample, log_prob=log_prob, mode=mode, to_env=lambda a: jnp.clip(a, low, high)
    )


def make_continuous_ppo(cfg: PPOConfig, env):
    """The PPO run for a continuous env: ``algo.init(key)``, ``algo.train_chunk(state)``."""
    return make_ppo(cfg, env, make_gaussian_model(env, cfg.hidden))

