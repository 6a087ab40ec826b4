"""Hyper-parameter sweeps: a grid of config values x seeds, float fields in one vmapped program.

    grid = parse_grid(["alpha=0.2,0.5,1,1.5", "num_samples=1,5,10"], task.algo_cfg)
    sweep = run_sweep(task, "mafis", grid, out="runs/sweep_x", run_cfg=budget(task, seeds=5))
    sweep.points[0].returns        # the final return of each seed at the first grid point

A grid field is either

* **vmapped**: a rate or coefficient that the train state holds as an array leaf
  (:data:`VMAPPED`: MAFIS's ``HParams``, and the optimizer's injected learning rate). Every
  combination of the vmapped fields times every seed is one row of a single program: the
  trainer (:func:`mafis_jax.train.run_training`) sees ``rows x seeds`` seeds, the root key
  of row ``(g, s)`` is ``key(run.seed + s)`` (every grid point has the same seeds), and the
  hyper-parameters are written into each row of the initial state. Evaluation reads them
  from the state too, so a row's policy is that grid point's policy.
* **static**: anything else (sample counts, Langevin steps, widths, batch size): one such
  program per combination of the static fields.

Layout of ``out``::

    sweep.json                      the grid (a rerun with another grid is refused)
    programs/<static point>/        the trainer's run directory of one program (resumable);
                                    ``<static point>.part<k>of<n>`` when ``rows_per_program``
                                    splits a static point's rows over n programs
    runs/<grid point>/seed_<s>/     one run directory per (grid point, seed): its own config
                                    (the point's values), checkpoint, metrics, eval.json;
                                    ``mafis eval`` and ``load_policy`` open it
    results.json, results.png       final return per grid point (mean, std over seeds) and
                                    the learning curves; rewritten after each program, with
                                    ``status`` "partial" until every grid point is finished

A rerun resumes the program that was interrupted and skips the grid points whose run
directories are finished at the requested budget.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mafis_jax import checkpoint as ckpt
from mafis_jax.config import PROTOCOLS, RunConfig, apply_protocol
from mafis_jax.evaluate import EVAL_FILE
from mafis_jax.experiment import Task, export_seed
from mafis_jax.plotting import learning_curve
from mafis_jax.presets import make_algo, run_config
from mafis_jax.results import write_results
from mafis_jax.runs import ConfigMismatchError, read_record, write_record
from mafis_jax.train import run_training
from mafis_jax.types import EnvSpec

__all__ = [
    "VMAPPED",
    "ALIASES",
    "config_fields",
    "resolve_field",
    "parse_grid",
    "Grid",
    "GridPoint",
    "PointResult",
    "SweepResult",
    "run_sweep",
    "point_name",
]

VMAPPED: dict[str, str] = {
    "alpha": "hparams.alpha",
    "gamma": "hparams.gamma",
    "grad_penalty": "hparams.grad_penalty",
    "grad_penalty_margin": "hparams.grad_penalty_margin",
    "l2": "hparams.l2",
    "target_tau": "hparams.target_tau",
    "sgld.eps": "hparams.sgld_eps",
    "sgld.sigma": "hparams.sgld_sigma",
    "sgld.delta": "hparams.sgld_delta",
    "lr": "opt_state.hyperparams.learning_rate",
}
"""Config field -> where the train state holds it as an f32 leaf (these fields are vmapped)."""

ALIASES: dict[str, str] = {"N": "sgld.num_samples", "K": "sgld.num_steps"}
"""The paper's symbols for the sampler's counts."""

SWEEP_FILE = "sweep.json"
RESULTS_FILE = "results.json"
PLOT_FILE = "results.png"


def config_fields(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf field of a (nested) config dataclass as ``{"dotted.path": value}``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out.update(config_fields(value, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = value
    return out


def resolve_field(name: str, cfg: Any) -> str:
    """The dotted path of grid field ``name``: itself, an alias (:data:`ALIASES`), or the one
    field whose last part is ``name`` (``num_samples`` -> ``sgld.num_samples``).

    Raises:
        ValueError: no such field (the message lists those that exist), or an ambiguous name.
    """
    fields = config_fields(cfg)
    name = ALIASES.get(name, name)
    if name in fields:
        return name
    matches = [p for p in fields if p.rsplit(".", 1)[-1] == name]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise ValueError(f"grid field {name!r} is ambiguous: {', '.join(matches)}; give the full path")
    raise ValueError(
        f"unknown grid field {name!r} for {type(cfg).__name__}; fields: {', '.join(sorted(fields))}"
        f" (aliases: {', '.join(f'{k}={v}' for k, v in ALIASES.items())})"
    )


def _field_hint(cfg: Any, path: str) -> Any:
    obj, *parents, last = [cfg, *path.split(".")]
    for part in parents:
        obj = getattr(obj, part)
    return typing.get_type_hints(type(obj))[last]


def _parse_value(text: str, hint: Any, path: str) -> Any:
    text = text.strip()
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = type(None) in typing.get_args(hint)
    if optional and text.lower() == "none":
        return None
    base = args[0] if optional and len(args) == 1 else hint
    origin = typing.get_origin(base)
    try:
        if base is bool:
            if text.lower() not in ("true", "false"):
                raise ValueError
            return text.lower() == "true"
        if base is int:
            return int(text)
        if base is float:
            return float(text)
        if origin is tuple:
            return tuple(int(x) for x in text.split("x"))  # widths: 256x256
        if origin is typing.Literal:
            if text not in typing.get_args(base):
                raise ValueError
            return text
        return text
    except ValueError:
        kind = "widths like 256x256" if origin is tuple else getattr(base, "__name__", str(base))
        raise ValueError(f"grid field {path}: {text!r} is not a valid value ({kind})") from None


def _replace(cfg: Any, path: str, value: Any) -> Any:
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _replace(getattr(cfg, head), rest, value)})


def apply_point(cfg: Any, values: dict[str, Any]) -> Any:
    """``cfg`` with the dotted fields ``values`` replaced (validated by the config's checks)."""
    for path, value in values.items():
        cfg = _replace(cfg, path, value)
    return cfg


@dataclass(frozen=True)
class Grid:
    """Fields (dotted paths, in command-line order) and their values."""

    fields: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]

    @property
    def vmapped(self) -> tuple[str, ...]:
        return tuple(f for f in self.fields if f in VMAPPED)

    @property
    def static(self) -> tuple[str, ...]:
        return tuple(f for f in self.fields if f not in VMAPPED)

    def _product(self, fields: Sequence[str]) -> list[dict[str, Any]]:
        vals = [self.values[self.fields.index(f)] for f in fields]
        return [dict(zip(fields, combo, strict=True)) for combo in itertools.product(*vals)]

    def static_points(self) -> list[dict[str, Any]]:
        """Every combination of the static fields (one program each; [{}] with none)."""
        return self._product(self.static)

    def vmapped_points(self) -> list[dict[str, Any]]:
        """Every combination of the vmapped fields (the rows of a program; [{}] with none)."""
        return self._product(self.vmapped)

    @property
    def size(self) -> int:
        return math.prod(len(v) for v in self.values)

    def to_dict(self) -> dict[str, list]:
        return {f: list(v) for f, v in zip(self.fields, self.values, strict=True)}


def parse_grid(specs: Sequence[str], cfg: Any) -> Grid:
    """``["alpha=0.2,0.5", "num_samples=1,5"]`` -> a :class:`Grid` of fields of ``cfg``.

    Every value is parsed by its field's type and checked by building the config.

    Raises:
        ValueError: a malformed spec, an unknown or repeated field, a bad value.
    """
    if not specs:
        raise ValueError("empty grid: give at least one --grid FIELD=V1,V2,...")
    fields, values = [], []
    for spec in specs:
        name, sep, rest = spec.partition("=")
        if not sep or not name.strip() or not rest.strip():
            raise ValueError(f"--grid {spec!r}: expected FIELD=V1,V2,... (e.g. alpha=0.2,0.5,1)")
        path = resolve_field(name.strip(), cfg)
        if path in fields:
            raise ValueError(f"--grid: field {path} given twice")
        hint = _field_hint(cfg, path)
        vals = tuple(_parse_value(v, hint, path) for v in rest.split(","))
        if len(set(vals)) != len(vals):
            raise ValueError(f"--grid {spec!r}: repeated values")
        for v in vals:
            try:
                apply_point(cfg, {path: v})
            except (TypeError, ValueError) as e:
                raise ValueError(f"grid field {path}={v!r}: {e}") from e
        fields.append(path)
        values.append(vals)
    return Grid(tuple(fields), tuple(values))


def _format(v: Any) -> str:
    if isinstance(v, tuple):
        return "x".join(map(str, v))
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def point_name(values: dict[str, Any]) -> str:
    """A grid point's directory name: ``alpha=0.5,sgld.num_samples=5`` (``all`` when empty)."""
    return ",".join(f"{k}={_format(v)}" for k, v in values.items()) or "all"


@dataclass(frozen=True)
class GridPoint:
    """One grid point: its values (all fields, grid order) and the program that trains it."""

    values: dict[str, Any]
    static: dict[str, Any]
    vmapped: dict[str, Any]

    @property
    def name(self) -> str:
        return point_name(self.values)


@dataclass(frozen=True)
class PointResult:
    """A grid point's outcome: the final evaluation return of each seed, and the curves."""

    point: GridPoint
    run_dirs: list[Path]
    returns: np.ndarray
    """f32[S]: each seed's mean final evaluation return."""
    curve_steps: np.ndarray
    curve: np.ndarray
    """f32[K, S]: ``eval/return`` of the periodic evaluations (K steps)."""

    def to_dict(self) -> dict[str, Any]:
        r = self.returns
        return {
            "values": {k: _format(v) if isinstance(v, tuple) else v for k, v in self.point.values.items()},
            "name": self.point.name,
            "return_mean": float(np.mean(r)),
            "return_std": float(np.std(r)),
            "per_seed": [float(x) for x in r],
            "run_dirs": [str(p) for p in self.run_dirs],
            "curve": {
                "steps": [int(s) for s in self.curve_steps],
                "mean": [float(x) for x in np.nanmean(self.curve, 1)] if self.curve.size else [],
                "std": [float(x) for x in np.nanstd(self.curve, 1)] if self.curve.size else [],
            },
        }


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` returns."""

    out: Path
    grid: Grid
    points: list[PointResult]
    trained: list[str]
    """Programs (static point names) trained by this call; finished ones are skipped."""
    seconds: float
    results_path: Path
    plot_path: Path


def _set_leaf(state: Any, where: str, values: jax.Array) -> Any:
    """``state`` with the leaf at dotted attribute/key path ``where`` replaced by ``values``."""
    head, _, rest = where.partition(".")
    if isinstance(state, dict):
        child = state[head]
        return {**state, head: values if not rest else _set_leaf(child, rest, values)}
    child = getattr(state, head)
    new = values.astype(jnp.asarray(child).dtype) if not rest else _set_leaf(child, rest, values)
    if dataclasses.is_dataclass(state):
        return state.replace(**{head: new})
    return state._replace(**{head: new})  # optax NamedTuple states


def _hparam_algo(algo: Any) -> Any:
    """``algo`` evaluated with each row's own hyper-parameters (MAFIS: temperature and sampler
    from the state's ``HParams``): what a grid point's own run would execute."""
    if algo.name != "mafis":
        return algo
    base_step = algo.policy_step

    def policy_step(params_hp, key, carry, obs, avail, first):
        params, hp = params_hp
        return base_step(params, key, carry, obs, avail, first, hp=hp)

    return dataclasses.replace(
        algo, policy_step=policy_step, policy_params=lambda state: (state.params, state.hparams)
    )


def _point_done(run_dir: Path, num_updates: int) -> bool:
    path = run_dir / EVAL_FILE
    return path.is_file() and json.loads(path.read_text()).get("step") == num_updates


def _check_sweep_file(out: Path, record: dict[str, Any]) -> None:
    path = out / SWEEP_FILE
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved != record:
            diff = [k for k in record if saved.get(k) != record[k]]
            raise ConfigMismatchError(
                f"{out} holds a sweep with a different {', '.join(diff)}; use another --out "
                f"directory (or --overwrite to start it over)"
            )
    else:
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")


def run_sweep(
    task: Task,
    method: str,
    grid: Grid,
    *,
    out: str | Path,
    run_cfg: RunConfig | None = None,
    algo_cfg: Any = None,
    quiet: bool = False,
    title: str | None = None,
    note: str | None = None,
    rows_per_program: int | None = None,
    say: Callable[[str], None] = print,
) -> SweepResult:
    """Train every grid point x ``run_cfg.num_seeds`` seeds of ``method`` on ``task`` (offline).

    Args:
        task: from :func:`mafis_jax.experiment.prepare_task`.
        method: "mafis" or "bc".
        grid: from :func:`parse_grid` (on the same config as ``algo_cfg``).
        out: the sweep directory (see the module docstring); an existing one resumes.
        run_cfg: budget and seeds per grid point (default: the task's preset profile).
        algo_cfg: the base MAFIS config (default: the profile's).
        quiet: no progress bars from the trainer.
        title, note: the plot's title and a line under it (e.g. a reduced budget).
        rows_per_program: at most this many vmapped (grid point, seed) rows per program
            (default: all the rows of a static point). Smaller programs each take less time,
            so a sweep stopped by a time limit loses less; the rows train the same either way.
    Raises:
        ConfigMismatchError: ``out`` holds another sweep; ValueError: bad grid values.
    """
    if rows_per_program is not None and rows_per_program < 1:
        raise ValueError(f"rows_per_program must be >= 1, got {rows_per_program}")
    out = Path(out)
    run_cfg = run_cfg or task.run_cfg
    base = algo_cfg or task.algo_cfg
    seeds = run_cfg.num_seeds
    bad = [f for f in grid.vmapped if method != "mafis" and f != "lr"]
    if bad:
        raise ValueError(f"method {method!r} has no {', '.join(bad)} (its train state holds only lr)")
    _check_sweep_file(out, {
        "task": task.env_id, "method": method, "profile": task.profile, "grid": grid.to_dict(),
        "num_seeds": seeds, "seed": run_cfg.seed, "data_sha1": task.source.get("sha1"),
        "base_config": json.loads(json.dumps(dataclasses.asdict(base))),
    })
    statics, rows_v = grid.static_points(), grid.vmapped_points()
    ordered = list(grid.fields)
    points = {
        (i, j): GridPoint(
            values={f: {**st, **vm}[f] for f in ordered}, static=st, vmapped=vm
        )
        for i, st in enumerate(statics)
        for j, vm in enumerate(rows_v)
    }
    total = len(points)

    def seed_dir(p: GridPoint, s: int) -> Path:
        return out / "runs" / p.name / f"seed_{s}"

    def finished(p: GridPoint) -> bool:
        return all(_point_done(seed_dir(p, s), run_cfg.num_updates) for s in range(seeds))

    done = sum(finished(p) for p in points.values())
    say(f"sweep {task.env_id} {method}: {total} grid point(s) x {seeds} seed(s), "
        f"{len(statics)} program(s) of {len(rows_v) * seeds} vmapped row(s); {done}/{total} done")

    def summarize() -> tuple[list[PointResult], Path, Path]:
        """results.json and the PNG over the grid points finished so far (``status`` partial
        until every point is), so that a sweep stopped between programs still shows its points."""
        ready = [p for p in points.values() if finished(p)]
        results = [_collect(p, [seed_dir(p, s) for s in range(seeds)]) for p in ready]
        payload = {
            "task": task.env_id, "method": method, "profile": task.profile, "grid": grid.to_dict(),
            "vmapped_fields": list(grid.vmapped), "static_fields": list(grid.static),
            "status": "complete" if len(ready) == total else "partial",
            "points_done": len(ready), "points_total": total,
            "budget": {"num_updates": run_cfg.num_updates, "num_seeds": seeds,
                       "final_eval_episodes": run_cfg.final_eval_episodes,
                       "eval_every": run_cfg.eval_every, "eval_episodes": run_cfg.eval_episodes},
            "note": note, "data": task.source, "expert_return": task.expert.mean,
            "points": [r.to_dict() for r in results],
        }
        shown = note if len(ready) == total else f"PARTIAL: {len(ready)} of {total} grid points" + (
            f"; {note}" if note else "")
        results_path = write_results(out / RESULTS_FILE, payload)
        plot_path = plot_sweep(results, grid, out / PLOT_FILE, title=title or f"{task.env_id} {method}",
                               budget=run_cfg, note=shown, expert=task.expert.mean)
        return results, results_path, plot_path

    trained: list[str] = []
    t0 = time.time()
    all_rows = [(j, s) for j in range(len(rows_v)) for s in range(seeds)]
    size = rows_per_program or len(all_rows)
    slices = [all_rows[a:a + size] for a in range(0, len(all_rows), size)]
    programs = [(i, st, part, rows) for i, st in enumerate(statics) for part, rows in enumerate(slices)]
    for i, st, part, rows in programs:
        if all(_point_done(seed_dir(points[i, j], s), run_cfg.num_updates) for j, s in rows):
            continue
        mine = [points[i, j] for j in sorted({j for j, _ in rows})]
        cfg = apply_point(base, st)
        algo, cfg = make_algo(method, cfg, EnvSpec.from_env(task.env))
        name = point_name(st) if len(slices) == 1 else f"{point_name(st)}.part{part + 1}of{len(slices)}"
        prog_cfg = dataclasses.replace(run_cfg, num_seeds=len(rows))
        record = run_config(algo, cfg, task.env, task.preset.env_options, task.profile, data=task.source)
        record = record.replace(extra={"sweep_rows": [
            {"values": {k: rows_v[j][k] for k in grid.vmapped}, "seed": run_cfg.seed + s}
            for j, s in rows
        ]})
        prog_dir = out / "programs" / name
        if (prog_dir / ckpt.CONFIG_FILE).is_file():
            saved = read_record(prog_dir).extra.get("sweep_rows")
            if saved != json.loads(json.dumps(record.extra["sweep_rows"])):
                raise ConfigMismatchError(f"{prog_dir} holds other grid rows; use another --out")
        root = jax.vmap(jax.random.key)(jnp.asarray([run_cfg.seed + s for _, s in rows]))

        def prepare(state, rows=rows):
            for f in grid.vmapped:
                vals = jnp.asarray([float(rows_v[j][f]) for j, _ in rows], jnp.float32)
                state = _set_leaf(state, VMAPPED[f], vals)
            return state

        say(f"program {name}: {len(rows)} row(s) "
            f"({', '.join(p.name for p in mine)}) x {run_cfg.num_updates} updates")
        result = run_training(
            prog_cfg, _hparam_algo(algo) if grid.vmapped else algo, task.demos, prog_dir,
            config=record, env=task.env, quiet=quiet, print_fn=say, root_keys=root, prepare=prepare,
        )
        for r, (j, s) in enumerate(rows):
            p = points[i, j]
            dest = seed_dir(p, s)
            export_seed(prog_dir, r, dest, stats=result.final_stats,
                        extra={"sweep_point": {k: _format(v) for k, v in p.values.items()}})
            rec = read_record(dest)
            point_cfg = apply_point(cfg, p.vmapped)
            write_record(dest, rec.replace(
                algo_config=point_cfg, run=dataclasses.replace(run_cfg, num_seeds=1, seed=run_cfg.seed + s),
            ))
        trained.append(name)
        done = sum(finished(p) for p in points.values())
        say(f"[{done}/{total} grid points done] {time.time() - t0:.0f} s")
        if done < total:
            summarize()

    results, results_path, plot_path = summarize()
    return SweepResult(out=out, grid=grid, points=results, trained=trained,
                       seconds=time.time() - t0, results_path=results_path, plot_path=plot_path)


def _collect(p: GridPoint, dirs: list[Path]) -> PointResult:
    returns = np.asarray(
        [json.loads((d / EVAL_FILE).read_text())["return_mean"] for d in dirs], np.float64
    )
    curves = [learning_curve(d) for d in dirs]
    steps = curves[0][0]
    ok = all(len(c[0]) == len(steps) and np.array_equal(c[0], steps) for c in curves)
    curve = np.concatenate([c[1] for c in curves], axis=1) if ok and len(steps) else np.zeros((0, 0))
    return PointResult(point=p, run_dirs=dirs, returns=returns, curve_steps=steps if ok else np.zeros(0),
                       curve=curve)


def budget_line(run_cfg: RunConfig) -> str:
    """The budget of every grid point, as a plot states it."""
    return (f"offline, {run_cfg.num_updates:,} updates x {run_cfg.num_seeds} seeds, final eval "
            f"{run_cfg.final_eval_episodes} episodes/seed")


def plot_sweep(
    results: list[PointResult],
    grid: Grid,
    path: str | Path,
    *,
    title: str,
    budget: RunConfig,
    note: str | None = None,
    expert: float | None = None,
) -> Path:
    """Left: final return (mean, std over seeds) against the first grid field, one line per
    combination of the others. Right: every grid point's learning curve. Saves a PNG."""
    import matplotlib.pyplot as plt  # mafis_jax.plotting chose the Agg backend

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    first = grid.fields[0]
    groups: dict[str, list[PointResult]] = {}
    for r in results:
        rest = {k: v for k, v in r.point.values.items() if k != first}
        groups.setdefault(point_name(rest) if rest else "", []).append(r)
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in grid.values[0])
    for label, rs in groups.items():
        xs = [r.point.values[first] for r in rs]
        x = xs if numeric else list(range(len(xs)))
        mean = [float(np.mean(r.returns)) for r in rs]
        std = [float(np.std(r.returns)) for r in rs]
        ax.errorbar(x, mean, yerr=std, marker="o", capsize=4, label=label or None)
        if not numeric:
            ax.set_xticks(x, [_format(v) for v in xs])
    for r in results:
        if r.curve.size:
            m, s = np.nanmean(r.curve, 1), np.nanstd(r.curve, 1)
            (line,) = ax2.plot(r.curve_steps, m, marker="o", ms=2, label=r.point.name)
            ax2.fill_between(r.curve_steps, m - s, m + s, color=line.get_color(), alpha=0.15)
    for a in (ax, ax2):
        if expert is not None:
            a.axhline(expert, color="k", ls="--", lw=1, label="demonstrations")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    ax.set_xlabel(first)
    ax.set_ylabel(f"final return (mean +- std over {budget.num_seeds} seeds)")
    ax2.set_xlabel("gradient updates")
    ax2.set_ylabel("evaluation return")
    sub = budget_line(budget) + (f"\n{note}" if note else "")
    fig.suptitle(f"{title}\n{sub}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---- `mafis sweep` --------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """``mafis sweep --task T --method M --grid alpha=0.2,0.5 --grid num_samples=1,5 --seeds 5``."""
    import argparse
    import shutil

    from mafis_jax.experiment import budget, prepare_task

    p = argparse.ArgumentParser(
        prog="mafis sweep",
        description="Train a grid of config values x seeds (offline): float fields "
        f"({', '.join(VMAPPED)}) in one vmapped program per combination of the other fields. "
        "Writes one run directory per (grid point, seed), results.json and results.png.",
    )
    p.add_argument("--task", default="mpe/simple_spread", help="environment id (its preset)")
    p.add_argument("--method", default="mafis", choices=("mafis", "bc"))
    p.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2,...",
                   help="a config field and its values (repeat for a product); e.g. alpha=0.2,0.5 "
                   "num_samples=1,5 critic_hidden=64x64,256x256; aliases N, K")
    p.add_argument("--seeds", type=int, default=None, help="seeds per grid point (default: the profile's)")
    p.add_argument("--updates", type=int, default=None, help="updates per seed (default: the profile's)")
    p.add_argument("--profile", default="quick", choices=("quick", "paper"))
    p.add_argument("--data", default=None, help="demonstrations HDF5 (default: the task's)")
    p.add_argument("--eval-every", type=int, default=None)
    p.add_argument("--eval-episodes", type=int, default=None, help="episodes per periodic evaluation")
    p.add_argument("--final-episodes", type=int, default=None)
    p.add_argument("--out", default=None, help="sweep directory (default: runs/sweep_<method>_<task>)")
    p.add_argument("--overwrite", action="store_true", help="delete --out first instead of resuming")
    p.add_argument("--rows-per-program", type=int, default=None,
                   help="at most this many (grid point, seed) rows per vmapped program (default: all of a "
                   "static point's); smaller programs lose less to a time limit")
    p.add_argument("--protocol", default="mafisjax", choices=PROTOCOLS,
                   help="our choices, or the authors' code's (mafis_jax.config.apply_protocol), applied to "
                   "the preset before the grid")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    from mafis_jax.presets import task_name

    if args.protocol != "mafisjax" and args.method != "mafis":
        p.error(f"--protocol {args.protocol} sets MAFIS's choices; --method {args.method} has its own")
    out = Path(args.out or f"runs/sweep_{args.method}_{task_name(args.task)}")
    if args.overwrite and out.exists():
        shutil.rmtree(out)
    task = prepare_task(args.task, args.data, profile=args.profile, cache_dir=out)
    base = task.algo_cfg
    if args.protocol != "mafisjax":
        base = apply_protocol(base, args.protocol, discrete=task.env.is_discrete)
    grid = parse_grid(args.grid, base)
    run_cfg = budget(task, updates=args.updates, seeds=args.seeds, eval_every=args.eval_every,
                     curve_episodes=args.eval_episodes, final_episodes=args.final_episodes)
    res = run_sweep(task, args.method, grid, out=out, run_cfg=run_cfg, algo_cfg=base, quiet=args.quiet,
                    rows_per_program=args.rows_per_program)
    for r in res.points:
        print(f"{r.point.name}: return {np.mean(r.returns):.2f} +- {np.std(r.returns):.2f} "
              f"over {len(r.returns)} seeds")
    print(f"results: {res.results_path}, {res.plot_path}")
    return 0
