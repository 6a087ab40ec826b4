"""Read the MAFIS authors' dataset layouts (LAMDA-RL/MAFIS) into :class:`Demonstrations`.

Continuous (HASAC-collected, ``{scenario}.h5``, flat transitions in time order):
    obs [N, n, o], actions [N, n, a], rewards [N, n, 1], share_obs [N, n, s],
    terminated [N, n], next_obs [N, n, o], next_share_obs [N, n, s]
Episodes are cut where a transition terminates or where ``next_obs[i] != obs[i + 1]``
(a reset); an episode that ends without termination is marked truncated (time limit). The
authors used the first 20000 rows (``max_rows``). ``share_obs`` is taken from agent 0
(it is the same global state for every agent in their files).

Discrete (pymarl ``EpisodeBatch``, T = episode limit + 1):
    state [E, T, s], obs [E, T, n, o], actions [E, T, n, 1], avail_actions [E, T, n, A],
    reward [E, T, 1], terminated [E, T, 1], filled [E, T, 1]
pymarl fills slot ``t`` for every pre-transition record, including the last observation
at ``t = L`` (L = episode length), so transition ``t`` is real iff ``filled[t]`` and
``filled[t + 1]``. The team reward is given to every agent. An episode whose last step is
stored with ``terminated = False`` is marked truncated. pymarl stores ``terminated = done !=
info.get("episode_limit", False)`` (LAMDA-RL/MAFIS ``mafis_discrete/src/runners/episode_runner.py``
95 at 8dcb069), and none of the authors' MPE, SMACv2 (``continuing_episode: False``) or Gold
Miner wrappers puts ``episode_limit`` in ``info``, so files their runner wrote flag a time-limit end as
terminated and it is imported as such.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mafis_jax.data.demonstrations import (
    Demonstrations,
    DemonstrationsError,
    validate_demonstrations,
)

__all__ = ["import_continuous_transitions", "import_pymarl_episodes", "CONTINUOUS_KEYS", "PYMARL_KEYS"]

CONTINUOUS_KEYS = ("obs", "actions", "rewards", "share_obs", "terminated", "next_obs", "next_share_obs")
PYMARL_KEYS = ("state", "obs", "actions", "avail_actions", "reward", "terminated", "filled")


def _read(path: Path, keys: tuple[str, ...], rows: int | None = None) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise DemonstrationsError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DemonstrationsError(f"{path}: not a readable HDF5 file: {e}") from e
    with f:
        out = {}
        for k in keys:
            if k not in f:
                raise DemonstrationsError(f"{path}: field {k!r} missing (expected {', '.join(keys)})")
            out[k] = f[k][:rows] if rows is not None else f[k][()]
    return out


def _expect(path: Path, name: str, x: np.ndarray, shape: tuple) -> None:
    """shape entries: int (exact) or None (any)."""
    ok = x.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, x.shape, strict=True))
    if not ok:
        want = "[" + ", ".join("?" if s is None else str(s) for s in shape) + "]"
        raise DemonstrationsError(f"{path}: field {name!r} has shape {x.shape}, expected {want}")


def import_continuous_transitions(
    path: str | Path, max_rows: int | None = 20000, env: Any = None, atol: float = 1e-6
) -> Demonstrations:
    """Read the authors' continuous flat-transition file as episodes.

    Args:
        path: the ``{scenario}.h5`` file.
        max_rows: use only the first rows (the authors used 20000); None = all.
        env: validate the result against it when given.
        atol: tolerance of the ``next_obs[i] == obs[i + 1]`` continuity test.
    Returns:
        Demonstrations with E episodes padded to the longest (T = its length).
    """
    path = Path(path)
    d = _read(path, CONTINUOUS_KEYS, max_rows)
    obs = d["obs"].astype(np.float32)
    if obs.ndim != 3:
        raise DemonstrationsError(f"{path}: field 'obs' has shape {obs.shape}, expected [N, n, o]")
    N, n, o = obs.shape
    _expect(path, "actions", d["actions"], (N, n, None))
    _expect(path, "rewards", d["rewards"], (N, n, 1))
    _expect(path, "share_obs", d["share_obs"], (N, n, None))
    _expect(path, "next_obs", d["next_obs"], (N, n, o))
    _expect(path, "next_share_obs", d["next_share_obs"], d["share_obs"].shape)
    term_raw = np.asarray(d["terminated"])
    if term_raw.ndim == 3 and term_raw.shape[-1] == 1:
        term_raw = term_raw[..., 0]
    _expect(path, "terminated", term_raw, (N, n))
    terminated = term_raw.astype(bool).any(axis=1)
    next_obs = d["next_obs"].astype(np.float32)

    # An episode ends at row i if it terminates, or the next row does not continue it.
    continues = np.zeros(N, bool)
    if N > 1:
        continues[:-1] = np.all(np.isclose(next_obs[:-1], obs[1:], atol=atol, rtol=0), axis=(1, 2))
    ends = terminated | ~continues
    ends[-1] = True
    stops = np.flatnonzero(ends) + 1
    starts = np.concatenate([[0], stops[:-1]])
    lengths = stops - starts
    E, T = len(starts), int(lengths.max())

    gs = d["share_obs"][:, 0].astype(np.float32)
    next_gs = d["next_share_obs"][:, 0].astype(np.float32)
    a = d["actions"].astype(np.float32)
    r = d["rewards"][..., 0].astype(np.float32)
    s = gs.shape[-1]
    out = {
        "obs": np.zeros((E, T + 1, n, o), np.float32),
        "global_state": np.zeros((E, T + 1, s), np.float32),
        "actions": np.zeros((E, T, n, a.shape[-1]), np.float32),
        "rewards": np.zeros((E, T, n), np.float32),
        "terminated": np.zeros((E, T), bool),
        "truncated": np.zeros((E, T), bool),
        "mask": np.zeros((E, T), bool),
    }
    for e, (b, L) in enumerate(zip(starts, lengths, strict=True)):
        sl = slice(b, b + L)
        out["obs"][e, :L] = obs[sl]
        out["obs"][e, L:] = next_obs[b + L - 1]  # the true last obs, repeated as padding
        out["global_state"][e, :L] = gs[sl]
        out["global_state"][e, L:] = next_gs[b + L - 1]
        out["actions"][e, :L] = a[sl]
        out["rewards"][e, :L] = r[sl]
        out["mask"][e, :L] = True
        if terminated[b + L - 1]:
            out["terminated"][e, L - 1] = True
        else:
            out["truncated"][e, L - 1] = True
    demos = Demonstrations(avail_actions=None, **out)
    return validate_demonstrations(demos, env)


def import_pymarl_episodes(
    path: str | Path, max_episodes: int | None = 100, env: Any = None
) -> Demonstrations:
    """Read a pymarl episode batch (the authors' discrete datasets) as Demonstrations.

    Args:
        path: the HDF5 file with pymarl's ``EpisodeBatch`` fields.
        max_episodes: use the first episodes only (the authors used 100); None = all.
        env: validate the result against it when given.
    Returns:
        Demonstrations with T = pymarl's T - 1 transitions.
    """
    path = Path(path)
    d = _read(path, PYMARL_KEYS, max_episodes)
    obs = d["obs"].astype(np.float32)
    if obs.ndim != 4:
        raise DemonstrationsError(f"{path}: field 'obs' has shape {obs.shape}, expected [E, T, n, o]")
    E, T1, n, _ = obs.shape
    if T1 < 2:
        raise DemonstrationsError(f"{path}: field 'obs' needs T >= 2 time slots, got {T1}")
    T = T1 - 1
    _expect(path, "state", d["state"], (E, T1, None))
    _expect(path, "actions", d["actions"], (E, T1, n, 1))
    _expect(path, "avail_actions", d["avail_actions"], (E, T1, n, None))
    for k in ("reward", "terminated", "filled"):
        _expect(path, k, d[k], (E, T1, 1))
    filled = d["filled"][..., 0].astype(bool)
    mask = filled[:, :-1] & filled[:, 1:]
    term = d["terminated"][:, :T, 0].astype(bool) & mask
    # steps after a termination are not real, whatever `filled` says
    after_term = np.cumsum(term, axis=1) - term > 0
    mask &= ~after_term
    lengths = mask.sum(axis=1)
    if np.any(lengths == 0):
        e = int(np.argmin(lengths))
        raise DemonstrationsError(f"{path}: field 'filled': episode {e} has no complete transition")
    last = np.zeros_like(mask)
    last[np.arange(E), lengths - 1] = True
    terminated = term & last
    truncated = last & ~terminated
    actions = np.where(mask[..., None], d["actions"][:, :T, :, 0], 0).astype(np.int32)
    reward = d["reward"][:, :T, 0].astype(np.float32) * mask
    avail = d["avail_actions"].astype(bool)
    state = d["state"].astype(np.float32)
    # pad past the last observation with it (pymarl leaves zeros there)
    idx = np.minimum(np.arange(T1)[None, :], lengths[:, None])
    take = lambda x: np.take_along_axis(x, idx.reshape(idx.shape + (1,) * (x.ndim - 2)), axis=1)
    demos = Demonstrations(
        obs=take(obs),
        global_state=take(state),
        actions=actions,
        avail_actions=take(avail),
        rewards=np.repeat(reward[..., None], n, axis=-1),
        terminated=terminated,
        truncated=truncated,
        mask=mask,
    )
    return validate_demonstrations(demos, env)
