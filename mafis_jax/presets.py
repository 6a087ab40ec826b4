"""Every task's settings in one place: the imitation presets (the paper's hyper-parameters
and a quick CPU profile) and the expert presets (PPO / MAPPO), plus what a preset turns into
(an algorithm, a run record).

    preset = load_preset("mpe/simple_spread")          # a Preset
    algo_cfg, run_cfg = preset.profile("quick")         # or "paper"
    algo, algo_cfg = make_algo("mafis", algo_cfg, EnvSpec.from_env(env))
    expert = expert_preset("mpe/simple_spread")         # an ExpertPreset for `mafis expert`

Every MPE, SMACv2 and Gold Miner task shares the discrete settings and every MaMuJoCo task the
continuous ones, so a preset is its family's factory applied to the env id. Run budgets come
from the preset (``Preset.quick`` / ``Preset.paper``); commands and scripts only override them.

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
    "authors_offline_updates",
    "authors_offline_updates_of_data",
    "AUTHORS_ALPHA",
    "CONTINUOUS_OFFLINE_UPDATES",
    "discrete_preset",
    "mamujoco_preset",
    "task_name",
    "load_preset",
    "expert_preset",
    "expert_tasks",
    "MPE_EXPERT",
    "MUJOCO_EXPERT",
    "SMACV2_EXPERT",
    "GOLDMINER_EXPERT",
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

    ``paper`` is the paper's protocol (Table 1: 5 seeds, 10 final evaluation episodes, the
    authors' offline budget where their code gives one, :func:`paper_protocol`); ``quick`` is a budget that finishes on 2 CPU cores in minutes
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
    authors_epoch: int = 5
    """Gradient steps per collected batch in the authors' discrete online loop (their
    ``epoch``: 5 for MPE and SMACv2, 2 for Gold Miner in ``runalgo.sh``), used by
    ``--protocol authors``."""

    def profile(self, name: str) -> tuple[Any, RunConfig]:
        """``(algo config, run config)`` of profile ``"quick"`` or ``"paper"``."""
        if name == "paper":
            return self.algo, self.paper
        if name == "quick":
            return (self.quick_algo or self.algo), self.quick
        raise ValueError(f"unknown profile {name!r}; known: quick, paper")


AUTHORS_OFFLINE_T_ENV = 3_000_000
"""The paper's discrete offline budget, "3e6 steps": in the authors' loop a counter ``t_env``
that grows by ``batch_size * max_t_filled`` per update (``mafis_discrete/src/run.py`` 229-238),
not a number of updates."""

CONTINUOUS_OFFLINE_UPDATES = 4000
"""Our continuous offline budget. The authors' repository has no continuous offline loop, so
the paper's budget cannot be read from it; 4000 updates is the budget of our Table 1 MaMuJoCo
rows and of the side-by-side runs with the authors' critic."""


def authors_offline_updates(episode_length: int, batch_size: int = 32) -> int:
    """Updates the authors' discrete offline loop makes for 3e6 ``t_env``.

    Each update adds ``batch_size * max_t_filled`` to ``t_env``, with ``max_t_filled`` the
    longest episode of the batch plus its final step (``episode_length + 1`` when an episode
    runs to the limit). Exact for MPE (every episode lasts 25 steps: 3e6 / (32 x 26) = 3606);
    a lower bound where episodes end early (SMACv2 battles, Gold Miner eliminations).
    """
    return round(AUTHORS_OFFLINE_T_ENV / (batch_size * (episode_length + 1)))


def authors_offline_updates_of_data(lengths, batch_size: int = 32) -> int:
    """Updates the authors' discrete offline loop makes for 3e6 ``t_env`` on these demonstrations.

    Their ``demo_buffer.sample`` draws ``batch_size`` distinct episodes (pymarl's
    ``np.random.choice(..., replace=False)``), and ``t_env`` grows by ``batch_size`` times the
    longest of them plus one. With ``lengths`` the episodes' step counts, the expected increment
    uses the exact law of that maximum, ``P(max <= l) = C(#{L <= l}, b) / C(E, b)``; the
    budget is 3e6 over it. Every MPE episode lasts 25 steps, so MPE gets 3606 as
    :func:`authors_offline_updates` does.

    Args:
        lengths: i[E] steps of each demonstration episode.
    """
    from math import comb

    lengths = sorted(int(x) for x in lengths)
    num, b = len(lengths), min(batch_size, len(lengths))
    if num == 0:
        raise ValueError("no demonstration episodes to count the authors' offline budget from")
    total = comb(num, b)
    expected, below = 0.0, 0.0
    for steps in sorted(set(lengths)):
        at_most = comb(sum(x <= steps for x in lengths), b) / total
        expected += (steps + 1) * (at_most - below)
        below = at_most
    return round(AUTHORS_OFFLINE_T_ENV / (batch_size * expected))


def paper_protocol(num_updates: int) -> RunConfig:
    """Table 1's run protocol at ``num_updates`` per seed: 5 seeds, 10 final evaluation episodes,
    a learning-curve point every eighth of the run."""
    return RunConfig(
        num_updates=num_updates,
        num_seeds=5,
        updates_per_chunk=max(num_updates // 8, 1),
        eval_every=max(num_updates // 8, 1),
        eval_episodes=10,
        final_eval_episodes=10,
    )


AUTHORS_ALPHA = {
    "smacv2/protoss_5_vs_5": 0.5,
    "smacv2/zerg_5_vs_5": 0.5,
    "smacv2/zerg_10_vs_11": 0.5,
}
"""Discrete tasks whose alpha differs from 0.2 in the authors' launch script
(``mafis_discrete/runalgo.sh`` 2-7: protoss_5_vs_5, zerg_5_vs_5 and zerg_10_vs_11 use 0.5;
every other SMACv2, MPE and Gold Miner line uses 0.2)."""


def discrete_preset(env_id: str) -> Preset:
    """The preset of a discrete task (MPE, SMACv2, Gold Miner).

    Discrete MAFIS: GRU agents (hidden 64), mixer embed 256 with dropout 0.5, batch 32 whole
    episodes, alpha 0.2 (0.5 where :data:`AUTHORS_ALPHA` says), lr 5e-4, gamma 0.99; 100
    expert episodes. ``paper`` runs the updates the authors' loop makes for the paper's "3e6
    steps" (:func:`authors_offline_updates` of the task's episode limit: 3606 on MPE).
    ``quick`` is `mafis train`'s CPU default: the same objective with a 64x64 mixer and 3000
    updates on MPE, 1000 on SMACv2 and Gold Miner (their batches hold 4-8x MPE's steps).
    """
    alpha = AUTHORS_ALPHA.get(env_id, 0.2)
    episode_length = envs.make(env_id).episode_length
    return Preset(
        env_id=env_id,
        algo=MafisConfig.paper_defaults(discrete=True, alpha=alpha),
        paper=paper_protocol(authors_offline_updates(episode_length)),
        quick_algo=MafisConfig.paper_defaults(
            discrete=True, alpha=alpha, network=NetworkConfig(gru_hidden=64, mixer_hidden=(64, 64))
        ),
        quick=RunConfig(
            num_updates=3000 if env_id.startswith("mpe/") else 1000,
            num_seeds=1,
            updates_per_chunk=250,
            eval_every=1000,
            eval_episodes=20,
            final_eval_episodes=100,
        ),
        num_demo_episodes=100,
        authors_epoch=2 if env_id.startswith("goldminer/") else 5,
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
        paper=paper_protocol(CONTINUOUS_OFFLINE_UPDATES),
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


FAMILY_PRESETS = {
    "mpe/": discrete_preset,
    "smacv2/": discrete_preset,
    "goldminer/": discrete_preset,
    "mamujoco/": mamujoco_preset,
}
"""Env-id prefix -> the preset factory of that task family."""


def _preset_tasks() -> list[str]:
    return [i for i in envs.registered() if i.startswith(tuple(FAMILY_PRESETS))]


def load_preset(env_id: str) -> Preset:
    """The :class:`Preset` of a registered MPE, MaMuJoCo, SMACv2 or Gold Miner task.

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
# Experts: PPO (MaMuJoCo, centralized) and MAPPO (MPE, SMACv2, Gold Miner) that record the
# demonstrations.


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


GOLDMINER_EXPERT = PPOConfig(
    num_envs=1024, num_steps=100, total_timesteps=200_000_000, chunk_updates=10, update_epochs=4,
    num_minibatches=4, lr=5e-4, anneal_lr=False, ent_coef=0.01, gamma=0.99, reward_scale=0.01,
    clip_value=False, hidden=(128, 128),
)
"""Gold Miner experts (100-step games, 6 actions under the authors' mask, two learners sharing
the team reward): 1024 envs x one whole game per update (102,400 env steps). Team returns run in
the thousands (a craft scores up to 50 per learner), so rewards are scaled by 0.01 for learning
and the value update is not clipped (a +-0.2 clip would hold the critic back on returns of
order 10-50). Plain MAPPO: the scripted bots (:mod:`envs.goldminer.greedy` and the others)
act on the game state (positions, energies, gold amounts, bot memories), not on a learner's
199-feature observation, so they cannot be the ``PPOConfig.teacher``, which is called on
``(obs, avail)``."""


def expert_tasks() -> dict[str, ExpertPreset]:
    """env id -> its :class:`ExpertPreset`.

    MaMuJoCo presets start from brax PPO's (``brax/training`` configs: Ant 4096 envs, discount
    0.97, entropy 1e-2; HalfCheetah 2048 envs, discount 0.95, entropy 1e-3, 8 epochs), with
    updates of 65,536 env steps (5x smaller than brax's 327,680), so a GPU budget of minutes
    gives a few hundred updates. brax's reward_scaling (Ant 10) is left at 1: without value
    clipping the critic fits unscaled returns faster, and the actor sees normalized
    advantages either way. simple_reference kickstarts MAPPO from the scripted heuristic (say
    the partner's goal, go where told) for its first 100 updates: plain MAPPO does not
    discover the communication protocol there and plateaus. Gold Miner's three levels share
    :data:`GOLDMINER_EXPERT` (plain MAPPO, no teacher: see there).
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
        **{
            f"goldminer/{level}": ExpertPreset(algo="mappo", config=GOLDMINER_EXPERT)
            for level in ("easy", "medium", "hard")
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
