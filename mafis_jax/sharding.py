"""Seeds sharded across devices: a one-axis ``Mesh`` and ``NamedSharding`` of the seed axis.

The trainer (:mod:`mafis_jax.train`) runs ``jit(vmap(chunk))`` over a leading seed axis:
every carried pytree (the TrainState, the per-seed keys, the per-seed metrics) is stacked
over seeds, and seeds never talk to each other. Sharding that axis over the devices is
therefore pure data parallelism: each device holds ``num_seeds / num_devices`` seeds, the
demonstrations are replicated, and XLA's SPMD partitioner compiles the same program with
no collective in the update loop. Nothing here schedules work by hand.

Single host, several GPUs (automatic)::

    mafis train --seeds 8                    # 8 seeds over all of jax.devices()
    CUDA_VISIBLE_DEVICES=0,1 mafis train --seeds 8   # only two of them
    mafis train --seeds 8 --run.no-shard-seeds       # everything on the default device

``run_training`` builds a :class:`SeedPlacement` with :func:`seed_placement` from
``jax.devices()``: one device (or ``RunConfig.shard_seeds=False``) changes nothing. With
``D`` devices the number of seeds should be a multiple of ``D``; when it is not, the
trainer shards over the largest ``d <= D`` dividing ``num_seeds`` and says so (5 seeds on
4 GPUs run on 1: pass ``--seeds 8`` or ``--seeds 4`` to use them all). The library call
:func:`seed_mesh` / :func:`check_divisible` refuse instead, with a :class:`SeedShardingError`.

Checkpoints and metrics stay per seed and do not depend on the device count: the trainer
saves the state stacked over seeds (orbax, gathered to host numpy first), so a run
started on 4 GPUs resumes on 1 and vice versa, and ``metrics.jsonl`` has one line per
seed per chunk as before.

Results: each seed's computation is the same program on a smaller batch, so a sharded run
matches the unsharded one to float rounding (tests/test_sharding.py checks parameters,
metrics and checkpoints on 4 forced CPU devices, and states whether the match was bitwise).

Multi-host (**not tested here**: this project had one host to test on). Start one process
per host, and call :func:`initialize_multihost` (``jax.distributed.initialize``) before
anything else touches JAX; ``jax.devices()`` then lists every host's devices and
:func:`seed_mesh` spans them. Under SLURM, Open MPI or a TPU pod the arguments are found
automatically; elsewhere pass them::

    from mafis_jax.sharding import initialize_multihost
    initialize_multihost(coordinator_address="10.0.0.1:1234", num_processes=2, process_id=0)

:func:`shard_seeds` builds global arrays with ``jax.make_array_from_callback`` (each
process fills its own shards from the same host values, which every process computes
from the run's seed). The trainer's host loop, however, is single-process code: it reads
metrics with ``jax.device_get``, writes config.json / metrics.jsonl from every process and
gathers the state to host numpy before saving. A multi-host run needs those reads to go
through :meth:`SeedPlacement.gather` (``multihost_utils.process_allgather``) and the
writes to happen on process 0 only; until then, run one single-host job per host with a
disjoint ``--run.seed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = [
    "SEED_AXIS",
    "SeedShardingError",
    "SeedPlacement",
    "seed_mesh",
    "seed_sharding",
    "replicated_sharding",
    "check_divisible",
    "shard_seeds",
    "replicate",
    "seed_placement",
    "initialize_multihost",
]

SEED_AXIS = "seeds"
"""The mesh axis name of the seed (and hyper-parameter grid) axis."""


class SeedShardingError(ValueError):
    """The seeds cannot be split evenly over the devices (the message says how to fix it)."""


def seed_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A one-axis mesh ``("seeds",)`` over ``devices`` (default: all of ``jax.devices()``)."""
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise SeedShardingError("seed_mesh: no devices given")
    return Mesh(np.asarray(devices, dtype=object), (SEED_AXIS,))


def seed_sharding(mesh: Mesh) -> NamedSharding:
    """Leading (seed) axis split over the mesh, every other axis whole."""
    return NamedSharding(mesh, PartitionSpec(SEED_AXIS))


def replicated_sharding(mesh: Mesh) -> NamedSharding:
    """A full copy on every device of the mesh (the demonstrations)."""
    return NamedSharding(mesh, PartitionSpec())


def check_divisible(num_seeds: int, mesh: Mesh) -> None:
    """Raise :class:`SeedShardingError` unless ``num_seeds`` is a multiple of the mesh size."""
    num_devices = mesh.devices.size
    if num_seeds < 1 or num_seeds % num_devices:
        lower = (num_seeds // num_devices) * num_devices
        upper = -(-num_seeds // num_devices) * num_devices
        options = " or ".join(str(n) for n in dict.fromkeys((lower, upper)) if n >= num_devices)
        raise SeedShardingError(
            f"{num_seeds} seed(s) cannot be split evenly over {num_devices} devices: use "
            f"{options} seeds, restrict the visible devices (CUDA_VISIBLE_DEVICES), or turn "
            f"sharding off (RunConfig.shard_seeds=False, --run.no-shard-seeds)"
        )


def _leading_sizes(tree: Any) -> set[int]:
    return {int(np.shape(x)[0]) if np.ndim(x) else 0 for x in jax.tree.leaves(tree)}


def _put(x: Any, sharding: NamedSharding) -> jax.Array:
    if isinstance(x, jax.Array) and x.sharding == sharding:
        return x
    if jax.process_count() == 1:
        return jax.device_put(x, sharding)
    # multi-host: every process holds the same host value; each fills its own shards
    is_key = jax.dtypes.issubdtype(getattr(x, "dtype", np.float32), jax.dtypes.prng_key)
    impl = jax.random.key_impl(x) if is_key else None
    host = np.asarray(jax.random.key_data(x) if is_key else x)
    out = jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])
    return jax.random.wrap_key_data(out, impl=impl) if is_key else out


def shard_seeds(tree: Any, mesh: Mesh) -> Any:
    """Place every leaf of a seed-stacked pytree with its leading axis split over ``mesh``.

    Args:
        tree: a pytree whose array leaves all have the same leading size S (seeds);
            typed PRNG keys are fine.
        mesh: from :func:`seed_mesh`.
    Returns:
        The same pytree of ``jax.Array`` with ``NamedSharding(mesh, P("seeds"))``.
    Raises:
        SeedShardingError: a scalar leaf, leaves with different leading sizes, or S not a
            multiple of the mesh size.
    """
    sizes = _leading_sizes(tree)
    if 0 in sizes or len(sizes) > 1:
        raise SeedShardingError(
            f"shard_seeds: every leaf needs the same leading seed axis, got leading sizes "
            f"{sorted(sizes)} (0 = a scalar leaf)"
        )
    if sizes:
        check_divisible(sizes.pop(), mesh)
    sharding = seed_sharding(mesh)
    return jax.tree.map(lambda x: _put(x, sharding), tree)


def replicate(tree: Any, mesh: Mesh) -> Any:
    """A full copy of every leaf on every device of ``mesh``."""
    sharding = replicated_sharding(mesh)
    return jax.tree.map(lambda x: _put(x, sharding), tree)


@dataclass(frozen=True)
class SeedPlacement:
    """Where the trainer puts seed-stacked pytrees and the shared data.

    ``mesh is None`` means one device: :meth:`shard` and :meth:`replicate` are plain
    ``jax.device_put`` to the default device, exactly what an unsharded run does.

    Attributes:
        mesh: the ``("seeds",)`` mesh, or None.
        note: why fewer devices than available are used (printed by the trainer), or None.
    """

    mesh: Mesh | None = None
    note: str | None = None

    @property
    def devices(self) -> list[jax.Device]:
        """The devices that hold the seeds (no mesh: the default device)."""
        return jax.devices()[:1] if self.mesh is None else list(self.mesh.devices.flat)

    @property
    def num_devices(self) -> int:
        return len(self.devices)

    def shard(self, tree: Any) -> Any:
        """Seed-stacked pytree -> device arrays, leading axis split over the mesh."""
        return jax.device_put(tree) if self.mesh is None else shard_seeds(tree, self.mesh)

    def replicate(self, tree: Any) -> Any:
        """Shared pytree (demonstrations) -> device arrays, a copy on every mesh device."""
        return jax.device_put(tree) if self.mesh is None else replicate(tree, self.mesh)

    def gather(self, tree: Any) -> Any:
        """Device arrays -> host numpy, also for arrays spread over several processes."""
        if jax.process_count() == 1:
            return jax.device_get(tree)
        return multihost_utils.process_allgather(tree, tiled=True)

    def describe(self) -> str:
        """One line: how many devices of which kind hold the seeds."""
        if self.mesh is None:
            return "seeds on one device"
        kinds = sorted({d.device_kind for d in self.mesh.devices.flat})
        return f"seeds sharded over {self.num_devices} devices ({', '.join(kinds)})"


def seed_placement(
    num_seeds: int,
    *,
    enabled: bool = True,
    devices: Sequence[jax.Device] | None = None,
) -> SeedPlacement:
    """The trainer's automatic choice: shard the seeds over ``devices`` when there are several.

    Args:
        num_seeds: S, the seeds trained together.
        enabled: False keeps everything on the default device.
        devices: candidate devices (default: ``jax.devices()``).
    Returns:
        A :class:`SeedPlacement` over the first ``d`` devices, ``d`` the largest number
        ``<= len(devices)`` dividing ``num_seeds`` (``note`` says so when ``d`` is smaller);
        no mesh when ``d == 1`` or sharding is off.
    """
    if num_seeds < 1:
        raise SeedShardingError(f"seed_placement: num_seeds must be >= 1, got {num_seeds}")
    devices = list(jax.devices() if devices is None else devices)
    if not enabled or len(devices) <= 1:
        return SeedPlacement()
    d = max(k for k in range(1, min(len(devices), num_seeds) + 1) if num_seeds % k == 0)
    note = None
    if d < len(devices):
        note = (
            f"{num_seeds} seed(s) do not split evenly over {len(devices)} devices: using "
            f"{d} of them (a multiple of {len(devices)} seeds uses all)"
        )
    if d == 1:
        return SeedPlacement(note=note)
    return SeedPlacement(mesh=seed_mesh(devices[:d]), note=note)


def initialize_multihost(**kwargs: Any) -> None:
    """``jax.distributed.initialize(**kwargs)`` for a multi-host run (untested here).

    Call it first thing in every process (before any other JAX call). Without arguments
    JAX detects SLURM, Open MPI and Cloud TPU settings; otherwise pass
    ``coordinator_address="host:port"``, ``num_processes`` and ``process_id``. See the
    module docstring for what the trainer's host loop still assumes about one process.
    """
    jax.distributed.initialize(**kwargs)
