"""Training of an imitation algorithm, offline or online.

* :mod:`mafis_jax.train.core` — the pure trainer: compiled chunks of updates, the whole run
  as one program, the named keys of a seed, the :class:`TrainProgram` the host loop runs.
* :mod:`mafis_jax.train.online` — online MAFIS: environments and a replay buffer inside the
  compiled chunk.
* :mod:`mafis_jax.train.loop` — the host loop :func:`run_training`: logging, evaluation,
  checkpoints, resume, and a refusal of runs whose state would not fit in memory.

The run directory's record (config.json) and when a run resumes are :mod:`mafis_jax.runs`.
"""

from mafis_jax.runs import ConfigMismatchError, data_fingerprint
from mafis_jax.train.core import (
    RunKeys,
    TrainProgram,
    make_train,
    make_train_chunk,
    offline_program,
    seed_keys,
    split_root,
)
from mafis_jax.train.loop import NonFiniteLossError, RunMemoryError, TrainResult, run_training
from mafis_jax.train.online import (
    OnlineState,
    make_online_init,
    make_online_train_chunk,
    online_program,
)

__all__ = [
    "NonFiniteLossError",
    "RunMemoryError",
    "ConfigMismatchError",
    "RunKeys",
    "TrainResult",
    "TrainProgram",
    "OnlineState",
    "seed_keys",
    "split_root",
    "make_train_chunk",
    "make_train",
    "offline_program",
    "make_online_init",
    "make_online_train_chunk",
    "online_program",
    "run_training",
    "data_fingerprint",
]
