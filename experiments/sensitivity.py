"""MAFIS's sensitivity to its sampler's settings (the paper's Section 5.2 and Appendix D), offline.

One command per figure, each a :func:`mafis_jax.sweep.run_sweep` over one field x 5 seeds at
the Table 1 budget (the task's "paper" profile: 4000 offline updates on MaMuJoCo, 5 seeds,
10 final evaluation episodes per seed), written to
``experiments/results/sensitivity_<param>_<task>.{json,png}`` with the budget on the plot:

* ``fig3``: N (samples per state and agent) in {1, 5, 10, 20, 30} on MaMuJoCo Ant 2x4 (the
  paper's Figure 3; a static field: one program per value);
* ``fig4``: alpha in {0.2, 0.5, 1, 1.5} on Walker2d 2x3 (Figure 4; one vmapped program);
* ``k``, ``sigma``, ``eps``: our grids on Ant 2x4 (the paper shows Figures 8-10 only as
  images, without their values): K in {5, 10, 25, 50}, sigma in {0.1, 0.25, 0.5, 1.0}, the
  Langevin gradient multiplier eps in {0.1, 0.25, 0.5, 1.0}.

The sampler step follows the authors' code (a += clip(eta_k (eps * grad + sigma * xi), +-0.5),
see :class:`mafis_jax.config.SGLDConfig`), so sigma and eps are swept as that code defines them.
A reduced budget (``--updates``, ``--profile quick``) is stated in the JSON and on the plot.

    python -m experiments.sensitivity --figure fig4
    python -m experiments.sensitivity --figure fig4 --profile quick --updates 2000 --final-episodes 2
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from mafis_jax.experiment import budget, prepare_task
from mafis_jax.presets import task_name
from mafis_jax.sweep import parse_grid, run_sweep

RESULTS = Path(__file__).resolve().parent / "results"

FIGURES: dict[str, tuple[str, str, str, str]] = {
    # name: (task, param label, grid spec, whose grid)
    "fig3": ("mamujoco/ant_2x4", "N", "sgld.num_samples=1,5,10,20,30", "the paper's Figure 3"),
    "fig4": ("mamujoco/walker2d_2x3", "alpha", "alpha=0.2,0.5,1,1.5", "the paper's Figure 4"),
    "k": ("mamujoco/ant_2x4", "K", "sgld.num_steps=5,10,25,50", "our grid (the paper's Figure 8-10 values are not given)"),
    "sigma": ("mamujoco/ant_2x4", "sigma", "sgld.sigma=0.1,0.25,0.5,1.0", "our grid (the paper's Figure 8-10 values are not given)"),
    "eps": ("mamujoco/ant_2x4", "eps", "sgld.eps=0.1,0.25,0.5,1.0", "our grid (the paper's Figure 8-10 values are not given)"),
}


@dataclass(frozen=True, kw_only=True)
class SensitivityArgs:
    """One sensitivity figure: a sweep of one sampler setting x seeds, offline."""

    figure: Literal["fig3", "fig4", "k", "sigma", "eps"]
    """Which figure (see the module docstring)."""
    profile: Literal["quick", "paper"] = "paper"
    """Preset profile: paper (Table 1's budget) or quick (a CPU-sized network and budget)."""
    updates: int | None = None
    """Updates per seed (default: the profile's; less than the paper's is labelled reduced)."""
    seeds: int = 5
    eval_every: int | None = None
    eval_episodes: int | None = None
    final_episodes: int | None = None
    out: Path | None = None
    """Sweep directory (default: runs/sensitivity_<param>_<task>; resumable)."""
    rows_per_program: int | None = None
    """At most this many (grid point, seed) rows per vmapped program (default: all of a static
    point's): e.g. 10 splits Figure 4's 20 rows into two programs of half the time each."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(SensitivityArgs, args=argv, prog="python -m experiments.sensitivity")
    env_id, param, spec, whose = FIGURES[args.figure]
    name = f"sensitivity_{param}_{task_name(env_id)}"
    out = args.out or Path("runs") / name
    task = prepare_task(env_id, profile=args.profile, cache_dir=out)
    run_cfg = budget(task, updates=args.updates, seeds=args.seeds, eval_every=args.eval_every,
                     curve_episodes=args.eval_episodes, final_episodes=args.final_episodes)
    paper = task.preset.profile("paper")[1]
    reduced = args.profile != "paper" or run_cfg.num_updates < paper.num_updates
    note = whose + (
        f"; REDUCED budget ({args.profile} profile, {run_cfg.num_updates:,} of the paper's "
        f"{paper.num_updates:,} updates), not the paper's protocol" if reduced else "; Table 1 budget"
    )
    grid = parse_grid([spec], task.algo_cfg)
    res = run_sweep(task, "mafis", grid, out=out, run_cfg=run_cfg, title=f"{env_id}: MAFIS vs {param}",
                    note=note, rows_per_program=args.rows_per_program)
    RESULTS.mkdir(parents=True, exist_ok=True)
    for src, ext in ((res.results_path, "json"), (res.plot_path, "png")):
        (RESULTS / f"{name}.{ext}").write_bytes(src.read_bytes())
    print(f"wrote {RESULTS / name}.json and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
