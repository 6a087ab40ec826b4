"""Whole-episode rollouts of a decentralized policy: one jitted, vmapped ``lax.scan``.

Both evaluation (returns) and demonstration collection (the recorded episodes) run here.
Episodes are rolled on the *base* environment for exactly ``env.episode_length`` steps;
once an episode ends (terminated or truncated) its state is frozen and the remaining steps
are padding (``mask`` False, reward 0, flags False, the last observation repeated), so no
auto-reset is needed and a terminal observation is never lost.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mafis_jax.data.demonstrations import Demonstrations

__all__ = ["EpisodeStats", "rollout", "make_rollout", "PAPER_MPE_STEPS"]

# The authors' MPE wrapper drops the 25th step's reward (LAMDA-RL/MAFIS
# ``mafis_discrete/src/envs/pz_wrapper.py`` 56-61: the agent list PettingZoo empties at the
# time limit gives rewards [0] * n): their returns cover 24 steps.
PAPER_MPE_STEPS = 24


@struct.dataclass
class EpisodeStats:
    """Per-episode statistics.

    Attributes:
        returns: f32[E] sum over all real steps of the mean-over-agents reward.
        returns_24: f32[E] the same over the first 24 steps only (the MPE paper's convention).
        lengths: i32[E] real steps per episode.
        wins: bool[E] whether the episode ended in a win, for envs that report one in
            ``ts.info["won"]`` (SMACv2); None for the others.
    """

    returns: jax.Array
    returns_24: jax.Array
    lengths: jax.Array
    wins: jax.Array | None = None


PolicyStep = Callable[[Any, jax.Array, Any, jax.Array, Any, jax.Array], tuple[Any, jax.Array]]


def _episode(env, policy_step: PolicyStep, init_carry, record: bool, params, key):
    key_reset, key_steps = jax.random.split(key)
    state, ts = env.reset(key_reset)
    carry = init_carry() if callable(init_carry) else init_carry
    discrete = env.num_actions is not None

    def body(c, key_t):
        state, ts, carry, done, first = c
        key_policy, key_env = jax.random.split(key_t)
        carry_new, actions = policy_step(params, key_policy, carry, ts.obs, ts.avail_actions, first)
        actions = actions.astype(jnp.int32 if discrete else jnp.float32)
        state_new, ts_new = env.step(key_env, state, actions)
        active = jnp.logical_not(done)
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(active, a, b), new, old)
        state_out, ts_out, carry_out = keep(state_new, state), keep(ts_new, ts), keep(carry_new, carry)
        out = {
            "rewards": jnp.where(active, ts_new.reward, 0.0).astype(jnp.float32),
            "terminated": jnp.logical_and(active, ts_new.terminated),
            "truncated": jnp.logical_and(active, ts_new.truncated),
            "mask": active,
        }
        if "won" in ts_new.info:
            out["won"] = jnp.logical_and(active, ts_new.info["won"])
        if record:
            out["actions"] = jnp.where(active, actions, jnp.zeros_like(actions))
            out["obs"] = ts_out.obs
            out["global_state"] = ts_out.global_state
            if ts_out.avail_actions is not None:
                out["avail_actions"] = ts_out.avail_actions
        done_new = jnp.logical_or(done, ts_new.done)
        return (state_out, ts_out, carry_out, done_new, jnp.asarray(False)), out

    init = (state, ts, carry, jnp.asarray(False), jnp.asarray(True))
    keys = jax.random.split(key_steps, env.episode_length)
    _, out = jax.lax.scan(body, init, keys)

    mean_r = out["rewards"].mean(axis=-1)
    t = jnp.arange(env.episode_length)
    stats = EpisodeStats(
        returns=mean_r.sum(),
        returns_24=jnp.where(t < PAPER_MPE_STEPS, mean_r, 0.0).sum(),
        lengths=out["mask"].sum().astype(jnp.int32),
        wins=out["won"].any() if "won" in out else None,
    )
    if not record:
        return None, stats
    first_obs = lambda x0, xs: jnp.concatenate([x0[None], xs], axis=0)
    demos = Demonstrations(
        obs=first_obs(ts.obs, out["obs"]),
        global_state=first_obs(ts.global_state, out["global_state"]),
        actions=out["actions"],
        avail_actions=None if ts.avail_actions is None else first_obs(ts.avail_actions, out["avail_actions"]),
        rewards=out["rewards"],
        terminated=out["terminated"],
        truncated=out["truncated"],
        mask=out["mask"],
    )
    return demos, stats


def make_rollout(
    env, policy_step: PolicyStep, init_carry: Any, num_episodes: int, record: bool = True
) -> Callable[[Any, jax.Array], tuple[Demonstrations | None, EpisodeStats]]:
    """Compile-once rollout: returns jitted ``fn(params, key) -> (demos | None, stats)``.

    Args:
        env: a base :class:`envs.core.Environment` (not auto-resetting).
        policy_step: ``(params, key, carry, obs f32[n, o], avail bool[n, A] | None,
            first bool[]) -> (carry, actions)`` for one environment.
        init_carry: ``() -> carry`` or the carry itself (``()`` for feed-forward policies).
        num_episodes: E, episodes rolled in parallel (vmapped).
        record: also return the episodes as :class:`Demonstrations` (E, T = episode_length).
    """
    episode = functools.partial(_episode, env, policy_step, init_carry, record)

    @jax.jit
    def run(params, key):
        keys = jax.random.split(key, num_episodes)
        return jax.vmap(episode, in_axes=(None, 0))(params, keys)

    return run


_cached_make_rollout = functools.lru_cache(maxsize=64)(make_rollout)


def rollout(
    env,
    policy_step: PolicyStep,
    init_carry: Any,
    params: Any,
    key: jax.Array,
    num_episodes: int,
    record: bool = True,
) -> tuple[Demonstrations | None, EpisodeStats]:
    """Roll ``num_episodes`` whole episodes of ``policy_step`` in ``env``.

    The compiled function is cached per (env, policy_step, init_carry, num_episodes,
    record) when those are hashable, so calling this in an evaluation loop compiles once.

    Returns:
        ``(demos, stats)``: Demonstrations with obs f32[E, T+1, n, o] ... (None when
        ``record=False``) and :class:`EpisodeStats` with f32[E] returns.
    """
    try:
        fn = _cached_make_rollout(env, policy_step, init_carry, num_episodes, record)
    except TypeError:  # unhashable init_carry (e.g. an array carry)
        fn = make_rollout(env, policy_step, init_carry, num_episodes, record)
    return fn(params, key)
