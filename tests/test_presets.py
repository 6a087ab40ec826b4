"""mafis_jax.presets: every task's imitation and expert settings, against the paper's values."""

import pytest

from envs import registered
from mafis_jax import presets


@pytest.mark.parametrize("env_id", ["mpe/simple_spread", "mamujoco/ant_2x4"])
def test_preset_holds_the_papers_values(env_id):
    preset = presets.load_preset(env_id)
    discrete = env_id.startswith("mpe/")
    algo, paper = preset.profile("paper")
    assert (paper.num_updates, paper.num_seeds, paper.final_eval_episodes) == (3_000_000, 5, 10)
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


def test_unknown_task_lists_presets():
    with pytest.raises(ValueError, match="no preset for task 'mpe/nope'.*mamujoco_ant_2x4.*mpe_simple_spread"):
        presets.load_preset("mpe/nope")


def test_expert_presets_cover_every_task_with_an_expert_trainer():
    with_experts = [i for i in registered() if i.startswith(("mpe/", "mamujoco/", "smacv2/"))]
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


def test_make_algo_unknown_method():
    with pytest.raises(ValueError, match="unknown method 'gail'"):
        presets.make_algo("gail", None, None)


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
