"""Online learning curves of several methods on one task: train (or resume), read, plot.

What ``experiments/figure1.py`` (Ant 2x4: MAFIS vs the adversarial update),
``experiments/figure2.py`` (MPE: MAFIS, MIFQ, MA-GAIL, BC dashed) and the MA-GAIL rows of
``experiments/online.py`` share:

    trained = train_online(method, task, run_cfg, runs_dir)        # resumes a finished run
    steps, returns = read_curve(trained.run_dir, trained.transitions_per_update)
    plot_curves(path, task, {"MAFIS": (steps, returns), ...}, hlines={"BC": -19.3})

Every method goes through :func:`mafis_jax.experiment.train_method` with the task's preset
(``mode="online"``): MAFIS, MIFQ and the adversarial update with the preset's online
settings, MA-GAIL with its own MAPPO iterations (``algo_overrides`` such as
``{"ppo.num_envs": 16, "ppo.num_steps": 25}`` set its rollout per iteration).
"""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from mafis_jax.config import RunConfig
from mafis_jax.plotting import seeds_label

__all__ = ["online_run_dir", "train_online", "read_curve", "plot_curves", "curve_summary"]


def online_run_dir(runs_dir: Path, task: str, method: str) -> Path:
    """``runs_dir/<task>/<method>_online``: where every online script keeps a method's run."""
    return Path(runs_dir) / task.replace("/", "_") / f"{method}_online"


def train_online(
    method: str,
    task: Any,
    run_cfg: RunConfig,
    runs_dir: Path,
    *,
    profile: str = "quick",
    protocol: str = "mafisjax",
    online: dict[str, Any] | None = None,
    algo_overrides: dict[str, Any] | None = None,
    restart_on_other_data: bool = False,
    time_limit_s: float | None = None,
    quiet: bool = True,
):
    """Train ``method`` online on ``task`` (resuming :func:`online_run_dir`).

    Args:
        method: mafis | mifq | adversarial | magail.
        task: an env id (prepared here: the shipped data or scripted demonstrations cached in
            the run directory), or a :class:`~mafis_jax.experiment.Task` already prepared.
        run_cfg: updates (MA-GAIL: MAPPO iterations), seeds, chunks, evaluation.
        protocol: the online loop and MAFIS critic choices
            (:func:`mafis_jax.config.protocol_configs`; ``"authors"``: their loop and update
            ratio). The adversarial update derives its critic from the same MAFIS config, so
            both see the same critic; MIFQ and MA-GAIL take the loop only (MA-GAIL's rollout is
            its own).
        online: overrides of the protocol's :class:`OnlineConfig` (unused by MA-GAIL).
        algo_overrides: fields of the method's config by dotted path
            (:func:`mafis_jax.config.replace_fields`; MA-GAIL: ``ppo.num_envs``, ``bc_steps``, ...).
        restart_on_other_data, time_limit_s: as :func:`~mafis_jax.experiment.train_method`.
    Returns:
        The :class:`~mafis_jax.experiment.Trained` run (``transitions_per_update``: env
        transitions per update and seed).
    """
    from mafis_jax.config import protocol_configs
    from mafis_jax.experiment import prepare_task, train_method

    env_id = task if isinstance(task, str) else task.env_id
    run_dir = online_run_dir(runs_dir, env_id, method)
    prepared = prepare_task(task, profile=profile, cache_dir=run_dir, seed=run_cfg.seed) if isinstance(task, str) else task
    algo_cfg, online_cfg = protocol_configs(
        prepared.algo_cfg, prepared.preset.online, protocol, discrete=prepared.env.num_actions is not None,
        episode_length=prepared.env.episode_length, online_mode=True, authors_epoch=prepared.preset.authors_epoch)
    online_cfg = dataclasses.replace(online_cfg, **(online or {}))
    if method not in ("mafis", "adversarial"):  # the protocol's MAFIS choices stay with the MAFIS critic
        algo_cfg = None
    return train_method(prepared, method, run_dir=run_dir, run_cfg=run_cfg, mode="online", online=online_cfg,
                        algo_cfg=algo_cfg, algo_overrides=algo_overrides, restart_on_other_data=restart_on_other_data,
                        time_limit_s=time_limit_s, quiet=quiet)


def read_curve(run_dir: Path, transitions_per_update: int, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(env steps per seed [K], evaluation returns [K, S]) from a run's metrics.jsonl: an
    evaluation after update u sits at ``offset + u * transitions_per_update`` env steps
    (``offset``: :attr:`~mafis_jax.experiment.Trained.warmup_transitions`)."""
    from mafis_jax.logging import read_metrics

    by_step: dict[int, dict[int, float]] = {}
    for rec in read_metrics(run_dir):
        if rec.get("eval/return") is not None:
            by_step.setdefault(int(rec["step"]), {})[int(rec["seed"])] = float(rec["eval/return"])
    steps = sorted(by_step)
    if not steps:
        return np.zeros(0), np.zeros((0, 0))
    seeds = sorted(set().union(*by_step.values()))
    values = np.array([[by_step[s].get(i, np.nan) for i in seeds] for s in steps])
    return offset + np.asarray(steps) * transitions_per_update, values


def curve_summary(steps: np.ndarray, values: np.ndarray) -> dict[str, Any]:
    """JSON-able curve: env steps, per-seed returns, mean and std over seeds."""
    return {
        "env_steps": [int(s) for s in steps],
        "per_seed_return": values.tolist(),
        "return_mean": np.nanmean(values, 1).tolist() if values.size else [],
        "return_std": np.nanstd(values, 1).tolist() if values.size else [],
    }


def plot_curves(path: Path, title: str, curves: dict[str, tuple[np.ndarray, np.ndarray]],
                hlines: dict[str, float] | None = None, note: str = "") -> None:
    """Mean over seeds (std shaded) against env steps per seed; ``hlines`` dashed (e.g. BC)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for label, (steps, values) in curves.items():
        if not len(steps):
            continue
        mean, std = np.nanmean(values, 1), np.nanstd(values, 1)
        (line,) = ax.plot(steps, mean, marker="o", ms=3, label=f"{label} ({seeds_label(values.shape[1])})")
        ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    for label, y in (hlines or {}).items():
        ax.axhline(y, ls="--", lw=1.2, color="k" if label.lower().startswith("expert") else "gray", label=label)
    ax.set_xlabel("env steps per seed")
    ax.set_ylabel("evaluation return")
    ax.set_title(title + ("\n" + "\n".join(textwrap.wrap(note, 80)) if note else ""), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
