"""The trainer: compiled chunks, the pure whole run, the host loop, resume, the NaN stop.

The algorithm here is a real one with a closed-form answer: least-squares regression of
the expert's one-hot actions on the observations, by full-batch gradient descent. After
k steps from W_0, W_k = W* + (I - lr H)^k (W_0 - W*) exactly (H = 2 X^T X / N), so the
trainer's output is checked against numpy, not against itself. MAFIS end to end runs in
tests/test_cli.py.
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from mafis_jax import checkpoint as ckpt
from mafis_jax.config import MafisConfig, RunConfig
from mafis_jax.logging import read_metrics
from mafis_jax.rollout import rollout
from mafis_jax.train import (
    ConfigMismatchError,
    NonFiniteLossError,
    data_fingerprint,
    make_train,
    run_training,
    seed_keys,
    split_root,
)


@struct.dataclass
class LSQState:
    params: jax.Array  # f32[o, A]
    step: jax.Array  # i32[]


@dataclass(frozen=True)
class LeastSquares:
    """Full-batch gradient descent on mean_{steps, agents} ||obs W - onehot(a)||^2."""

    num_actions: int
    lr: float

    def init(self, key, demos):
        obs_size = demos.obs.shape[-1]
        return LSQState(
            params=0.1 * jax.random.normal(key, (obs_size, self.num_actions)),
            step=jnp.zeros((), jnp.int32),
        )

    def sample_batch(self, key, demos):
        # every episode, in a random order: the gradient is the full-batch one
        order = jax.random.permutation(key, demos.obs.shape[0])
        return jax.tree.map(lambda x: x[order], (demos.obs[:, :-1], demos.actions, demos.mask))

    def _loss(self, w, batch):
        obs, actions, mask = batch
        target = jax.nn.one_hot(actions, self.num_actions)
        err = jnp.sum((obs @ w - target) ** 2, axis=-1)  # [E, T, n]
        weight = jnp.broadcast_to(mask[..., None], err.shape)
        return jnp.sum(err * weight) / jnp.sum(weight)

    def update(self, key, state, batch):
        loss, grad = jax.value_and_grad(self._loss)(state.params, batch)
        state = state.replace(params=state.params - self.lr * grad, step=state.step + 1)
        return state, {"loss": loss, "grad_norm": jnp.linalg.norm(grad)}

    def init_carry(self):
        return ()

    def policy_step(self, params, key, carry, obs, avail, first):
        scores = obs @ params
        if avail is not None:
            scores = jnp.where(avail, scores, -jnp.inf)
        return carry, jnp.argmax(scores, axis=-1).astype(jnp.int32)

    def diagnostics(self, state, demos):
        _, actions = jax.vmap(
            jax.vmap(lambda o: self.policy_step(state.params, None, (), o, None, True))
        )(demos.obs[:, :-1])
        agree = (actions == demos.actions) * demos.mask[..., None]
        return {"action_agreement": agree.sum() / (demos.mask.sum() * actions.shape[-1])}


def _gd_oracle(demos, w0, lr, num_steps):
    """Closed-form W after num_steps of full-batch gradient descent (float64 numpy)."""
    x = np.asarray(demos.obs[:, :-1], np.float64)
    m = np.asarray(demos.mask)
    y = np.eye(5)[np.asarray(demos.actions)]
    rows = np.broadcast_to(m[..., None], x.shape[:-1]).reshape(-1)
    x, y = x.reshape(-1, x.shape[-1])[rows], y.reshape(-1, 5)[rows]
    w = np.asarray(w0, np.float64)
    n = x.shape[0]
    for _ in range(num_steps):
        w = w - lr * (2.0 / n) * x.T @ (x @ w - y)
    return w


ALGO = LeastSquares(num_actions=5, lr=0.05)
CONFIG = {"algo": "lsq", "env_id": "mpe/simple_spread", "algo_config": {"lr": 0.05}}


def _run_cfg(**kw):
    base = dict(
        num_updates=40,
        updates_per_chunk=20,
        num_seeds=2,
        eval_every=0,
        eval_episodes=0,
        final_eval_episodes=4,
        max_checkpoints=None,
    )
    base.update(kw)
    return RunConfig(**base)


def test_pure_train_matches_closed_form_gradient_descent(spread_demos):
    run_cfg = _run_cfg(num_updates=50, updates_per_chunk=20)  # chunks 20, 20, 10
    train = jax.jit(jax.vmap(make_train(run_cfg, ALGO, jax.device_put(spread_demos))))
    keys = seed_keys(run_cfg)
    state, metrics = train(keys)
    assert metrics["loss"].shape == (2, 3)
    assert np.all(np.diff(np.asarray(metrics["loss"]), axis=1) < 0)  # GD on a convex loss
    np.testing.assert_array_equal(state.step, [50, 50])
    for s in range(2):
        w0 = ALGO.init(split_root(keys[s]).init, spread_demos).params
        expected = _gd_oracle(spread_demos, w0, ALGO.lr, 50)
        np.testing.assert_allclose(state.params[s], expected, rtol=1e-4, atol=1e-5)
    # two seeds start from different initializations
    assert not np.allclose(state.params[0], state.params[1])


def test_host_loop_matches_pure_train_and_logs(tmp_path, spread_demos):
    run_cfg = _run_cfg()
    result = run_training(run_cfg, ALGO, spread_demos, tmp_path, config=CONFIG, quiet=True)
    pure, _ = jax.jit(jax.vmap(make_train(run_cfg, ALGO, jax.device_put(spread_demos))))(
        seed_keys(run_cfg)
    )
    np.testing.assert_allclose(result.state.params, pure.params, rtol=1e-6, atol=1e-7)
    assert result.num_updates == 40
    assert ckpt.all_steps(tmp_path) == [0, 20, 40]
    config = ckpt.read_config(tmp_path)
    assert config["algo"] == "lsq" and config["run"]["num_seeds"] == 2
    records = read_metrics(tmp_path)
    assert [(r["step"], r["seed"]) for r in records] == [(20, 0), (20, 1), (40, 0), (40, 1)]
    for key in (
        "train/loss",
        "train/grad_norm",
        "train/updates_per_second",
        "diag/action_agreement",
    ):
        assert all(np.isfinite(r[key]) for r in records), key
    assert records[2]["train/loss"] < records[0]["train/loss"]
    assert list((tmp_path / "tb").iterdir())  # TensorBoard events per seed
    # restoring one seed for a policy loader
    single = jax.eval_shape(lambda: ALGO.init(jax.random.key(0), spread_demos))
    seed1 = ckpt.restore_params_for_policy(tmp_path, single, seed=1)
    np.testing.assert_array_equal(seed1.params, result.state.params[1])


def test_resume_is_exact(tmp_path, spread_demos):
    run_cfg = _run_cfg()
    full = run_training(run_cfg, ALGO, spread_demos, tmp_path / "full", config=CONFIG, quiet=True)
    half_cfg = _run_cfg(num_updates=20)
    run_training(half_cfg, ALGO, spread_demos, tmp_path / "split", config=CONFIG, quiet=True)
    assert ckpt.latest_step(tmp_path / "split") == 20
    resumed = run_training(run_cfg, ALGO, spread_demos, tmp_path / "split", config=CONFIG, quiet=True)
    np.testing.assert_array_equal(np.asarray(resumed.state.params), np.asarray(full.state.params))
    assert ckpt.read_config(tmp_path / "split")["run"]["num_updates"] == 40
    # a finished run resumed again does nothing and keeps its parameters
    again = run_training(run_cfg, ALGO, spread_demos, tmp_path / "split", config=CONFIG, quiet=True)
    np.testing.assert_array_equal(np.asarray(again.state.params), np.asarray(full.state.params))
    # the chunk size does not change the result either (keys come from the update index)
    other = run_training(
        _run_cfg(updates_per_chunk=10), ALGO, spread_demos, tmp_path / "c10", config=CONFIG, quiet=True
    )
    np.testing.assert_allclose(other.state.params, full.state.params, rtol=1e-6, atol=1e-7)


def test_resume_refuses_a_different_run(tmp_path, spread_demos):
    run_training(_run_cfg(num_updates=20), ALGO, spread_demos, tmp_path, config=CONFIG, quiet=True)
    with pytest.raises(ConfigMismatchError, match="algo_config"):
        run_training(
            _run_cfg(),
            ALGO,
            spread_demos,
            tmp_path,
            config={**CONFIG, "algo_config": {"lr": 1}},
            quiet=True,
        )
    with pytest.raises(ConfigMismatchError, match="run.num_seeds"):
        run_training(_run_cfg(num_seeds=3), ALGO, spread_demos, tmp_path, config=CONFIG, quiet=True)
    # the same shapes and config, other demonstrations (a re-collected file at the same path)
    other = spread_demos.replace(rewards=spread_demos.rewards + 1.0)
    with pytest.raises(ConfigMismatchError, match="data_fingerprint"):
        run_training(_run_cfg(), ALGO, other, tmp_path, config=CONFIG, quiet=True)
    assert ckpt.latest_step(tmp_path) == 20  # nothing saved is touched


def test_runs_saved_before_a_config_field_existed_resume_at_its_default(tmp_path, spread_demos):
    # a MAFIS record whose algo_config predates MafisConfig.chi2 and .truncation
    saved = MafisConfig(lr=0.1).to_dict()
    del saved["chi2"], saved["truncation"]
    old = {**CONFIG, "algo": "mafis", "algo_config": saved}
    run_training(_run_cfg(num_updates=20), ALGO, spread_demos, tmp_path, config=old, quiet=True)
    on_disk = ckpt.read_config(tmp_path)
    on_disk["algo_config"] = saved  # as such a run wrote it
    ckpt.write_config(tmp_path, on_disk)
    with pytest.raises(ConfigMismatchError, match="algo_config"):
        run_training(_run_cfg(), ALGO, spread_demos, tmp_path, quiet=True,
                     config={**old, "algo_config": MafisConfig(lr=0.1, chi2=0.5).to_dict()})
    assert "chi2" not in ckpt.read_config(tmp_path)["algo_config"]  # a refusal writes nothing
    now = {**old, "algo_config": MafisConfig(lr=0.1, chi2=0.0, truncation="bootstrap").to_dict()}
    assert run_training(_run_cfg(), ALGO, spread_demos, tmp_path, config=now, quiet=True).num_updates == 40


def test_data_fingerprint_follows_contents_only(spread_demos):
    fp = data_fingerprint(spread_demos)
    assert fp == data_fingerprint(jax.tree.map(np.asarray, spread_demos))  # host or device arrays
    assert fp != data_fingerprint(spread_demos.replace(rewards=jnp.asarray(spread_demos.rewards).at[0, 0, 0].add(1)))


def test_non_finite_loss_stops_and_keeps_last_good_checkpoint(tmp_path, spread_demos):
    # a learning rate far above 2 / lambda_max(H): gradient descent diverges to inf, then NaN
    diverging = LeastSquares(num_actions=5, lr=50.0)
    run_cfg = _run_cfg(num_updates=400, updates_per_chunk=4, num_seeds=1)
    with pytest.raises(NonFiniteLossError, match="non-finite loss") as err:
        run_training(run_cfg, diverging, spread_demos, tmp_path, config=CONFIG, quiet=True)
    last_good = ckpt.latest_step(tmp_path)
    assert f"last good checkpoint is update {last_good}" in str(err.value)
    assert 0 < last_good < 400
    target = jax.eval_shape(jax.vmap(diverging.init, in_axes=(0, None)), seed_keys(run_cfg), spread_demos)
    state = ckpt.restore_checkpoint(tmp_path, target)
    assert np.all(np.isfinite(state.params)) and int(state.step[0]) == last_good
    assert read_metrics(tmp_path)[-1]["train/loss"] is None  # the bad chunk is logged as null


def test_periodic_and_final_evaluation(tmp_path, spread_env, spread_demos):
    run_cfg = _run_cfg(num_updates=40, eval_every=20, eval_episodes=3, final_eval_episodes=5)
    result = run_training(run_cfg, ALGO, spread_demos, tmp_path, config=CONFIG, env=spread_env, quiet=True)
    records = read_metrics(tmp_path)
    assert all("eval/return" in r and "eval/return_24" in r for r in records)
    ev = result.evaluation
    assert ev["num_seeds"] == 2 and ev["episodes_per_seed"] == 5 and ev["step"] == 40
    assert (tmp_path / "eval.json").is_file()
    # the final evaluation is the rollout of each seed's params with its eval key
    keys = jax.vmap(split_root)(seed_keys(run_cfg))
    for s in range(2):
        _, stats = rollout(
            spread_env,
            ALGO.policy_step,
            ALGO.init_carry,
            result.state.params[s],
            jax.random.fold_in(keys.eval[s], 40),
            5,
            record=False,
        )
        np.testing.assert_allclose(
            ev["per_seed"]["return_mean"][s], np.mean(stats.returns), rtol=1e-5
        )
    assert -80 < ev["return_mean"] < 0 and ev["return_24_mean"] >= ev["return_mean"]


def test_final_evaluation_reuses_the_last_periodic_one_at_equal_episodes(
    tmp_path, spread_env, spread_demos, monkeypatch
):
    """With as many final as periodic episodes, one evaluator is built, and the final
    evaluation is the periodic one at the last update (the same keys give the same stats)."""
    from mafis_jax.train import loop

    built = []
    real = loop.make_seed_evaluator

    def counting(*args, **kwargs):
        built.append(args[-1])
        return real(*args, **kwargs)

    monkeypatch.setattr(loop, "make_seed_evaluator", counting)
    run_cfg = _run_cfg(num_updates=40, eval_every=20, eval_episodes=4, final_eval_episodes=4)
    result = run_training(run_cfg, ALGO, spread_demos, tmp_path, config=CONFIG, env=spread_env, quiet=True)
    assert built == [4]
    at_end = sorted((r for r in read_metrics(tmp_path) if r["step"] == 40), key=lambda r: r["seed"])
    np.testing.assert_allclose(
        result.evaluation["per_seed"]["return_mean"], [r["eval/return"] for r in at_end], rtol=1e-6
    )
    keys = jax.vmap(split_root)(seed_keys(run_cfg))
    _, stats = rollout(spread_env, ALGO.policy_step, ALGO.init_carry, result.state.params[1],
                       jax.random.fold_in(keys.eval[1], 40), 4, record=False)
    np.testing.assert_allclose(result.evaluation["per_seed"]["return_mean"][1], np.mean(stats.returns), rtol=1e-5)


def test_time_limit_stops_at_a_chunk_and_resumes_exactly(tmp_path, spread_demos):
    run_cfg = _run_cfg(num_updates=60)
    first = run_training(
        run_cfg, ALGO, spread_demos, tmp_path / "a", config=CONFIG, quiet=True, time_limit_s=0.0
    )
    assert not first.finished and first.num_updates == 20 and first.evaluation is None
    assert ckpt.latest_step(tmp_path / "a") == 20
    while not (
        result := run_training(
            run_cfg, ALGO, spread_demos, tmp_path / "a", config=CONFIG, quiet=True, time_limit_s=0.0
        )
    ).finished:
        pass
    assert result.num_updates == 60
    full = run_training(run_cfg, ALGO, spread_demos, tmp_path / "b", config=CONFIG, quiet=True)
    np.testing.assert_array_equal(np.asarray(result.state.params), np.asarray(full.state.params))
