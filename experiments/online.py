"""Table 1's last column: online MAFIS, beside offline MAFIS at an equal number of updates.

For every task: the same demonstrations and reference returns as ``experiments.table1``;
online MAFIS with the preset's hyper-parameters, online settings (``Preset.online``: MPE 1
env, MaMuJoCo the paper's 20; 5 steps of every env per update) and budget, all seeds in one
program (:func:`mafis_jax.experiment.train_method`, ``mode="online"``); the final checkpoint
scored like Table 1's offline rows (``mode = "online"``), beside offline MAFIS of exactly as
many updates (the table1 row and run when they match, else trained here) and the throughput
(median env steps/s and updates/s over the chunks after the first, which compiles).

``--method mifq`` gives MIFQ's rows the same way (discrete tasks). ``--method magail`` gives
MA-GAIL's: trained by :func:`mafis_jax.curves.train_online` (what ``experiments/figure2.py``
trains it with), ``--updates`` MAPPO iterations of ``--magail-envs`` x ``--magail-steps`` env
steps (default: as many env steps per seed as the preset's online MAFIS run); on-policy and
online only, so its rows have no offline comparison.

Outputs: ``experiments/results/table1_online.{json,md}`` (rows keyed by task and method),
``table1_online_<task>[_<method>].png`` (return against env steps) and seed 0 under
``experiments/checkpoints/<method>_online/<task>/`` (the learner only: ``load_policy`` and
``mafis eval`` open it).

    python -m experiments.online --tasks mpe/simple_spread
    python -m experiments.online --method magail --tasks mpe/simple_spread --updates 150
"""

from __future__ import annotations

import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import tyro

from mafis_jax import checkpoint as ckpt
from mafis_jax.config import RunConfig, apply_protocol
from mafis_jax.curves import online_run_dir, train_online
from mafis_jax.experiment import (
    RESULTS_DIR,
    ExperimentArgs,
    budget,
    export_seed,
    resolve_output_dirs,
    train_method,
)
from mafis_jax.hardware import device_name
from mafis_jax.logging import read_metrics
from mafis_jax.plotting import Curve, final_point, learning_curve, plot_curves
from mafis_jax.presets import task_name
from mafis_jax.results import (
    PAPER_EPISODES,
    PAPER_TABLE1,
    make_rows,
    merge_rows,
    read_rows,
    row_done,
    write_results,
)

REPO = Path(__file__).resolve().parents[1]
TASKS = tuple(PAPER_TABLE1)


@dataclass(frozen=True, kw_only=True)
class OnlineArgs(ExperimentArgs):
    """Online MAFIS vs offline MAFIS at equal updates: train, evaluate, write JSON/Markdown/PNG."""

    tasks: tuple[str, ...] = TASKS
    """Env ids (MaMuJoCo rows need <data-dir>/<task>.h5, else they are skipped)."""
    num_envs: int | None = None
    """Override the preset's number of online environments per seed."""
    warmup_steps: int | None = None
    """Override the preset's random-action warm-up (steps of every env)."""
    buffer_capacity: int | None = None
    """Override the preset's replay capacity."""
    truncation: Literal["bootstrap", "terminal"] | None = None
    """Override ``MafisConfig.truncation`` of the online runs."""
    chi2: float | None = None
    """Override ``MafisConfig.chi2`` of the online runs (the offline comparison keeps the preset's)."""
    value_replay_weight: float | None = None
    """Override ``MafisConfig.value_replay_weight`` of the online runs (discrete tasks): the
    replay's share of the value term."""
    runs_dir: Path = Path("runs/online")
    """Where the all-seed online run directories go (and offline ones trained here, under offline/)."""
    offline_runs_dir: Path = Path("runs/table1")
    """``experiments.table1``'s runs directory (its offline runs and cached data are reused)."""
    results_dir: Path = RESULTS_DIR
    """Where table1_online.{json,md} and table1_online_<task>.png go."""
    checkpoints_dir: Path | None = None
    """Where the seed-0 runs go (mafis_online/<task>/; default:
    ``mafis_jax.experiment.checkpoints_dir_for(results_dir)``)."""
    method: Literal["mafis", "mifq", "magail"] = "mafis"
    """The method trained online (and offline at equal updates; mifq: discrete tasks only;
    magail: online only, --updates counts its MAPPO iterations). Its rows and runs sit beside
    MAFIS's, keyed by method."""
    magail_envs: int = 16
    """MA-GAIL: parallel envs per seed of each MAPPO iteration's rollout."""
    magail_steps: int = 25
    """MA-GAIL: steps of every env per iteration (25 = one MPE episode)."""
    magail_bc_steps: int = 0
    """MA-GAIL: behaviour-cloning warm start of the actor, in Adam steps (0 = off)."""
    protocol: Literal["mafisjax", "authors"] = "mafisjax"
    """The online loop and MAFIS choices (``mafis_jax.config.protocol_configs``: ``authors`` =
    their loops); the overrides above apply on top. A non-default protocol writes under
    ``protocol_<name>/`` of the results, runs and checkpoints directories (its offline
    comparison too)."""


def throughput(run_dir: Path, num_seeds: int) -> dict:
    """Median updates/s and env steps/s over the chunks after the first (which compiles)."""
    recs = [r for r in read_metrics(run_dir) if r.get("seed") == 0 and "train/updates_per_second" in r]
    recs = recs[1:] if len(recs) > 1 else recs
    ups = statistics.median(r["train/updates_per_second"] for r in recs)
    eps = statistics.median(r["train/env_steps_per_second"] for r in recs)
    return {
        "updates_per_second_per_seed": round(ups, 2),
        "env_steps_per_second_per_seed": round(eps, 1),
        "updates_per_second_all_seeds": round(ups * num_seeds, 2),
        "env_steps_per_second_all_seeds": round(eps * num_seeds, 1),
        "chunks_timed": len(recs),
        "note": "median over chunks after the first; a chunk's time includes its env steps, "
        "updates and nothing else (evaluation and checkpoints are outside)",
    }


def offline_rows_to_reuse(known: list[dict], run_dir: Path, task: str, *, updates: int, seeds: int,
                          profile: str, final_episodes: int, source: dict,
                          method: str = "mafis") -> list[dict] | None:
    """table1's offline rows of ``method`` for this budget and data when its run stands at ``updates``
    (the same program and evaluation keys would give the same numbers), else None."""
    if row_done(known, task, method, updates=updates, seeds=seeds, profile=profile,
                final_episodes=final_episodes, source=source) and ckpt.latest_step(run_dir) == updates:
        return [r for r in known if r["task"] == task and r["method"] == method]
    return None


def markdown(rows: list[dict], skipped: dict[str, str]) -> str:
    lines = [
        "# Table 1, online vs offline at equal updates (MAFIS; MIFQ on the discrete tasks; MA-GAIL online only)",
        "",
        "Mean +- std over seeds of each seed's mean return on the final checkpoint (MPE: all 25",
        "steps; (24) the paper's first-24-steps convention). Offline at equal updates: the same method",
        "offline with the same data, networks, seeds and number of updates, evaluated the same way (same",
        "episodes per seed, the same evaluation keys). Throughput: median per chunk after",
        "compilation, all seeds of the vmapped program together (per-seed numbers in the JSON).",
        "The paper reports an online number for MAFIS only. MA-GAIL's updates are MAPPO iterations (a",
        "rollout of envs x steps, one discriminator step, the PPO epochs on it; the budget column gives",
        "envs x steps); it is on-policy and online only, so it has no offline row to compare with (-).",
        "",
        "| task | method | episodes/seed | updates | env steps/seed | online return (24) | online norm | offline @ equal updates (24) | online >= offline | paper online (24) | env steps/s | updates/s | device |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        big = not r["task"].startswith("mpe/")
        ret = f"{r['return_mean']:.2f} +- {r['return_std']:.2f}" + ("" if big else f" ({r['return24_mean']:.2f})")
        if "win_rate_mean" in r:  # SMACv2
            ret += f", win {r['win_rate_mean']:.2f}"
        off = r.get("offline_at_equal_updates")
        off_s = "-" if off is None else f"{off['return_mean']:.2f} +- {off['return_std']:.2f}" + (
            f" ({off['return24_mean']:.2f})" if "return24_mean" in off else "")
        ge = "-" if off is None else ("yes" if r["return_mean"] >= off["return_mean"] else "**no**")
        tp = r["throughput"]
        method = r.get("method", "mafis")
        paper = PAPER_TABLE1[r["task"]]["online"] if method == "mafis" else None
        gen = r.get("generator")
        updates = r["updates"] if gen is None else (
            f"{r['updates']} iterations of {gen['num_envs']} x {gen['num_steps']}")
        lines.append(
            f"| {r['task']} | {method} | {r['episodes']} | {updates} | {r['env_steps_per_seed']} | {ret} | "
            f"{r['normalized_mean']:.2f} +- {r['normalized_std']:.2f} | {off_s} | {ge} | "
            f"{'-' if paper is None else paper} | {tp['env_steps_per_second_all_seeds']} | "
            f"{tp['updates_per_second_all_seeds']} | {r['device']} |"
        )
    for task, reason in skipped.items():
        lines.append(f"| {task} | skipped: {reason} |" + " |" * 11)
    lines += ["", "Curves: `table1_online_<task>.png` (MAFIS), `table1_online_<task>_<method>.png` (the others). "
              "Seed-0 runs: `experiments/checkpoints/<method>_online/<task>/`.", ""]
    return "\n".join(lines)


def write_tables(rows: list[dict], skipped: dict[str, str], results_dir: Path) -> None:
    order = ("mifq", "mafis", "magail")
    rows.sort(key=lambda x: (TASKS.index(x["task"]), x["episodes"], order.index(x.get("method", "mafis"))))
    write_results(results_dir / "table1_online.json", {"rows": rows})
    (results_dir / "table1_online.md").write_text(markdown(rows, skipped))


def magail_budget(args: OnlineArgs, task) -> RunConfig:
    """MA-GAIL's run: ``--updates`` MAPPO iterations (default: as many env steps per seed as the
    preset's online MAFIS run), a curve point and a chunk every tenth of them unless given."""
    per_iteration = args.magail_envs * args.magail_steps
    mafis_steps = task.run_cfg.num_updates * task.preset.online.transitions_per_update
    iterations = args.updates or max(1, mafis_steps // per_iteration)
    every = args.eval_every or max(1, iterations // 10)
    return budget(task, updates=iterations, seeds=args.seeds, updates_per_chunk=args.updates_per_chunk or every,
                  eval_every=every, curve_episodes=args.curve_episodes, final_episodes=args.final_episodes)


def magail_rows(args: OnlineArgs, task, rows: list[dict], device: str) -> tuple[list[dict], str | None]:
    """Train (or resume) MA-GAIL online on ``task`` and return ``rows`` with its rows in place,
    plus the reason when none were made (unfinished), else None."""
    task_id = task.env_id
    run_cfg = magail_budget(args, task)
    generator = {"num_envs": args.magail_envs, "num_steps": args.magail_steps}
    same = dict(updates=run_cfg.num_updates, seeds=args.seeds, profile=args.profile,
                final_episodes=args.final_episodes, source=task.source)
    mine = [x for x in rows if x["task"] == task_id and x.get("method") == "magail"]
    if (not args.redo and row_done(rows, task_id, "magail", mode="online", **same)
            and all(x.get("generator", {}).get(k) == v for x in mine for k, v in generator.items())
            and all(x.get("bc_warm_start_steps", 0) == args.magail_bc_steps for x in mine)):
        print(f"[online] {task_id} magail: done (in table1_online.json); --redo recomputes it")
        return rows, None
    over = {"ppo.num_envs": args.magail_envs, "ppo.num_steps": args.magail_steps, "bc_steps": args.magail_bc_steps}
    trained = train_online("magail", task, run_cfg, args.runs_dir, algo_overrides=over, restart_on_other_data=True,
                           time_limit_s=args.time_limit_s, quiet=args.quiet)
    result, run_dir, k = trained.result, trained.run_dir, trained.transitions_per_update
    if not result.finished:
        print(f"[online] {task_id} magail: --time-limit-s reached; rerun the same command to resume")
        return rows, "unfinished (time limit): rerun to resume"
    ppo = trained.algo_cfg.ppo
    steps = int(result.num_updates * k)
    new = make_rows(task_id, "magail", result.final_stats, updates=result.num_updates, expert=task.expert.as_dict(),
                    random=task.random.as_dict(), source=task.source, final_episodes=args.final_episodes,
                    profile=args.profile, algo_config=trained.record.to_dict()["algo_config"], device=device,
                    train_seconds=trained.seconds, mode="online")
    old_seconds = {x["episodes"]: x.get("train_seconds") for x in mine}
    tp = throughput(run_dir, args.seeds)
    for row in new:
        row.update(
            env_steps_per_seed=steps, iterations=result.num_updates,
            generator={**generator, "update_epochs": ppo.update_epochs, "num_minibatches": ppo.num_minibatches,
                       "lr": ppo.lr, "ent_coef": ppo.ent_coef, "hidden": list(ppo.hidden)},
            bc_warm_start_steps=trained.algo_cfg.bc_steps,
            budget=f"{result.num_updates} MAPPO iterations x {ppo.num_envs} envs x {ppo.num_steps} steps = "
                   f"{steps} env steps per seed",
            throughput=tp, offline_at_equal_updates=None,
            offline_note="MA-GAIL is on-policy and online only: no offline counterpart",
        )
        if trained.seconds == 0 and old_seconds.get(row["episodes"]) is not None:
            row["train_seconds"] = old_seconds[row["episodes"]]  # already trained: keep its time
    rows = merge_rows(args.results_dir / "table1_online.json", new, task=task_id, method="magail")
    dest = export_seed(run_dir, 0, args.checkpoints_dir / "magail_online" / task_name(task_id),
                       stats=result.final_stats)
    curves = [Curve("MA-GAIL online", *learning_curve(run_dir), final_point(run_dir))]
    mafis_dir = online_run_dir(args.runs_dir, task_id, "mafis")
    if (mafis_dir / "metrics.jsonl").is_file():  # MAFIS online on the same axis (its updates x its k)
        o = ckpt.read_config(mafis_dir)["online"]
        k_mafis = o["num_envs"] * o["env_steps_per_update"]
        x, v = learning_curve(mafis_dir)
        fin = final_point(mafis_dir)
        fin = None if fin is None else (fin[0] * k_mafis / k, *fin[1:])
        curves.append(Curve("MAFIS online", np.asarray(x) * k_mafis / k, v, fin))
    mpe = " (all 25 steps)" if task_id.startswith("mpe/") else ""
    plot_curves(curves, args.results_dir / f"table1_online_{task_name(task_id)}_magail.png",
                title=f"{task_id}: MA-GAIL online ({ppo.num_envs} envs x {ppo.num_steps} steps per iteration)",
                x_scale=k, xlabel="env steps per seed",
                ylabel=f"return{mpe}, {args.curve_episodes} episodes per seed",
                references={"expert (demonstrations)": task.expert.mean, "uniform random": task.random.mean},
                secondary_x=("MAPPO iterations", lambda s, k=k: np.asarray(s) / k, lambda u, k=k: np.asarray(u) * k))
    first = new[0]
    print(f"[online] {task_id} magail: {first['return_mean']:.2f} +- {first['return_std']:.2f} after "
          f"{result.num_updates} iterations ({steps} env steps per seed); "
          f"{tp['env_steps_per_second_all_seeds']} env steps/s ({args.seeds} seeds) -> {dest}")
    return rows, None


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(OnlineArgs, args=argv, prog="python -m experiments.online")
    if args.method == "magail":
        fields = ("num_envs", "warmup_steps", "buffer_capacity", "truncation", "chi2", "value_replay_weight")
        moot = [f"--{k.replace('_', '-')}" for k in fields if getattr(args, k) is not None] + (
            ["--protocol"] if args.protocol != "mafisjax" else [])
        if moot:
            raise ValueError(f"{', '.join(moot)} set MAFIS's online loop and choices; MA-GAIL has its own "
                             f"(--magail-envs, --magail-steps, --magail-bc-steps)")
    args = resolve_output_dirs(args, extra=("offline_runs_dir",))
    device = device_name()
    json_path = args.results_dir / "table1_online.json"
    rows = read_rows(json_path)
    offline_known = read_rows(args.results_dir / "table1_offline.json")
    skipped: dict[str, str] = {}
    for task_id in args.tasks:
        path = Path(args.data_dir) / f"{task_name(task_id)}.h5"
        if not task_id.startswith("mpe/") and not path.is_file():
            print(f"[online] {task_id}: skipped: no {path} (needs expert demonstrations)")
            skipped[task_id] = f"no {path} (the expert demonstrations)"
            continue
        task = args.prepare(task_id, args.offline_runs_dir / task_name(task_id))
        if args.method == "mifq" and not task.env.is_discrete:
            print(f"[online] {task_id}: skipped: MIFQ is for discrete actions only")
            continue
        if args.method == "magail":
            rows, reason = magail_rows(args, task, rows, device)
            if reason is not None:
                skipped[task_id] = reason
            write_tables(rows, skipped, args.results_dir)
            continue
        run_cfg = args.budget(task)
        same = dict(updates=run_cfg.num_updates, seeds=args.seeds, profile=args.profile,
                    final_episodes=args.final_episodes, source=task.source)
        if not args.redo and row_done(rows, task_id, args.method, mode="online", **same):
            print(f"[online] {task_id}: done (in {json_path.name}); --redo recomputes it")
            continue
        expert, rand = task.expert.as_dict(), task.random.as_dict()
        over = {k: getattr(args, k) for k in ("num_envs", "warmup_steps", "buffer_capacity") if getattr(args, k) is not None}
        algo_over = {k: getattr(args, k) for k in ("chi2", "truncation", "value_replay_weight")
                     if getattr(args, k) is not None}
        trained = train_online(args.method, task, run_cfg, args.runs_dir, protocol=args.protocol, online=over,
                               algo_overrides=algo_over, restart_on_other_data=True, quiet=args.quiet,
                               time_limit_s=args.time_limit_s)
        result, run_dir, online = trained.result, trained.run_dir, trained.record.online
        if not result.finished:
            print(f"[online] {task_id}: --time-limit-s reached; rerun the same command to resume")
            skipped[task_id] = "unfinished (time limit): rerun to resume"
            continue
        new = make_rows(task_id, args.method, result.final_stats, updates=result.num_updates, expert=expert,
                        random=rand, source=task.source, final_episodes=args.final_episodes, profile=args.profile,
                        algo_config=trained.record.to_dict()["algo_config"], device=device,
                        train_seconds=trained.seconds, mode="online")
        off_dir = args.offline_runs_dir / task_name(task_id) / f"{args.method}_offline"
        off_rows = offline_rows_to_reuse(offline_known, off_dir, task_id, method=args.method, **same)
        if off_rows is not None:
            print(f"[online] {task_id}: offline {args.method.upper()} at {result.num_updates} updates from table1_offline.json")
        else:
            off_dir = args.runs_dir / "offline" / task_name(task_id) / f"{args.method}_offline"
            off_cfg = None if args.method != "mafis" else apply_protocol(
                task.algo_cfg, args.protocol, discrete=task.env.num_actions is not None)
            off = train_method(task, args.method, run_dir=off_dir, run_cfg=run_cfg, restart_on_other_data=True,
                               algo_cfg=off_cfg,
                               quiet=args.quiet)
            off_rows = make_rows(task_id, args.method, off.result.final_stats, updates=off.result.num_updates,
                                 expert=expert, random=rand, source=task.source,
                                 final_episodes=args.final_episodes, profile=args.profile,
                                 algo_config=off.record.to_dict()["algo_config"], device=device,
                                 train_seconds=off.seconds)
        offline_by_episodes = {
            o["episodes"]: {
                "return_mean": o["return_mean"], "return_std": o["return_std"],
                "per_seed_return": o["per_seed_return"], "source": str(off_dir),
                "protocol": f"final checkpoint, {o['episodes']} episodes per seed",
                **({"return24_mean": o["return24_mean"]} if "return24_mean" in o else {}),
            }
            for o in off_rows
        }
        offline = offline_by_episodes[PAPER_EPISODES]
        mine = [x for x in rows if x["task"] == task_id and x.get("method", "mafis") == args.method]
        old_seconds = {x["episodes"]: x.get("train_seconds") for x in mine}
        tp = throughput(run_dir, args.seeds)
        for row in new:
            row.update(
                env_steps_per_seed=int(result.num_updates * online.transitions_per_update),
                warmup_transitions_per_seed=online.warmup_steps * online.num_envs, protocol=args.protocol,
                online=online.to_dict(), throughput=tp,
                offline_at_equal_updates=offline_by_episodes.get(row["episodes"], offline),
                paper_online_return24=PAPER_TABLE1[task_id]["online"], **algo_over,
            )
            if trained.start_update and trained.seconds:  # resumed: the time covers this call only
                row["train_seconds_from_update"] = trained.start_update
            if trained.seconds == 0 and old_seconds.get(row["episodes"]) is not None:
                row["train_seconds"] = old_seconds[row["episodes"]]  # already trained: keep its time
        rows = merge_rows(json_path, new, task=task_id, method=args.method)
        dest = export_seed(run_dir, 0, args.checkpoints_dir / f"{args.method}_online" / task_name(task_id),
                           stats=result.final_stats)
        k = online.transitions_per_update
        name = args.method.upper()
        curves = [Curve(f"{name} online", *learning_curve(run_dir), final_point(run_dir)),
                  Curve(f"{name} offline (same updates)", *learning_curve(off_dir), final_point(off_dir))]
        png = f"table1_online_{task_name(task_id)}" + ("" if args.method == "mafis" else f"_{args.method}")
        steps = " (all 25 steps)" if task_id.startswith("mpe/") else ""
        plot_curves(curves, args.results_dir / f"{png}.png",
                    title=f"{task_id}: online vs offline {name}", x_scale=k,
                    xlabel=f"env steps per seed (online; offline: updates x {k})",
                    ylabel=f"return{steps}, {args.curve_episodes} episodes per seed",
                    references={"expert (demonstrations)": expert["return"], "uniform random": rand["return"]},
                    secondary_x=("gradient updates", lambda s, k=k: np.asarray(s) / k, lambda u, k=k: np.asarray(u) * k))
        write_tables(rows, skipped, args.results_dir)
        first = new[0]
        print(f"[online] {task_id}: online {first['return_mean']:.2f} +- {first['return_std']:.2f} vs offline "
              f"{offline['return_mean']:.2f} at {result.num_updates} updates; "
              f"{tp['env_steps_per_second_all_seeds']} env steps/s ({args.seeds} seeds) -> {dest}")
    rows = read_rows(json_path)
    done = {x["task"] for x in rows}
    skipped.update({t: "not run yet" for t in TASKS if t not in done and t not in skipped})
    write_tables(rows, skipped, args.results_dir)
    print(f"[online] wrote {json_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
