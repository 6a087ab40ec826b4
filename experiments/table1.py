"""Table 1 offline: MAFIS vs behavioural cloning on the paper's six tasks, all seeds vmapped.

For every task and method: the task's demonstrations and reference returns
(:func:`mafis_jax.experiment.prepare_task`: the shipped ``experiments/data/<task>.h5``, or
for MPE a scripted set; R_random over ``--random-episodes``), training with the preset's
hyper-parameters and budget (:func:`~mafis_jax.experiment.train_method`; any budget field
can be overridden here), the final checkpoint scored on the paper's first 10 episodes per
seed and on all ``--final-episodes`` (two rows, :func:`mafis_jax.results.make_rows`), and
seed 0 exported to ``experiments/checkpoints/<method>_offline/<task>/``.

Outputs: ``experiments/results/table1_offline.{json,csv,md}`` and ``table1_<task>.png``.
Rows already in the JSON with the same budget and data are skipped (``--redo`` recomputes).
Budgets and commands behind the committed rows: ``experiments/README.md``.

    python -m experiments.table1 --tasks mpe/simple_spread
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from mafis_jax.config import apply_protocol
from mafis_jax.experiment import (
    RESULTS_DIR,
    ExperimentArgs,
    export_seed,
    resolve_output_dirs,
    train_method,
)
from mafis_jax.hardware import device_name
from mafis_jax.plotting import Curve, final_point, learning_curve, plot_curves
from mafis_jax.presets import DATA_DIR, task_name
from mafis_jax.results import (
    PAPER_TABLE1,
    make_rows,
    merge_rows,
    read_rows,
    row_done,
    write_results,
)

REPO = Path(__file__).resolve().parents[1]
TASKS = tuple(PAPER_TABLE1)
METHODS = ("mafis", "bc", "mifq")
DISCRETE_ONLY = ("mifq",)  # methods without continuous-action rows


@dataclass(frozen=True, kw_only=True)
class Table1Args(ExperimentArgs):
    """Offline Table 1 (MAFIS vs BC): train, evaluate, write JSON/CSV/Markdown/PNG."""

    tasks: tuple[str, ...] = TASKS
    """Env ids (MaMuJoCo rows need <data-dir>/<task>.h5, else they are skipped)."""
    methods: tuple[str, ...] = METHODS
    """Imitation methods (mafis, bc, mifq; mifq runs on the discrete tasks only)."""
    runs_dir: Path = Path("runs/table1")
    """Where the all-seed run directories and cached scripted demonstrations go."""
    results_dir: Path = RESULTS_DIR
    """Where table1_offline.{json,csv,md} and table1_<task>.png go."""
    checkpoints_dir: Path | None = None
    """Where the seed-0 runs go (<method>_offline/<task>/; default:
    ``mafis_jax.experiment.checkpoints_dir_for(results_dir)``)."""
    protocol: Literal["mafisjax", "authors"] = "mafisjax"
    """MAFIS's protocol (``mafis_jax.config.apply_protocol``; BC keeps its own). A non-default
    protocol writes under ``protocol_<name>/`` of the results, runs and checkpoints
    directories, so its rows never replace the default's."""

    def __post_init__(self):
        super().__post_init__()
        for t in self.tasks:
            if t not in TASKS:
                raise ValueError(f"unknown task {t!r}; Table 1 tasks: {', '.join(TASKS)}")
        for m in self.methods:
            if m not in METHODS:
                raise ValueError(f"unknown method {m!r}; known: {', '.join(METHODS)}")


def missing_data(task: str, data_dir: Path = DATA_DIR) -> str | None:
    """Why a task cannot run (no demonstrations in ``data_dir`` and no scripted expert), or None."""
    path = Path(data_dir) / f"{task_name(task)}.h5"
    if task.startswith("mpe/") or path.is_file():
        return None
    path = path.resolve()
    shown = path.relative_to(REPO) if path.is_relative_to(REPO) else path
    return f"no {shown} (the expert demonstrations)"


def skip_reasons(rows: list[dict], data_dir: Path = DATA_DIR) -> dict[str, str]:
    """Tasks without rows and why (missing data, or not run yet)."""
    done = {r["task"] for r in rows}
    return {t: missing_data(t, data_dir) or "not run yet" for t in TASKS if t not in done}


# ---- outputs --------------------------------------------------------------------------------

CSV_KEYS = (
    "task", "method", "mode", "episodes", "seeds", "updates", "return_mean", "return_std",
    "return24_mean", "return24_std", "normalized_mean", "normalized_std", "expert_return",
    "expert_return24", "random_return", "random_return24", "profile", "device",
)


def write_tables(rows: list[dict], skipped: dict[str, str], results_dir: Path) -> None:
    """table1_offline.json (all rows), .csv (flat columns), .md (the comparison table)."""
    rows = sorted(rows, key=lambda r: (TASKS.index(r["task"]), METHODS.index(r["method"]), r["episodes"]))
    write_results(results_dir / "table1_offline.json", {"rows": rows})
    with open(results_dir / "table1_offline.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_KEYS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (results_dir / "table1_offline.md").write_text(markdown(rows, skipped) + ablations(results_dir))


def _fmt(x: float, big: bool) -> str:
    return f"{x:.0f}" if big else f"{x:.2f}"


def ablations(results_dir: Path) -> str:
    """Markdown of the ablation results (``python -m experiments.table1_ablation``), if any."""
    lines = []
    for path in sorted(results_dir.glob("table1_ablation_*.json")):
        d = json.loads(path.read_text())
        if not lines:
            lines += ["", "## What was tried (experiments/table1_ablation.py)", ""]
        first = d["rows"][0]
        lines += [
            f"{d['task']}: MAFIS variants, {first['seeds']} seeds each, {first['updates']} updates, "
            f"{first['episodes']} episodes per seed, on {d.get('device') or d['provenance']['device']} "
            f"(`{path.name}`).",
            "",
            "| networks | mixer hidden | alpha | return | normalized | agreement on demos |",
            "|---|---|---|---|---|---|",
        ]
        for r in d["rows"]:
            lines.append(
                f"| {r['networks']} | {r['mixer_hidden']} | {r['alpha']} | {r['return_mean']:.2f} +- "
                f"{r['return_std']:.2f} | {r['normalized_mean']:.2f} | {r['demo_action_agreement']:.3f} |"
            )
        lines.append("")
    return "\n".join(lines)


def _ret(r: dict | None, big: bool, mpe: bool) -> str:
    if r is None:
        return "-"
    s = f"{_fmt(r['return_mean'], big)} +- {_fmt(r['return_std'], big)}"
    if "win_rate_mean" in r:  # SMACv2
        s += f", win {r['win_rate_mean']:.2f}"
    return s + (f" ({r['return24_mean']:.2f})" if mpe else "")


def _nrm(r: dict | None) -> str:
    return "-" if r is None else f"{r['normalized_mean']:.2f} +- {r['normalized_std']:.2f}"


def _better(mafis: dict | None, other: dict | None) -> str:
    if mafis is None or other is None:
        return "-"
    return "yes" if mafis["normalized_mean"] > other["normalized_mean"] else "**no**"


def _paper(x: float | None) -> str:
    return "-" if x is None else str(x)


def markdown(rows: list[dict], skipped: dict[str, str]) -> str:
    """The Markdown table: per task, expert/random, BC, MIFQ and MAFIS, beside the paper's."""
    lines = [
        "# Table 1, offline: MAFIS vs behavioural cloning and MIFQ",
        "",
        "Mean over seeds +- std over seeds of each seed's mean return on the final checkpoint.",
        "MPE: `return` sums all 25 steps (ours), `(24)` the first 24 steps (the paper's",
        "convention). `norm` = (R - R_random) / (R_expert - R_random) on 25-step returns, R_expert",
        "the demonstrations' mean return, R_random uniform random actions (measured).",
        "Paper columns: Table 1 (24-step returns for MPE; a different expert; \"3e6 steps\", which",
        "the authors' discrete loop counts as 32 x 26 per MPE update: 3606 updates).",
        "",
    ]
    key = lambda r: (r["updates"], r["seeds"], r["profile"], r["device"])  # noqa: E731
    for updates, seeds, profile, device in sorted({key(r) for r in rows}):
        tasks = ", ".join(sorted({r["task"].split("/")[1] for r in rows if key(r) == (updates, seeds, profile, device)}))
        lines.append(
            f"Budget: {updates} updates per seed, {seeds} seeds vmapped, "
            f"`{profile}` preset networks, on {device} ({tasks})."
        )
    nets = sorted({(r["task"].split("/")[0], r["method"], r["networks"]) for r in rows if r.get("networks")})
    if nets:
        lines += ["", "Networks (the `quick` preset's are smaller than the paper's: continuous MAFIS there is "
                  "MLP (256, 256), batch 1000, mixer (256, 256, 256), SGLD K=25 N=20):"]
        lines += [f"- {fam} {method.upper()}: {s}" for fam, method, s in nets]
    lines += [
        "",
        "| task | data | episodes/seed | expert (24) | random | BC return (24) | BC norm | MIFQ return (24) | MIFQ norm "
        "| MAFIS return (24) | MAFIS norm | MAFIS > BC | MAFIS > MIFQ | gap to expert (24): ours / paper "
        "| paper expert / BC / MIFQ / MAFIS |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    by = {(r["task"], r["method"], r["episodes"]): r for r in rows}
    for task in TASKS:
        for episodes in sorted({k[2] for k in by if k[0] == task}):
            bc, mf, mq = (by.get((task, m, episodes)) for m in ("bc", "mafis", "mifq"))
            any_row = bc or mf or mq
            mpe = task.startswith("mpe/")
            big = task.startswith(("mamujoco/", "goldminer/"))
            expert = _fmt(any_row["expert_return"], big) + (f" ({any_row['expert_return24']:.2f})" if mpe else "")
            if "expert_win_rate" in any_row["data"]:
                expert += f", win {any_row['data']['expert_win_rate']:.2f}"
            p = PAPER_TABLE1[task]
            if mf is None:
                gap = "-"
            elif mpe:
                gap = f"{mf['expert_return24'] - mf['return24_mean']:.2f} / {p['expert'] - p['mafis']:.2f}"
            else:
                gap = f"ratio {mf['return_mean'] / mf['expert_return']:.2f} / {p['mafis'] / p['expert']:.2f}"
            lines.append(
                f"| {task} | {any_row['data']['kind']} | {episodes} | {expert} | "
                f"{_fmt(any_row['random_return'], big)} | {_ret(bc, big, mpe)} | {_nrm(bc)} | {_ret(mq, big, mpe)} | "
                f"{_nrm(mq)} | {_ret(mf, big, mpe)} | {_nrm(mf)} | {_better(mf, bc)} | {_better(mf, mq)} | {gap} | "
                f"{p['expert']} / {p['bc']} / {_paper(p['mifq'])} / {p['mafis']} |"
            )
    for task, reason in skipped.items():
        lines.append(f"| {task} | skipped: {reason} |" + " |" * 13)
    lines += [
        "",
        "MIFQ: discrete actions only (as in the paper), so no MaMuJoCo rows.",
        "Gap to the expert: expert minus MAFIS on 24-step returns for MPE (target: at most the",
        "paper's); elsewhere the MAFIS / expert return ratio (target: at least the paper's).",
        "Learning curves: `table1_<task>.png`. Seed-0 runs: `experiments/checkpoints/<method>_offline/<task>/`.",
        "",
    ]
    return "\n".join(lines)


def plot_task(task: str, run_dirs: dict[str, Path], expert: dict, rand: dict, path: Path,
              curve_episodes: int) -> None:
    """Return against updates per method: mean over seeds, std shaded, the final point."""
    curves = [Curve(m.upper(), *learning_curve(d), final_point(d)) for m, d in run_dirs.items()]
    steps = " (all 25 steps)" if task.startswith("mpe/") else ""
    plot_curves(curves, path, title=f"{task}: offline imitation",
                ylabel=f"return{steps}, {curve_episodes} episodes per seed",
                references={"expert (demonstrations)": expert["return"], "uniform random": rand["return"]})


# ---- main -------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Table1Args, args=argv, prog="python -m experiments.table1")
    args = resolve_output_dirs(args)
    deadline = None if args.time_limit_s is None else time.time() + args.time_limit_s
    device = device_name()
    json_path = args.results_dir / "table1_offline.json"
    rows = read_rows(json_path)
    for task_id in args.tasks:
        reason = missing_data(task_id, args.data_dir)
        if reason:
            print(f"[table1] {task_id}: skipped: {reason}")
            continue
        task = args.prepare(task_id, args.runs_dir / task_name(task_id))
        run_cfg = args.budget(task)
        expert, rand = task.expert.as_dict(), task.random.as_dict()
        print(f"[table1] {task_id}: {task.demos.num_episodes} {task.source['kind']} demonstration episodes, "
              f"expert {expert['return']:.2f}, random {rand['return']:.2f}")
        run_dirs = {}
        for method in args.methods:
            if method in DISCRETE_ONLY and not task.env.is_discrete:
                print(f"[table1] {task_id} {method}: skipped (discrete actions only)")
                continue
            run_dir = run_dirs[method] = args.runs_dir / task_name(task_id) / f"{method}_offline"
            done = row_done(rows, task_id, method, updates=run_cfg.num_updates, seeds=args.seeds,
                            profile=args.profile, final_episodes=args.final_episodes, source=task.source)
            if done and not args.redo:
                print(f"[table1] {task_id} {method}: done (in {json_path.name}); --redo recomputes it")
                continue
            left = None if deadline is None else deadline - time.time()
            if left is not None and left <= 0:
                print(f"[table1] {task_id} {method}: not started, --time-limit-s reached; rerun to continue")
                continue
            algo_cfg = None
            if method == "mafis" and args.protocol != "mafisjax":
                algo_cfg = apply_protocol(task.algo_cfg, args.protocol, discrete=task.env.num_actions is not None)
            trained = train_method(task, method, run_dir=run_dir, run_cfg=run_cfg, restart_on_other_data=True,
                                   quiet=args.quiet, time_limit_s=left, algo_cfg=algo_cfg)
            result = trained.result
            if not result.finished:
                print(f"[table1] {task_id} {method}: stopped at update {result.num_updates} by --time-limit-s "
                      f"(checkpoint in {run_dir}); rerun to resume")
                continue
            new = make_rows(task_id, method, result.final_stats, updates=result.num_updates, expert=expert,
                            random=rand, source=task.source, final_episodes=args.final_episodes,
                            profile=args.profile, algo_config=trained.record.to_dict()["algo_config"],
                            device=device, train_seconds=trained.seconds)
            rows = merge_rows(json_path, new, task=task_id, method=method)
            dest = export_seed(run_dir, 0, args.checkpoints_dir / f"{method}_offline" / task_name(task_id),
                               stats=result.final_stats,
                               extra={"table1": {"seed_of_run": 0, "full_run_seeds": run_cfg.num_seeds,
                                                 "expert_return": expert["return"],
                                                 "random_return": rand["return"]}})
            write_tables(rows, skip_reasons(rows, args.data_dir), args.results_dir)
            r = new[-1]
            print(f"[table1] {task_id} {method}: {r['return_mean']:.2f} +- {r['return_std']:.2f}, "
                  f"normalized {r['normalized_mean']:.2f} ({r['updates']} updates, "
                  f"{trained.seconds:.0f} s) -> {dest}")
        if any(len(learning_curve(d)[0]) for d in run_dirs.values()):  # keep a PNG made elsewhere
            plot_task(task_id, run_dirs, expert, rand, args.results_dir / f"table1_{task_name(task_id)}.png",
                      args.curve_episodes)
    rows = read_rows(json_path)
    write_tables(rows, skip_reasons(rows, args.data_dir), args.results_dir)
    print(f"[table1] wrote {json_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
