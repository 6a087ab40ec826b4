"""Every task's settings in one place: the imitation presets (the paper's hyper-parameters
and a quick CPU profile) and the expert presets (PPO / MAPPO), plus what a preset turns into
(an algorithm, a run record).

    preset = load_preset("mpe/simple_spread")          # a Preset
    algo_cfg, run_cfg = preset.profile("quick")         # or "paper"
    algo, algo_cfg = make_algo("mafis", algo_cfg, EnvSpec.from_env(env))
    expert = expert_preset("mpe/simple_spread")         # an ExpertPreset for `mafis expert`

Every MPE task shares the discrete settings and every MaMuJoCo task the continuous ones, so
a preset is its family's factory applied to the env id. Run budgets come from the preset
(``Preset.quick`` / ``Preset.paper``); commands and scripts only override them.

Shipped artifacts live beside the package in a checkout: :data:`DATA_DIR` (demonstrations)
and :data:`EXPERTS_DIR` (expert run directories); a non-editable install has neither, and
the defaults that use them fall back (scripted demonstrations) or ask for a path.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import envs
from mafis_jax.algos.bc import bc_config_from_mafis, make_bc
from mafis_jax.algos.mafis import make_mafis
from mafis_jax.config import MafisConfig, NetworkConfig, OnlineConfig, RunConfig, SGLDConfig
from mafis_jax.experts.core import PPOConfig
from mafis_jax.runs import RunRecord
from mafis_jax.types import EnvSpec

__all__ = [
    "DATA_DIR",
    "EXPERTS_DIR",
    "Preset",
    "ExpertPreset",
    "paper_protocol",
    "mpe_preset",
    "mamujoco_preset",
    "task_name",
    "load_preset",
    "expert_preset",
    "expert_tasks",
    "MPE_EXPERT",
    "MUJOCO_EXPERT",
    "SMACV2_EXPERT",
    "config_class",
    "method_config",
    "make_algo",
    "run_config",
    "make_explore_step",
    "METHODS",
    "ONLINE_METHODS",
    "ONLINE_ONLY",
]

_CHECKOUT = Path(__file__).resolve().parents[1]
DATA_DIR = _CHECKOUT / "experiments" / "data"
"""The shipped demonstrations ``<task>.h5`` (present in a checkout of the repository)."""
EXPERTS_DIR = _CHECKOUT / "experiments" / "experts"
"""The shipped expert run directories ``<task>/`` (present in a checkout of the repository)."""


def task_name(env_id: str) -> str:
    """``"mpe/simple_spread"`` -> ``"mpe_simple_spread"`` (file and directory names)."""
    return env_id.replace("/", "_")


@dataclass(frozen=True, kw_only=True)
class Preset:
    """One task's imitation settings: the paper's hyper-parameters and two run budgets.

    ``paper`` is the paper's protocol (Table 1: 3e6 offline updates, 5 seeds, 10 final
    evaluation episodes); ``quick`` is a budget that finishes on 2 CPU cores in minutes
    (``mafis train``'s default), possibly with smaller networks (``quick_algo``).
    """

    env_id: str
    """The environment id (envs.registered())."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """Options for envs.make (e.g. obs_mode="global" for MaMuJoCo as in the paper)."""
    algo: Any
    """The algorithm config with the paper's hyper-parameters (a MafisConfig)."""
    paper: RunConfig
    """The paper's run protocol."""
    quick: RunConfig
    """A short CPU run (the default of `mafis train`)."""
    quick_algo: Any = None
    """The algorithm config of the quick run (None: the same as ``algo``)."""
    num_demo_episodes: int = 100
    """Demonstration episodes the paper trains on (100 discrete, 20 continuous)."""
    online: OnlineConfig = field(default_factory=OnlineConfig)
    """Online MAFIS (`mafis train --mode online`): envs, update frequency, replay, warm-up."""

    def profile(self, name: str) -> tuple[Any, RunConfig]:
        """``(algo config, run config)`` of profile ``"quick"`` or ``"paper"``."""
        if name == "paper":
            return self.algo, self.paper
        if name == "quick":
            return (self.quick_algo or self.algo), self.quick
        raise ValueError(f"unknown profile {name!r}; known: quick, paper")


def paper_protocol() -> RunConfig:
    """Table 1's run protocol: 3e6 offline updates, 5 seeds, 10 final evaluation episodes."""
    return RunConfig(
        num_updates=3_000_000,
        num_seeds=5,
        updates_per_chunk=10_000,
        eval_every=100_000,
        eval_episodes=10,
        final_eval_episodes=10,
    )


def mpe_preset(env_id: str) -> Preset:
    """The preset of a discrete MPE task.

    Discrete MAFIS: GRU agents (hidden 64), mixer embed 256 with dropout 0.5, batch 32 whole
    episodes, alpha 0.2, lr 5e-4, gamma 0.99; 100 expert episodes; Table 1's protocol.
    ``quick`` is `mafis train`'s CPU default: the same objective with a 64x64 mixer and 3000
    updates.
    """
    return Preset(
        env_id=env_id,
        algo=MafisConfig.paper_defaults(discrete=True),
        paper=paper_protocol(),
        quick_algo=MafisConfig.paper_defaults(
            discrete=True, network=NetworkConfig(gru_hidden=64, mixer_hidden=(64, 64))
        ),
        quick=RunConfig(
            num_updates=3000,
            num_seeds=1,
            updates_per_chunk=250,
            eval_every=1000,
            eval_episodes=20,
            final_eval_episodes=100,
        ),
        num_demo_episodes=100,
    )


def mamujoco_preset(env_id: str) -> Preset:
    """The preset of a continuous MaMuJoCo task.

    Continuous MAFIS: critic MLP [256, 256] ReLU per agent, batch 1000 transitions, alpha 0.5,
    lr 5e-4, gamma 0.99, target critic Polyak 0.005, gradient penalty 0.25 (margin 1), L2 0.01
    on Q outputs; SGLD K = 25 steps, N = 20 samples, sigma^2 = 0.25 (MafisConfig defaults);
    the paper's observation setting (obs_mode="global": every agent sees the full observation
    plus its one-hot id); 20 expert episodes; Table 1's protocol. Online (protocol mafisjax): 20 envs,
    5 steps of each between updates, a 200k-transition replay.
    ``quick`` is a CPU smoke run (smaller critic and sampler, a few hundred updates, two
    1000-step evaluation episodes): it exercises the whole pipeline, it does not learn to walk.
    """
    return Preset(
        env_id=env_id,
        env_options={"obs_mode": "global"},
        algo=MafisConfig.paper_defaults(discrete=False),
        paper=paper_protocol(),
        quick_algo=MafisConfig.paper_defaults(
            discrete=False,
            batch_size=256,
            network=NetworkConfig(critic_hidden=(64, 64), mixer_hidden=(64,), mixer_dropout=0.0),
            sgld=SGLDConfig(num_steps=10, num_samples=8),
        ),
        quick=RunConfig(
            num_updates=500,
            num_seeds=1,
            updates_per_chunk=100,
            eval_every=0,
            eval_episodes=0,
            final_eval_episodes=2,
        ),
        num_demo_episodes=20,
        online=OnlineConfig(
            num_envs=20, env_steps_per_update=5, buffer_capacity=200_000, warmup_steps=1000
        ),
    )


FAMILY_PRESETS = {"mpe/": mpe_preset, "mamujoco/": mamujoco_preset}
"""Env-id prefix -> the preset factory of that task family."""


def _preset_tasks() -> list[str]:
    return [i for i in envs.registered() if i.startswith(tuple(FAMILY_PRESETS))]


def load_preset(env_id: str) -> Preset:
    """The :class:`Preset` of a registered MPE or MaMuJoCo task.

    Raises:
        ValueError: no preset for ``env_id`` (the message lists the known tasks).
    """
    if env_id in envs.registered():
        for prefix, factory in FAMILY_PRESETS.items():
            if env_id.startswith(prefix):
                return factory(env_id)
    known = ", ".join(task_name(i) for i in _preset_tasks())
    raise ValueError(f"no preset for task {env_id!r}; presets: {known}")


# ---------------------------------------------------------------------------------------
# Experts: PPO (MaMuJoCo, centralized) and MAPPO (MPE) that record the demonstrations.


@dataclass(frozen=True, kw_only=True)
class ExpertPreset:
    """How ``mafis expert`` trains a task's expert."""

    algo: str
    """"mappo" (discrete, decentralized actors) or "ppo" (continuous, centralized)."""
    config: PPOConfig
    env_options: dict[str, Any] = field(default_factory=dict)


MPE_EXPERT = PPOConfig(
    num_envs=1024, num_steps=25, total_timesteps=200_000_000, chunk_updates=100, update_epochs=5,
    num_minibatches=4, lr=5e-4, anneal_lr=False, ent_coef=0.01, hidden=(128, 128),
)
"""MPE experts (25-step episodes): 1024 envs x one episode per update, sized for one GPU; a
constant learning rate, so a run cut by a time budget is not left with an unfinished schedule."""

MUJOCO_EXPERT = PPOConfig(
    num_envs=2048, num_steps=32, total_timesteps=50_000_000, chunk_updates=10, update_epochs=8,
    num_minibatches=8, lr=3e-4, anneal_lr=False, ent_coef=1e-3, gamma=0.97, reward_scale=1.0,
    normalize_obs=True, clip_value=False, hidden=(256, 256), max_grad_norm=1.0,
)
"""MaMuJoCo experts (1000-step episodes): brax PPO's recipe (normalized inputs, no value
clipping, a constant learning rate)."""

SMACV2_EXPERT = PPOConfig(
    num_envs=256, num_steps=64, total_timesteps=50_000_000, chunk_updates=10, update_epochs=5,
    num_minibatches=4, lr=5e-4, anneal_lr=False, ent_coef=0.01, hidden=(128, 128),
    teacher="heuristic", kickstart_updates=100,
)
"""SMACv2 stand-in experts (200-step limit, battles of ~30-60 steps, 5-11 units): 256 envs x
64 steps per update, kickstarted from the focus-fire script (:mod:`envs.smacv2.heuristics`) for
the first 100 updates, then plain PPO."""


def expert_tasks() -> dict[str, ExpertPreset]:
    """env id -> its :class:`ExpertPreset`.

    MaMuJoCo presets start from brax PPO's (``brax/training`` configs: Ant 4096 envs, discount
    0.97, entropy 1e-2; HalfCheetah 2048 envs, discount 0.95, entropy 1e-3, 8 epochs), with
    updates of 65,536 env steps (5x smaller than brax's 327,680), so a GPU budget of minutes
    gives a few hundred updates. brax's reward_scaling (Ant 10) is left at 1: without value
    clipping the critic fits unscaled returns faster, and the actor sees normalized
    advantages either way. simple_reference kickstarts MAPPO from the scripted heuristic (say
    the partner's goal, go where told) for its first 100 updates: plain MAPPO does not
    discover the communication protocol there and plateaus.
    """
    mujoco = {"obs_mode": "global", "profile": "fast"}
    replace = dataclasses.replace
    return {
        "mpe/simple_spread": ExpertPreset(algo="mappo", config=MPE_EXPERT),
        "mpe/simple_reference": ExpertPreset(
            algo="mappo", config=replace(MPE_EXPERT, teacher="heuristic", kickstart_updates=100)
        ),
        "mpe/simple_speaker_listener": ExpertPreset(algo="mappo", config=MPE_EXPERT),
        "mamujoco/ant_2x4": ExpertPreset(algo="ppo", env_options=mujoco, config=replace(
            MUJOCO_EXPERT, num_envs=4096, num_steps=16, update_epochs=4, gamma=0.97,
            ent_coef=1e-2, chunk_updates=5)),
        "mamujoco/halfcheetah_2x3": ExpertPreset(algo="ppo", env_options=mujoco, config=replace(
            MUJOCO_EXPERT, num_envs=2048, num_steps=32, update_epochs=8, gamma=0.95, ent_coef=1e-3)),
        "mamujoco/walker2d_2x3": ExpertPreset(algo="ppo", env_options=mujoco, config=replace(
            MUJOCO_EXPERT, num_envs=2048, num_steps=32, update_epochs=8, gamma=0.99, ent_coef=1e-3)),
        **{
            f"smacv2/{race}_{size}": ExpertPreset(algo="mappo", config=SMACV2_EXPERT)
            for race in ("terran", "protoss", "zerg")
            for size in ("5_vs_5", "10_vs_11")
        },
    }


def expert_preset(task: str) -> tuple[str, ExpertPreset]:
    """``(env id, ExpertPreset)`` of an env id or task name (``mpe_simple_spread``).

    Raises:
        ValueError: no expert preset for ``task`` (the message lists the known tasks).
    """
    known = expert_tasks()
    for env_id, preset in known.items():
        if task in (env_id, task_name(env_id)):
            return env_id, preset
    raise ValueError(f"no expert preset for task {task!r}; known: {', '.join(known)}")


# ---------------------------------------------------------------------------------------
# What a preset turns into.


def config_class(method: str) -> type:
    """The config dataclass ``method`` trains with (MafisConfig, BCConfig, MifqConfig,
    AdversarialConfig, MagailConfig).

    Raises:
        ValueError: unknown method (the message lists the known ones).
    """
    if method == "mafis":
        return MafisConfig
    if method == "bc":
        from mafis_jax.algos.bc import BCConfig

        return BCConfig
    if method == "mifq":
        from mafis_jax.algos.mifq import MifqConfig

        return MifqConfig
    if method == "adversarial":
        from mafis_jax.algos.adversarial import AdversarialConfig

        return AdversarialConfig
    if method == "magail":
        from mafis_jax.algos.magail import MagailConfig

        return MagailConfig
    raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")


def method_config(method: str, cfg: Any) -> Any:
    """The config of ``method``: ``cfg`` itself when it already is one (of
    :func:`config_class`), else derived from the (preset's) MAFIS config ``cfg``: BC and MIFQ
    take its agent network, lr, batch and clip (``bc_config_from_mafis``,
    ``mifq_config_from_mafis``), the adversarial update its critic
    (``adversarial_config_from_mafis``); MA-GAIL shares nothing with it (``MagailConfig()``).

    Raises:
        ValueError: unknown method, or ``cfg`` neither the method's config nor a MafisConfig.
    """
    cls = config_class(method)
    if isinstance(cfg, cls):
        return cfg
    if not isinstance(cfg, MafisConfig):
        raise ValueError(f"method {method!r} takes a {cls.__name__} or a MafisConfig, got {type(cfg).__name__}")
    if method == "bc":
        return bc_config_from_mafis(cfg)
    if method == "mifq":
        from mafis_jax.algos.mifq import mifq_config_from_mafis

        return mifq_config_from_mafis(cfg)
    if method == "adversarial":
        from mafis_jax.algos.adversarial import adversarial_config_from_mafis

        return adversarial_config_from_mafis(cfg)
    return cls()  # magail


def make_algo(method: str, cfg: Any, spec, env=None) -> tuple[Any, Any]:
    """``(Algo, its config)`` for ``method`` from its config or the (preset's) MAFIS config
    (:func:`method_config`) and the EnvSpec.

    ``"mafis"``; ``"bc"`` the behavioural-cloning baseline; ``"mifq"`` the MIFQ baseline
    (discrete tasks only); ``"adversarial"`` the continuous MAFIS critic trained against
    tanh-Gaussian actors; ``"magail"`` MA-GAIL with its own MAPPO generator (online only;
    needs ``env``, which its generator steps).
    """
    cfg = method_config(method, cfg)
    if method == "mafis":
        return make_mafis(cfg, spec), cfg
    if method == "bc":
        return make_bc(cfg, spec), cfg
    if method == "mifq":
        from mafis_jax.algos.mifq import make_mifq

        return make_mifq(cfg, spec), cfg
    if method == "adversarial":
        from mafis_jax.algos.adversarial import make_adversarial

        return make_adversarial(cfg, spec), cfg
    from mafis_jax.algos.magail import make_magail

    if env is None:
        raise ValueError("make_algo('magail', ...) needs env= (its generator steps it)")
    return make_magail(cfg, env), cfg


METHODS = ("mafis", "bc", "mifq", "adversarial", "magail")
"""Every method ``make_algo`` builds."""
ONLINE_METHODS = ("mafis", "mifq", "adversarial", "magail")
"""The methods ``mafis train --mode online`` runs (all but magail through ``make_explore_step``)."""
ONLINE_ONLY = ("magail",)
"""Methods without an offline mode."""


def make_explore_step(method: str, algo_cfg, spec):
    """The online behaviour policy of ``method`` (its module's ``make_explore_step``) for the
    config ``make_algo`` returned.

    Raises:
        ValueError: ``method`` has no online mode.
    """
    if method == "mafis":
        from mafis_jax.algos.mafis import make_explore_step as make
    elif method == "mifq":
        from mafis_jax.algos.mifq import make_explore_step as make
    elif method == "adversarial":
        from mafis_jax.algos.adversarial import make_explore_step as make
    else:
        raise ValueError(f"method {method!r} has no online mode; online methods: {', '.join(ONLINE_METHODS)}")
    return make(algo_cfg, spec)


def run_config(
    algo, algo_cfg, env, env_options: dict[str, Any], profile: str, data: dict[str, Any], online=None
) -> RunRecord:
    """The record (config.json) of a ``mafis train``-style run (what ``load_policy`` and resume read).

    Args:
        algo: the :class:`~mafis_jax.algos.Algo` (its ``name`` is the "algo" key).
        algo_cfg: its config dataclass.
        env: the environment (``env.id`` and its :class:`~mafis_jax.types.EnvSpec`).
        env_options: the ``envs.make`` options the run used.
        profile: the preset profile ("quick" / "paper").
        data: where the demonstrations came from (path or source, episode count, returns).
        online: the :class:`~mafis_jax.config.OnlineConfig` of an online run; None offline.
    Returns:
        A :class:`~mafis_jax.runs.RunRecord` (the trainer adds ``run`` and the data fingerprint).
    """
    return RunRecord(
        algo=algo.name,
        env_id=env.id,
        env_options=dict(env_options),
        algo_config=algo_cfg,
        spec=EnvSpec.from_env(env),
        profile=profile,
        online=online,
        data=data,
    )
