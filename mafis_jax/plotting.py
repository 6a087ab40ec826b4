"""Learning curves as PNG: evaluation return against updates (or env steps), per method.

    curves = [Curve("MAFIS", *learning_curve(run_dir), final_point(run_dir))]
    plot_curves(curves, "out.png", title="mpe/simple_spread", references={"expert": -9.1})

The curves come from a run directory's ``metrics.jsonl`` (``eval/return`` of the periodic
evaluations, one value per seed) and its final ``eval.json``; an expert run's training
curve (``episode_return`` against ``env_steps``) from :func:`training_curve`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np

from mafis_jax.evaluate import EVAL_FILE
from mafis_jax.logging import read_metrics

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the file backend)

__all__ = ["Curve", "learning_curve", "training_curve", "final_point", "plot_curves"]


@dataclass(frozen=True)
class Curve:
    """One line: x [K], values [K, S] (mean over seeds drawn, std shaded), an optional final point
    ``(x, mean, std, episodes per seed)``."""

    label: str
    x: np.ndarray
    values: np.ndarray
    final: tuple[float, float, float, int] | None = None


def learning_curve(run_dir: str | Path, key: str = "eval/return") -> tuple[np.ndarray, np.ndarray]:
    """``(steps [K], values [K, S])`` of ``key`` in a run's metrics.jsonl (NaN where a seed has none)."""
    by_step: dict[int, dict[int, float]] = {}
    for rec in read_metrics(run_dir):
        if rec.get(key) is not None:
            by_step.setdefault(int(rec["step"]), {})[int(rec["seed"])] = float(rec[key])
    steps = sorted(by_step)
    if not steps:
        return np.zeros(0), np.zeros((0, 0))
    seeds = sorted(set().union(*[set(v) for v in by_step.values()]))
    values = np.array([[by_step[s].get(i, np.nan) for i in seeds] for s in steps])
    return np.asarray(steps), values


def training_curve(run_dir: str | Path) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """An expert run's ``(seed, env_steps [K], episode_return [K])`` per seed."""
    rows = read_metrics(run_dir)
    out = []
    for s in sorted({r["seed"] for r in rows}):
        pts = sorted((r["env_steps"], r["episode_return"]) for r in rows
                     if r["seed"] == s and r.get("episode_return") is not None)
        if pts:
            x, y = zip(*pts, strict=True)
            out.append((s, np.asarray(x), np.asarray(y)))
    return out


def final_point(run_dir: str | Path) -> tuple[int, float, float, int] | None:
    """``(step, mean, std over seeds, episodes per seed)`` of a run's final eval.json, or None."""
    path = Path(run_dir) / EVAL_FILE
    if not path.is_file():
        return None
    d = json.loads(path.read_text())
    r = np.asarray(d["per_seed"]["return_mean"], np.float64)
    return int(d["step"]), float(r.mean()), float(r.std()), int(d["episodes_per_seed"])


def seeds_label(n: int) -> str:
    """"1 seed" / "n seeds", for legends."""
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _draw(ax, curve: Curve, scale: float) -> None:
    color = None
    if len(curve.x) and curve.values.ndim == 2:
        x = np.asarray(curve.x) * scale
        mean, std = np.nanmean(curve.values, 1), np.nanstd(curve.values, 1)
        (line,) = ax.plot(x, mean, marker="o", ms=3, label=f"{curve.label} ({seeds_label(curve.values.shape[1])})")
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
        color = line.get_color()
    elif len(curve.x):
        (line,) = ax.plot(curve.x, curve.values, label=curve.label)
        color = line.get_color()
    if curve.final is not None:
        step, mean, std, episodes = curve.final
        ax.errorbar([step * scale], [mean], yerr=[std], fmt="s", ms=6, capsize=4, color=color,
                    label=f"{curve.label}, final ({episodes} episodes/seed)")


def plot_curves(
    curves: Sequence[Curve],
    path: str | Path,
    *,
    title: str,
    xlabel: str = "gradient updates",
    ylabel: str = "return",
    references: dict[str, float] | None = None,
    x_scale: float = 1.0,
    secondary_x: tuple[str, Callable, Callable] | None = None,
) -> Path:
    """Draw ``curves`` (x multiplied by ``x_scale``) with horizontal ``references`` (label ->
    return, e.g. expert and random) and save a PNG at ``path``.

    ``secondary_x``: ``(label, forward, inverse)`` of a second x axis on top.
    """
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for curve in curves:
        _draw(ax, curve, x_scale)
    for (label, value), style in zip((references or {}).items(), ("--", ":", "-."), strict=False):
        ax.axhline(value, color="k" if style == "--" else "gray", ls=style, lw=1, label=label)
    if secondary_x is not None:
        top = ax.secondary_xaxis("top", functions=secondary_x[1:])
        top.set_xlabel(secondary_x[0])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
