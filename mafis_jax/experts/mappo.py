"""Discrete multi-agent PPO (MAPPO): one shared actor with an agent-id input, masked by
``avail_actions``, and a centralized critic on the global state (:mod:`.core`).

The actor is decentralized: agent i's logits depend on (obs_i, one_hot(i)) only, so the
trained policy runs from each agent's own observation, as every ``load_policy`` policy does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.mpe.heuristics import heuristic_actions
from mafis_jax.experts.core import PolicyModel, PPOConfig, make_ppo, mlp

__all__ = ["make_mappo_model", "make_mappo", "make_teacher"]

def _with_id(obs: jax.Array) -> jax.Array:
    n = obs.shape[0]
    return jnp.concatenate([obs, jnp.eye(n, dtype=obs.dtype)], axis=-1)


def _digits(num_actions: int, factors: tuple[int, ...]) -> np.ndarray:
    """i32[A, J]: the mixed-radix digits of every action."""
    if int(np.prod(factors)) != num_actions:
        raise ValueError(f"action_factors {factors} multiply to {int(np.prod(factors))}, not {num_actions} actions")
    a = np.arange(num_actions)
    out = []
    for f in factors:
        out.append(a % f)
        a = a // f
    return np.stack(out, axis=1).astype(np.int32)


def make_mappo_model(env, hidden: tuple[int, ...], action_factors: tuple[int, ...] = ()) -> PolicyModel:
    """Shared categorical actor over ``env.num_actions`` actions, masked by availability.

    With ``action_factors`` the actor has one head per factor and the joint logit of an
    action is the sum of its parts' logits (so the joint softmax is the product of the
    parts' softmaxes).
    """
    A = env.num_actions
    if A is None:
        raise ValueError(f"{env.id}: MAPPO needs a discrete action space, got {env.action_space}")
    factors = tuple(action_factors)
    digits = _digits(A, factors) if factors else None
    offsets = np.concatenate([[0], np.cumsum(factors)[:-1]]).astype(np.int32) if factors else None
    net = mlp(hidden, int(sum(factors)) if factors else A)

    def logits(params, obs, avail):
        out = net.apply(params, _with_id(obs))
        lg = out if digits is None else out[:, digits + offsets].sum(-1)  # [n, A]
        return lg if avail is None else jnp.where(avail, lg, -1e9)

    def init(key, obs, gs):
        return net.init(key, _with_id(obs))

    def log_prob(params, obs, gs, avail, actions):
        lg = jax.nn.log_softmax(logits(params, obs, avail))
        logp = jnp.take_along_axis(lg, actions[:, None], axis=-1)[:, 0]
        p = jnp.exp(lg)
        ent = -jnp.sum(jnp.where(p > 0, p * lg, 0.0), axis=-1)
        return logp, ent

    def sample(params, key, obs, gs, avail):
        lg = logits(params, obs, avail)
        a = jax.random.categorical(key, lg).astype(jnp.int32)
        return a, log_prob(params, obs, gs, avail, a)[0]

    def mode(params, obs, gs, avail):
        return jnp.argmax(logits(params, obs, avail), axis=-1).astype(jnp.int32)

    return PolicyModel(init=init, sample=sample, log_prob=log_prob, mode=mode)


def make_teacher(name: str, env):
    """The kickstarting teacher ``(obs f32[n, o], avail) -> i32[n]`` named by ``PPOConfig.teacher``
    ("" -> None; "heuristic" -> the env's scripted policy from :mod:`envs.mpe.heuristics`, or
    the focus-fire script of :mod:`envs.smacv2.heuristics` for ``smacv2/*``; ``goldminer/*`` has
    none and raises)."""
    if not name:
        return None
    if name == "heuristic" and env.id.startswith("goldminer/"):
        raise ValueError(
            f"{env.id}: no observation-level teacher; the Gold Miner bots act on the game state "
            "(positions, energies, gold, their own memories), not on (obs, avail)"
        )
    if name == "heuristic" and env.id.startswith("smacv2/"):
        from envs.smacv2.heuristics import heuristic_actions as smacv2_heuristic

        return smacv2_heuristic(env, "focus")
    if name == "heuristic":
        act = heuristic_actions(env)  # raises for envs without a scripted policy
        return lambda obs, avail: act(obs)
    raise ValueError(f"unknown teacher {name!r}; known: '' (none), 'heuristic'")


def make_mappo(cfg: PPOConfig, env):
    """The MAPPO run for a discrete env: ``algo.init(key)``, ``algo.train_chunk(state)``."""
    return make_ppo(cfg, env, make_mappo_model(env, cfg.hidden, cfg.action_factors), make_teacher(cfg.teacher, env))


