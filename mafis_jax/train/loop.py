"""The host loop: :func:`run_training` drives a :class:`~mafis_jax.train.core.TrainProgram` chunk by chunk.

``jit(vmap(chunk))`` over seeds with the state donated, and between chunks metrics to
JSONL/TensorBoard, diagnostics, periodic evaluation of the decentralized policy, an orbax
checkpoint and progress; it resumes from the run directory's latest checkpoint (when
:func:`mafis_jax.runs.check_resumable` agrees) and stops on a non-finite loss.

Checkpoints hold the algorithm's TrainState **stacked over seeds** (leading axis
``num_seeds``), at step 0 and after every chunk; see :mod:`mafis_jax.checkpoint`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mafis_jax import checkpoint as ckpt
from mafis_jax.config import RunConfig
from mafis_jax.evaluate import make_seed_evaluator, summarize, write_eval
from mafis_jax.hardware import available_memory_bytes
from mafis_jax.logging import MetricsLogger, progress_bar
from mafis_jax.runs import ONLINE_DIR, RunRecord, check_resumable, data_fingerprint, write_record
from mafis_jax.sharding import seed_placement
from mafis_jax.train.core import TrainProgram, offline_program, seed_keys, split_root

__all__ = ["NonFiniteLossError", "RunMemoryError", "TrainResult", "check_memory", "run_training"]


class NonFiniteLossError(RuntimeError):
    """Training produced a non-finite loss or parameters; the run stopped (see message)."""


class RunMemoryError(ValueError):
    """A run's state would not fit the memory of the devices it runs on (see message)."""


PEAK_STATE_FACTOR = 3.0
"""Peak memory of a run as a multiple of its training state (all seeds). Online runs hold
their replay in the state, and XLA's working copies and the checkpoint's host copy come on
top. Measured on 2 CPU cores: SMACv2 terran_10_vs_11 online with 5 seeds and 1000-episode
replays (a 7.7 GB state) was killed by the kernel at 24 GB resident, over 3x its state;
terran_5_vs_5 with 2 seeds peaked 0.96 GB above the same run with a 10-episode replay at 1000
episodes (0.80 GB of state) and 2.55 GB above it at 2000 (1.61 GB): 1.2x and 1.6x the state's
growth (``python -m experiments.online_memory_probe``,
``experiments/results/online_memory_probe_cpu.json``)."""

SKIP_MEMORY_CHECK = "MAFIS_SKIP_MEMORY_CHECK"
"""Environment variable: set to 1 to start a run that :func:`check_memory` refuses."""


def _leaf_bytes(leaf) -> int:
    return int(np.prod(leaf.shape)) * leaf.dtype.itemsize  # typed PRNG keys: their key data's bytes


def check_memory(state_shape: Any, num_seeds: int, available: int | None, where: str = "the device") -> int:
    """Refuse a run whose training state will not fit before allocating it.

    Args:
        state_shape: the stacked state's shapes (``jax.eval_shape`` of the vmapped init).
        num_seeds: seeds in it (for the message).
        available: bytes free on the devices (:func:`mafis_jax.hardware.available_memory_bytes`);
            None skips the check.
        where: the devices, for the message.
    Returns:
        The state's size in bytes.
    Raises:
        RunMemoryError: ``PEAK_STATE_FACTOR`` times the state exceeds ``available``; the
            message names the largest leaf and what to lower.
    """
    leaves = jax.tree_util.tree_flatten_with_path(state_shape)[0]
    sizes = [(_leaf_bytes(x), jax.tree_util.keystr(path)) for path, x in leaves if hasattr(x, "shape")]
    total = sum(b for b, _ in sizes)
    if available is None or os.environ.get(SKIP_MEMORY_CHECK) == "1":
        return total
    if PEAK_STATE_FACTOR * total > available:
        big, name = max(sizes)
        gb = lambda b: f"{b / 1e9:.2f} GB"
        raise RunMemoryError(
            f"the training state of {num_seeds} seed(s) takes {gb(total)} (largest leaf {name}: "
            f"{gb(big)}); a run peaks near {PEAK_STATE_FACTOR:g}x its state, {gb(PEAK_STATE_FACTOR * total)}, "
            f"but {where} has {gb(available)} free. Lower the replay capacity "
            f"(--online.buffer-capacity; experiments.online --buffer-capacity) or train fewer seeds "
            f"at once; set {SKIP_MEMORY_CHECK}=1 to try anyway"
        )
    return total


def _policy_params(algo, state):
    fn = getattr(algo, "policy_params", None)
    return fn(state) if fn is not None else state.params


def _all_finite(tree) -> jax.Array:
    leaves = [
        jnp.all(jnp.isfinite(x))
        for x in jax.tree.leaves(tree)
        if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)
    ]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


@dataclass(frozen=True)
class TrainResult:
    """What :func:`run_training` returns.

    Attributes:
        run_dir: the run directory.
        state: the final TrainState, stacked over seeds.
        num_updates: updates done per seed.
        metrics: the last chunk's logged metrics per seed (``[{name: float}]``).
        evaluation: the final evaluation summary (``mafis_jax.evaluate.summarize``), or
            None without an environment or when the run stopped early.
    """

    run_dir: Path
    state: Any
    num_updates: int
    metrics: list[dict[str, float]]
    evaluation: dict[str, Any] | None
    finished: bool = True
    """False when ``time_limit_s`` stopped the run early (rerun to resume)."""
    final_stats: Any = None
    """The final evaluation's per-episode ``EpisodeStats`` (fields [S, E]) behind
    ``evaluation`` (callers slice it, e.g. Table 1's first 10 episodes per seed), or None."""


def run_training(
    run_cfg: RunConfig,
    algo,
    demos,
    run_dir: str | Path,
    *,
    config: RunRecord | dict[str, Any] | None = None,
    env=None,
    quiet: bool = False,
    print_fn: Callable[[str], None] = print,
    time_limit_s: float | None = None,
    program: TrainProgram | None = None,
    root_keys: jax.Array | None = None,
    prepare: Callable[[Any], Any] | None = None,
) -> TrainResult:
    """Train every seed to ``run_cfg.num_updates`` updates, resuming from ``run_dir``.

    Args:
        run_cfg: the run (budget, seeds, chunks, evaluation, checkpoints).
        algo: an ``Algo`` (init, sample_batch, update, policy_step, init_carry, diagnostics).
        demos: the demonstrations (numpy or device arrays); moved to the device once.
        run_dir: where config.json, metrics.jsonl, tb/, checkpoints/ and eval.json go. If
            it already has a checkpoint, training resumes from the latest one (exactly:
            the result equals an uninterrupted run), provided the saved record is the same
            run (:func:`mafis_jax.runs.check_resumable`: algorithm and its config, env,
            seeds, mode, the demonstrations' contents).
        config: the :class:`~mafis_jax.runs.RunRecord` to write to config.json (or its
            dict); its ``run`` and ``data_fingerprint`` are set here from ``run_cfg`` and
            ``demos``.
        env: the base environment for evaluation; None skips evaluation.
        quiet: no progress bar and no printing.
        print_fn: where status lines go.
        time_limit_s: stop after the first chunk that ends past this many seconds (its
            checkpoint written, no final evaluation): a long run split into bounded
            commands, each resuming the last (``TrainResult.finished`` is False).
        program: what to run (default :func:`~mafis_jax.train.core.offline_program`;
            :func:`~mafis_jax.train.online.online_program` for online MAFIS); ``TrainResult.state`` is its carry.
        root_keys: key[S], each seed's root key (default ``seed_keys(run_cfg)``): a sweep
            gives every grid point the same seeds.
        prepare: ``carry[S] -> carry[S]`` applied to a new run's stacked initial carry
            before its step-0 checkpoint (a sweep writes each row's hyper-parameters).
    Returns:
        A :class:`TrainResult`.
    Raises:
        NonFiniteLossError: a chunk produced a non-finite loss or parameters; the run
            directory keeps the last good checkpoint (the one before that chunk).
        ConfigMismatchError: ``run_dir`` holds a different run.
    """
    run_dir = Path(run_dir)
    say = (lambda s: None) if quiet else print_fn
    if config is None:
        config = RunRecord(algo=getattr(algo, "name", "train"))
    record = config if isinstance(config, RunRecord) else RunRecord.from_dict(config)
    record = record.replace(run=run_cfg, data_fingerprint=data_fingerprint(demos))
    # seeds sharded over jax.devices() (mafis_jax.sharding); one device: plain device_put
    placement = seed_placement(run_cfg.num_seeds, enabled=run_cfg.shard_seeds)
    for line in (placement.note, placement.mesh is not None and placement.describe()):
        if line:
            say(line)
    data = placement.replicate(demos)
    keys = placement.shard(jax.vmap(split_root)(seed_keys(run_cfg) if root_keys is None else root_keys))
    program = program or offline_program(algo)
    init_fn = jax.jit(jax.vmap(program.init, in_axes=(0, None)))
    target = jax.eval_shape(init_fn, keys.init, data)
    devices = placement.devices
    where = "this host's RAM" if devices[0].platform == "cpu" else f"{len(devices)} {devices[0].platform} device(s)"
    check_memory(target, run_cfg.num_seeds, available_memory_bytes(devices), where=where)
    learner_of = program.learner  # structural: works on the stacked carry

    def save(step, state):
        ckpt.save_checkpoint(run_dir, step, learner_of(state), max_to_keep=run_cfg.max_checkpoints)
        if program.rest is not None:
            ckpt.save_checkpoint(
                run_dir / ONLINE_DIR, step, program.rest(state),
                max_to_keep=run_cfg.max_checkpoints,
            )

    start = ckpt.latest_step(run_dir)
    if start is None:
        state = init_fn(keys.init, data)
        if prepare is not None:
            state = prepare(state)
        write_record(run_dir, record)
        save(0, state)
        start = 0
    else:
        check_resumable(run_dir, record)
        state = ckpt.restore_checkpoint(run_dir, learner_of(target), start)
        if program.rest is not None:
            rest = ckpt.restore_checkpoint(run_dir / ONLINE_DIR, program.rest(target), start)
            state = program.join(state, rest)
        write_record(run_dir, record)  # num_updates etc. may have grown
        say(f"resuming {run_dir} from update {start}")
    state = placement.shard(state)  # checkpoints hold host arrays, whatever the devices

    chunk_fns: dict[int, Callable] = {}

    def chunk_fn(n: int) -> Callable:
        if n not in chunk_fns:
            chunk = jax.vmap(program.make_chunk(n), in_axes=(0, 0, None, None))
            chunk_fns[n] = jax.jit(chunk, donate_argnums=(0,))
        return chunk_fns[n]

    diagnostics_fn = getattr(algo, "diagnostics", None)
    diagnostics_fn = diagnostics_fn and jax.jit(jax.vmap(diagnostics_fn, in_axes=(0, None)))
    finite_fn = jax.jit(jax.vmap(_all_finite))
    evaluator = final_evaluator = None
    if env is not None and run_cfg.eval_every and run_cfg.eval_episodes:
        evaluator = make_seed_evaluator(
            env, algo.policy_step, algo.init_carry, run_cfg.eval_episodes
        )
    if env is not None:
        # The same episode count is the same program: reuse it (and, below, its stats at the
        # last update, which the final evaluation would only recompute with the same keys).
        same = evaluator is not None and run_cfg.final_eval_episodes == run_cfg.eval_episodes
        final_evaluator = evaluator if same else make_seed_evaluator(
            env, algo.policy_step, algo.init_carry, run_cfg.final_eval_episodes
        )

    def evaluate(fn, step):
        eval_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys.eval, step)
        return jax.device_get(fn(_policy_params(algo, learner_of(state)), eval_keys))

    step = start
    last: list[dict[str, float]] = []
    last_eval: tuple[int, Any] | None = None
    with (
        MetricsLogger(run_dir) as logger,
        progress_bar(
            run_cfg.num_updates,
            initial=start,
            description=record.algo,
            keys=["train/loss", "eval/return"],
            disable=quiet,
        ) as bar,
    ):
        t_start = time.perf_counter()
        while step < run_cfg.num_updates:
            if (
                time_limit_s is not None
                and step > start
                and time.perf_counter() - t_start > time_limit_s
            ):
                break
            n = min(run_cfg.updates_per_chunk, run_cfg.num_updates - step)
            t0 = time.perf_counter()
            state, metrics = chunk_fn(n)(state, keys.train, jnp.asarray(step, jnp.int32), data)
            metrics = jax.device_get(metrics)
            seconds = time.perf_counter() - t0
            if "loss" not in metrics:
                raise KeyError(f"{type(algo).__name__}.update must return a 'loss' metric")
            finite = np.isfinite(np.asarray(metrics["loss"])) & np.asarray(finite_fn(learner_of(state)))
            logged = {f"train/{k}": v for k, v in metrics.items()}
            logged["train/updates_per_second"] = np.full(run_cfg.num_seeds, n / seconds)
            if program.transitions_per_update:
                logged["train/env_steps_per_second"] = np.full(
                    run_cfg.num_seeds, n * program.transitions_per_update / seconds
                )
            if not finite.all():
                logger.log_seeds(step + n, logged)
                bad = [i for i in range(run_cfg.num_seeds) if not finite[i]]
                raise NonFiniteLossError(
                    f"non-finite loss or parameters in updates {step}..{step + n} for seed(s) "
                    f"{bad} (loss {np.asarray(metrics['loss']).tolist()}); the run stopped. "
                    f"The last good checkpoint is update {step} in {run_dir / ckpt.CHECKPOINT_DIR}; "
                    f"lower the learning rate or check the data."
                )
            step += n
            if diagnostics_fn is not None:
                logged.update(
                    {
                        f"diag/{k}": v
                        for k, v in jax.device_get(diagnostics_fn(learner_of(state), data)).items()
                    }
                )
            due = evaluator is not None and (
                step // run_cfg.eval_every > (step - n) // run_cfg.eval_every
            )
            if due:
                stats = evaluate(evaluator, step)
                last_eval = (step, stats)
                logged["eval/return"] = stats.returns.mean(axis=-1)
                logged["eval/return_24"] = stats.returns_24.mean(axis=-1)
            last = logger.log_seeds(step, logged)
            save(step, state)
            bar.update(n, {k: float(np.mean(v)) for k, v in logged.items()})

    evaluation = None
    if step < run_cfg.num_updates:
        say(f"time limit: stopped at update {step} of {run_cfg.num_updates}; run again to resume")
        return TrainResult(
            run_dir=run_dir,
            state=state,
            num_updates=step,
            metrics=last,
            evaluation=None,
            finished=False,
        )
    final_stats = None
    if final_evaluator is not None:
        if final_evaluator is evaluator and last_eval is not None and last_eval[0] == step:
            final_stats = last_eval[1]
        else:
            final_stats = evaluate(final_evaluator, step)
        evaluation = summarize(final_stats, step=step, source="train")
        write_eval(run_dir, evaluation)
    return TrainResult(
        run_dir=run_dir, state=state, num_updates=step, metrics=last, evaluation=evaluation,
        final_stats=final_stats,
    )
