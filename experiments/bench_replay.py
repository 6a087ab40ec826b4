"""One replay draw without replacement: ``buffers.sample(..., replace=False)`` against a Gumbel
top-k over the whole capacity, in one command.

    python -m experiments.bench_replay                 # writes bench_replay_<platform>.json

The authors' continuous protocol draws its replay half without replacement
(``torch.randperm(size)[:batch]``, LAMDA-RL/MAFIS ``off_policy_buffer_ep.py`` 56-59 at
8dcb069), from a buffer of 1e6 transitions, at every one of its 5 updates per vectorised
step. Both sides draw ``--batch`` row indices (and gather a [capacity, --row-size] f32 leaf
at them, as an update does) from a buffer with ``--fill`` of its capacity written:

* ``ours``: :func:`mafis_jax.buffers.sample` (a Gumbel top-k over an 8 x batch window while
  the buffer holds fewer rows, the first distinct values of 2 x batch + 64 iid draws after;
  these buffers hold more, so the second);
* ``full_topk``: a Gumbel top-k over every row of the capacity (the baseline).

Each is one jitted call of ``--draws`` draws in a ``lax.scan`` (one warm-up call, then the
median of ``--repeats``); the JSON reports microseconds per draw.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from mafis_jax import buffers
from mafis_jax.results import write_results

RESULTS = Path(__file__).resolve().parent / "results"


def full_topk(buffer: buffers.ReplayBuffer, key: jax.Array, batch: int) -> jax.Array:
    """``batch`` distinct written rows by a Gumbel top-k over the whole capacity."""
    rows = jnp.arange(buffer.capacity)
    score = jax.random.gumbel(key, (buffer.capacity,)) + jnp.where(rows < buffer.count, 0.0, -1e9)
    return jax.lax.top_k(score, batch)[1]


def make_draws(impl: str, batch: int, draws: int):
    def one(buffer, key):
        if impl == "ours":
            return buffers.sample(buffer, key, batch, replace=False)["x"]
        return buffer.data["x"][full_topk(buffer, key, batch)]

    @jax.jit
    def run(buffer, key):
        def body(total, k):
            return total + jnp.sum(one(buffer, k)), None

        return jax.lax.scan(body, jnp.zeros(()), jax.random.split(key, draws))[0]

    return run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--capacities", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    p.add_argument("--batch", type=int, default=1000)
    p.add_argument("--fill", type=float, default=0.5, help="share of the capacity written")
    p.add_argument("--row-size", type=int, default=16, help="floats per row of the gathered leaf")
    p.add_argument("--draws", type=int, default=50)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    out = a.out or RESULTS / f"bench_replay_{jax.default_backend()}.json"
    rows = []
    for cap in a.capacities:
        count = int(cap * a.fill)
        buf = buffers.init_buffer({"x": jnp.zeros((a.row_size,))}, cap)
        buf = buf.replace(data={"x": jax.random.normal(jax.random.key(1), (cap, a.row_size))},
                          count=jnp.asarray(count, jnp.int32), ptr=jnp.asarray(count % cap, jnp.int32))
        row = {"capacity": cap, "written": count, "batch": a.batch}
        for impl in ("full_topk", "ours"):
            run = make_draws(impl, a.batch, a.draws)
            t = time.perf_counter()
            jax.block_until_ready(run(buf, jax.random.key(0)))
            compile_s = time.perf_counter() - t
            ts = []
            for i in range(a.repeats):
                t = time.perf_counter()
                jax.block_until_ready(run(buf, jax.random.key(i + 1)))
                ts.append(time.perf_counter() - t)
            row[impl] = {"us_per_draw": round(1e6 * statistics.median(ts) / a.draws, 2),
                         "first_call_s": round(compile_s, 3)}
        row["speedup"] = round(row["full_topk"]["us_per_draw"] / row["ours"]["us_per_draw"], 2)
        print(row, flush=True)
        rows.append(row)
    write_results(out, {"script": "experiments/bench_replay.py", "draws_per_call": a.draws, "repeats": a.repeats,
                        "row_size": a.row_size, "load_average_1m": round(os.getloadavg()[0], 2), "rows": rows})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
