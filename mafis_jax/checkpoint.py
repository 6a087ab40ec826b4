"""Run directories on disk: orbax checkpoints, the resolved ``config.json``, policy params.

Layout of a run directory::

    run_dir/config.json          the run record (mafis_jax.runs.RunRecord; write_config / read_config)
    run_dir/checkpoints/<step>/  one orbax checkpoint per saved step (save_checkpoint)
    run_dir/metrics.jsonl, tb/   written by mafis_jax.logging.MetricsLogger
    run_dir/eval.json            the final evaluation, written once by training
    run_dir/eval_*.json          later evaluations by ``mafis eval``

Checkpoints are written by orbax into a temporary directory and renamed once complete,
so an interrupted save never leaves a step that :func:`latest_step` would pick up.
Typed PRNG keys (``jax.random.key``) are stored as their raw key data and rewrapped on
restore, so any pytree the trainer carries can be saved as is.

The trainer (mafis_jax.train) saves the algorithm's TrainState, a pytree whose leaves are
**stacked over seeds** (leading axis ``S = run["num_seeds"]`` of config.json, even when
``S == 1``); :func:`restore_params_for_policy` slices one seed back out for ``load_policy``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

__all__ = [
    "CheckpointError",
    "save_checkpoint",
    "restore_checkpoint",
    "latest_step",
    "all_steps",
    "write_config",
    "read_config",
    "restore_params_for_policy",
    "CHECKPOINT_DIR",
    "CONFIG_FILE",
]

CHECKPOINT_DIR = "checkpoints"
CONFIG_FILE = "config.json"


class CheckpointError(FileNotFoundError):
    """A run directory has no (matching) checkpoint or config; the message says which."""


def _manager(run_dir: str | Path, max_to_keep: int | None = None) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(
        create=True, enable_async_checkpointing=False, max_to_keep=max_to_keep
    )
    return ocp.CheckpointManager(Path(run_dir).absolute() / CHECKPOINT_DIR, options=options)


def _is_key(x: Any) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _to_storable(tree: Any) -> Any:
    """Typed keys -> uint32 key data; everything else -> an array.

    Zero-size arrays (e.g. MJX's ``act`` of a model without actuator activations, in an
    online run's env state) become one-element placeholders, since orbax refuses to save
    them; :func:`restore_checkpoint` rebuilds them from the target's shape.
    """

    def leaf(x):
        if _is_key(x):
            return jax.random.key_data(x)
        x = np.asarray(x)
        return np.zeros((1,), x.dtype) if x.size == 0 else x

    return jax.tree.map(leaf, tree)


def _is_empty(x: Any) -> bool:
    return not _is_key(x) and 0 in tuple(np.shape(x))


def _abstract_target(target: Any) -> Any:
    """The restore target with keys replaced by their key-data shapes.

    Every leaf is placed on this process's first device, so a checkpoint written on a GPU
    restores on a CPU-only machine (orbax otherwise refuses a different device topology).
    """
    sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])

    def leaf(x):
        if _is_key(x):
            s = jax.eval_shape(jax.random.key_data, x)
            return jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding)
        if _is_empty(x):  # saved as a one-element placeholder (see _to_storable)
            return jax.ShapeDtypeStruct((1,), x.dtype, sharding=sharding)
        if hasattr(x, "shape") and hasattr(x, "dtype"):
            return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding)
        return jax.ShapeDtypeStruct(np.shape(x), np.result_type(x), sharding=sharding)

    return jax.tree.map(leaf, target)


def _key_impl(x: Any) -> Any:
    try:
        return jax.random.key_impl(x)
    except (TypeError, AttributeError):  # a ShapeDtypeStruct of keys
        return x.dtype._impl


def save_checkpoint(
    run_dir: str | Path, step: int, pytree: Any, *, max_to_keep: int | None = None
) -> Path:
    """Save ``pytree`` as checkpoint ``step`` of ``run_dir`` (atomic; blocking).

    Args:
        run_dir: the run directory (created if missing).
        step: a non-negative integer, usually the number of updates done.
        pytree: any pytree of arrays (typed PRNG keys allowed).
        max_to_keep: keep only the newest this many checkpoints (None keeps all).
    Returns:
        The checkpoint's directory.
    Raises:
        ValueError: a negative step, or a step that already exists.
    """
    step = int(step)
    if step < 0:
        raise ValueError(f"save_checkpoint: step must be >= 0, got {step}")
    manager = _manager(run_dir, max_to_keep)
    try:
        if step in manager.all_steps():
            raise ValueError(f"save_checkpoint: {run_dir} already has a checkpoint at step {step}")
        manager.save(step, args=ocp.args.StandardSave(_to_storable(pytree)))
        manager.wait_until_finished()
    finally:
        manager.close()
    return Path(run_dir) / CHECKPOINT_DIR / str(step)


def all_steps(run_dir: str | Path) -> list[int]:
    """The completed checkpoint steps of ``run_dir``, ascending (``[]`` if none)."""
    if not (Path(run_dir) / CHECKPOINT_DIR).is_dir():
        return []
    manager = _manager(run_dir)
    try:
        return sorted(manager.all_steps())
    finally:
        manager.close()


def latest_step(run_dir: str | Path) -> int | None:
    """The newest completed checkpoint step of ``run_dir``, or None if it has none."""
    steps = all_steps(run_dir)
    return steps[-1] if steps else None


def restore_checkpoint(run_dir: str | Path, target: Any, step: int | None = None) -> Any:
    """Restore a checkpoint into the structure of ``target``.

    Args:
        run_dir: the run directory.
        target: a pytree with the saved structure, shapes and dtypes: concrete arrays or
            ``jax.ShapeDtypeStruct`` (e.g. from ``jax.eval_shape``); typed-key leaves come
            back as typed keys (of the target's key implementation). ``None`` restores the
            raw saved tree (nested dicts of arrays, keys as uint32 data).
        step: which checkpoint; None = the latest.
    Returns:
        The restored pytree (jax arrays).
    Raises:
        CheckpointError: no checkpoint at all, or none at ``step``.
        ValueError: the target's structure or shapes do not match what was saved.
    """
    steps = all_steps(run_dir)
    if not steps:
        raise CheckpointError(f"{run_dir}: no checkpoint in {Path(run_dir) / CHECKPOINT_DIR}")
    if step is None:
        step = steps[-1]
    if int(step) not in steps:
        raise CheckpointError(f"{run_dir}: no checkpoint at step {step}; saved steps: {steps}")
    manager = _manager(run_dir)
    try:
        if target is None:
            return manager.restore(int(step), args=ocp.args.StandardRestore())
        abstract = _abstract_target(target)
        try:
            restored = manager.restore(int(step), args=ocp.args.StandardRestore(abstract))
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(
                f"{run_dir}: checkpoint {step} does not match the target structure: {e}"
            ) from e
    finally:
        manager.close()
    def leaf(t, x):
        if _is_key(t):
            return jax.random.wrap_key_data(x, impl=_key_impl(t))
        return jnp.zeros(t.shape, t.dtype) if _is_empty(t) else x

    return jax.tree.map(leaf, target, restored)


def write_config(run_dir: str | Path, config: dict[str, Any]) -> Path:
    """Write ``run_dir/config.json`` atomically (temporary file, then rename).

    ``config`` must be JSON-serializable (plain dicts, lists, numbers, strings, None).
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(config, indent=2, sort_keys=True, allow_nan=False)
    fd, tmp = tempfile.mkstemp(dir=run_dir, prefix=".config.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, run_dir / CONFIG_FILE)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return run_dir / CONFIG_FILE


def read_config(run_dir: str | Path) -> dict[str, Any]:
    """Read ``run_dir/config.json``.

    Raises:
        CheckpointError: the file does not exist.
    """
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"{run_dir}: not a run directory (no {CONFIG_FILE})")
    return json.loads(path.read_text())


def restore_params_for_policy(
    run_dir: str | Path, target: Any = None, seed: int = 0, step: int | None = None
) -> Any:
    """One seed's saved training state, for a ``load_policy`` implementation.

    The trainer saves its state stacked over seeds (see the module docstring); this
    restores the stacked checkpoint and returns seed ``seed``'s slice.

    Args:
        run_dir: a run directory written by ``mafis train``.
        target: the *single-seed* structure of what was saved (e.g. the algorithm's
            ``TrainState`` from ``jax.eval_shape(algo.init, key, demos)``), or None to
            get the raw saved tree (nested dicts of arrays).
        seed: which seed (an index in ``0 .. run["num_seeds"] - 1``).
        step: which checkpoint; None = the latest.
    Returns:
        The seed's pytree, structured like ``target`` (or raw nested dicts).
    Raises:
        CheckpointError: no checkpoint; ValueError: ``seed`` out of range.
    """
    config = read_config(run_dir)
    num_seeds = int(config.get("run", {}).get("num_seeds", 1))
    if not 0 <= seed < num_seeds:
        raise ValueError(f"{run_dir}: seed {seed} out of range; the run has {num_seeds} seed(s)")
    if target is None:
        stacked = restore_checkpoint(run_dir, None, step)
    else:
        stacked_target = jax.tree.map(
            lambda x: jax.ShapeDtypeStruct((num_seeds, *np.shape(x)), x.dtype), target
        )
        stacked = restore_checkpoint(run_dir, stacked_target, step)
    return jax.tree.map(lambda x: x[seed], stacked)
