"""mafis_jax.presets: every task's imitation and expert settings, against the paper's values."""

import dataclasses

import jax
import numpy as np
import pytest

from envs import make, registered
from mafis_jax import presets
from mafis_jax.experts.runner import make_expert


@pytest.mark.parametrize("env_id", ["mpe/simple_spread", "mamujoco/ant_2x4"])
def test_preset_holds_the_papers_values(env_id):
    preset = presets.load_preset(env_id)
    discrete = env_id.startswith("mpe/")
    algo, paper = preset.profile("paper")
    # discrete: the authors' loop counts 3e6 "steps" as 32 x 26 per MPE update
    assert (paper.num_updates, paper.num_seeds, paper.final_eval_episodes) == (
        (3606 if discrete else 4000), 5, 10)
    assert (algo.alpha, algo.batch_size, algo.lr, algo.gamma) == (
        (0.2, 32, 5e-4, 0.99) if discrete else (0.5, 1000, 5e-4, 0.99)
    )
    if discrete:
        assert algo.network.gru_hidden == 64 and algo.network.mixer_dropout == 0.5
        assert algo.max_grad_norm == 10.0 and preset.env_options == {}
    else:
        assert algo.network.critic_hidden == (256, 256) and algo.max_grad_norm is None
        assert (algo.sgld.num_steps, algo.sgld.num_samples) == (25, 20)
        assert preset.env_options == {"obs_mode": "global"}
        assert (preset.online.num_envs, preset.online.env_steps_per_update) == (20, 5)
    assert preset.num_demo_episodes == (100 if discrete else 20)
    quick_algo, quick = preset.profile("quick")
    assert quick.num_updates == (3000 if discrete else 500) and type(quick_algo) is type(algo)
    with pytest.raises(ValueError, match="unknown profile 'fast'"):
        preset.profile("fast")


@pytest.mark.parametrize("level", ["easy", "medium", "hard"])
def test_goldminer_preset_is_the_papers_discrete_one(level):
    preset = presets.load_preset(f"goldminer/{level}")
    algo, paper = preset.profile("paper")
    assert algo == presets.load_preset("mpe/simple_spread").algo  # one discrete setting for all
    assert (algo.alpha, algo.batch_size, algo.network.gru_hidden) == (0.2, 32, 64)
    assert (paper.num_updates, paper.num_seeds, preset.num_demo_episodes) == (928, 5, 100)  # 3e6 / (32 x 101)
    quick_algo, quick = preset.profile("quick")
    assert quick.num_updates == 1000 and quick_algo.network.mixer_hidden == (64, 64)


def test_unknown_task_lists_presets():
    with pytest.raises(ValueError, match="no preset for task 'mpe/nope'.*mamujoco_ant_2x4.*mpe_simple_spread"):
        presets.load_preset("mpe/nope")


def test_expert_presets_cover_every_task_with_an_expert_trainer():
    with_experts = [i for i in registered() if i.startswith(("mpe/", "mamujoco/", "smacv2/", "goldminer/"))]
    assert sorted(presets.expert_tasks()) == sorted(with_experts)
    _, smac = presets.expert_preset("smacv2/zerg_10_vs_11")
    assert smac.algo == "mappo" and smac.config.teacher == "heuristic"
    env_id, spread = presets.expert_preset("mpe_simple_spread")  # a task name works too
    assert env_id == "mpe/simple_spread" and spread.algo == "mappo" and spread.config == presets.MPE_EXPERT
    _, reference = presets.expert_preset("mpe/simple_reference")
    assert (reference.config.teacher, reference.config.kickstart_updates) == ("heuristic", 100)
    _, ant = presets.expert_preset("mamujoco/ant_2x4")
    assert ant.algo == "ppo" and ant.env_options == {"obs_mode": "global", "profile": "fast"}
    assert (ant.config.num_envs, ant.config.gamma, ant.config.ent_coef) == (4096, 0.97, 1e-2)
    with pytest.raises(ValueError, match="no expert preset for task 'mpe/nope'"):
        presets.expert_preset("mpe/nope")


@pytest.mark.parametrize("level", ["easy", "medium", "hard"])
def test_goldminer_expert_preset_builds_plain_mappo(level):
    env_id, preset = presets.expert_preset(f"goldminer_{level}")
    assert env_id == f"goldminer/{level}" and preset.algo == "mappo" and preset.env_options == {}
    cfg = preset.config
    assert cfg.teacher == "" and cfg.num_steps == make(env_id).episode_length == 100
    assert cfg.reward_scale == 0.01 and not cfg.clip_value
    algo = make_expert(preset.algo, cfg, make(env_id))
    actor = jax.eval_shape(algo.init, jax.random.key(0)).learner.actor["params"]
    kernels = [actor[k]["kernel"].shape for k in sorted(actor)]
    assert kernels == [(199 + 2, 128), (128, 128), (128, 6)]  # obs + agent id -> 6 actions


def test_goldminer_has_no_kickstart_teacher():
    _, preset = presets.expert_preset("goldminer/easy")
    cfg = dataclasses.replace(preset.config, teacher="heuristic", kickstart_updates=10)
    with pytest.raises(ValueError, match="goldminer/easy: no observation-level teacher"):
        make_expert("mappo", cfg, make("goldminer/easy"))


def test_make_algo_unknown_method():
    with pytest.raises(ValueError, match="unknown method 'gail'"):
        presets.make_algo("gail", None, None)


def test_authors_offline_budget_counts_their_t_env():
    """run.py adds batch_size * (longest episode + 1) to t_env per update: 3e6 of it is 3606 MPE
    updates of 32 x 26, and fewer for longer episode limits."""
    assert presets.authors_offline_updates(25) == 3606
    assert presets.authors_offline_updates(100) == round(3e6 / (32 * 101))
    assert presets.authors_offline_updates(25, batch_size=16) == 2 * 3606


@pytest.mark.parametrize("env_id,alpha", [("smacv2/protoss_5_vs_5", 0.5), ("smacv2/terran_5_vs_5", 0.2),
                                          ("smacv2/zerg_10_vs_11", 0.5), ("goldminer/hard", 0.2)])
def test_discrete_presets_take_the_launch_scripts_alpha(env_id, alpha):
    preset = presets.load_preset(env_id)
    assert preset.algo.alpha == alpha and preset.profile("quick")[0].alpha == alpha
    assert preset.algo.batch_size == 32 and preset.num_demo_episodes == 100


def test_authors_budget_of_data_follows_the_longest_sampled_episode():
    """Equal lengths give the closed form; one long episode among short ones raises the expected
    maximum by its chance to be drawn (32 of 100 episodes without replacement: 0.32)."""
    assert presets.authors_offline_updates_of_data([25] * 100) == presets.authors_offline_updates(25)
    mixed = [50] * 99 + [200]
    expected_max = 0.32 * 201 + 0.68 * 51
    assert presets.authors_offline_updates_of_data(mixed) == round(3e6 / (32 * expected_max))
    brute = np.random.default_rng(0)
    draws = [max(brute.choice(mixed, 32, replace=False)) + 1 for _ in range(20000)]
    assert abs(3e6 / (32 * np.mean(draws)) - presets.authors_offline_updates_of_data(mixed)) < 15
    with pytest.raises(ValueError, match="no demonstration episodes"):
        presets.authors_offline_updates_of_data([])


def test_method_config_derives_from_mafis_or_passes_the_methods_own():
    from mafis_jax.algos.adversarial import AdversarialConfig
    from mafis_jax.algos.bc import BCConfig
    from mafis_jax.algos.magail import MagailConfig
    from mafis_jax.algos.mifq import MifqConfig

    mafis, _ = presets.load_preset("mpe/simple_spread").profile("quick")
    bc = presets.method_config("bc", mafis)
    assert isinstance(bc, BCConfig) and (bc.network, bc.lr, bc.batch_size) == (mafis.network, mafis.lr, mafis.batch_size)
    mifq = presets.method_config("mifq", mafis)
    assert isinstance(mifq, MifqConfig) and mifq.network == mafis.network and mifq.alpha == 0.5  # its own alpha
    assert presets.method_config("magail", mafis) == MagailConfig()
    assert isinstance(presets.method_config("adversarial", mafis), AdversarialConfig)
    own = MifqConfig(mixer="linear")
    assert presets.method_config("mifq", own) is own and presets.method_config("mafis", mafis) is mafis
    with pytest.raises(ValueError, match="method 'bc' takes a BCConfig or a MafisConfig, got MifqConfig"):
        presets.method_config("bc", own)


def test_replace_fields_by_dotted_path_and_unknown_fields_named():
    from mafis_jax.algos.magail import MagailConfig
    from mafis_jax.config import MafisConfig, field_paths, replace_fields

    cfg = MagailConfig()
    new = replace_fields(cfg, {"ppo.num-envs": 8, "ppo.hidden": (16,), "bc_steps": 5})
    assert (new.ppo.num_envs, new.ppo.hidden, new.bc_steps) == (8, (16,), 5)
    assert new.ppo.num_steps == cfg.ppo.num_steps and new.disc_lr == cfg.disc_lr  # the rest kept
    assert replace_fields(cfg, {}) == cfg
    assert "network.gru_hidden" in field_paths(MafisConfig) and "sgld.num_steps" in field_paths(MafisConfig)
    with pytest.raises(ValueError, match=r"MagailConfig has no field 'alpha', 'ppo.bogus'; its fields: ppo.num_envs, .*bc_lr"):
        replace_fields(cfg, {"alpha": 0.1, "ppo.bogus": 1, "disc_lr": 1e-3})
    with pytest.raises(ValueError, match="bc_steps must be >= 0"):  # the config's own checks still run
        replace_fields(cfg, {"bc_steps": -1})
