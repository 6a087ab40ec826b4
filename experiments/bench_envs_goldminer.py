"""Gold Miner throughput: our jitted tasks against the authors' Python game with its C++ bot.

    PYTHONPATH=$PWD python experiments/bench_envs_goldminer.py \\
        [--authors PATH_TO_MAFIS_CHECKOUT] [--pybind11-include DIR] \\
        [--out experiments/results/bench_envs_goldminer_cpu.json]

For each task and batch size B (1024, 16384), one jitted call runs a ``lax.scan`` of
``--steps`` vmapped steps over B auto-reset games (``envs.core.AutoReset``) with uniform
legal learner actions drawn inside the scan, carrying a running reward sum. One warm-up call
(compilation, timed separately) precedes ``--repeats`` timed calls; the median is reported.
env-steps/s = B * steps / seconds (an env step moves both learners and both bots).

The authors' game (``--authors``) plays ``--authors-episodes`` whole episodes with uniform
legal learners in one process (``envs.goldminer.authors``); its rate is steps / seconds, one
env at a time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import envs
from envs.core import AutoReset
from envs.goldminer import authors
from mafis_jax.hardware import device_name


def make_run(env, batch: int, steps: int):
    auto = AutoReset(env)

    def run(key):
        k_reset, k_run = jax.random.split(key)
        state, ts = jax.vmap(auto.reset)(jax.random.split(k_reset, batch))

        def body(carry, k):
            state, ts, total = carry
            ka, ks = jax.random.split(k)
            actions = jax.vmap(env.sample_actions)(jax.random.split(ka, batch), ts.avail_actions)
            state, ts = jax.vmap(auto.step)(jax.random.split(ks, batch), state, actions)
            return (state, ts, total + jnp.sum(ts.reward[:, 0])), None

        (_, ts, total), _ = jax.lax.scan(
            body, (state, ts, jnp.float32(0)), jax.random.split(k_run, steps)
        )
        return total + jnp.sum(ts.obs)

    return jax.jit(run)


def bench_ours(level: str, batch: int, steps: int, repeats: int) -> dict:
    run = make_run(envs.make(f"goldminer/{level}"), batch, steps)
    t0 = time.perf_counter()
    run(jax.random.key(0)).block_until_ready()
    compile_s = time.perf_counter() - t0
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        run(jax.random.key(r + 1)).block_until_ready()
        times.append(time.perf_counter() - t0)
    sec = statistics.median(times)
    return dict(
        batch=batch,
        steps=steps,
        seconds=times,
        first_call_seconds=compile_s,
        env_steps_per_s=batch * steps / sec,
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--levels", nargs="*", default=["easy", "medium", "hard"])
    p.add_argument("--batches", nargs="*", type=int, default=[1024, 16384])
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--authors", default=None, help="a LAMDA-RL/MAFIS checkout (optional)")
    p.add_argument(
        "--pybind11-include", default=None, help="default: the pybind11 package's headers"
    )
    p.add_argument("--build", default="third_party/build")
    p.add_argument("--authors-episodes", type=int, default=20)
    p.add_argument("--out", default="experiments/results/bench_envs_goldminer_cpu.json")
    args = p.parse_args()
    out_path = Path(args.out)
    result = json.loads(out_path.read_text()) if out_path.exists() else {}
    result.update(device=device_name(), jax=jax.__version__, backend=jax.default_backend())
    tasks = result.setdefault("tasks", {})
    for level in args.levels:
        row = tasks.setdefault(f"goldminer/{level}", {})
        if args.authors:
            build = authors.build_miner_cpp(args.authors, args.build, args.pybind11_include)
            r = authors.run_authors(args.authors, build, level, "random", args.authors_episodes, 0)
            row["authors"] = dict(
                episodes=args.authors_episodes, seconds=r["seconds"], steps=r["steps"],
                env_steps_per_s=r["steps"] / r["seconds"],
            )  # fmt: skip
            print(
                level,
                "authors",
                round(row["authors"]["env_steps_per_s"], 1),
                "env-steps/s",
                flush=True,
            )
            out_path.parent.mkdir(parents=True, exist_ok=True)
            out_path.write_text(json.dumps(result, indent=1))
        for batch in args.batches:
            row[f"ours_{batch}"] = bench_ours(level, batch, args.steps, args.repeats)
            print(
                level,
                batch,
                round(row[f"ours_{batch}"]["env_steps_per_s"], 1),
                "env-steps/s",
                flush=True,
            )
            if "authors" in row:
                row[f"speedup_{batch}"] = (
                    row[f"ours_{batch}"]["env_steps_per_s"] / row["authors"]["env_steps_per_s"]
                )
            out_path.parent.mkdir(parents=True, exist_ok=True)
            out_path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
