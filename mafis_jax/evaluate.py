"""Evaluation of decentralized policies: returns over whole episodes, ``mafis eval``.

Episodes are rolled by :mod:`mafis_jax.rollout` (one jitted, vmapped scan). Returns follow
its two conventions: ``return`` sums the mean-over-agents reward over every step; for MPE
``return_24`` sums the first 24 steps only, the convention of the paper's Table 1.

``mafis eval RUN_DIR --episodes 100`` opens the run with ``load_policy`` (any algorithm:
MAFIS, BC, an expert) and evaluates every seed of the run. It never touches the run's own
``eval.json`` (the final evaluation training wrote): its summary goes to ``--out`` or to a
new file in the run directory named by its settings (:func:`eval_file_name`).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
import tyro

from envs import make
from mafis_jax import checkpoint as ckpt
from mafis_jax.errors import command, refuse_existing
from mafis_jax.policy import load_policy
from mafis_jax.rollout import make_rollout
from mafis_jax.runs import RunRecord

__all__ = [
    "make_seed_evaluator", "summarize", "write_eval", "evaluate_run", "eval_file_name", "EVAL_FILE",
    "main",
]

EVAL_FILE = "eval.json"
"""The final evaluation of a run, written once by training."""


def make_seed_evaluator(env, policy_step, init_carry, num_episodes: int) -> Callable:
    """Evaluation of stacked per-seed params: ``fn(params[S], keys[S]) -> EpisodeStats[S, E]``.

    Args:
        env: the base environment.
        policy_step: ``(params, key, carry, obs, avail, first) -> (carry, actions)``.
        init_carry: ``() -> carry`` (or the carry).
        num_episodes: E, episodes per seed.
    Returns:
        A jitted function of params stacked over seeds and key[S]; the stats' fields are
        f32[S, E] (``lengths`` i32[S, E]).
    """
    single = make_rollout(env, policy_step, init_carry, num_episodes, record=False)

    @jax.jit
    def run(params, keys):
        return jax.vmap(lambda p, k: single(p, k)[1])(params, keys)

    return run


def summarize(stats, **extra: Any) -> dict[str, Any]:
    """EpisodeStats stacked [S, E] (or [E]) -> a JSON-able summary.

    Keys: ``return_mean``/``return_std`` over all episodes of all seeds,
    ``return_24_mean``/``return_24_std``, ``length_mean``, ``num_seeds``,
    ``episodes_per_seed``, ``per_seed`` (each seed's means), ``win_rate`` (and per seed) where
    the env reports wins (SMACv2), plus ``extra``.
    """
    returns = np.atleast_2d(np.asarray(stats.returns, np.float64))
    returns_24 = np.atleast_2d(np.asarray(stats.returns_24, np.float64))
    lengths = np.atleast_2d(np.asarray(stats.lengths, np.float64))
    out = {
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "return_24_mean": float(returns_24.mean()),
        "return_24_std": float(returns_24.std()),
        "length_mean": float(lengths.mean()),
        "num_seeds": int(returns.shape[0]),
        "episodes_per_seed": int(returns.shape[1]),
        "per_seed": {
            "return_mean": returns.mean(axis=1).tolist(),
            "return_24_mean": returns_24.mean(axis=1).tolist(),
        },
    }
    if getattr(stats, "wins", None) is not None:
        wins = np.atleast_2d(np.asarray(stats.wins, np.float64))
        out["win_rate"] = float(wins.mean())
        out["per_seed"]["win_rate"] = wins.mean(axis=1).tolist()
    out.update(extra)
    return out


def write_eval(run_dir: str | Path, summary: dict[str, Any], name: str = EVAL_FILE) -> Path:
    """Write ``run_dir/<name>`` (default eval.json) atomically."""
    path = Path(run_dir) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".eval.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(summary, f, indent=2, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)
    return path


def eval_file_name(episodes: int, seed: int, step: int | None, policy_seed: int | None = None) -> str:
    """The file ``mafis eval`` writes in the run directory: its settings in the name, e.g.
    ``eval_100ep_seed0_step3000.json`` (``_policy1`` when only one trained seed is evaluated)."""
    name = f"eval_{episodes}ep_seed{seed}_step{step}"
    return name + (f"_policy{policy_seed}" if policy_seed is not None else "") + ".json"


def evaluate_run(
    run_dir: str | Path,
    *,
    episodes: int = 100,
    seed: int = 0,
    policy_seeds: list[int] | None = None,
    env_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Evaluate a run directory's policy (each of its seeds) in its environment.

    Args:
        run_dir: a run directory with config.json (MAFIS, BC or expert).
        episodes: episodes per policy seed.
        seed: the evaluation key is ``jax.random.key(seed)`` (folded with the policy seed).
        policy_seeds: which trained seeds to evaluate (default: all of
            ``config["run"]["num_seeds"]``); the loader gets ``config["policy_seed"]``.
        env_options: override config.json's ``env_options``.
    Returns:
        The :func:`summarize` dict, with ``env_id``, ``algo`` and ``checkpoint_step``.
    """
    run_dir = Path(run_dir)
    config = ckpt.read_config(run_dir)
    record = RunRecord.from_dict(config)
    num_seeds = record.num_seeds
    policy_seeds = list(range(num_seeds)) if policy_seeds is None else list(policy_seeds)
    options = record.env_options if env_options is None else env_options
    env = None
    stats, steps = [], []
    for s in policy_seeds:
        if not 0 <= s < num_seeds:
            raise ValueError(f"{run_dir}: policy seed {s} out of range; the run has {num_seeds}")
        policy = _load_seed(run_dir, config, s)
        if env is None:
            env = make(policy.env_id, **options)
            fn = make_rollout(env, policy.step_fn, policy.init_carry_fn, episodes, record=False)
        _, st = fn(policy.params, jax.random.fold_in(jax.random.key(seed), s))
        stats.append(jax.device_get(st))
        steps.append(policy.info.get("step"))
    stacked = jax.tree.map(lambda *xs: np.stack(xs), *stats)
    return summarize(
        stacked,
        env_id=env.id if env is not None else record.env_id,
        algo=record.algo,
        policy_seeds=policy_seeds,
        checkpoint_step=steps[0] if len(set(map(str, steps))) == 1 else steps,
        eval_seed=seed,
        source="mafis eval",
    )


def _load_seed(run_dir: Path, config: dict, seed: int) -> Any:
    if seed == 0 and "policy_seed" not in config:
        return load_policy(run_dir)
    return load_policy(run_dir, {"policy_seed": seed})


@dataclass(frozen=True, kw_only=True)
class EvalArgs:
    """Evaluate a run directory's decentralized policy; the run's own eval.json is left as it is."""

    run_dir: tyro.conf.Positional[Path]
    """The run directory (written by `mafis train`, or an expert run)."""
    episodes: int = 100
    """Episodes per trained seed."""
    seed: int = 0
    """Evaluation seed."""
    policy_seed: int | None = None
    """Evaluate only this trained seed (default: every seed of the run)."""
    out: Path | None = None
    """Where the summary goes (default: RUN_DIR/eval_<episodes>ep_seed<seed>_step<step>.json)."""
    overwrite: bool = False
    """Replace the output file if it exists."""


@command("mafis eval")
def main(argv: list[str] | None = None) -> int:
    """``mafis eval RUN_DIR --episodes 100``."""
    args = tyro.cli(EvalArgs, args=list(argv or []), prog="mafis eval")
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    ckpt.read_config(args.run_dir)  # names a directory that is not a run before anything else
    out = args.out or args.run_dir / eval_file_name(
        args.episodes, args.seed, ckpt.latest_step(args.run_dir), args.policy_seed
    )
    if out.resolve() == (args.run_dir / EVAL_FILE).resolve():
        raise ValueError(f"{out} is the run's own final evaluation (written by training); "
                         f"choose another --out")
    refuse_existing(out, args.overwrite)
    summary = evaluate_run(
        args.run_dir,
        episodes=args.episodes,
        seed=args.seed,
        policy_seeds=None if args.policy_seed is None else [args.policy_seed],
    )
    path = write_eval(out.parent, summary, name=out.name)
    print(
        f"{summary['env_id']} ({summary['algo']}, {summary['num_seeds']} seed(s) x "
        f"{summary['episodes_per_seed']} episodes): return {summary['return_mean']:.2f} "
        f"+- {summary['return_std']:.2f} (all steps), {summary['return_24_mean']:.2f} "
        f"(first 24 steps, the paper's MPE convention) -> {path}"
    )
    return 0
