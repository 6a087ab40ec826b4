"""The experiment pipeline: a task's data and reference returns, a method trained on them,
a seed exported, results written. ``mafis train`` and every script in ``experiments/``
compose these functions::

    task = prepare_task("mpe/simple_spread", profile="quick", random_episodes=100)
    trained = train_method(task, "mafis", run_dir="runs/x", run_cfg=task.run_cfg)
    export_seed(trained.run_dir, 0, "experiments/checkpoints/mafis_offline/mpe_simple_spread")
    write_results("experiments/results/x.json", {"rows": rows})   # mafis_jax.results

Default demonstrations: the shipped ``experiments/data/<task>.h5`` beside the package when
the package runs from a checkout (:data:`mafis_jax.presets.DATA_DIR`), else, for MPE, a
scripted-expert set recorded once and cached.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import h5py
import jax
import numpy as np

from envs import make
from mafis_jax import checkpoint as ckpt
from mafis_jax.config import OnlineConfig, RunConfig, replace_fields
from mafis_jax.data import load_demonstrations_with_meta, make_meta, save_demonstrations
from mafis_jax.data.synthetic import random_policy_step, scripted_demonstrations
from mafis_jax.evaluate import summarize, write_eval
from mafis_jax.logging import METRICS_FILE, read_metrics
from mafis_jax.presets import (
    DATA_DIR,
    ONLINE_METHODS,
    ONLINE_ONLY,
    Preset,
    authors_offline_updates_of_data,
    load_preset,
    make_algo,
    make_explore_step,
    method_config,
    paper_protocol,
    run_config,
    task_name,
)
from mafis_jax.rollout import rollout
from mafis_jax.runs import RunRecord, read_record, write_record
from mafis_jax.train import TrainResult, online_program, run_training
from mafis_jax.types import EnvSpec

__all__ = [
    "SCRIPTED_KEY",
    "SCRIPTED_FILE",
    "Returns",
    "Task",
    "Trained",
    "load_task_data",
    "random_returns",
    "prepare_task",
    "budget",
    "ExperimentArgs",
    "restart_if_other_data",
    "train_method",
    "export_seed",
    "checkpoints_dir_for",
    "resolve_output_dirs",
]

SCRIPTED_KEY = 10_000
"""Scripted demonstrations of seed ``s`` are recorded with ``jax.random.key(SCRIPTED_KEY + s)``."""
RANDOM_KEY = 123
SCRIPTED_FILE = "scripted_demos.h5"
REPO_ROOT = DATA_DIR.parents[1]
RESULTS_DIR = REPO_ROOT / "experiments" / "results"
"""Where the committed results tables live."""
CHECKPOINTS_DIR = REPO_ROOT / "experiments" / "checkpoints"
"""Where the committed seed-0 runs behind those tables live."""


def checkpoints_dir_for(results_dir: Path) -> Path:
    """Where a results script puts its seed-0 runs: :data:`CHECKPOINTS_DIR` for the committed
    :data:`RESULTS_DIR`, else ``results_dir/checkpoints``, so that a variant written to a results
    directory of its own never replaces the committed runs."""
    if Path(results_dir).resolve() == RESULTS_DIR.resolve():
        return CHECKPOINTS_DIR
    return Path(results_dir) / "checkpoints"


def resolve_output_dirs(args, extra: tuple[str, ...] = ()):
    """A results script's options with its output directories settled: ``checkpoints_dir``
    None becomes :func:`checkpoints_dir_for` ``(results_dir)``, and a non-default ``protocol``
    moves ``results_dir``, ``runs_dir``, ``checkpoints_dir`` and the fields named in ``extra``
    under ``protocol_<name>/``, so each protocol's tables and runs sit apart.

    ``args``: a frozen dataclass with those fields (e.g. ``experiments.table1.Table1Args``).
    """
    if args.checkpoints_dir is None:
        args = dataclasses.replace(args, checkpoints_dir=checkpoints_dir_for(args.results_dir))
    if args.protocol != "mafisjax":
        sub = f"protocol_{args.protocol}"
        names = ("results_dir", "runs_dir", "checkpoints_dir", *extra)
        args = dataclasses.replace(args, **{n: getattr(args, n) / sub for n in names})
    return args


@dataclass(frozen=True)
class Returns:
    """A mean return in both MPE conventions: all steps, and the paper's first 24."""

    mean: float
    mean_24: float

    def as_dict(self) -> dict[str, float]:
        """``{"return", "return24"}``, as results rows store reference returns."""
        return {"return": self.mean, "return24": self.mean_24}


@dataclass(frozen=True, kw_only=True)
class Task:
    """What a method is trained and scored on: environment, preset, data, reference returns."""

    env_id: str
    env: Any
    preset: Preset
    profile: str
    """The preset profile the algorithm and run settings come from ("quick" / "paper")."""
    demos: Any
    """The demonstrations (:class:`~mafis_jax.data.Demonstrations`)."""
    source: dict[str, Any]
    """Where they came from: path, kind, sha1, num_episodes, return_mean, return_24_mean."""
    expert: Returns
    """The demonstrations' mean return (R_expert)."""
    random: Returns | None
    """Uniformly random available actions (R_random); None when not measured."""

    @property
    def algo_cfg(self) -> Any:
        return self.preset.profile(self.profile)[0]

    @property
    def run_cfg(self) -> RunConfig:
        """The profile's run; the ``paper`` profile of a discrete task counts the authors'
        offline updates on these demonstrations' episode lengths
        (:func:`~mafis_jax.presets.authors_offline_updates_of_data`: SMACv2 battles and Gold
        Miner games that end early get more updates than their episode limit implies)."""
        run = self.preset.profile(self.profile)[1]
        if self.profile == "paper" and self.demos.is_discrete:
            lengths = np.asarray(self.demos.mask).sum(axis=1)
            run = paper_protocol(authors_offline_updates_of_data(lengths, self.algo_cfg.batch_size))
        return run


@dataclass(frozen=True, kw_only=True)
class Trained:
    """A method's run on a task (see :func:`train_method`)."""

    result: TrainResult
    algo: Any
    algo_cfg: Any
    record: RunRecord
    run_dir: Path
    seconds: float
    """Wall-clock seconds of this call's training (0 when the run was already finished)."""
    start_update: int = 0
    """The update this call resumed from: ``seconds`` covers ``start_update`` to the end."""

    @property
    def finished(self) -> bool:
        return self.result.finished

    @property
    def transitions_per_update(self) -> int:
        """Env transitions per update and seed of an online run (MA-GAIL: one MAPPO
        iteration's rollout, envs x steps); 0 offline."""
        if self.algo.name == "magail":
            return int(self.algo_cfg.ppo.num_envs * self.algo_cfg.ppo.num_steps)
        online = self.record.online
        return 0 if online is None else int(online.transitions_per_update)

    @property
    def warmup_transitions(self) -> int:
        """Random env transitions per seed stepped before the first update (the authors'
        continuous loop), which no update's count includes; 0 when the warm-up runs inside
        the updates or offline."""
        online = self.record.online
        if online is None or self.algo.name == "magail" or not online.warmup_before_updates:
            return 0
        return int(online.warmup_steps * online.num_envs)


def _relative(path: Path) -> str:
    path = Path(path).resolve()
    return str(path.relative_to(REPO_ROOT)) if path.is_relative_to(REPO_ROOT) else str(path)


def file_sha1(path: Path, arrays: bool = False) -> str:
    """A data file's fingerprint (only its arrays when ``arrays``: HDF5 headers hold times)."""
    if not arrays:
        return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:12]
    h = hashlib.sha1()
    with h5py.File(path, "r") as f:
        for k in sorted(f.keys()):
            if isinstance(f[k], h5py.Dataset):
                h.update(np.ascontiguousarray(f[k][()]).tobytes())
    return h.hexdigest()[:12]


def load_task_data(
    env,
    data: str | Path | None = None,
    *,
    num_episodes: int = 100,
    cache_dir: str | Path | None = None,
    seed: int = 0,
    data_dir: str | Path = DATA_DIR,
    say=print,
) -> tuple[Any, dict[str, Any]]:
    """``(demos, source)``: ``data`` if given, else ``data_dir/<task>.h5``, else scripted demos.

    The scripted set (MPE only) is ``num_episodes`` episodes recorded with key
    ``SCRIPTED_KEY + seed`` and cached as ``cache_dir/scripted_demos.h5``.

    Raises:
        DemonstrationsError: the file does not fit ``env``; ValueError: no data file and no
        scripted expert for ``env``.
    """
    shipped = Path(data) if data is not None else Path(data_dir) / f"{task_name(env.id)}.h5"
    if data is not None or shipped.is_file():
        demos, meta = load_demonstrations_with_meta(shipped, env)
        kind = meta.get("source") or meta.get("expert") or "expert"
        source = {"path": _relative(shipped), "kind": str(kind), "sha1": file_sha1(shipped)}
        if "expert_win_rate" in meta:  # SMACv2
            source["expert_win_rate"] = float(meta["expert_win_rate"])
    else:
        if cache_dir is None:
            raise ValueError(f"{env.id}: no {shipped} and no cache directory for scripted demonstrations")
        cached = Path(cache_dir) / SCRIPTED_FILE
        if not cached.is_file():
            say(f"no {shipped.name} in {shipped.parent}: recording {num_episodes} episodes of the scripted expert")
            try:
                demos = scripted_demonstrations(env, jax.random.key(SCRIPTED_KEY + seed), num_episodes)
            except ValueError as e:
                raise ValueError(f"{e}; pass --data PATH (e.g. recorded with `mafis collect`)") from e
            meta = make_meta(env, source="scripted", seed=SCRIPTED_KEY + seed,
                             expert_return_mean=float(demos.returns().mean()))
            save_demonstrations(cached, demos, meta)
        demos, _ = load_demonstrations_with_meta(cached, env)
        source = {
            "path": _relative(cached),
            "kind": "scripted",
            "command": f"scripted_demonstrations(env, jax.random.key({SCRIPTED_KEY + seed}), {num_episodes})",
            "sha1": file_sha1(cached, arrays=True),
        }
    source.update(
        num_episodes=int(demos.num_episodes),
        return_mean=float(demos.returns().mean()),
        return_24_mean=float(demos.returns(24).mean()),
    )
    return demos, source


def random_returns(env, episodes: int, cache_dir: str | Path | None = None) -> Returns:
    """R_random: the mean return of uniformly random available actions over ``episodes``.

    With ``cache_dir`` the result is kept in ``cache_dir/random_returns.json`` per env id,
    options and episode count (1000-step MaMuJoCo episodes are slow on CPU).
    """
    cache = None if cache_dir is None else Path(cache_dir) / "random_returns.json"
    options = {k: getattr(env, k) for k in ("obs_mode", "agent_obsk", "profile") if hasattr(env, k)}
    tag = json.dumps([env.id, options, episodes, RANDOM_KEY], sort_keys=True, default=str)
    known = json.loads(cache.read_text()) if cache is not None and cache.is_file() else {}
    if tag in known:
        return Returns(*known[tag])
    _, stats = rollout(env, random_policy_step(env), (), None, jax.random.key(RANDOM_KEY), episodes,
                       record=False)
    value = Returns(float(np.mean(stats.returns)), float(np.mean(stats.returns_24)))
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps({**known, tag: [value.mean, value.mean_24]}, indent=1) + "\n")
    return value


def prepare_task(
    task: str,
    data: str | Path | None = None,
    *,
    profile: str = "quick",
    cache_dir: str | Path | None = None,
    num_demo_episodes: int | None = None,
    seed: int = 0,
    random_episodes: int = 0,
    data_dir: str | Path = DATA_DIR,
    say=print,
) -> Task:
    """The environment, preset, demonstrations and reference returns of ``task``.

    Args:
        task: an env id with a preset (:func:`mafis_jax.presets.load_preset`).
        data: a demonstrations file (default: :func:`load_task_data`'s).
        profile: the preset profile ("quick" / "paper").
        cache_dir: where scripted demonstrations and random returns are cached.
        num_demo_episodes: scripted episodes to record (default: the preset's).
        seed: the scripted demonstrations' seed offset.
        random_episodes: episodes measuring R_random (0: not measured).
    Raises:
        ValueError: unknown task or profile, or no data; DemonstrationsError: bad data.
    """
    preset = load_preset(task)
    preset.profile(profile)  # names an unknown profile before anything is loaded
    env = make(task, **preset.env_options)
    demos, source = load_task_data(
        env, data, num_episodes=num_demo_episodes or preset.num_demo_episodes,
        cache_dir=cache_dir, seed=seed, data_dir=data_dir, say=say,
    )
    rand = random_returns(env, random_episodes, cache_dir) if random_episodes else None
    return Task(
        env_id=task, env=env, preset=preset, profile=profile, demos=demos, source=source,
        expert=Returns(source["return_mean"], source["return_24_mean"]), random=rand,
    )


def budget(
    task: Task,
    *,
    updates: int | None = None,
    seeds: int | None = None,
    updates_per_chunk: int | None = None,
    eval_every: int | None = None,
    curve_episodes: int | None = None,
    final_episodes: int | None = None,
    max_checkpoints: int | None = 2,
) -> RunConfig:
    """The task's preset run (its profile's RunConfig) with the given fields replaced."""
    over = {
        "num_updates": updates, "num_seeds": seeds, "updates_per_chunk": updates_per_chunk,
        "eval_every": eval_every, "eval_episodes": curve_episodes,
        "final_eval_episodes": final_episodes,
    }
    run = dataclasses.replace(task.run_cfg, **{k: v for k, v in over.items() if v is not None})
    return dataclasses.replace(run, max_checkpoints=max_checkpoints)


def restart_if_other_data(run_dir: str | Path, source: dict[str, Any], say=print) -> bool:
    """Delete ``run_dir`` if its record names other demonstrations than ``source`` (by the
    data file's sha1, which runs recorded before the trainer's own fingerprint also carry);
    True when it did. A dataset re-collected at the same path then starts its runs over."""
    run_dir = Path(run_dir)
    if not (run_dir / ckpt.CONFIG_FILE).is_file():
        return False
    old = (ckpt.read_config(run_dir).get("data") or {}).get("sha1")
    if old == source.get("sha1"):
        return False
    say(f"{run_dir}: trained on other data ({old}); starting it over")
    shutil.rmtree(run_dir)
    return True


@dataclass(frozen=True, kw_only=True)
class ExperimentArgs:
    """Options every Table-1-style script shares (tyro command lines extend this dataclass)."""

    data_dir: Path = DATA_DIR
    """Where the demonstrations <task>.h5 are read from."""
    profile: Literal["quick", "paper"] = "quick"
    """Preset profile: hyper-parameters and budget (paper: the paper's networks and protocol)."""
    updates: int | None = None
    """Gradient updates per seed (default: the profile's)."""
    seeds: int = 5
    """Seeds trained together in one vmapped program."""
    updates_per_chunk: int | None = None
    """Updates per compiled chunk, a checkpoint after each (default: the profile's)."""
    eval_every: int | None = None
    """Learning-curve evaluation every this many updates (default: the profile's)."""
    curve_episodes: int = 10
    """Episodes per seed of each learning-curve evaluation (not of the final one)."""
    final_episodes: int = 100
    """Evaluation episodes per seed of the final checkpoint (the first 10: the paper's protocol)."""
    random_episodes: int = 1000
    """Episodes of the uniform random policy that measure R_random."""
    time_limit_s: float | None = None
    """Stop training (checkpointed) after the chunk that passes this many seconds; a rerun resumes."""
    redo: bool = False
    """Recompute rows that are already in the results JSON."""
    quiet: bool = False
    """No progress output."""

    def __post_init__(self):
        if self.curve_episodes < 1 or self.random_episodes < 1:
            raise ValueError(f"--curve-episodes and --random-episodes must be >= 1, got "
                             f"{self.curve_episodes}, {self.random_episodes}")
        if self.final_episodes < 10:
            raise ValueError("--final-episodes must be >= 10 (the paper's protocol)")

    def budget(self, task: Task) -> RunConfig:
        """The task's preset run with these options' overrides (see :func:`budget`)."""
        return budget(task, updates=self.updates, seeds=self.seeds,
                      updates_per_chunk=self.updates_per_chunk, eval_every=self.eval_every,
                      curve_episodes=self.curve_episodes, final_episodes=self.final_episodes)

    def prepare(self, task_id: str, cache_dir: Path) -> Task:
        """:func:`prepare_task` with these options' data directory, profile and R_random episodes."""
        return prepare_task(task_id, profile=self.profile, cache_dir=cache_dir,
                            random_episodes=self.random_episodes, data_dir=self.data_dir)


def train_method(
    task: Task,
    method: str = "mafis",
    *,
    run_dir: str | Path,
    run_cfg: RunConfig | None = None,
    mode: str = "offline",
    online: OnlineConfig | None = None,
    algo_cfg: Any = None,
    algo_overrides: dict[str, Any] | None = None,
    restart_on_other_data: bool = False,
    quiet: bool = False,
    time_limit_s: float | None = None,
    say=print,
) -> Trained:
    """Train (or resume) ``method`` on ``task`` in ``run_dir``, all seeds in one program.

    Args:
        task: from :func:`prepare_task`.
        method: one of :data:`~mafis_jax.presets.METHODS`.
        run_dir: the run directory (an existing run of the same record resumes).
        run_cfg: the run (default: the task's preset profile; MA-GAIL: its updates are
            MAPPO iterations).
        mode: "offline", or "online" (``ONLINE_METHODS``; ``online`` default: the preset's,
            unused by MA-GAIL, whose generator's rollout is its own config's).
        algo_cfg: the method's config, or a MAFIS config it is derived from
            (:func:`~mafis_jax.presets.method_config`; default: the profile's MAFIS config).
        algo_overrides: fields of the method's config by dotted path, applied last
            (:func:`~mafis_jax.config.replace_fields`: ``{"ppo.num_envs": 8}``).
        restart_on_other_data: delete a run directory trained on other demonstrations (by
            the recorded file sha1) instead of refusing it.
        time_limit_s: stop (checkpointed) after the chunk that passes this many seconds.
    Raises:
        ValueError: unknown method, an offline-only method online or an online-only one offline,
        an override that names no field of the method's config; ConfigMismatchError / NonFiniteLossError from the trainer.
    """
    if mode not in ("offline", "online"):
        raise ValueError(f"unknown mode {mode!r}; known: offline, online")
    if mode == "online" and method not in ONLINE_METHODS:
        raise ValueError(f"online mode is for {', '.join(ONLINE_METHODS)} (got method {method!r})")
    if mode == "offline" and method in ONLINE_ONLY:
        raise ValueError(f"method {method!r} is online only")
    run_dir = Path(run_dir)
    run_cfg = run_cfg or task.run_cfg
    base = replace_fields(method_config(method, algo_cfg or task.algo_cfg), algo_overrides or {})
    spec = EnvSpec.from_env(task.env)
    algo, cfg = make_algo(method, base, spec, env=task.env)
    online = (online or task.preset.online) if mode == "online" else None
    record = run_config(algo, cfg, task.env, task.preset.env_options, task.profile,
                        data=task.source, online=online)
    if restart_on_other_data:
        restart_if_other_data(run_dir, task.source, say=say)
    program = None
    if online is not None and method == "magail":  # its own program: a MAPPO generator
        from mafis_jax.algos.magail import make_program

        program = make_program(cfg, task.env)
    elif online is not None:
        program = online_program(algo, make_explore_step(method, cfg, spec), task.env, online)
    start_update = ckpt.latest_step(run_dir) or 0
    done_before = start_update == run_cfg.num_updates
    t0 = time.time()
    result = run_training(run_cfg, algo, task.demos, run_dir, config=record, env=task.env,
                          quiet=quiet, print_fn=say, time_limit_s=time_limit_s, program=program)
    seconds = 0.0 if done_before else time.time() - t0
    return Trained(result=result, algo=algo, algo_cfg=cfg, record=read_record(run_dir),
                   run_dir=run_dir, seconds=seconds, start_update=start_update)


def export_seed(
    run_dir: str | Path,
    seed: int,
    dest: str | Path,
    *,
    stats: Any = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Seed ``seed`` of a run as a one-seed run directory ``dest`` (``load_policy`` and
    ``mafis eval`` open it): its record, latest learner checkpoint, metrics and evaluation.

    Args:
        run_dir: a run directory of several seeds.
        seed: which seed.
        dest: the new run directory (replaced if it exists).
        stats: the final evaluation's per-episode ``EpisodeStats`` [S, E] to summarize for
            ``dest/eval.json`` (default: the run's eval.json, seed ``seed``'s figures).
        extra: keys added to the record (kept in config.json as they are).
    """
    run_dir, dest = Path(run_dir), Path(dest)
    record = read_record(run_dir)
    if not 0 <= seed < record.num_seeds:
        raise ValueError(f"{run_dir}: seed {seed} out of range; the run has {record.num_seeds} seed(s)")
    step = ckpt.latest_step(run_dir)
    if step is None:
        raise ckpt.CheckpointError(f"{run_dir}: no checkpoint to export")
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    state = ckpt.restore_checkpoint(run_dir, None, step)
    run = dataclasses.replace(record.run, num_seeds=1)
    write_record(dest, record.replace(run=run, extra={**record.extra, **(extra or {})}))
    ckpt.save_checkpoint(dest, step, jax.tree.map(lambda x: x[seed : seed + 1], state), max_to_keep=1)
    if stats is not None:
        one = jax.tree.map(lambda x: x[seed : seed + 1], stats)
        write_eval(dest, summarize(one, step=step, source=f"seed {seed} of {_relative(run_dir)}"))
    with open(dest / METRICS_FILE, "w") as f:
        for rec in read_metrics(run_dir):
            if rec.get("seed") == seed:
                f.write(json.dumps({**rec, "seed": 0}) + "\n")
    return dest
