"""Results rows and files: what every reported number is written as.

A **row** is one trained method on one task, scored on its final checkpoint with a given
number of evaluation episodes per seed (:func:`make_rows`): mean and std over seeds of each
seed's mean return, the expert-normalized score ``(R - R_random) / (R_expert - R_random)``
per seed, and for MPE the same in the paper's 24-step convention. Table 1's protocol is the
first 10 episodes per seed (:data:`PAPER_EPISODES`); a run evaluated on more gets a second row.

Every results JSON carries :func:`provenance` (device, JAX version, git commit, UTC date),
written by :func:`write_results`.
"""

from __future__ import annotations

import datetime
import json
import subprocess
from pathlib import Path
from typing import Any

import jax
import numpy as np

from mafis_jax.hardware import device_name

__all__ = [
    "PAPER_EPISODES",
    "PAPER_TABLE1",
    "make_rows",
    "row_done",
    "algo_summary",
    "provenance",
    "write_results",
    "read_rows",
    "merge_rows",
]

PAPER_EPISODES = 10
"""Table 1's protocol: 10 evaluation episodes per seed."""

PAPER_TABLE1 = {
    "mpe/simple_spread": {"expert": -11.44, "bc": -20.27, "mifq": -39.95, "mafis": -18.77, "online": -17.84},
    "mpe/simple_reference": {"expert": -12.98, "bc": -30.82, "mifq": -18.74, "mafis": -17.80, "online": -15.87},
    "mpe/simple_speaker_listener": {"expert": -8.50, "bc": -21.92, "mifq": -29.40, "mafis": -13.49, "online": -11.60},
    "mamujoco/ant_2x4": {"expert": 5687.83, "bc": 1547.32, "mifq": None, "mafis": 3694.13, "online": 3790.63},
    "mamujoco/halfcheetah_2x3": {"expert": 9187.68, "bc": 2333.69, "mifq": None, "mafis": 2446.51, "online": 3114.38},
    "mamujoco/walker2d_2x3": {"expert": 6481.51, "bc": 1743.18, "mifq": None, "mafis": 3679.56, "online": 3685.90},
    "smacv2/terran_5_vs_5": {"expert": 17.55, "bc": 7.64, "mifq": None, "mafis": 18.35, "online": None},
    "smacv2/protoss_5_vs_5": {"expert": 20.08, "bc": 10.51, "mifq": None, "mafis": 15.11, "online": None},
    "smacv2/zerg_5_vs_5": {"expert": 18.62, "bc": 7.1, "mifq": None, "mafis": 13.28, "online": None},
    "smacv2/terran_10_vs_11": {"expert": 18.05, "bc": 5.21, "mifq": None, "mafis": 16.27, "online": None},
    "smacv2/protoss_10_vs_11": {"expert": 16.1, "bc": 8.16, "mifq": None, "mafis": 13.21, "online": None},
    "smacv2/zerg_10_vs_11": {"expert": 19.53, "bc": 5.54, "mifq": None, "mafis": 16.08, "online": None},
    "goldminer/easy": {"expert": 4810, "bc": 2396, "mifq": None, "mafis": 4004, "online": None},
    "goldminer/medium": {"expert": 4815, "bc": 2295, "mifq": None, "mafis": 3979, "online": None},
    "goldminer/hard": {"expert": 4692, "bc": 2309, "mifq": None, "mafis": 3851, "online": None},
}
"""The paper's Table 1 returns (MPE: 24-step returns): expert, BC, MIFQ, MAFIS offline and
online. None: a number this table does not carry (no MIFQ on continuous actions; the SMACv2
and Gold Miner MIFQ and online columns are not transcribed here)."""


def algo_summary(algo_config: dict, continuous: bool) -> str:
    """One line naming a run's network and sampler sizes (a row's ``networks``)."""
    if "ppo" in algo_config:  # MA-GAIL: a MAPPO generator and a discriminator
        g = algo_config["ppo"]
        s = (f"MAPPO actor/critic MLP {tuple(g['hidden'])}, discriminator MLP {tuple(algo_config['disc_hidden'])}, "
             f"{g['num_envs']} envs x {g['num_steps']} steps per iteration")
        return s + (f", BC warm start {algo_config['bc_steps']} steps" if algo_config.get("bc_steps") else "")
    net = algo_config.get("network", {})
    if not continuous:
        return (f"GRU {net.get('gru_hidden')}, mixer {tuple(net.get('mixer_hidden', ()))}, "
                f"batch {algo_config.get('batch_size')} episodes")
    s = f"MLP {tuple(net.get('critic_hidden', ()))}, batch {algo_config.get('batch_size')} transitions"
    if "sgld" in algo_config:
        g = algo_config["sgld"]
        s += f", mixer {tuple(net.get('mixer_hidden', ()))}, SGLD K={g['num_steps']} N={g['num_samples']}"
    return s


def make_rows(
    task: str,
    method: str,
    stats: Any,
    *,
    updates: int,
    expert: dict[str, float],
    random: dict[str, float],
    source: dict[str, Any],
    final_episodes: int,
    profile: str,
    algo_config: dict | None = None,
    device: str,
    train_seconds: float,
    mode: str = "offline",
) -> list[dict[str, Any]]:
    """The rows of one run: the paper's first 10 episodes per seed, and all ``final_episodes``.

    Args:
        stats: the final evaluation's ``EpisodeStats`` (``returns``/``returns_24`` [S, E]).
        expert, random: ``{"return", "return24"}`` reference returns (R_expert, R_random).
        source: where the demonstrations came from (its ``sha1`` keys :func:`row_done`).
        algo_config: the run's ``algo_config`` dict (its sizes go in ``networks``).
    """
    mpe = task.startswith("mpe/")
    rows = []
    for episodes in sorted({PAPER_EPISODES, final_episodes}):
        r = np.asarray(stats.returns, np.float64)[:, :episodes].mean(axis=1)  # [S]
        r24 = np.asarray(stats.returns_24, np.float64)[:, :episodes].mean(axis=1)
        norm = (r - random["return"]) / (expert["return"] - random["return"])
        row = {
            "task": task,
            "method": method,
            "mode": mode,
            "episodes": episodes,
            "return_mean": float(r.mean()),
            "return_std": float(r.std()),
            "normalized_mean": float(norm.mean()),
            "normalized_std": float(norm.std()),
            "expert_return": expert["return"],
            "random_return": random["return"],
            "seeds": int(r.shape[0]),
            "updates": int(updates),
            "per_seed_return": r.tolist(),
            "profile": profile,
            "networks": algo_summary(algo_config or {}, task.startswith("mamujoco/")),
            "data": source,
            "device": device,
            "train_seconds": round(float(train_seconds), 1),
        }
        if getattr(stats, "wins", None) is not None:
            w = np.asarray(stats.wins, np.float64)[:, :episodes].mean(axis=1)
            row.update(win_rate_mean=float(w.mean()), win_rate_std=float(w.std()),
                       per_seed_win_rate=w.tolist())
        if mpe:
            row.update(
                return24_mean=float(r24.mean()),
                return24_std=float(r24.std()),
                expert_return24=expert["return24"],
                random_return24=random["return24"],
            )
        rows.append(row)
    return rows


def row_done(rows: list[dict], task: str, method: str, *, updates: int, seeds: int, profile: str,
             final_episodes: int, source: dict, mode: str | None = None) -> bool:
    """Whether ``rows`` already hold this run's rows (same budget, seeds, profile, data)."""
    wanted = {PAPER_EPISODES, final_episodes}
    have = [r for r in rows if r["task"] == task and r["method"] == method
            and (mode is None or r.get("mode", "offline") == mode)]
    return len(have) == len(wanted) and all(
        r["updates"] == updates and r["seeds"] == seeds and r["profile"] == profile
        and r["data"].get("sha1") == source.get("sha1") and r["episodes"] in wanted
        for r in have
    )


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def provenance() -> dict[str, Any]:
    """Where a number came from: device, JAX version and backend, git commit, UTC date."""
    return {
        "device": device_name(),
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "git_commit": _git_commit(),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def write_results(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write a results JSON: :func:`provenance` under ``"provenance"``, then ``payload``
    (atomically: a killed job leaves the previous file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps({"provenance": provenance(), **payload}, indent=1, default=str) + "\n")
    tmp.replace(path)
    return path


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The ``rows`` of a results JSON (:func:`write_results`, or a bare list); [] without a file."""
    path = Path(path)
    if not path.is_file():
        return []
    d = json.loads(path.read_text())
    return list(d if isinstance(d, list) else d.get("rows", []))


def merge_rows(path: str | Path, new: list[dict[str, Any]], *, task: str, method: str) -> list[dict[str, Any]]:
    """The rows of ``path`` as they are on disk now, with those of (``task``, ``method``)
    replaced by ``new`` (a row without a method is MAFIS's).

    Reading the file at each write (not once at start) keeps the rows that another run of the
    same script, on other tasks, wrote in the meantime.
    """
    keep = [r for r in read_rows(path) if not (r["task"] == task and r.get("method", "mafis") == method)]
    return keep + list(new)
