"""Peak host memory of short online runs against the size of their training state.

What ``mafis_jax.train.loop.PEAK_STATE_FACTOR`` rests on: each replay capacity runs
``mafis train --mode online`` in its own process (``--updates`` updates, ``--seeds`` seeds,
final evaluation included) and records the process's peak resident set size
(``os.wait4``) beside the state's bytes as ``check_memory`` counts them. The growth in peak
RSS over the smallest capacity, divided by the growth in state, is the run's peak per byte
of state.

    python -m experiments.online_memory_probe --out experiments/results/online_memory_probe_cpu.json
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import jax
import tyro

import envs
from mafis_jax.algos.mafis import make_explore_step, make_mafis
from mafis_jax.data import load_demonstrations
from mafis_jax.presets import DATA_DIR, discrete_preset, task_name
from mafis_jax.results import write_results
from mafis_jax.train import online_program
from mafis_jax.train.loop import check_memory
from mafis_jax.types import EnvSpec

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Config:
    task: str = "smacv2/terran_5_vs_5"
    capacities: tuple[int, ...] = (10, 1000, 2000)
    """Replay capacities (episodes); the first is the baseline."""
    seeds: int = 2
    updates: int = 20
    out: Path = REPO / "experiments" / "results" / "online_memory_probe_cpu.json"


def make_state_bytes(task: str, seeds: int):
    """``capacity -> bytes`` of the stacked online state of ``seeds`` seeds (abstract: nothing
    allocated); the env, networks and demonstrations are built once."""
    env = envs.make(task)
    spec = EnvSpec.from_env(env)
    preset = discrete_preset(task)
    cfg = preset.quick_algo or preset.algo
    algo = make_mafis(cfg, spec)
    explore = make_explore_step(cfg, spec)
    demos = load_demonstrations(DATA_DIR / f"{task_name(task)}.h5")
    keys = jax.random.split(jax.random.key(0), seeds)

    def state_bytes(capacity: int) -> int:
        program = online_program(algo, explore, env, dataclasses.replace(preset.online, buffer_capacity=capacity))
        return check_memory(jax.eval_shape(jax.vmap(program.init, in_axes=(0, None)), keys, demos), seeds, None)

    return state_bytes


def peak_rss_bytes(argv: list[str]) -> int:
    """Run ``argv`` to completion; its peak resident set size in bytes."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({status})")
    return usage.ru_maxrss * 1024  # Linux: kilobytes


def main(argv=None) -> dict:
    cfg = tyro.cli(Config, args=argv)
    state_bytes = make_state_bytes(cfg.task, cfg.seeds)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cap in cfg.capacities:
            cmd = [sys.executable, "-m", "mafis_jax.cli", "train", "--mode", "online", "--task", cfg.task,
                   "--seeds", str(cfg.seeds), "--updates", str(cfg.updates), "--online.buffer-capacity",
                   str(cap), "--out", f"{tmp}/run_{cap}", "--quiet"]
            rows.append({"capacity": cap, "state_bytes": state_bytes(cap),
                         "peak_rss_bytes": peak_rss_bytes(cmd)})
            print(f"capacity {cap}: state {rows[-1]['state_bytes'] / 1e9:.2f} GB, "
                  f"peak RSS {rows[-1]['peak_rss_bytes'] / 1e9:.2f} GB", flush=True)
    base = rows[0]
    for r in rows[1:]:
        r["peak_per_state_byte"] = round(
            (r["peak_rss_bytes"] - base["peak_rss_bytes"]) / (r["state_bytes"] - base["state_bytes"]), 2)
    out = {
        "what": "peak RSS of short online runs by replay capacity, beside their training state's bytes",
        "config": {"task": cfg.task, "capacities": list(cfg.capacities), "seeds": cfg.seeds, "updates": cfg.updates},
        "rows": rows,
    }
    write_results(cfg.out, out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
