"""Environment throughput of the SMACv2 stand-in beside JaxMARL's SMAX on the same unit counts.

    python -m experiments.bench_envs_smacv2 --smax-python /tmp/venv-smac/bin/python \\
        --out experiments/results/bench_envs_smacv2_cpu.json

For each task and batch size B, one jitted call runs a ``lax.scan`` of ``--steps`` vmapped
steps over B envs with uniformly random integer actions (every action index, available or
not) drawn inside the scan, with auto-reset, carrying the observations and a running reward
sum so nothing is dead code. One warm-up call (compilation) precedes ``--repeats`` timed
calls; the median is reported. env-steps/s = B * steps / seconds (an env step moves every
unit of both teams: n agents and m scripted enemies).

* ``ours``: ``envs.core.AutoReset(envs.make(task))``.
* ``smax``: JaxMARL's ``HeuristicEnemySMAX`` (its scripted enemy, its own auto-reset) with a
  ``Scenario`` of the same n allies and m enemies and SMACv2 unit-type and position
  generation. JaxMARL is not a dependency of this project: SMAX runs in a separate
  interpreter that has it (``--smax-python``), by this same module (``-m`` from the repository root) with ``--impl smax``, which
  imports nothing from this repository. Skipped, with the reason recorded, when that fails.

The JSON names the device, the JAX versions, the host load average (CPU timings on a busy
host are noisy) and every timed run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

TASKS = {"smacv2/terran_5_vs_5": (5, 5), "smacv2/terran_10_vs_11": (10, 11)}


def time_calls(fn, carry, key, repeats: int) -> dict:
    """Two warm-up calls (the second compiles again where a step changes the carry's dtypes,
    as SMAX's does), then ``repeats`` timed calls."""
    start = time.perf_counter()
    carry = jax.block_until_ready(fn(carry, key))
    carry = jax.block_until_ready(fn(carry, key))
    compile_s = time.perf_counter() - start
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        carry = jax.block_until_ready(fn(carry, jax.random.fold_in(key, i)))
        times.append(time.perf_counter() - start)
    return {"median_s": statistics.median(times), "runs_s": times, "compile_s": compile_s}


def bench_ours(task: str, batch: int, steps: int, repeats: int) -> dict:
    import envs
    from envs.core import AutoReset

    env = AutoReset(envs.make(task))
    n, num_actions = env.num_agents, env.num_actions

    def body(carry, key):
        state, obs, total = carry
        key_act, key_step = jax.random.split(key)
        actions = jax.random.randint(key_act, (batch, n), 0, num_actions)
        state, ts = jax.vmap(env.step)(jax.random.split(key_step, batch), state, actions)
        return (state, ts.obs, total + ts.reward.sum()), None

    @jax.jit
    def run(carry, key):
        return jax.lax.scan(body, carry, jax.random.split(key, steps))[0]

    state, ts = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch))
    out = time_calls(run, (state, ts.obs, jnp.zeros(())), jax.random.key(1), repeats)
    return {"env_steps_per_s": batch * steps / out["median_s"], **out}


def bench_smax(n: int, m: int, batch: int, steps: int, repeats: int) -> dict:
    from jaxmarl.environments.smax import HeuristicEnemySMAX, Scenario

    scenario = Scenario(jnp.zeros((n + m,), jnp.uint8), n, m, True, True)
    env = HeuristicEnemySMAX(scenario=scenario)
    agents = list(env.agents)
    num_actions = env.action_spaces[agents[0]].n

    def body(carry, key):
        state, obs, total = carry
        key_act, key_step = jax.random.split(key)
        acts = jax.random.randint(key_act, (batch, n), 0, num_actions)
        actions = {a: acts[:, i] for i, a in enumerate(agents)}
        obs, state, reward, _, _ = jax.vmap(env.step)(
            jax.random.split(key_step, batch), state, actions
        )
        return (state, obs, total + sum(r.sum() for r in reward.values())), None

    @jax.jit
    def run(carry, key):
        return jax.lax.scan(body, carry, jax.random.split(key, steps))[0]

    obs, state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch))
    out = time_calls(run, (state, obs, jnp.zeros(())), jax.random.key(1), repeats)
    return {"env_steps_per_s": batch * steps / out["median_s"], **out}


def run_smax_here(args) -> dict:
    import importlib.metadata as md

    rows = {}
    for task, (n, m) in TASKS.items():
        if task not in args.tasks:
            continue
        rows[task] = {}
        for b in args.batch_sizes:
            rows[task][str(b)] = bench_smax(n, m, b, args.steps, args.repeats)
            print(f"{task} B={b} smax {rows[task][str(b)]['env_steps_per_s']:.4g}", flush=True)
    return {"rows": rows, "jaxmarl_version": md.version("jaxmarl"), "jax_version": jax.__version__}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--impl", choices=("both", "ours", "smax"), default="both")
    p.add_argument("--tasks", nargs="+", default=list(TASKS))
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[1024, 16384])
    p.add_argument("--steps", type=int, default=20, help="steps per timed call")
    p.add_argument("--repeats", type=int, default=3, help="timed calls; the median is reported")
    p.add_argument("--smax-python", default=None, help="interpreter with jaxmarl installed")
    p.add_argument("--out", default=None, help="results JSON (--impl smax: raw rows)")
    args = p.parse_args(argv)
    if unknown := set(args.tasks) - set(TASKS):
        p.error(f"unknown tasks {sorted(unknown)}; choose from {list(TASKS)}")

    if args.impl == "smax":
        result = run_smax_here(args)
        if args.out:
            Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
        return 0

    from mafis_jax.hardware import device_name

    report: dict = {
        "benchmark": "bench_envs_smacv2",
        "device": device_name(),
        "backend": jax.default_backend(),
        "jax_version": jax.__version__,
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "config": vars(args),
        "note": "uniform random integer actions; one env step = every unit of both teams",
        "tasks": {},
    }
    for task in args.tasks:
        report["tasks"][task] = {"ours": {}}
        for b in args.batch_sizes:
            r = bench_ours(task, b, args.steps, args.repeats)
            report["tasks"][task]["ours"][str(b)] = r
            print(f"{task} B={b} ours {r['env_steps_per_s']:.4g} env-steps/s", flush=True)
    if args.impl == "both":
        try:
            if not args.smax_python:
                raise RuntimeError("no --smax-python given")
            with tempfile.TemporaryDirectory() as tmp:
                raw = Path(tmp) / "smax.json"
                cmd = [
                    args.smax_python,
                    "-m",
                    "experiments.bench_envs_smacv2",
                    "--impl",
                    "smax",
                    "--out",
                    str(raw),
                    "--tasks",
                    *args.tasks,
                    "--batch-sizes",
                    *map(str, args.batch_sizes),
                    "--steps",
                    str(args.steps),
                    "--repeats",
                    str(args.repeats),
                ]
                env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
                # this process already holds most of a GPU's memory: the child allocates on demand
                env["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
                subprocess.run(cmd, check=True, env=env, cwd=Path(__file__).resolve().parents[1])
                smax = json.loads(raw.read_text())
            report["smax_versions"] = {
                "jaxmarl": smax["jaxmarl_version"],
                "jax": smax["jax_version"],
            }
            for task, rows in smax["rows"].items():
                report["tasks"][task]["smax"] = rows
                report["tasks"][task]["speedup_vs_smax"] = {
                    b: report["tasks"][task]["ours"][b]["env_steps_per_s"]
                    / rows[b]["env_steps_per_s"]
                    for b in rows
                }
        except Exception as e:  # noqa: BLE001  (record why the baseline is missing)
            for task in args.tasks:
                report["tasks"][task]["smax"] = {"unavailable": repr(e)}
    report["host_load_average_1_5_15min"] = os.getloadavg()
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
