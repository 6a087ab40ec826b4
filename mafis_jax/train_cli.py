"""``mafis train``: preset -> demonstrations -> algorithm -> :func:`mafis_jax.train.run_training` -> summary.

    mafis train                                        # MPE simple_spread, quick CPU budget
    mafis train --task mpe/simple_reference --profile paper --seeds 5
    mafis train --method bc --data my_demos.h5 --updates 20000
    mafis train --mode online --task mamujoco/halfcheetah_2x3

Every default comes from the task's preset (:func:`mafis_jax.presets.load_preset`); any
field of the algorithm, run or online config can be overridden (``--algo.alpha 0.1``,
``--run.eval-every 500``, ``mafis train --help`` lists them). ``--algo.*`` are the fields of
the chosen method's own config (:func:`mafis_jax.presets.config_class`: ``--method mifq
--algo.mixer linear``, ``--method magail --algo.ppo.num-envs 8 --algo.bc-steps 500``),
whose defaults derive from the preset's MAFIS config (:func:`mafis_jax.presets.method_config`);
``mafis train --method magail --help`` lists MA-GAIL's. A field the method's config does not
have is refused with the list of those it has.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from mafis_jax.checkpoint import CONFIG_FILE
from mafis_jax.config import MafisConfig, OnlineConfig, RunConfig, field_paths
from mafis_jax.errors import OutputExistsError, command
from mafis_jax.experiment import SCRIPTED_FILE, prepare_task, train_method
from mafis_jax.presets import (
    METHODS,
    ONLINE_METHODS,
    ONLINE_ONLY,
    load_preset,
    method_config,
    task_name,
)
from mafis_jax.train import NonFiniteLossError

__all__ = ["TrainArgs", "check_algo_options", "main"]


@dataclass(frozen=True, kw_only=True)
class TrainArgs:
    """Train MAFIS (or the BC baseline) offline on expert demonstrations (defaults: the task's preset).

    With no arguments: MPE simple_spread, its shipped demonstrations (or a scripted-expert
    set), the preset's quick CPU budget; prints the evaluation return beside the
    demonstrations' return. `--profile paper` gives the paper's protocol.
    """

    method: Literal["mafis", "bc", "mifq", "adversarial", "magail"] = "mafis"
    """mafis; bc: behavioural cloning with the same agent network, lr and batch (--algo.*);
    mifq: the MIFQ baseline (discrete tasks; the same agent network, lr, batch); adversarial:
    the MAFIS continuous critic against tanh-Gaussian actors (continuous tasks); magail:
    MA-GAIL with a MAPPO generator (online only; --run.updates counts MAPPO iterations)."""
    mode: Literal["offline", "online"] = "offline"
    """offline (demonstrations only), or online MAFIS: envs stepped inside the compiled run,
    half of every batch from their replay (--online.*)."""
    task: str = "mpe/simple_spread"
    """Environment id (see `envs.registered()`); selects its preset (mafis_jax.presets)."""
    data: Path | None = None
    """Demonstrations HDF5 (default: the shipped <task>.h5 of a checkout, else scripted demos cached in the run dir)."""
    updates: int | None = None
    """Gradient updates per seed (default: the profile's run.num_updates)."""
    seeds: int | None = None
    """Seeds trained together in one vmapped program (default: the profile's)."""
    out: Path | None = None
    """Run directory (default: runs/<method>_<task>); an existing run with the same config resumes."""
    profile: Literal["quick", "paper"] = "quick"
    """Preset profile: quick (minutes on a CPU) or paper (Table 1's protocol)."""
    protocol: Literal["mafisjax", "authors"] = "mafisjax"
    """Our choices, or those of the authors' code (``mafis_jax.config.apply_protocol``: inputs,
    init, mixer, dropout masks, execution, terminations; online, their loops); applied to the
    preset before the --algo.* / --online.* overrides."""
    overwrite: bool = False
    """Delete an existing run directory (or another directory at --out) first instead of
    resuming it."""
    demo_episodes: int | None = None
    """Scripted demonstrations to record when no data file is given (default: the preset's)."""
    quiet: bool = False
    """No progress bar."""
    time_limit_s: float | None = None
    """Stop (checkpointed) after the chunk that passes this many seconds; rerun to resume."""
    algo: MafisConfig = MafisConfig()
    """The algorithm's hyper-parameters (defaults: the preset's; with another --method, that
    method's config, e.g. MagailConfig)."""
    run: RunConfig = RunConfig()
    """The run (defaults: the preset's profile; --updates/--seeds override it)."""
    online: OnlineConfig = OnlineConfig()
    """Online mode: envs, update frequency, replay capacity, warm-up (defaults: the preset's)."""


def _args_class(config_cls: type) -> type:
    """TrainArgs whose ``algo`` is a ``config_cls`` (the chosen method's config), so tyro's
    ``--algo.*`` options are that config's fields."""
    if config_cls is MafisConfig:
        return TrainArgs
    cls = dataclasses.make_dataclass(
        "TrainArgs", [("algo", config_cls, dataclasses.field(default_factory=config_cls))],
        bases=(TrainArgs,), frozen=True, kw_only=True,
    )
    cls.__doc__ = TrainArgs.__doc__
    return cls


def check_algo_options(argv: list[str], config_cls: type, method: str) -> None:
    """Refuse ``--algo.<path>`` options that name no field of ``config_cls``.

    Raises:
        ValueError: naming each unknown option, the method and every valid ``--algo.*`` option.
    """
    valid = {p.replace("_", "-") for p in field_paths(config_cls)}
    valid |= {p.rsplit(".", k)[0] for p in valid for k in range(1, p.count(".") + 1)}  # whole nested configs

    def known(path: str) -> bool:
        head, _, last = path.rpartition(".")
        bare = last[3:] if last.startswith("no-") else last  # tyro's --algo.x.no-flag for booleans
        return path in valid or (head + "." if head else "") + bare in valid

    bad = [a.split("=", 1)[0] for a in argv
           if a.startswith("--algo.") and not known(a.split("=", 1)[0][len("--algo."):].replace("_", "-"))]
    if bad:
        options = ", ".join(f"--algo.{p.replace('_', '-')}" for p in field_paths(config_cls))
        raise ValueError(f"{', '.join(bad)}: not a field of {config_cls.__name__} (--method {method}); "
                         f"its options: {options}")


def _parse(argv: list[str]) -> TrainArgs:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--method", default=TrainArgs.method)
    pre.add_argument("--task", default=TrainArgs.task)
    pre.add_argument("--profile", default=TrainArgs.profile)
    pre.add_argument("--protocol", default=TrainArgs.protocol)
    pre.add_argument("--mode", default=TrainArgs.mode)
    known, _ = pre.parse_known_args(argv)
    preset = load_preset(known.task)
    algo_cfg, run_cfg = preset.profile(known.profile)
    online = preset.online
    if known.protocol != "mafisjax":
        from envs import make
        from mafis_jax.config import protocol_configs

        env = make(known.task, **preset.env_options)
        algo_cfg, online = protocol_configs(
            algo_cfg, online, known.protocol, discrete=env.num_actions is not None,
            episode_length=env.episode_length, online_mode=known.mode == "online",
            authors_epoch=preset.authors_epoch,
        )
    if known.method in METHODS:  # else tyro names the bad --method and its choices
        algo_cfg = method_config(known.method, algo_cfg)
        check_algo_options(argv, type(algo_cfg), known.method)
    cls = _args_class(type(algo_cfg))
    return tyro.cli(
        cls,
        default=cls(
            task=known.task, profile=known.profile, protocol=known.protocol, algo=algo_cfg, run=run_cfg,
            online=online,
        ),
        args=argv,
        prog="mafis train",
    )


@command("mafis train")
def main(argv: list[str] | None = None) -> int:
    """``mafis train``: see ``mafis train --help``."""
    args = _parse(list(argv or []))
    overrides = {}
    if args.updates is not None:
        overrides["num_updates"] = args.updates
    if args.seeds is not None:
        overrides["num_seeds"] = args.seeds
    run_cfg = dataclasses.replace(args.run, **overrides)
    if args.mode == "online" and args.method not in ONLINE_METHODS:
        raise ValueError(f"--mode online is for {', '.join(ONLINE_METHODS)} (got --method {args.method})")
    if args.mode == "offline" and args.method in ONLINE_ONLY:
        raise ValueError(f"--method {args.method} is online only (pass --mode online)")
    mode_part = "online_" if args.mode == "online" else ""
    run_dir = args.out or Path("runs") / f"{args.method}_{mode_part}{task_name(args.task)}"
    if args.overwrite and run_dir.exists():
        shutil.rmtree(run_dir)
    elif run_dir.is_dir() and not (run_dir / CONFIG_FILE).is_file():
        foreign = sorted(p.name for p in run_dir.iterdir() if p.name != SCRIPTED_FILE)
        if foreign:  # not a run directory: someone else's files
            raise OutputExistsError(
                f"{run_dir} exists and is not a run directory (it holds {', '.join(foreign[:3])}"
                f"{', ...' if len(foreign) > 3 else ''}); pass --overwrite to replace it or choose another --out"
            )
    task = prepare_task(
        args.task, args.data, profile=args.profile, cache_dir=run_dir,
        num_demo_episodes=args.demo_episodes, seed=run_cfg.seed,
    )
    env, demos = task.env, task.demos
    online = ' (online)' if args.mode == 'online' else ''
    print(
        f"{args.method.upper()}{online} on {env.id}: {run_cfg.num_updates} updates x "
        f"{run_cfg.num_seeds} seed(s), {demos.num_episodes} demonstration episodes from "
        f"{task.source['path']} -> {run_dir}"
    )
    if args.method == "magail":
        g = args.algo.ppo
        print(
            f"MA-GAIL: {g.num_envs} env(s) x {g.num_steps} steps per iteration "
            f"({run_cfg.num_updates * g.num_envs * g.num_steps} env steps per seed), "
            f"BC warm start {args.algo.bc_steps} steps"
        )
    elif args.mode == "online":
        o = args.online
        print(
            f"online: {o.num_envs} env(s) x {o.env_steps_per_update} steps per update "
            f"({run_cfg.num_updates * o.transitions_per_update} transitions per seed), replay "
            f"{o.buffer_capacity} {'episodes' if env.is_discrete else 'transitions'}, "
            f"{o.warmup_steps} random warm-up steps"
        )
    try:
        trained = train_method(
            task, args.method, run_dir=run_dir, run_cfg=run_cfg, mode=args.mode,
            online=args.online, algo_cfg=args.algo, quiet=args.quiet,
            time_limit_s=args.time_limit_s,
        )
    except NonFiniteLossError as e:
        print(f"mafis train: {e}")
        return 1
    result = trained.result
    if not result.finished:
        print(
            f"stopped at update {result.num_updates} (--time-limit-s); rerun the same command to resume"
        )
        return 0
    ev = result.evaluation
    mpe = env.id.startswith("mpe/")

    def returns(mean, mean_24, std=None):
        text = f"{mean:.2f}" + (f" +- {std:.2f}" if std is not None else "")
        text += f" (all {env.episode_length} steps)"
        return text + (
            f", {mean_24:.2f} (first 24 steps, the paper's MPE convention)" if mpe else ""
        )

    per_seed = ""
    if ev["num_seeds"] > 1:
        per_seed = (
            " [per seed: " + ", ".join(f"{r:.2f}" for r in ev["per_seed"]["return_mean"]) + "]"
        )
    print(
        f"evaluation ({ev['num_seeds']} seed(s) x {ev['episodes_per_seed']} episodes, after "
        f"{result.num_updates} updates): return "
        f"{returns(ev['return_mean'], ev['return_24_mean'], ev['return_std'])}{per_seed}\n"
        f"demonstrations ({demos.num_episodes} episodes): return "
        f"{returns(task.expert.mean, task.expert.mean_24)}\n"
        f"run directory: {run_dir} (mafis eval {run_dir} --episodes 100)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
