"""Fixed-size replay buffers that live inside the (online) training state.

* :class:`ReplayBuffer` — a ring of ``capacity`` rows of any pytree (leading axis C):
  :func:`add` writes the valid rows of a batch in order at the write pointer, wrapping
  around and overwriting the oldest; :func:`sample` draws rows uniformly from those written.
  Continuous MAFIS stores flat transitions (:class:`~mafis_jax.types.TransitionBatch` rows);
  discrete MAFIS stores whole episodes (:class:`~mafis_jax.types.EpisodeBatch` rows, the
  layout of :class:`~mafis_jax.data.Demonstrations`), since GRU agents read histories.
* :class:`EpisodeStaging` — the episodes being played by ``num_envs`` environments, one
  step at a time (:func:`stage_step`), handed over as finished episodes
  (:func:`finished_episodes`) when an environment's episode ends.

Everything is a pure function of pytrees with static shapes, so it runs inside ``lax.scan``
and ``vmap`` (over seeds). Transitions store the true next observation (``final_obs`` of
:class:`envs.core.AutoReset`), not the observation after an automatic reset, and keep
``terminated`` (no bootstrap) apart from ``truncated`` (a time limit: bootstrap).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mafis_jax.data import Demonstrations
from mafis_jax.types import EnvSpec, EpisodeBatch, TransitionBatch

__all__ = [
    "ReplayBuffer",
    "init_buffer",
    "add",
    "sample",
    "first_distinct",
    "absorbing_transitions",
    "EpisodeStaging",
    "init_staging",
    "stage_step",
    "finished_episodes",
    "empty_episode",
    "empty_transition",
    "episode_batch",
]


@struct.dataclass
class ReplayBuffer:
    """A ring buffer of ``capacity`` rows of ``data`` (every leaf has leading axis C)."""

    data: Any  # pytree, leaves [C, ...]
    ptr: jax.Array  # i32[] next row to write
    count: jax.Array  # i32[] rows written so far, at most C

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init_buffer(example: Any, capacity: int) -> ReplayBuffer:
    """An empty buffer of ``capacity`` zero rows shaped like ``example`` (one row, no batch axis)."""
    if capacity < 1:
        raise ValueError(f"replay buffer capacity must be >= 1, got {capacity}")
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example)
    return ReplayBuffer(data=data, ptr=jnp.zeros((), jnp.int32), count=jnp.zeros((), jnp.int32))


def add(buffer: ReplayBuffer, rows: Any, valid: jax.Array | None = None) -> ReplayBuffer:
    """Write the valid rows of ``rows`` (leaves [M, ...]) in order at the write pointer.

    Args:
        buffer: the buffer (capacity C >= M).
        rows: a batch of M rows shaped like the buffer's data.
        valid: bool[M], the rows to keep (None: all); invalid rows are skipped, not written.
    Returns:
        The buffer with the rows at ``(ptr + rank) % C`` (rank among the valid rows), the
        pointer advanced and the count grown (at most C).
    """
    C = buffer.capacity
    M = jax.tree.leaves(rows)[0].shape[0]
    if M > C:
        raise ValueError(f"cannot add {M} rows at once to a replay buffer of capacity {C}")
    valid = jnp.ones((M,), bool) if valid is None else valid.astype(bool)
    rank = jnp.cumsum(valid.astype(jnp.int32)) - 1
    slots = jnp.where(valid, (buffer.ptr + rank) % C, C)  # C: out of range, dropped
    data = jax.tree.map(
        lambda d, x: d.at[slots].set(x.astype(d.dtype), mode="drop"), buffer.data, rows
    )
    num = jnp.sum(valid.astype(jnp.int32))
    return ReplayBuffer(
        data=data, ptr=(buffer.ptr + num) % C, count=jnp.minimum(buffer.count + num, C)
    )


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int, replace: bool = True) -> Any:
    """``batch_size`` rows drawn uniformly from the rows written so far.

    ``replace`` False: without replacement, at a cost that does not grow with the capacity
    (:func:`_indices_without_replacement`); when fewer than ``batch_size`` rows are written,
    the draws past them are unwritten rows, masked.
    The row's ``mask`` field (when it has one) is False everywhere for an empty buffer, so a
    loss that honours masks ignores the draw; rows of a non-empty buffer keep their masks.
    """
    written = None
    if replace:
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.count, 1))
    else:
        if batch_size > buffer.capacity:
            raise ValueError(f"cannot draw {batch_size} rows without replacement from a capacity of {buffer.capacity}")
        idx, written = _indices_without_replacement(key, buffer.count, batch_size, buffer.capacity)
    rows = jax.tree.map(lambda d: d[idx], buffer.data)
    if hasattr(rows, "mask"):
        keep = buffer.count > 0 if written is None else written
        m = rows.mask
        rows = rows.replace(mask=jnp.logical_and(m, keep.reshape(keep.shape + (1,) * (m.ndim - keep.ndim))))
    return rows


# Past WINDOW_FACTOR x batch_size written rows, draws without replacement come from iid draws.
WINDOW_FACTOR = 8


def first_distinct(draws: jax.Array, k: int) -> tuple[jax.Array, jax.Array]:
    """The first ``k`` distinct values of ``draws`` (int[M]) in draw order, and how many
    distinct values ``draws`` holds. Drawing iid and skipping repeats is drawing without
    replacement, so for iid uniform draws the ``k`` values are a uniform k-subset in a
    uniform order. Cost: two sorts of M, whatever the range of the values."""
    M = draws.shape[0]
    order = jnp.argsort(draws, stable=True)  # by value, then by draw position
    sorted_d = draws[order]
    first = jnp.concatenate([jnp.ones((1,), bool), sorted_d[1:] != sorted_d[:-1]])
    positions = jnp.sort(jnp.where(first, order, M))[:k]  # draw positions of first occurrences
    return draws[jnp.minimum(positions, M - 1)], jnp.sum(first)


def _indices_without_replacement(key: jax.Array, count: jax.Array, k: int, capacity: int):
    """``k`` distinct row indices, uniform among the ``count`` written rows, and whether each is
    a written row (bool[k]); the authors' ``torch.randperm(size)[:batch]``.

    While at most W = ``WINDOW_FACTOR`` x k rows are written they are rows 0..count-1 (a ring
    does not wrap before it is full), so a Gumbel top-k over those W rows draws them exactly.
    Past W rows, the first k distinct values of M = 2k + 64 iid draws do: with count > 8k
    the M draws hold fewer than k distinct values with probability below 8^-64, so the k
    indices are distinct. Either path costs O(k log k), where a Gumbel top-k over the whole
    capacity costs O(capacity) per draw. (Under ``vmap`` over seeds the ``cond`` runs both.)
    """
    W = min(capacity, WINDOW_FACTOR * k)

    def window(key):
        score = jax.random.gumbel(key, (W,)) + jnp.where(jnp.arange(W) < count, 0.0, -1e9)
        idx = jax.lax.top_k(score, k)[1]
        return idx, idx < count

    def iid(key):
        idx, _ = first_distinct(jax.random.randint(key, (2 * k + 64,), 0, jnp.maximum(count, 1)), k)
        return idx, jnp.ones((k,), bool)

    if W == capacity:
        return window(key)
    return jax.lax.cond(count <= W, window, iid, key)


def absorbing_transitions(rows: TransitionBatch, num_absorbing: int) -> tuple[TransitionBatch, jax.Array]:
    """Terminal transitions made absorbing, as the authors' continuous runner stores them
    (LAMDA-RL/MAFIS ``off_policy_base_runner.py`` 365-411 at 8dcb069, which inserts the
    absorbing rows just before the real ones; under uniform sampling the order matters only
    to which rows a full buffer overwrites first).

    A row with ``terminated`` gets s' = 0 (next_obs and next_global_state zeroed) and brings
    ``num_absorbing`` all-zero rows (s = 0, a = 0, s' = 0, reward 0, not terminated) after it;
    ``terminated`` is kept on the real row (a loss in absorbing mode ignores it).

    Args:
        rows: M transitions (leaves [M, ...]).
    Returns:
        ``(rows', valid)``: M * (1 + num_absorbing) rows (the M real ones first, then the
        absorbing ones, ``num_absorbing`` per real row) and bool[M * (1 + num_absorbing)],
        the rows to add (``add(buffer, rows', valid)``).
    """
    term = rows.terminated.astype(bool)
    zero_where = lambda x: jnp.where(term.reshape(term.shape + (1,) * (x.ndim - 1)), 0.0, x)
    real = rows.replace(next_obs=zero_where(rows.next_obs), next_global_state=zero_where(rows.next_global_state))
    if num_absorbing == 0:
        return real, jnp.ones(term.shape, bool)
    M = term.shape[0]
    fake = jax.tree.map(lambda x: jnp.zeros((M * num_absorbing, *x.shape[1:]), x.dtype), rows)
    fake = fake.replace(mask=jnp.ones((M * num_absorbing,), bool))
    out = jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=0), real, fake)
    valid = jnp.concatenate([jnp.ones((M,), bool), jnp.repeat(term, num_absorbing)])
    return out, valid


def empty_transition(spec: EnvSpec) -> TransitionBatch:
    """One zero transition row (continuous actions), the row type of a transition buffer."""
    n, o, s = spec.num_agents, spec.obs_size, spec.state_size
    z = lambda *shape: jnp.zeros(shape, jnp.float32)
    return TransitionBatch(
        obs=z(n, o), global_state=z(s), actions=z(n, spec.act_dim), rewards=z(n),
        next_obs=z(n, o), next_global_state=z(s),
        terminated=jnp.zeros((), bool), mask=jnp.zeros((), bool),
    )


def empty_episode(spec: EnvSpec) -> Demonstrations:
    """One zero episode row (discrete actions) in the Demonstrations' layout without the
    episode axis: obs f32[T+1, n, o], global_state f32[T+1, s], actions i32[T, n],
    avail_actions bool[T+1, n, A], rewards f32[T, n], terminated/truncated/mask bool[T]."""
    T, n = spec.episode_length, spec.num_agents
    f = lambda *shape: jnp.zeros(shape, jnp.float32)
    b = lambda *shape: jnp.zeros(shape, bool)
    return Demonstrations(
        obs=f(T + 1, n, spec.obs_size), global_state=f(T + 1, spec.state_size),
        actions=jnp.zeros((T, n), jnp.int32), avail_actions=b(T + 1, n, spec.num_actions),
        rewards=f(T, n), terminated=b(T), mask=b(T), truncated=b(T),
    )


@struct.dataclass
class EpisodeStaging:
    """The episodes in progress of ``num_envs`` environments (leaves [num_envs, ...])."""

    episodes: Demonstrations  # [num_envs, T+1 | T, ...] steps 0..t written
    t: jax.Array  # i32[num_envs] the next step to write


def init_staging(spec: EnvSpec, num_envs: int) -> EpisodeStaging:
    row = empty_episode(spec)
    return EpisodeStaging(
        episodes=jax.tree.map(lambda x: jnp.broadcast_to(x, (num_envs, *x.shape)), row),
        t=jnp.zeros((num_envs,), jnp.int32),
    )


def stage_step(
    staging: EpisodeStaging,
    obs: jax.Array,
    global_state: jax.Array,
    avail_actions: jax.Array,
    actions: jax.Array,
    rewards: jax.Array,
    next_obs: jax.Array,
    next_global_state: jax.Array,
    next_avail_actions: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
) -> EpisodeStaging:
    """Record one step of every environment (leading axis num_envs on each argument).

    ``next_*`` are the true observation after the step (``final_obs`` under AutoReset).
    Episodes must end (terminate or truncate) within ``spec.episode_length`` steps.
    Advance ``t`` with :func:`finished_episodes`.
    """

    def one(ep: Demonstrations, t, o, s, av, a, r, o2, s2, av2, term, trunc):
        return ep.replace(
            obs=ep.obs.at[t].set(o).at[t + 1].set(o2),
            global_state=ep.global_state.at[t].set(s).at[t + 1].set(s2),
            avail_actions=ep.avail_actions.at[t].set(av).at[t + 1].set(av2),
            actions=ep.actions.at[t].set(a.astype(jnp.int32)),
            rewards=ep.rewards.at[t].set(r),
            terminated=ep.terminated.at[t].set(term),
            truncated=ep.truncated.at[t].set(trunc),
            mask=ep.mask.at[t].set(True),
        )

    episodes = jax.vmap(one)(
        staging.episodes, staging.t, obs, global_state, avail_actions, actions, rewards,
        next_obs, next_global_state, next_avail_actions, terminated, truncated,
    )
    return staging.replace(episodes=episodes)


def finished_episodes(staging: EpisodeStaging, done: jax.Array) -> tuple[EpisodeStaging, Demonstrations]:
    """Close the episodes of the environments where ``done`` (bool[num_envs]).

    Returns:
        ``(staging, episodes)``: the staging with ``t`` advanced (0 where done) and the
        episodes [num_envs, ...] in the Demonstrations' layout: steps after the episode's
        length L masked (actions 0, rewards 0, flags False) and obs/state/avail after step L
        repeated from step L. Add them with ``add(buffer, episodes, valid=done)``.
    """
    length = staging.t + 1  # [num_envs] steps of the episode incl. this one

    def close(ep: Demonstrations, L):
        T = ep.mask.shape[0]
        real = jnp.arange(T) < L
        keep = jnp.arange(T + 1) <= L

        def hold(x):  # repeat step L after it
            last = x[L]
            return jnp.where(keep.reshape((-1,) + (1,) * (x.ndim - 1)), x, last[None])

        return ep.replace(
            obs=hold(ep.obs), global_state=hold(ep.global_state), avail_actions=hold(ep.avail_actions),
            actions=jnp.where(real[:, None], ep.actions, 0),
            rewards=jnp.where(real[:, None], ep.rewards, 0.0),
            terminated=ep.terminated & real, truncated=ep.truncated & real, mask=real,
        )

    episodes = jax.vmap(close)(staging.episodes, length)
    new_t = jnp.where(done, 0, length)
    return staging.replace(t=new_t), episodes


def episode_batch(episodes: Demonstrations) -> EpisodeBatch:
    """Sampled episode rows [B, ...] as the learner's :class:`~mafis_jax.types.EpisodeBatch`."""
    return EpisodeBatch(
        obs=episodes.obs, global_state=episodes.global_state, actions=episodes.actions,
        avail_actions=episodes.avail_actions, rewards=episodes.rewards,
        terminated=episodes.terminated, mask=episodes.mask,
    )
