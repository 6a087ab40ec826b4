"""Time the continuous sampler alone over its implementations and Pallas tilings.

One call of :func:`mafis_jax.fused_langevin.langevin_mlp` at the Ant 2x4 paper shapes (2000
states: 1000 expert + 1000 replay, N = 20 samples, 2 agents: 80,000 rows; K = 25 steps; critic
256 x 256, action dim 4) per variant: the lax.scan ("xla") at each precision given, also with
the reduction onto the action as one (``xla_stacked_reduce``, names ending in ``_stacked``), then the
``pallas_steps`` tilings of a grid (rows per program x warps x pipelining stages x contraction
block x forward column block x backward column block). A continuous update makes two such
calls (the states and the next states), so an update's sampler time is about twice the figure
here. Each variant: compile, then the median of ``--repeats`` timed calls, and the largest
difference of its samples from each xla variant's (same key).

    python -m experiments.tune_sampler                       # the default grid
    XLA_FLAGS=--xla_gpu_triton_gemm_any=true python -m experiments.tune_sampler --only-xla \\
        --out experiments/results/tune_sampler_triton_gemm_gpu.json

Writes ``experiments/results/tune_sampler_<platform>.json`` (rewritten after every variant) and,
with ``--hlo-dir``, the optimized HLO of each xla variant.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import tyro

from experiments.bench_update import summarize_trace, variant_config
from mafis_jax.results import write_results


@dataclasses.dataclass(frozen=True, kw_only=True)
class TuneArgs:
    """Sampler-alone timings per implementation and tiling."""

    states: int = 2000
    num_samples: int = 20
    num_agents: int = 2
    act_dim: int = 4
    hidden: int = 256
    num_steps: int = 25
    repeats: int = 10
    xla_precisions: tuple[str, ...] = ("bfloat16_out", "bfloat16")
    only_xla: bool = False
    block_rows: tuple[int, ...] = (128, 64)
    num_warps: tuple[int, ...] = (8, 4)
    num_stages: tuple[int, ...] = (3, 4)
    block_k: tuple[int, ...] = (64, 128)
    cols: tuple[str, ...] = ("256:128", "256:256", "128:64")
    """forward column block : backward column block pairs."""
    budget_s: float = 240.0
    """Skip the remaining tilings past this many seconds."""
    hlo_dir: Path | None = None
    profile: tuple[str, ...] = ()
    """Variants to trace (3 calls, jax.profiler): device time per kernel in the JSON."""
    variants: tuple[str, ...] = ()
    """Time only these named variants (``experiments.bench_update.variant_config`` names)."""
    out: Path | None = None


def main(argv=None) -> int:
    args = tyro.cli(TuneArgs, args=argv, prog="python -m experiments.tune_sampler")
    import jax
    import jax.numpy as jnp

    from mafis_jax import fused_langevin as fl
    from mafis_jax.config import SGLDConfig

    t0 = time.perf_counter()
    B, N, n, d, H = args.states, args.num_samples, args.num_agents, args.act_dim, args.hidden
    k = jax.random.split(jax.random.key(0), 6)
    w = fl.MLPWeights(act_in=jax.random.normal(k[0], (d, H)) * 0.5,
                      hidden_w=(jax.random.normal(k[1], (H, H)) / jnp.sqrt(H),), hidden_b=(jnp.zeros(H),),
                      out=jax.random.normal(k[2], (H,)) / jnp.sqrt(H))
    embed = jax.random.normal(k[3], (B, n, H))
    weight = jax.random.uniform(k[4], (B, n), minval=0.5, maxval=4.0)
    a0 = jax.random.uniform(k[5], (B, N, n, d), minval=-1, maxval=1)
    key = jax.random.key(1)
    out_path = args.out or Path(f"experiments/results/tune_sampler_{jax.default_backend()}.json")
    result = {"shapes": {"rows": B * N * n, "states": B, "num_samples": N, "num_agents": n, "act_dim": d,
                         "hidden": [H, H], "num_steps": args.num_steps},
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "variants": {}}

    def time_variant(name: str, over: dict) -> dict:
        stacked = name.endswith("_stacked")  # the xla variant with the one-pass reduction
        sc = SGLDConfig(num_steps=args.num_steps, **over)
        f = jax.jit(lambda key, a: fl.langevin_mlp(
            key, w, embed, weight, a, sc, **fl.kernel_options(sc), xla_stacked_reduce=stacked))
        tc = time.perf_counter()
        compiled = f.lower(key, a0).compile()
        row = {"config": {**over, **({"xla_stacked_reduce": True} if stacked else {})},
               "compile_s": round(time.perf_counter() - tc, 2)}
        if args.hlo_dir is not None and sc.implementation == "xla":
            args.hlo_dir.mkdir(parents=True, exist_ok=True)
            (args.hlo_dir / f"{name}.hlo.txt").write_text(compiled.as_text())
        samples = compiled(key, a0).block_until_ready()
        times = []
        for _ in range(args.repeats):
            ts = time.perf_counter()
            compiled(key, a0).block_until_ready()
            times.append((time.perf_counter() - ts) * 1e3)
        row["ms"] = statistics.median(times)
        row["all_ms"] = [round(x, 3) for x in times]
        if name in args.profile:
            with tempfile.TemporaryDirectory() as tmp:
                with jax.profiler.trace(tmp, create_perfetto_trace=True):
                    for _ in range(3):
                        compiled(key, a0).block_until_ready()
                traces = sorted(Path(tmp).rglob("*.json.gz"))
                if traces:
                    row["profile_3_calls"] = summarize_trace(str(traces[-1]), top=12)
        return row, samples

    refs = {}
    names = [(f"xla_{p}{suffix}", {"implementation": "xla", "precision": p})
             for p in args.xla_precisions for suffix in ("", "_stacked")]
    if args.variants:
        names = [(v, variant_config(v.removesuffix("_stacked"))) for v in args.variants]
    elif not args.only_xla:
        for br, nw, ns, bk, cols in itertools.product(args.block_rows, args.num_warps, args.num_stages, args.block_k,
                                                      args.cols):
            bn, bc = (int(x) for x in cols.split(":"))
            name = f"pallas_steps_b{br}_w{nw}_s{ns}_k{bk}_n{bn}_c{bc}"
            names.append((name, variant_config(name)))
    for name, over in names:
        if time.perf_counter() - t0 > args.budget_s:
            result["variants"][name] = {"skipped": "time budget"}
            continue
        try:
            row, samples = time_variant(name, over)
            row["max_abs_diff"] = {r: float(jnp.max(jnp.abs(samples - x))) for r, x in refs.items()}
            if over["implementation"] == "xla":
                refs[name] = samples
        except Exception as err:  # a tiling that does not compile (shared memory, registers) is a result too
            row = {"config": over, "error": f"{type(err).__name__}: {str(err)[:300]}"}
        result["variants"][name] = row
        print(name, json.dumps({k: v for k, v in row.items() if k != "all_ms"}), flush=True)
        write_results(str(out_path), result)
    timed = {k: v["ms"] for k, v in result["variants"].items() if "ms" in v}
    if timed:
        result["best"] = min(timed, key=timed.get)
        result["best_ms"] = timed[result["best"]]
        write_results(str(out_path), result)
        print("best", result["best"], result["best_ms"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
