"""Figure 1: MAFIS vs the adversarial update (IQ-Learn's actor-critic) online on MaMuJoCo Ant 2x4.

Both methods train online through :func:`mafis_jax.curves.train_online` with the task's
preset (the same critic, data, envs per update and replay; MAFIS samples its soft policy by
Langevin dynamics, the adversarial update learns tanh-Gaussian actors,
:mod:`mafis_jax.algos.adversarial`), all seeds vmapped, evaluated every ``--eval-every``
updates on ``--curve-episodes`` episodes per seed. Outputs
``experiments/results/figure1_<task>.{json,png}`` (return against env steps per seed, the
budget and the machine in the title).

The default loop is the authors' (``--protocol authors``, :func:`mafis_jax.config.
apply_online_protocol`): 20 envs, 250 updates after every 50 vectorised steps (0.25 updates
per transition), ``--warmup-steps`` random steps per env before the first update (theirs:
5000, 1e5 transitions), their critic choices for both methods. The env-step axis includes
the warm-up. ``quick`` networks fit a CPU at a short budget; the paper's curves need
``--profile paper`` and a GPU:

    python experiments/figure1.py --updates 500 --seeds 2 --warmup-steps 50
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


@dataclass(frozen=True, kw_only=True)
class Figure1Args:
    """MAFIS vs the adversarial update, online, one MaMuJoCo task."""

    task: str = "mamujoco/ant_2x4"
    """A continuous task (its shipped demonstrations)."""
    methods: tuple[str, ...] = ("mafis", "adversarial")
    """The methods compared."""
    profile: Literal["quick", "paper"] = "quick"
    """Preset networks: quick (CPU) or the paper's."""
    protocol: Literal["mafisjax", "authors"] = "authors"
    """The online loop and critic choices (``mafis_jax.config.protocol_configs``); a
    non-default protocol's runs go under ``protocol_<name>/`` of ``runs_dir``."""
    updates: int = 1000
    """Gradient updates per seed (authors: 250 per iteration of 50 vectorised steps)."""
    seeds: int = 5
    """Seeds trained together in one vmapped program."""
    num_envs: int | None = None
    """Override the protocol's online envs per seed (20)."""
    warmup_steps: int | None = None
    """Override the protocol's random warm-up steps per env (authors: 5000; ours: 1000)."""
    buffer_capacity: int | None = None
    """Override the protocol's replay capacity (authors: 1e6 transitions per seed; two Ant
    seeds at that capacity held 12 GB of host memory on CPU). A replay that never fills
    samples as a larger one would, so a capacity over the run's transitions (warm-up +
    updates x env steps per update, plus absorbing rows) changes nothing but memory."""
    eval_every: int = 250
    """Curve point every this many updates."""
    curve_episodes: int = 2
    """Evaluation episodes per seed per curve point (1000-step episodes)."""
    final_episodes: int = 10
    """Evaluation episodes per seed of the final checkpoint."""
    runs_dir: Path = REPO / "runs" / "figure1"
    """Run directories (resumed)."""
    results_dir: Path = REPO / "experiments" / "results"
    """Where figure1_<task>.{json,png} go."""
    quiet: bool = True
    """No progress bars."""


def main(argv: list[str] | None = None) -> int:
    import numpy as np
    import tyro

    from mafis_jax.config import RunConfig
    from mafis_jax.curves import curve_summary, plot_curves, read_curve, train_online
    from mafis_jax.evaluate import summarize
    from mafis_jax.hardware import device_name

    args = tyro.cli(Figure1Args, args=argv, prog="experiments/figure1.py")
    device = device_name()
    online = {k: v for k, v in (("num_envs", args.num_envs), ("warmup_steps", args.warmup_steps),
                                ("buffer_capacity", args.buffer_capacity)) if v is not None}
    run_cfg = RunConfig(num_updates=args.updates, num_seeds=args.seeds, updates_per_chunk=min(args.eval_every, args.updates),
                        eval_every=args.eval_every, eval_episodes=args.curve_episodes,
                        final_eval_episodes=args.final_episodes, max_checkpoints=2)
    runs_dir = args.runs_dir if args.protocol == "mafisjax" else args.runs_dir / f"protocol_{args.protocol}"
    curves, final, expert = {}, {}, None
    for method in args.methods:
        trained = train_online(method, args.task, run_cfg, runs_dir, profile=args.profile, protocol=args.protocol,
                               online=online, quiet=args.quiet)
        run_dir, tpu, warm = trained.run_dir, trained.transitions_per_update, trained.warmup_transitions
        curves[method] = read_curve(run_dir, tpu, warm)
        if trained.result.final_stats is not None:
            final[method] = summarize(trained.result.final_stats)
        expert = json.loads((run_dir / "config.json").read_text())["data"]["return_mean"]
        print(f"[figure1] {args.task} {method}: {args.updates} updates x {args.seeds} seeds -> {run_dir}")
    name = args.task.replace("/", "_")
    labels = {"mafis": "MAFIS", "adversarial": "Adversarial update"}
    budget = (f"{args.protocol} loop: {warm} warm-up + {args.updates} updates x {tpu} env steps, "
              f"{args.profile} networks, {device}")
    out = {"task": args.task, "device": device, "profile": args.profile, "protocol": args.protocol,
           "updates": args.updates, "seeds": args.seeds, "env_steps_per_update": tpu, "warmup_env_steps": warm,
           "buffer_capacity": trained.record.online.buffer_capacity,
           "curve_episodes_per_seed": args.curve_episodes, "expert_return": expert,
           "curves": {labels.get(m, m): curve_summary(*c) for m, c in curves.items()},
           "final": {labels.get(m, m): {"episodes_per_seed": f["episodes_per_seed"],
                                         "per_seed_return": f["per_seed"]["return_mean"],
                                         "return_mean": float(np.mean(f["per_seed"]["return_mean"])),
                                         "return_std_over_seeds": float(np.std(f["per_seed"]["return_mean"]))}
                     for m, f in final.items()}}
    args.results_dir.mkdir(parents=True, exist_ok=True)
    (args.results_dir / f"figure1_{name}.json").write_text(json.dumps(out, indent=1) + "\n")
    plot_curves(args.results_dir / f"figure1_{name}.png", f"{args.task}: online, MAFIS vs adversarial update",
                {labels.get(m, m): c for m, c in curves.items()}, {"expert (demonstrations)": expert}, note=budget)
    print(f"[figure1] wrote {args.results_dir / f'figure1_{name}.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
