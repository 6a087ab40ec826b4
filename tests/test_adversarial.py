"""The adversarial update: its critic is continuous MAFIS's, its actors tanh-Gaussian; a probe
bandit, the trainer offline and online, load_policy and `mafis train --method adversarial`.

* tanh_gaussian_log_prob against the density of a = c tanh(u) by numerical differentiation
  of the CDF (numpy), and actor_loss against its definition.
* The critic step's loss equals continuous MAFIS's loss at the same action samples.
* 1-D continuous bandit: the actors' mean action moves to the expert's target.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.probe import ContinuousBandit
from mafis_jax import losses
from mafis_jax.algos.adversarial import (
    AdversarialConfig,
    adversarial_config_from_dict,
    adversarial_config_from_mafis,
    make_adversarial,
    make_explore_step,
)
from mafis_jax.algos.mafis import continuous_critic_loss
from mafis_jax.config import MafisConfig, NetworkConfig, OnlineConfig, RunConfig
from mafis_jax.networks import make_networks
from mafis_jax.policy import LOADERS, load_policy
from mafis_jax.rollout import rollout
from mafis_jax.types import EnvSpec


def test_tanh_gaussian_log_prob_is_the_density_of_the_squashed_action():
    from math import erf

    mean, log_std, c = 0.3, -0.4, 2.0
    a = np.linspace(-1.9, 1.9, 9)
    u = np.arctanh(a / c)
    got = np.asarray(losses.tanh_gaussian_log_prob(jnp.asarray(u)[:, None], jnp.full((9, 1), mean),
                                                   jnp.full((9, 1), log_std), c))
    std = np.exp(log_std)

    def cdf(x):  # P(c tanh(U) <= x)
        return 0.5 * (1 + erf((np.arctanh(x / c) - mean) / (std * np.sqrt(2))))

    h = 1e-5
    want = np.log([(cdf(x + h) - cdf(x - h)) / (2 * h) for x in a])
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
    q, lp, mask = jnp.asarray([[1.0, 3.0], [2.0, 0.0]]), jnp.asarray([[0.5, -1.0], [0.0, 2.0]]), jnp.asarray([True, False])
    np.testing.assert_allclose(float(losses.actor_loss(q, lp, 0.5, mask)), np.mean(0.5 * np.array([0.5, -1.0]) - [1.0, 3.0]))


def _cfg(**kw):
    critic = MafisConfig.paper_defaults(discrete=False, batch_size=64,
                                        network=NetworkConfig(critic_hidden=(32, 32), mixer_hidden=(16,), mixer_dropout=0.0))
    return AdversarialConfig(critic=critic, actor_hidden=(32, 32), actor_lr=3e-3, **kw)


@pytest.fixture(scope="module")
def bandit_run():
    env = ContinuousBandit()
    demos, stats = rollout(env, env.expert_step, (), None, jax.random.key(0), 64)
    cfg = _cfg()
    algo = make_adversarial(cfg, EnvSpec.from_env(env))
    state = jax.jit(algo.init)(jax.random.key(1), demos)

    @jax.jit
    def run(state, key):
        def body(state, u):
            key_batch, key_update = jax.random.split(jax.random.fold_in(key, u))
            return algo.update(key_update, state, algo.sample_batch(key_batch, demos))

        return jax.lax.scan(body, state, jnp.arange(400))

    init_state = state
    state, metrics = run(state, jax.random.key(2))
    return dict(env=env, cfg=cfg, algo=algo, state=state, init_state=init_state, demos=demos, metrics=metrics)


def test_bandit_actor_moves_to_the_expert_action(bandit_run):
    r = bandit_run
    algo, demos = r["algo"], r["demos"]
    assert all(np.all(np.isfinite(np.asarray(v))) for v in r["metrics"].values())
    before = float(jax.jit(algo.diagnostics)(r["init_state"], demos)["action_mae"])
    after = float(jax.jit(algo.diagnostics)(r["state"], demos)["action_mae"])
    assert after < 0.5 * before, (before, after)


def test_critic_step_is_mafis_continuous_loss_at_the_actor_samples(bandit_run):
    r = bandit_run
    env, cfg, algo, state, demos = r["env"], r["cfg"], r["algo"], r["init_state"], r["demos"]
    batch = algo.sample_batch(jax.random.key(5), demos)
    _, metrics = jax.jit(algo.update)(jax.random.key(6), state, batch)
    # the samples the update drew: its first two keys through the actors
    from mafis_jax.algos.adversarial import _actor_parts

    nets, _, sample, _ = _actor_parts(cfg, EnvSpec.from_env(env))
    k_cur, k_next, _ = jax.random.split(jax.random.key(6), 3)
    norm, net = state.params.norm, state.params.net
    draw = jax.jit(sample, static_argnums=4)
    a, _ = draw(net["actor"], norm, k_cur, batch.obs, cfg.num_samples)
    a2, _ = draw(net["actor"], norm, k_next, batch.next_obs, cfg.num_samples)
    critic = {"agent": net["agent"], "mixer": net["mixer"]}
    loss = jax.jit(lambda *x: continuous_critic_loss(make_networks(cfg.critic.network, EnvSpec.from_env(env)), *x)[0])
    want = loss(critic, norm, batch, state.hparams, (a, a2))
    np.testing.assert_allclose(float(metrics["loss"]), float(want), rtol=1e-5)
    assert nets.spec.act_dim == 1


def test_config_roundtrip_and_errors():
    cfg = adversarial_config_from_mafis(MafisConfig.paper_defaults(discrete=False))
    assert cfg.actor_hidden == (256, 256) and cfg.critic.alpha == 0.5
    assert adversarial_config_from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown keys"):
        adversarial_config_from_dict({**cfg.to_dict(), "mixer": "qmix"})
    with pytest.raises(ValueError, match="num_samples"):
        AdversarialConfig(num_samples=0)
    disc = EnvSpec(env_id="x", num_agents=2, obs_size=3, state_size=3, episode_length=5, num_actions=4)
    with pytest.raises(ValueError, match="discrete actions"):
        make_adversarial(cfg, disc)


def _trainer_setup(bandit_run):
    r = bandit_run
    env, cfg = r["env"], r["cfg"]
    spec = EnvSpec.from_env(env)
    algo = make_adversarial(cfg, spec)
    run_cfg = RunConfig(num_updates=4, num_seeds=2, updates_per_chunk=2, eval_every=0,
                        eval_episodes=0, final_eval_episodes=2)
    config = {"algo": algo.name, "env_id": env.id, "env_options": {}, "algo_config": cfg.to_dict(),
              "spec": spec.to_dict(), "version": "test"}
    return env, cfg, spec, algo, run_cfg, config


def test_trainer_offline_opens_with_load_policy(bandit_run, tmp_path):
    from mafis_jax.train import run_training

    env, cfg, spec, algo, run_cfg, config = _trainer_setup(bandit_run)
    demos = bandit_run["demos"]
    result = run_training(run_cfg, algo, demos, tmp_path / "off", config=config, env=env, quiet=True)
    _, ts = env.reset(jax.random.key(3))
    policy = load_policy(tmp_path / "off")
    params = jax.tree.map(lambda x: x[0], result.state.params)
    want = algo.policy_step(params, None, (), ts.obs, None, jnp.asarray(True))[1]
    np.testing.assert_allclose(policy.act(jax.random.key(4), ts.obs), want, atol=1e-6)
    assert policy.info["algo"] == "adversarial" and LOADERS["adversarial"].endswith("adversarial:load_policy")


@pytest.mark.slow
def test_trainer_online(bandit_run, tmp_path):
    from mafis_jax.train import online_program, run_training

    env, cfg, spec, algo, run_cfg, config = _trainer_setup(bandit_run)
    demos = bandit_run["demos"]
    online = OnlineConfig(num_envs=2, env_steps_per_update=2, buffer_capacity=16, warmup_steps=2)
    program = online_program(algo, make_explore_step(cfg, spec), env, online)
    res = run_training(run_cfg, algo, demos, tmp_path / "on", config={**config, "mode": "online"},
                       env=env, quiet=True, program=program)
    assert res.num_updates == 4


@pytest.mark.slow
def test_mafis_train_method_adversarial_cli(tmp_path):
    """`mafis train --method adversarial` on HalfCheetah with random demonstrations and tiny networks."""
    from envs import make
    from mafis_jax import cli
    from mafis_jax.checkpoint import read_config
    from mafis_jax.data import make_meta, save_demonstrations
    from mafis_jax.data.synthetic import random_demonstrations

    env = make("mamujoco/halfcheetah_2x3", obs_mode="global")
    data = save_demonstrations(tmp_path / "demos.h5", random_demonstrations(env, jax.random.key(0), 1),
                               make_meta(env, source="random"))
    tiny = ["--task", "mamujoco/halfcheetah_2x3", "--data", str(data), "--algo.critic.batch-size", "8",
            "--algo.critic.network.critic-hidden", "8", "8", "--algo.critic.network.mixer-hidden", "8",
            "--algo.actor-hidden", "8", "8", "--run.updates-per-chunk", "2", "--run.eval-every", "0", "--run.final-eval-episodes", "1",
            "--updates", "2", "--quiet"]
    assert cli.main(["train", "--method", "adversarial", "--out", str(tmp_path / "a"), *tiny]) == 0
    assert read_config(tmp_path / "a")["algo"] == "adversarial"
    saved = read_config(tmp_path / "a")["algo_config"]
    assert saved["actor_hidden"] == [8, 8] and saved["critic"]["network"]["critic_hidden"] == [8, 8]
