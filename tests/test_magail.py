"""MA-GAIL: the discriminator's reward on a probe, the trainer (discrete and continuous),
load_policy and `mafis train --method magail --mode online`.

* One-step matrix game: after a few MA-GAIL iterations the discriminator rewards the expert's
  joint action above the others and the generator's mode action is the expert's.
* Continuous bandit: the trainer runs MA-GAIL through run_training; load_policy acts as the Algo.
* BC warm start (both probes): the actor's log-likelihood of the expert's actions rises and its
  mode action becomes the expert's; the program applies it at update 0 only.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.probe import ContinuousBandit, MatrixGame
from mafis_jax.algos.magail import (
    GENERATOR,
    MagailConfig,
    magail_config_from_dict,
    make_magail,
    make_program,
    make_warm_start,
)
from mafis_jax.config import OnlineConfig, RunConfig
from mafis_jax.policy import LOADERS, load_policy
from mafis_jax.rollout import rollout
from mafis_jax.types import EnvSpec


def _cfg(**ppo):
    gen = dataclasses.replace(GENERATOR, num_envs=64, num_steps=1, update_epochs=4, num_minibatches=2,
                              hidden=(32,), lr=3e-3, **ppo)
    return MagailConfig(ppo=gen, disc_hidden=(32, 32), disc_lr=3e-3)


def _train(env, cfg, tmp_path, updates, seeds=1):
    from mafis_jax.train import run_training

    demos, _ = rollout(env, env.expert_step, (), None, jax.random.key(0), 64)
    algo = make_magail(cfg, env)
    spec = EnvSpec.from_env(env)
    run_cfg = RunConfig(num_updates=updates, num_seeds=seeds, updates_per_chunk=updates, eval_every=0,
                        eval_episodes=0, final_eval_episodes=4)
    config = {"algo": algo.name, "env_id": env.id, "env_options": {}, "algo_config": cfg.to_dict(),
              "spec": spec.to_dict(), "version": "test", "mode": "online",
              "online": dataclasses.asdict(OnlineConfig())}  # a record's online config (unused by MA-GAIL)
    result = run_training(run_cfg, algo, demos, tmp_path, config=config, env=env, quiet=True,
                          program=make_program(cfg, env))
    return algo, demos, result


@pytest.mark.slow
def test_matrix_game_discriminator_and_generator(tmp_path):
    env = MatrixGame()
    algo, demos, result = _train(env, _cfg(), tmp_path, updates=60)
    learner = jax.tree.map(lambda x: x[0], result.state.learner)
    from mafis_jax.algos.magail import Discriminator

    disc = Discriminator(hidden=(32, 32))
    for c in range(env.num_contexts):
        obs = jnp.broadcast_to(jax.nn.one_hot(c, env.num_contexts), (2, env.num_contexts))
        _, act = algo.policy_step(algo.policy_params(learner), None, (), obs, jnp.asarray(env.avail), jnp.asarray(True))
        np.testing.assert_array_equal(act, env.optimal_actions[c])
        # reward of agent 0's expert action above its other actions (agent 1's action fixed)
        x = (obs - learner.norm.obs_mean) / learner.norm.obs_std
        scores = []
        for a in range(env.num_actions):
            acts = jnp.asarray([a, env.optimal_actions[c][1]])
            inp = jnp.concatenate([x, jnp.eye(2), jax.nn.one_hot(acts, env.num_actions)], -1)
            scores.append(float(2 * jax.nn.sigmoid(disc.apply(learner.disc, inp))[0] - 1))
        assert int(np.argmax(scores)) == env.optimal_actions[c][0], scores
    assert result.evaluation["return_mean"] == pytest.approx(float(demos.returns().mean()), abs=1e-4)


@pytest.mark.slow
def test_continuous_trainer_and_load_policy(tmp_path):
    """The trainer on the bandit; its run directory restored as load_policy restores one (the
    probe env is not registered, so the env is passed in, not rebuilt from config.json)."""
    from mafis_jax.algos import common
    from mafis_jax.checkpoint import read_config

    env = ContinuousBandit()
    cfg = _cfg()
    algo, demos, result = _train(env, cfg, tmp_path, updates=2, seeds=2)
    policy = common.load_run_policy(tmp_path, read_config(tmp_path), lambda d, spec: (
        make_magail(magail_config_from_dict(d), env), cfg))
    _, ts = env.reset(jax.random.key(3))
    params = algo.policy_params(jax.tree.map(lambda x: x[0], result.state.learner))
    want = algo.policy_step(params, None, (), ts.obs, None, jnp.asarray(True))[1]
    np.testing.assert_allclose(policy.act(jax.random.key(4), ts.obs), want, atol=1e-6)
    assert policy.info["algo"] == "magail"


@pytest.mark.parametrize("env_cls", [MatrixGame, ContinuousBandit])
def test_bc_warm_start_raises_the_expert_log_likelihood(env_cls):
    """``bc_steps`` > 0: the warm-started actor gives the demonstrations' actions a higher
    log-likelihood (from the actor's own log density, summed over agents) and its mode action
    moves to the expert's; critic, PPO optimizer and discriminator stay as init made them;
    ``bc_steps`` = 0 is the identity."""
    from mafis_jax.experts.mappo import make_mappo_model

    env = env_cls()
    demos, _ = rollout(env, env.expert_step, (), None, jax.random.key(0), 32)
    key = jax.random.key(1)
    algo = make_magail(_cfg(), env)
    cold = algo.init(key, demos)
    warm_cfg = dataclasses.replace(_cfg(), bc_steps=100, bc_batch_size=32, bc_lr=1e-2)
    warm = make_warm_start(warm_cfg, env)(cold, jax.random.key(2), demos)
    jax.tree.map(np.testing.assert_array_equal, (cold.ppo.critic, cold.ppo.opt_state, cold.disc),
                 (warm.ppo.critic, warm.ppo.opt_state, warm.disc))
    obs = demos.obs[:, 0]  # [E, 2, C]: one step per episode
    act = demos.actions[:, 0]
    if env.is_discrete:
        model = make_mappo_model(env, (32,))
        log_prob = lambda actor: jax.vmap(model.log_prob, in_axes=(None, 0, None, None, 0))(
            actor, obs, None, jnp.asarray(env.avail), act)[0]
    else:
        def log_prob(actor):  # the diagonal Gaussian's log density, written out
            x = jnp.concatenate([obs, jnp.broadcast_to(jnp.eye(2), (obs.shape[0], 2, 2))], -1)
            p = actor["params"]
            h = jnp.tanh(x @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"])
            mean = h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]
            std = jnp.exp(p["log_std"])
            return jnp.sum(-0.5 * ((act - mean) / std) ** 2 - jnp.log(std) - 0.5 * np.log(2 * np.pi), -1)
    ll_cold = float(jnp.mean(jnp.sum(log_prob(cold.ppo.actor), -1)))
    ll_warm = float(jnp.mean(jnp.sum(log_prob(warm.ppo.actor), -1)))
    assert ll_warm > ll_cold + 1.0, (ll_cold, ll_warm)
    diag = algo.diagnostics(warm, demos)
    np.testing.assert_allclose(float(diag["expert_log_likelihood"]) * 2, ll_warm, rtol=1e-4, atol=1e-4)
    params = algo.policy_params(warm)
    for e in range(4):
        _, a = algo.policy_step(params, None, (), obs[e], None, jnp.asarray(True))
        if env.is_discrete:
            np.testing.assert_array_equal(a, act[e])
        else:
            np.testing.assert_allclose(a, act[e], atol=0.1)
    off = make_warm_start(_cfg(), env)(cold, jax.random.key(2), demos)
    assert off is cold


def test_the_program_warm_starts_at_update_0_only():
    """make_program: init does not depend on ``bc_steps``; a chunk from update 0 applies the
    warm start, a chunk resumed at update 1 does not (the same result as without it)."""
    env = MatrixGame()
    demos, _ = rollout(env, env.expert_step, (), None, jax.random.key(0), 16)
    key = jax.random.key(3)
    plain, bc = _cfg(), dataclasses.replace(_cfg(), bc_steps=20, bc_batch_size=16, bc_lr=1e-2)
    start = make_program(plain, env).init(key, demos)
    raw = lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x
    same = lambda a, b: jax.tree.map(lambda x, y: np.testing.assert_array_equal(raw(x), raw(y)), a, b)
    same(make_program(bc, env).init(key, demos), start)
    run = lambda cfg, u: make_program(cfg, env).make_chunk(1)(start, key, u, demos)[0].learner.ppo.actor
    same(run(bc, 1), run(plain, 1))
    diff = jax.tree.map(lambda x, y: float(jnp.max(jnp.abs(x - y))), run(bc, 0), run(plain, 0))
    assert max(jax.tree.leaves(diff)) > 1e-3


def test_config_roundtrip_and_errors():
    cfg = _cfg()
    assert magail_config_from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown keys"):
        magail_config_from_dict({**cfg.to_dict(), "alpha": 1.0})
    with pytest.raises(ValueError, match="bc_steps must be >= 0"):
        MagailConfig(bc_steps=-1)
    with pytest.raises(ValueError, match="teacher"):
        MagailConfig(ppo=dataclasses.replace(GENERATOR, teacher="heuristic", kickstart_updates=1))


@pytest.mark.slow
def test_mafis_train_method_magail_cli(tmp_path):
    from envs import make
    from mafis_jax import cli
    from mafis_jax.checkpoint import read_config
    from mafis_jax.data import make_meta, save_demonstrations
    from mafis_jax.data.synthetic import random_demonstrations

    env = make("mpe/simple_spread")
    data = save_demonstrations(tmp_path / "demos.h5", random_demonstrations(env, jax.random.key(0), 4),
                               make_meta(env, source="random"))
    args = ["train", "--method", "magail", "--data", str(data), "--run.updates-per-chunk", "1",
            "--run.eval-every", "0", "--run.final-eval-episodes", "1", "--updates", "2", "--quiet"]
    assert cli.main([*args, "--out", str(tmp_path / "off")]) == 2  # online only
    assert cli.main([*args, "--mode", "online", "--out", str(tmp_path / "a")]) == 0
    assert read_config(tmp_path / "a")["algo"] == "magail"
    assert cli.main(["eval", str(tmp_path / "a"), "--episodes", "1"]) == 0
    assert load_policy(tmp_path / "a").info["algo"] == "magail"
    assert LOADERS["magail"] == "mafis_jax.algos.magail:load_policy"
