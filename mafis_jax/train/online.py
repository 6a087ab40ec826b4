"""Online MAFIS as a :class:`~mafis_jax.train.core.TrainProgram`: environments inside the compiled run.

Each update of the chunk's ``lax.scan`` first steps ``num_envs`` vmapped environments
(auto-reset, the true final observation kept) ``env_steps_per_update`` times with actions
from the current soft-Q, writes what they saw into a replay buffer inside the state
(:mod:`mafis_jax.buffers`), then takes one gradient step on an expert batch and a replay
batch of the same size (the value term over their mixture). The host loop checkpoints the
learner's TrainState where offline runs keep it (so ``load_policy`` and ``mafis eval`` open
online runs too) and the rest (buffer, environments) under ``online/``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import AutoReset, LogWrapper
from mafis_jax import buffers
from mafis_jax.config import OnlineConfig
from mafis_jax.train.core import TrainProgram
from mafis_jax.types import EnvSpec, TransitionBatch

__all__ = ["OnlineState", "make_online_init", "make_online_train_chunk", "online_program"]


@struct.dataclass
class OnlineState:
    """One seed of an online run between updates (environment leaves carry [num_envs])."""

    learner: Any  # the algorithm's TrainState
    buffer: buffers.ReplayBuffer  # whole episodes (discrete) or transitions (continuous)
    staging: Any  # discrete: buffers.EpisodeStaging of the episodes in progress; else None
    env_state: Any  # [num_envs] LogWrapper(AutoReset(env)) states
    timestep: Any  # [num_envs] TimeStep the behaviour policy acts on next
    carry: Any  # [num_envs] behaviour-policy carry (GRU hidden state)
    first: jax.Array  # bool[num_envs] the current step starts an episode
    env_step: jax.Array  # i32[] steps taken by every environment so far


def _online_env(env):
    return LogWrapper(AutoReset(env))


def make_online_init(algo, env, online: OnlineConfig) -> Callable:
    """``init(key_init, data) -> OnlineState``: the learner (``algo.init``), ``num_envs`` reset
    environments and an empty replay buffer. ``key_init`` is split into (learner, envs)."""
    spec = EnvSpec.from_env(env)
    venv = _online_env(env)
    E = online.num_envs

    def init(key_init, data):
        key_learner, key_env = jax.random.split(key_init)
        learner = algo.init(key_learner, data)
        env_state, ts = jax.vmap(venv.reset)(jax.random.split(key_env, E))
        carry = jax.tree.map(lambda x: jnp.broadcast_to(x, (E, *jnp.shape(x))), algo.init_carry())
        row = buffers.empty_episode(spec) if spec.is_discrete else buffers.empty_transition(spec)
        return OnlineState(
            learner=learner,
            buffer=buffers.init_buffer(row, online.buffer_capacity),
            staging=buffers.init_staging(spec, E) if spec.is_discrete else None,
            env_state=env_state,
            timestep=ts,
            carry=carry,
            first=jnp.ones((E,), bool),
            env_step=jnp.zeros((), jnp.int32),
        )

    return init


def make_online_train_chunk(
    algo, explore_step: Callable, env, online: OnlineConfig, num_updates: int
) -> Callable:
    """One seed's chunk of online updates: ``chunk(state, key_train, start, data) -> (state, metrics)``.

    Update ``u`` (global index) uses ``fold_in(key_train, u)``, split into (envs, expert
    batch, replay batch, update); the envs key is split over the ``env_steps_per_update``
    steps, each split into (policy, random, env) keys, each split over the ``num_envs``.
    At each step every environment acts with ``explore_step`` (uniformly random actions
    during the first ``warmup_steps`` steps), steps under AutoReset, and its transition goes
    into the buffer: continuous, one transition per env with the true next observation;
    discrete, into the episode in progress, which enters the buffer when it ends.
    ``online.updates_per_iteration`` G > 1: the envs step only before updates u with
    u % G == 0 (G updates per iteration of ``env_steps_per_update`` steps); ``same_batch``:
    the G updates reuse the batches of the iteration's first update (fresh update keys);
    ``warmup_before_updates``: all ``warmup_steps`` random steps run before update 0;
    ``absorbing_rows``: terminal transitions are stored absorbing
    (:func:`mafis_jax.buffers.absorbing_transitions`).

    Args:
        algo: a MAFIS ``Algo`` (its ``update`` takes a ``replay`` batch).
        explore_step: ``(learner_state, key, carry, obs, global_state, avail, first) ->
            (carry, actions)`` (:func:`mafis_jax.algos.mafis.make_explore_step`).
        env: the base environment (episodes end within ``env.episode_length`` steps).
        online: envs, update frequency, replay capacity, warm-up.
        num_updates: updates in the chunk (static).
    Returns:
        A pure function; metrics are the update metrics averaged over the chunk plus
        ``behaviour_return`` (mean return of the episodes the behaviour policy finished in
        the chunk; NaN if none), ``behaviour_episodes``, ``env_steps`` (transitions so far,
        all envs) and ``buffer_size``.
    """
    venv = _online_env(env)
    K, E = online.env_steps_per_update, online.num_envs
    G = online.updates_per_iteration
    discrete = env.is_discrete

    def env_step(state: OnlineState, key, explore: bool = True):
        key_policy, key_random, key_env = jax.random.split(key, 3)
        ts = state.timestep
        avail = ts.avail_actions
        rand = jax.vmap(env.sample_actions)(jax.random.split(key_random, E), avail)
        if explore:
            carry, act = jax.vmap(explore_step, in_axes=(None, 0, 0, 0, 0, 0, 0))(
                state.learner, jax.random.split(key_policy, E), state.carry, ts.obs,
                ts.global_state, avail, state.first,
            )
            actions = jnp.where(state.env_step < online.warmup_steps, rand, act)
        else:  # the random warm-up before the first update
            carry, actions = state.carry, rand
        env_state, nts = jax.vmap(venv.step)(jax.random.split(key_env, E), state.env_state, actions)
        next_obs, next_gs = nts.info["final_obs"], nts.info["final_global_state"]
        done = nts.done
        staging = state.staging
        if discrete:
            ones = jnp.ones((E, env.num_agents, env.num_actions), bool)
            staging = buffers.stage_step(
                staging, ts.obs, ts.global_state, ones if avail is None else avail, actions,
                nts.reward, next_obs, next_gs, nts.info.get("final_avail_actions", ones),
                nts.terminated, nts.truncated,
            )
            staging, episodes = buffers.finished_episodes(staging, done)
            buffer = buffers.add(state.buffer, episodes, done)
        else:
            rows = TransitionBatch(
                obs=ts.obs, global_state=ts.global_state, actions=actions, rewards=nts.reward,
                next_obs=next_obs, next_global_state=next_gs, terminated=nts.terminated,
                mask=jnp.ones((E,), bool),
            )
            if online.absorbing_rows:  # static: s' = 0 and all-zero rows at terminations
                rows, valid = buffers.absorbing_transitions(rows, online.absorbing_rows)
                buffer = buffers.add(state.buffer, rows, valid)
            else:
                buffer = buffers.add(state.buffer, rows)
        finished = nts.info["returned_episode"]
        stats = {
            "episodes": jnp.sum(finished.astype(jnp.float32)),
            "return_sum": jnp.sum(jnp.where(finished, nts.info["returned_episode_return"], 0.0)),
        }
        new = state.replace(
            buffer=buffer, staging=staging, env_state=env_state, timestep=nts, carry=carry,
            first=done, env_step=state.env_step + 1,
        )
        return new, stats

    def collect(state: OnlineState, key_env):
        state, stats = jax.lax.scan(env_step, state, jax.random.split(key_env, K))
        return state, jax.tree.map(jnp.sum, stats)

    warm_first = online.warmup_before_updates and online.warmup_steps > 0  # static

    def update_keys(key_train, u):
        """(envs, warm-up, batch, replay, update) keys of update ``u``."""
        key_env, key_batch, key_replay, key_update = jax.random.split(jax.random.fold_in(key_train, u), 4)
        key_env, key_warm = jax.random.split(key_env) if warm_first else (key_env, None)
        return key_env, key_warm, key_batch, key_replay, key_update

    def chunk(state: OnlineState, key_train, start, data):
        if warm_first:
            # The random warm-up, before update 0 only. ``start`` is shared by the seeds (not
            # vmapped), so this stays a branch under vmap; a per-seed predicate would turn
            # into a select that steps the whole warm-up at every update.
            key_warm = update_keys(key_train, start)[1]
            warm = lambda st: jax.lax.scan(
                lambda c, k: (env_step(c, k, explore=False)[0], None), st,
                jax.random.split(key_warm, online.warmup_steps))[0]
            state = jax.lax.cond(jnp.asarray(start) == 0, warm, lambda st: st, state)

        def body(state: OnlineState, u):
            key_env, _, key_batch, key_replay, key_update = update_keys(key_train, u)
            if G == 1:  # static: the environments step before every update
                state, stats = collect(state, key_env)
            else:  # they step before the first update of each iteration of G updates
                no_stats = {"episodes": jnp.zeros(()), "return_sum": jnp.zeros(())}
                state, stats = jax.lax.cond(
                    u % G == 0, collect, lambda st, k: (st, no_stats), state, key_env
                )
            if online.same_batch:  # the iteration's updates share its first update's batch
                _, key_batch, key_replay, _ = jax.random.split(jax.random.fold_in(key_train, u - u % G), 4)
            batch = algo.sample_batch(key_batch, data)
            replay = buffers.sample(
                state.buffer, key_replay, batch.mask.shape[0], replace=not online.replay_without_replacement
            )
            if discrete:
                replay = buffers.episode_batch(replay)
                if batch.avail_actions is None:
                    replay = replay.replace(avail_actions=None)
            learner, metrics = algo.update(key_update, state.learner, batch, replay)
            return state.replace(learner=learner), (metrics, stats)

        steps = jnp.asarray(start, jnp.int32) + jnp.arange(num_updates, dtype=jnp.int32)
        state, (metrics, stats) = jax.lax.scan(body, state, steps)
        metrics = jax.tree.map(lambda m: jnp.mean(m, axis=0), metrics)
        episodes = jnp.sum(stats["episodes"])
        metrics["behaviour_return"] = jnp.where(
            episodes > 0, jnp.sum(stats["return_sum"]) / jnp.maximum(episodes, 1.0), jnp.nan
        )
        metrics["behaviour_episodes"] = episodes
        metrics["env_steps"] = (state.env_step * E).astype(jnp.float32)
        metrics["buffer_size"] = state.buffer.count.astype(jnp.float32)
        return state, metrics

    return chunk


def online_program(algo, explore_step: Callable, env, online: OnlineConfig) -> TrainProgram:
    """Online MAFIS for :func:`~mafis_jax.train.loop.run_training` (see :func:`make_online_train_chunk`)."""
    return TrainProgram(
        init=make_online_init(algo, env, online),
        make_chunk=lambda n: make_online_train_chunk(algo, explore_step, env, online, n),
        learner=lambda state: state.learner,
        rest=lambda state: state.replace(learner=None),
        join=lambda learner, rest: rest.replace(learner=learner),
        transitions_per_update=online.transitions_per_update,
    )

