"""Is a training run reproducible? The same config and seeds trained again in fresh processes.

Each repeat is one ``mafis train`` command in its own process (its own compile), with the same
task, profile, updates and seeds. The probe compares every repeat's final train state with the
first (of the same variant; ``wider`` against the first ``default``), leaf by leaf, and the
final evaluation returns. Two things can make repeats differ on a
GPU even with identical keys: kernels whose reductions are ordered by thread scheduling (atomic
adds), and compiles that pick different kernels. Variants:

* ``default``: the command as a user runs it;
* ``deterministic``: the same with ``XLA_FLAGS=--xla_gpu_deterministic_ops=true`` (XLA's GPU
  switch for run-to-run identical results; no effect on a CPU);
* ``wider``: the same seeds as the first ``--seeds`` rows of a program with ``--wider-seeds``
  rows, which is how one seed of a sweep sits beside other grid points' rows; row ``s`` has
  the root key ``key(seed + s)`` in both programs.

Writes ``experiments/results/determinism_<task>_<device>.json``: per variant and repeat, the
largest absolute difference over all train-state leaves against the reference, the share of
leaves that are bitwise equal, and each seed's final return.

    python -m experiments.determinism_probe                        # CPU, MPE quick profile
    python -m experiments.determinism_probe --task mamujoco/ant_2x4 --profile paper --updates 200
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import jax
import numpy as np
import tyro

from mafis_jax.checkpoint import restore_checkpoint
from mafis_jax.experiment import RESULTS_DIR
from mafis_jax.presets import task_name
from mafis_jax.results import write_results

Variant = Literal["default", "deterministic", "wider"]


@dataclass(frozen=True, kw_only=True)
class DeterminismArgs:
    """The same training command repeated in fresh processes, compared leaf by leaf."""

    task: str = "mpe/simple_spread"
    profile: Literal["quick", "paper"] = "quick"
    updates: int = 200
    seeds: int = 2
    wider_seeds: int = 4
    """Rows of the ``wider`` variant's program (its first ``seeds`` rows are compared)."""
    repeats: int = 2
    """Repeats of ``default`` and ``deterministic``; each is compared with its variant's first."""
    variants: tuple[Variant, ...] = ("default", "deterministic", "wider")
    eval_episodes: int = 4
    work_dir: Path = Path("runs/determinism")
    out: Path | None = None
    """Results JSON (default: experiments/results/determinism_<task>_<cpu|gpu>.json)."""


def _train(a: DeterminismArgs, run_dir: Path, seeds: int, xla_flags: str) -> float:
    """One ``mafis train`` in a fresh process; returns its wall-clock seconds."""
    cmd = [sys.executable, "-m", "mafis_jax.cli", "train", "--task", a.task, "--profile", a.profile,
           "--updates", str(a.updates), "--seeds", str(seeds), "--out", str(run_dir), "--overwrite",
           "--quiet", "--run.eval-every", str(a.updates), "--run.eval-episodes", str(a.eval_episodes),
           "--run.final-eval-episodes", str(a.eval_episodes)]
    env = dict(os.environ)
    env["XLA_FLAGS"] = " ".join(f for f in (env.get("XLA_FLAGS", ""), xla_flags) if f)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"mafis train failed ({run_dir}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return time.perf_counter() - t0


def _final_returns(run_dir: Path) -> list[float]:
    """Each seed's final evaluation return, from the run's ``eval.json``."""
    e = json.loads((run_dir / "eval.json").read_text())
    return [float(x) for x in e["per_seed"]["return_mean"]]


def _compare(ref: dict, other: dict, seeds: int) -> dict:
    """Largest |difference| and the share of bitwise-equal leaves over the first ``seeds`` rows."""
    a = jax.tree.leaves(ref)
    b = jax.tree.leaves(other)
    if len(a) != len(b):
        raise ValueError(f"train states differ in structure: {len(a)} against {len(b)} leaves")
    diffs, equal = [], 0
    for x, y in zip(a, b, strict=True):
        x, y = (np.asarray(t)[:seeds] if np.ndim(t) else np.asarray(t) for t in (x, y))
        if x.dtype.kind not in "fc":
            equal += int(np.array_equal(x, y))
            diffs.append(0.0 if np.array_equal(x, y) else float("inf"))
            continue
        d = np.abs(x.astype(np.float64) - y.astype(np.float64))
        diffs.append(float(np.nanmax(d)) if d.size else 0.0)
        equal += int(np.array_equal(x, y, equal_nan=True))
    return {"max_abs_diff": max(diffs), "leaves": len(a), "leaves_bitwise_equal": equal}


def main(argv: list[str] | None = None) -> int:
    a = tyro.cli(DeterminismArgs, args=argv, prog="python -m experiments.determinism_probe")
    if a.wider_seeds <= a.seeds:
        raise SystemExit(f"--wider-seeds ({a.wider_seeds}) must exceed --seeds ({a.seeds})")
    backend = jax.default_backend()
    out = a.out or RESULTS_DIR / f"determinism_{task_name(a.task)}_{backend}.json"
    work = a.work_dir / task_name(a.task)
    plan: list[tuple[str, int, int, str]] = []  # (variant, repeat, seeds, xla flags)
    for v in ("default", *(v for v in a.variants if v != "default")):  # default first: wider's reference
        n = 1 if v == "wider" else a.repeats
        flags = "--xla_gpu_deterministic_ops=true" if v == "deterministic" else ""
        plan += [(v, r, a.wider_seeds if v == "wider" else a.seeds, flags)
                 for r in range(n if v in a.variants else 1)]

    rows, refs = [], {}
    for i, (v, r, seeds, flags) in enumerate(plan):
        run_dir = work / f"{v}_{r}"
        print(f"[{i + 1}/{len(plan)}] {v} repeat {r}: {seeds} seed(s), {a.updates} updates", flush=True)
        seconds = _train(a, run_dir, seeds, flags)
        state = restore_checkpoint(run_dir, None)
        row = {"variant": v, "repeat": r, "seeds": seeds, "xla_flags": flags, "seconds": round(seconds, 1),
               "final_return": _final_returns(run_dir)[: a.seeds]}
        against = "default" if v == "wider" else v
        if against in refs:
            row.update(against=f"{against} repeat 0", **_compare(refs[against], state, a.seeds))
        else:
            refs[v] = state
        rows.append(row)
        print(f"    {row}", flush=True)
        write_results(out, {"task": a.task, "profile": a.profile, "updates": a.updates, "seeds": a.seeds,
                            "rows": rows, "status": "done" if i + 1 == len(plan) else "partial"})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
