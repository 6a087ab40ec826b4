"""``mafis expert`` (train an expert) and ``mafis collect`` (record its demonstrations).

    mafis expert --task mpe/simple_spread            # -> runs/experts/mpe_simple_spread/
    mafis collect --expert runs/experts/mpe_simple_spread --episodes 100 --out demos.h5

The experts' settings are :func:`mafis_jax.presets.expert_tasks`.
"""

from __future__ import annotations

import dataclasses
import shlex
from pathlib import Path
from typing import Any

import jax
import numpy as np
import tyro

from envs import make
from mafis_jax.data import make_meta, save_demonstrations
from mafis_jax.errors import command, refuse_existing
from mafis_jax.experts.runner import solver_profile, train_expert
from mafis_jax.plotting import Curve, plot_curves, training_curve
from mafis_jax.policy import load_policy
from mafis_jax.presets import expert_preset, task_name
from mafis_jax.results import write_results
from mafis_jax.rollout import rollout

__all__ = ["main_expert", "main_collect", "collect"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class ExpertArgs:
    """Train an expert with its task preset (PPO for MaMuJoCo, MAPPO for MPE)."""

    task: str
    """env id (mpe/simple_spread) or task name (mpe_simple_spread)."""
    run_dir: Path | None = None
    """run directory; default runs/experts/<task>. An existing run resumes."""
    total_timesteps: int | None = None
    """override the preset's environment steps."""
    num_envs: int | None = None
    """override the preset's parallel environments."""
    chunk_updates: int | None = None
    """override the preset's updates per compiled chunk."""
    ent_coef: float | None = None
    """override the preset's entropy bonus."""
    lr: float | None = None
    """override the preset's learning rate."""
    num_seeds: int = 1
    """seeds trained in one vmapped program; the best on evaluation becomes the policy."""
    seed: int = 0
    """root seed."""
    eval_episodes: int = 100
    """deterministic evaluation episodes at the end."""
    max_chunks: int | None = None
    """stop after this many chunks (resume later): for time-limited device commands."""
    max_seconds: float | None = None
    """wall-clock training budget of this call; when it runs out the expert is evaluated as
    it stands (eval.json records stopped_early and the steps done)."""
    env_checkpoint: bool = True
    """also checkpoint the env state (exact resume on this machine; large for MJX, never
    shipped); without it a resume re-resets the envs (not bitwise)."""
    results_dir: Path | None = None
    """where <task>.json (final evaluation) and <task>.png (learning curve) go (default: the
    run directory)."""


def plot_curve(run_dir: Path, out: Path, title: str) -> None:
    """Learning curve (training episode return vs env steps, one line per seed) as PNG."""
    curves = [Curve(f"seed {s}", x, y) for s, x, y in training_curve(run_dir)]
    plot_curves(curves, out, title=title, xlabel="environment steps",
                ylabel="training episode return (mean over agents)")


@command("mafis expert")
def main_expert(argv: list[str] | None = None) -> int:
    args = tyro.cli(ExpertArgs, args=list(argv or []), prog="mafis expert")
    env_id, preset = expert_preset(args.task)
    algo, cfg, env_options = preset.algo, preset.config, preset.env_options
    over = {k: getattr(args, k) for k in ("total_timesteps", "num_envs", "chunk_updates", "ent_coef", "lr") if getattr(args, k) is not None}
    cfg = dataclasses.replace(cfg, **over)
    run_dir = args.run_dir or Path("runs") / "experts" / task_name(env_id)
    result = train_expert(
        run_dir, env_id=env_id, env_options=env_options, algo_name=algo, cfg=cfg, seed=args.seed,
        num_seeds=args.num_seeds, eval_episodes=args.eval_episodes, max_chunks=args.max_chunks,
        max_seconds=args.max_seconds, env_checkpoint=args.env_checkpoint,
    )
    if result is None:
        print(f"{run_dir}: stopped after {args.max_chunks} chunks; run the same command again to resume")
        return 0
    name = task_name(env_id)
    result["command"] = "mafis expert " + shlex.join(list(argv or []))
    results_dir = args.results_dir or run_dir
    results_dir.mkdir(parents=True, exist_ok=True)
    write_results(results_dir / f"{name}.json", result)
    plot_curve(run_dir, results_dir / f"{name}.png", f"{algo} expert on {env_id}")
    e = result["eval"]
    print(f"{env_id}: deterministic return over {e['num_episodes']} episodes "
          f"{e['return_mean']:.2f} +- {e['return_std']:.2f} (24-step {e['return_24_mean']:.2f})")
    return 0


@dataclasses.dataclass(frozen=True, kw_only=True)
class CollectArgs:
    """Record demonstrations of an expert run (deterministic policy) into an HDF5 file."""

    expert: Path
    """expert run directory (e.g. runs/experts/mpe_simple_spread)."""
    episodes: int = 100
    """number of episodes."""
    out: Path
    """output .h5 file."""
    seed: int = 0
    """collection seed (the env resets); same seed, same file."""
    overwrite: bool = False
    """replace --out if it exists."""


def collect(expert: Path, episodes: int, out: Path, seed: int = 0, command: str | None = None) -> dict[str, Any]:
    """Roll the expert's policy for ``episodes`` episodes and save them with metadata.

    Returns the meta written to the file.
    """
    policy = load_policy(expert)
    env = make(policy.env_id, **policy.info.get("env_options", {}))
    demos, stats = rollout(env, policy.step_fn, policy.init_carry_fn, policy.params, jax.random.key(seed), episodes)
    r, r24 = np.asarray(stats.returns), np.asarray(stats.returns_24)
    extra = {}
    if stats.wins is not None:  # SMACv2
        extra["expert_win_rate"] = float(np.asarray(stats.wins).mean())
    meta = make_meta(
        env,
        env_options=policy.info.get("env_options", {}),
        obs_mode=policy.info.get("env_options", {}).get("obs_mode", getattr(env, "obs_mode", None)),
        expert=str(expert),
        expert_algo=policy.info.get("algo"),
        expert_step=policy.info.get("step"),
        expert_seed=policy.info.get("seed"),
        expert_policy="deterministic",
        expert_return_mean=float(r.mean()),
        expert_return_std=float(r.std()),
        expert_return_24_mean=float(r24.mean()),
        expert_return_24_std=float(r24.std()),
        seed=seed,
        command=command,
        env_profile=solver_profile(env),
        **extra,
    )
    save_demonstrations(out, demos.to_numpy(), meta)
    return meta


@command("mafis collect")
def main_collect(argv: list[str] | None = None) -> int:
    args = tyro.cli(CollectArgs, args=list(argv or []), prog="mafis collect")
    refuse_existing(args.out, args.overwrite)
    meta = collect(args.expert, args.episodes, args.out, args.seed, command="mafis collect " + shlex.join(list(argv or [])))
    print(f"{args.out}: {args.episodes} episodes of {meta['env_id']}, expert return "
          f"{meta['expert_return_mean']:.2f} +- {meta['expert_return_std']:.2f} (24-step {meta['expert_return_24_mean']:.2f})")
    return 0
