"""Figure 2 for MPE: online learning curves of MAFIS, MIFQ and MA-GAIL, BC as a dashed line.

Per task (MPE simple_spread / simple_reference / simple_speaker_listener):

* MAFIS and MIFQ: the online runs of ``experiments/online.py`` (``--method mafis`` /
  ``--method mifq``; the Table 1 online rows), read from ``--online-runs-dir``; a method
  whose run directory is missing is left out with the command that makes it;
* MA-GAIL: trained here (:func:`mafis_jax.curves.train_online`, resumed under ``--runs-dir``)
  with its MAPPO generator, ``--magail-iterations`` iterations of ``--magail-envs`` x
  ``--magail-steps`` env steps (default: the same env steps per seed as the MAFIS runs);
* BC: its offline Table 1 result (``experiments/results/table1_offline.json``, the paper's
  10 episodes per seed), dashed, as in the paper's figure;
* the expert (the demonstrations' return) dotted.

Every curve point is the mean over seeds of ``curve_episodes`` evaluation episodes per seed
(std shaded), against environment steps per seed. Outputs:
``experiments/results/figure2_<task>.{json,png}``.

    python experiments/figure2.py --tasks mpe/simple_spread --magail-iterations 40
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

TASKS = ("mpe/simple_spread", "mpe/simple_reference", "mpe/simple_speaker_listener")


@dataclass(frozen=True, kw_only=True)
class Figure2Args:
    """Online curves per MPE task: MAFIS and MIFQ (online.py's runs), MA-GAIL (trained here), BC."""

    tasks: tuple[str, ...] = TASKS
    """MPE env ids."""
    online_runs_dir: Path = REPO / "runs" / "online"
    """experiments/online.py's runs directory (<task>/<method>_online)."""
    runs_dir: Path = REPO / "runs" / "figure2"
    """Where the MA-GAIL runs go."""
    results_dir: Path = REPO / "experiments" / "results"
    """Where figure2_<task>.{json,png} go; table1_offline.json is read from here."""
    magail_iterations: int | None = None
    """MAPPO iterations of MA-GAIL (default: as many env steps per seed as the MAFIS run)."""
    magail_envs: int = 16
    """MA-GAIL's parallel envs per seed."""
    magail_steps: int = 25
    """MA-GAIL's steps of every env per iteration (25 = one MPE episode)."""
    magail_bc_steps: int = 0
    """MA-GAIL's behaviour-cloning warm start of its actor, in Adam steps (0 = off)."""
    seeds: int = 5
    """MA-GAIL seeds (vmapped)."""
    eval_every: int = 5
    """MA-GAIL: curve point every this many iterations."""
    curve_episodes: int = 10
    """Evaluation episodes per seed of each curve point."""
    final_episodes: int = 100
    """Evaluation episodes per seed of MA-GAIL's final checkpoint."""
    quiet: bool = True
    """No progress bars."""


def bc_offline(results_dir: Path, task: str) -> float | None:
    """BC's offline Table 1 return (10 episodes per seed), if that row exists."""
    path = results_dir / "table1_offline.json"
    rows = json.loads(path.read_text()) if path.is_file() else []
    r = [x for x in rows if x["task"] == task and x["method"] == "bc" and x["episodes"] == 10]
    return r[0]["return_mean"] if r else None


def main(argv: list[str] | None = None) -> int:
    import tyro

    from mafis_jax import checkpoint as ckpt
    from mafis_jax.config import RunConfig
    from mafis_jax.curves import curve_summary, plot_curves, read_curve, train_online
    from mafis_jax.hardware import device_name

    args = tyro.cli(Figure2Args, args=argv, prog="experiments/figure2.py")
    device = device_name()
    per_iter = args.magail_envs * args.magail_steps
    for task in args.tasks:
        name = task.replace("/", "_")
        curves, sources, missing = {}, {}, []
        for method in ("mafis", "mifq"):
            run_dir = args.online_runs_dir / name / f"{method}_online"
            if not (run_dir / "config.json").is_file():
                missing.append(f"{method}: python experiments/online.py --method {method} --tasks {task} --updates 3000")
                continue
            tpu = ckpt.read_config(run_dir)["online"]
            tpu = tpu["num_envs"] * tpu["env_steps_per_update"]
            curves[method.upper()] = read_curve(run_dir, tpu)
            sources[method] = str(run_dir.relative_to(REPO) if run_dir.is_relative_to(REPO) else run_dir)
        budget = max((int(s[-1]) for s, _ in curves.values() if len(s)), default=15_000)
        iters = args.magail_iterations or max(1, budget // per_iter)
        run_cfg = RunConfig(num_updates=iters, num_seeds=args.seeds, updates_per_chunk=min(args.eval_every, iters),
                            eval_every=args.eval_every, eval_episodes=args.curve_episodes,
                            final_eval_episodes=args.final_episodes, max_checkpoints=2)
        trained = train_online("magail", task, run_cfg, args.runs_dir, quiet=args.quiet,
                               algo_overrides={"ppo.num_envs": args.magail_envs, "ppo.num_steps": args.magail_steps,
                                               "bc_steps": args.magail_bc_steps})
        run_dir, tpu = trained.run_dir, trained.transitions_per_update
        curves["MA-GAIL"] = read_curve(run_dir, tpu)
        sources["magail"] = str(run_dir.relative_to(REPO) if run_dir.is_relative_to(REPO) else run_dir)
        bc = bc_offline(args.results_dir, task)
        expert = json.loads((run_dir / "config.json").read_text())["data"]
        hlines = {"expert (demonstrations)": expert["return_mean"]}
        if bc is not None:
            hlines["BC (offline, Table 1)"] = bc
        out = {
            "task": task, "device": device, "curve_episodes_per_seed": args.curve_episodes,
            "curves": {k: curve_summary(*v) for k, v in curves.items()}, "sources": sources,
            "bc_offline_return": bc, "magail": {"iterations": iters, "envs": args.magail_envs,
                                                "steps_per_iteration": args.magail_steps,
                                                "bc_warm_start_steps": args.magail_bc_steps},
            "missing": missing, "data": expert,
        }
        args.results_dir.mkdir(parents=True, exist_ok=True)
        (args.results_dir / f"figure2_{name}.json").write_text(json.dumps(out, indent=1) + "\n")
        plot_curves(args.results_dir / f"figure2_{name}.png", f"{task}: online imitation", curves, hlines,
                    note=f"MA-GAIL {iters} iterations x {per_iter} env steps; {device}")
        for line in missing:
            print(f"[figure2] {task}: no run for {line}")
        print(f"[figure2] {task}: wrote figure2_{name}.json/png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
