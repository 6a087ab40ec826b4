"""Online MAFIS: the compiled loop (envs + replay + updates in one lax.scan) against a
step-by-step Python reference of the same loop with the same keys; terminations vs
truncations in the replay; the expert + replay mixture of the value term; the host loop
(resume, load_policy) and the CLI.

The env is envs.probe.Corridor (2 agents, goal 3, 4 steps): random play both terminates
(goal) and truncates (time limit), and its observation (x / goal, t / T) tells a true
final observation (t > 0) from the observation after an automatic reset (t = 0).
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.probe import Corridor
from mafis_jax import buffers
from mafis_jax.algos.mafis import make_explore_step, make_mafis
from mafis_jax.config import MafisConfig, NetworkConfig, OnlineConfig, RunConfig, SGLDConfig
from mafis_jax.rollout import rollout
from mafis_jax.train import make_online_init, make_online_train_chunk, online_program, run_training
from mafis_jax.types import EnvSpec, EpisodeBatch, TransitionBatch

ONLINE = OnlineConfig(num_envs=2, env_steps_per_update=3, buffer_capacity=3, warmup_steps=5)
NUM_UPDATES = 6


def _setup(continuous: bool, online: OnlineConfig = ONLINE, goal: float = 3.0):
    env = Corridor(continuous=continuous, goal=goal)
    spec = EnvSpec.from_env(env)
    cfg = MafisConfig.paper_defaults(
        discrete=not continuous,
        batch_size=4,
        network=NetworkConfig(gru_hidden=8, critic_hidden=(8, 8), mixer_hidden=(8,), mixer_dropout=0.0),
        sgld=SGLDConfig(num_steps=3, num_samples=4, implementation="xla"),
    )
    algo = make_mafis(cfg, spec)
    demos, _ = rollout(env, env.expert_step, (), None, jax.random.key(7), 8)
    if continuous:
        online = OnlineConfig(**{**online.to_dict(), "buffer_capacity": 8})
    return env, spec, cfg, algo, make_explore_step(cfg, spec), jax.device_put(demos), online


# ---- the step-by-step Python reference ---------------------------------------------------


def _np(tree):
    return jax.tree.map(np.asarray, tree)


def reference_run(env, spec, algo, explore, demos, online, key_init, key_train, num_updates):
    """The online loop written out in Python: per env, per step, a list-based replay ring."""
    E, K = online.num_envs, online.env_steps_per_update
    discrete = spec.is_discrete
    explore = jax.jit(explore)
    update = jax.jit(algo.update)
    step_fn, reset_fn = jax.jit(env.step), jax.jit(env.reset)
    sample_actions = jax.jit(env.sample_actions)

    key_learner, key_env = jax.random.split(key_init)
    learner = algo.init(key_learner, demos)
    envs = [reset_fn(k) for k in jax.random.split(key_env, E)]  # (state, ts)
    carries = [algo.init_carry() for _ in range(E)]
    first = [True] * E
    ring: list = [None] * online.buffer_capacity
    ptr = count = pushed = 0
    episodes_in_progress: list[list[dict]] = [[] for _ in range(E)]
    env_step = 0

    def push(row):
        nonlocal ptr, count, pushed
        pushed += 1
        ring[ptr] = row
        ptr = (ptr + 1) % online.buffer_capacity
        count = min(count + 1, online.buffer_capacity)

    def close_episode(steps):
        T, L = spec.episode_length, len(steps)
        obs = [s["obs"] for s in steps] + [steps[-1]["next_obs"]]
        gs = [s["gs"] for s in steps] + [steps[-1]["next_gs"]]
        av = [s["avail"] for s in steps] + [steps[-1]["next_avail"]]
        pad = T - L
        f = lambda xs: np.stack(xs + [xs[-1]] * pad)
        z = lambda key, fill: np.stack([s[key] for s in steps] + [fill] * pad)
        return dict(
            obs=f(obs), global_state=f(gs), avail_actions=f(av),
            actions=z("action", np.zeros(spec.num_agents, np.int32)),
            rewards=z("reward", np.zeros(spec.num_agents, np.float32)),
            terminated=z("terminated", False), truncated=z("truncated", False),
            mask=np.arange(T) < L,
        )

    for u in range(num_updates):
        key_env_u, key_batch, key_replay, key_update = jax.random.split(jax.random.fold_in(key_train, u), 4)
        for key_t in jax.random.split(key_env_u, K):
            key_policy, key_random, key_step = jax.random.split(key_t, 3)
            kp, kr, ks = (jax.random.split(k, E) for k in (key_policy, key_random, key_step))
            for e in range(E):
                state, ts = envs[e]
                carries[e], act = explore(learner, kp[e], carries[e], ts.obs, ts.global_state,
                                          ts.avail_actions, jnp.asarray(first[e]))
                if env_step < online.warmup_steps:
                    act = sample_actions(kr[e], ts.avail_actions)
                k_step, k_reset = jax.random.split(ks[e])  # as envs.core.AutoReset
                state2, ts2 = step_fn(k_step, state, act)
                done = bool(ts2.terminated) or bool(ts2.truncated)
                if discrete:
                    episodes_in_progress[e].append(dict(
                        obs=np.asarray(ts.obs), gs=np.asarray(ts.global_state), avail=np.asarray(ts.avail_actions),
                        action=np.asarray(act), reward=np.asarray(ts2.reward),
                        next_obs=np.asarray(ts2.obs), next_gs=np.asarray(ts2.global_state),
                        next_avail=np.asarray(ts2.avail_actions),
                        terminated=bool(ts2.terminated), truncated=bool(ts2.truncated),
                    ))
                    if done:
                        push(close_episode(episodes_in_progress[e]))
                        episodes_in_progress[e] = []
                else:
                    push(dict(obs=np.asarray(ts.obs), global_state=np.asarray(ts.global_state),
                              actions=np.asarray(act), rewards=np.asarray(ts2.reward),
                              next_obs=np.asarray(ts2.obs), next_global_state=np.asarray(ts2.global_state),
                              terminated=bool(ts2.terminated), mask=True))
                envs[e] = reset_fn(k_reset) if done else (state2, ts2)
                first[e] = done
            env_step += 1
        batch = algo.sample_batch(key_batch, demos)
        idx = np.asarray(jax.random.randint(key_replay, (batch.mask.shape[0],), 0, max(count, 1)))
        if count == 0:  # an empty buffer's draw is all-zero rows with mask False
            empty = _np(buffers.empty_episode(spec) if discrete else buffers.empty_transition(spec))
            rows = [{k: getattr(empty, k) for k in empty.__dataclass_fields__}] * len(idx)
        else:
            rows = [ring[i] for i in idx]
        if discrete:
            replay = EpisodeBatch(**{k: jnp.asarray(np.stack([r[k] for r in rows]))
                                     for k in ("obs", "global_state", "actions", "avail_actions", "rewards",
                                               "terminated", "mask")})
        else:
            replay = TransitionBatch(**{k: jnp.asarray(np.stack([r[k] for r in rows])) for k in rows[0]})
        learner, _ = update(key_update, learner, batch, replay)
    return learner, ring, count, pushed


@pytest.fixture(scope="module", params=[False, True], ids=["discrete", "continuous"])
def compiled_and_reference(request):
    continuous = request.param
    env, spec, cfg, algo, explore, demos, online = _setup(continuous)
    key_init, key_train = jax.random.split(jax.random.key(3))
    init = jax.jit(make_online_init(algo, env, online))
    half = NUM_UPDATES // 2
    chunk = jax.jit(make_online_train_chunk(algo, explore, env, online, half))
    state = init(key_init, demos)
    state, _ = chunk(state, key_train, 0, demos)
    state, metrics = chunk(state, key_train, half, demos)  # two chunks: the keys don't care
    ref = reference_run(env, spec, algo, explore, demos, online, key_init, key_train, NUM_UPDATES)
    return dict(env=env, spec=spec, state=state, metrics=metrics, ref=ref, online=online, continuous=continuous)


def test_compiled_loop_equals_python_reference(compiled_and_reference):
    c = compiled_and_reference
    state, (learner, ring, count, pushed) = c["state"], c["ref"]
    assert int(state.env_step) == NUM_UPDATES * c["online"].env_steps_per_update
    assert int(state.buffer.count) == count
    assert pushed > count == c["online"].buffer_capacity  # the ring wrapped
    data = _np(state.buffer.data)
    for i in range(count):
        for k, v in ring[i].items():
            np.testing.assert_allclose(np.asarray(getattr(data, k)[i], np.float64), np.asarray(v, np.float64),
                                       rtol=1e-5, atol=1e-6, err_msg=f"buffer row {i} field {k}")
    for a, b in zip(jax.tree.leaves(state.learner.params), jax.tree.leaves(learner.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    assert int(state.learner.step) == NUM_UPDATES


def test_replay_keeps_true_final_obs_and_separates_termination_from_truncation(compiled_and_reference):
    """Random play (warm-up) on Corridor: both endings occur; next obs are never reset obs."""
    c = compiled_and_reference
    online = OnlineConfig(num_envs=4, env_steps_per_update=4, buffer_capacity=64, warmup_steps=10_000)
    goal = 1.5 if c["continuous"] else 3.0  # uniform moves reach 1.5 often enough in 4 steps
    env, spec, _, algo, explore, demos, online = _setup(c["continuous"], online, goal)
    if c["continuous"]:
        online = OnlineConfig(**{**online.to_dict(), "buffer_capacity": 64})
    state = jax.jit(make_online_init(algo, env, online))(jax.random.key(0), demos)
    state, _ = jax.jit(make_online_train_chunk(algo, explore, env, online, 4))(state, jax.random.key(1), 0, demos)
    T = env.episode_length
    d = _np(state.buffer.data)
    n = int(state.buffer.count)
    if c["continuous"]:
        x, t = d.obs[:n, 0, 0], np.rint(d.obs[:n, 0, 1] * T)
        x2, t2 = d.next_obs[:n, 0, 0], np.rint(d.next_obs[:n, 0, 1] * T)
        np.testing.assert_array_equal(t2, t + 1)  # the true next obs, never a reset obs (t = 0)
        np.testing.assert_array_equal(d.terminated[:n], x2 >= 1.0)
        truncated = (t2 == T) & (x2 < 1.0)
        np.testing.assert_allclose(x2, x + d.actions[:n, :, 0].sum(-1) / env.goal, rtol=1e-5, atol=1e-6)
        assert d.terminated[:n].any() and truncated.any() and not (truncated & d.terminated[:n]).any()
    else:
        L = d.mask[:n].sum(-1)
        assert (L >= 1).all() and (L <= T).all()
        xL = d.obs[np.arange(n), L, 0, 0]
        tL = np.rint(d.obs[np.arange(n), L, 0, 1] * T)
        np.testing.assert_array_equal(tL, L)  # the last stored obs is the true final one
        term = d.terminated[:n].any(-1)
        trunc = d.truncated[:n].any(-1)
        np.testing.assert_array_equal(term, xL >= 1.0)
        np.testing.assert_array_equal(trunc, (L == T) & (xL < 1.0))
        assert term.any() and trunc.any() and not (term & trunc).any()
        np.testing.assert_array_equal(d.terminated[np.arange(n), L - 1], term)  # at the last real step


def test_value_term_is_over_the_expert_replay_mixture():
    """Discrete, no dropout: expert term from the expert batch only; the value term is the
    mask-weighted mean over both batches (brute force: two offline updates' terms)."""
    env, spec, cfg, algo, _, demos, _ = _setup(False)
    state = algo.init(jax.random.key(0), demos)
    expert = algo.sample_batch(jax.random.key(1), demos)
    random_demos, _ = rollout(env, lambda p, k, c, o, a, f: (c, env.sample_actions(k, a)), (), None,
                              jax.random.key(2), 8)
    replay = algo.sample_batch(jax.random.key(3), jax.device_put(random_demos))
    update = jax.jit(algo.update)
    _, mix = update(jax.random.key(4), state, expert, replay)
    _, only_e = update(jax.random.key(4), state, expert)
    _, only_r = update(jax.random.key(4), state, replay)
    n_e, n_r = float(expert.mask.sum()), float(replay.mask.sum())
    assert n_e != n_r  # expert episodes are shorter: the weights matter
    np.testing.assert_allclose(mix["expert_term"], only_e["expert_term"], rtol=1e-5)
    want = (only_e["value_term"] * n_e + only_r["value_term"] * n_r) / (n_e + n_r)
    np.testing.assert_allclose(mix["value_term"], want, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(mix["loss"], want - only_e["expert_term"], rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="replay batch"):
        algo.update(jax.random.key(4), state, expert, replay.replace(obs=replay.obs[:, :2]))
    # MafisConfig.chi2 adds c * E_mu[r^2] over the same expert + replay mixture
    reg = make_mafis(dataclasses.replace(cfg, chi2=0.5), spec)
    upd = jax.jit(reg.update)
    _, with_chi2 = upd(jax.random.key(4), state, expert, replay)
    _, chi_e = upd(jax.random.key(4), state, expert)
    _, chi_r = upd(jax.random.key(4), state, replay)
    np.testing.assert_allclose(with_chi2["chi2"], (chi_e["chi2"] * n_e + chi_r["chi2"] * n_r) / (n_e + n_r),
                               rtol=1e-5)
    np.testing.assert_allclose(with_chi2["loss"], mix["loss"] + 0.5 * with_chi2["chi2"], rtol=1e-5, atol=1e-7)
    assert "chi2" not in mix
    # MafisConfig.truncation="terminal": the same update on a batch whose last steps are terminal
    term = make_mafis(dataclasses.replace(cfg, truncation="terminal"), spec)
    # (on the random-play batch: the expert's episodes all end at the goal, a termination)
    _, as_terminal = jax.jit(term.update)(jax.random.key(4), state, replay)
    ended = replay.replace(terminated=replay.terminated | (replay.mask & ~jnp.pad(replay.mask[:, 1:], ((0, 0), (0, 1)))))
    _, by_hand = update(jax.random.key(4), state, ended)
    np.testing.assert_allclose(as_terminal["loss"], by_hand["loss"], rtol=1e-6)
    assert int(ended.terminated.sum()) > int(replay.terminated.sum())  # some random episodes were truncated
    assert float(as_terminal["value_term"]) != float(only_r["value_term"])
    # MafisConfig.value_replay_weight w: (1 - w) x the expert rows' value term + w x the replay rows'
    for w in (0.0, 0.3, 1.0):
        weighted = make_mafis(dataclasses.replace(cfg, value_replay_weight=w), spec)
        _, got = jax.jit(weighted.update)(jax.random.key(4), state, expert, replay)
        want = (1 - w) * only_e["value_term"] + w * only_r["value_term"]
        np.testing.assert_allclose(got["value_term"], want, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got["loss"], want - only_e["expert_term"], rtol=1e-5, atol=1e-7)
        _, offline = jax.jit(weighted.update)(jax.random.key(4), state, expert)  # offline: no effect
        np.testing.assert_allclose(offline["loss"], only_e["loss"], rtol=1e-6)
    with pytest.raises(ValueError, match="value_replay_weight must be in"):
        dataclasses.replace(cfg, value_replay_weight=1.5)
    c_cfg = _setup(True)[2]
    with pytest.raises(ValueError, match="value_replay_weight applies to discrete actions only"):
        make_mafis(dataclasses.replace(c_cfg, value_replay_weight=0.5), EnvSpec.from_env(Corridor(continuous=True)))


def test_host_loop_resumes_online_runs_exactly_and_load_policy_opens_them(tmp_path):
    from mafis_jax.policy import load_policy

    env, spec, cfg, algo, explore, demos, online = _setup(False)
    program = online_program(algo, explore, env, online)
    run = RunConfig(num_updates=4, num_seeds=2, updates_per_chunk=2, eval_every=0, eval_episodes=0,
                    final_eval_episodes=2, max_checkpoints=None)
    config = {"algo": "mafis", "env_id": env.id, "algo_config": cfg.to_dict(), "spec": spec.to_dict(),
              "mode": "online", "online": online.to_dict()}
    full = run_training(run, algo, demos, tmp_path / "a", config=config, quiet=True, program=program)
    half = dict(run.to_dict(), num_updates=2)
    run_training(RunConfig(**half), algo, demos, tmp_path / "b", config=config, quiet=True, program=program)
    resumed = run_training(run, algo, demos, tmp_path / "b", config=config, quiet=True, program=program)
    for a, b in zip(jax.tree.leaves(full.state), jax.tree.leaves(resumed.state), strict=True):
        a, b = np.asarray(jax.random.key_data(a) if jnp.issubdtype(a.dtype, jax.dtypes.prng_key) else a), \
            np.asarray(jax.random.key_data(b) if jnp.issubdtype(b.dtype, jax.dtypes.prng_key) else b)
        np.testing.assert_array_equal(a, b)
    assert int(full.state.buffer.count[0]) > 0
    rec = [json.loads(line) for line in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert rec[-1]["train/env_steps"] == 4 * online.transitions_per_update
    assert rec[-1]["train/env_steps_per_second"] > 0
    policy = load_policy(tmp_path / "a")  # the learner sits where offline runs keep it
    _, ts = env.reset(jax.random.key(0))
    assert policy.act(jax.random.key(1), ts.obs, ts.avail_actions).shape == (2,)
    offline = {k: v for k, v in config.items() if k not in ("mode", "online")}
    with pytest.raises(ValueError, match="mode"):
        run_training(run, algo, demos, tmp_path / "a", config=offline, quiet=True)


def test_run_whose_replay_cannot_fit_is_refused_before_anything_is_written(tmp_path):
    from mafis_jax.hardware import available_memory_bytes
    from mafis_jax.train import RunMemoryError
    from mafis_jax.train.loop import check_memory

    env, spec, cfg, algo, explore, demos, online = _setup(True)
    free = available_memory_bytes()
    assert free is not None and free > 0  # CPU: the host's MemAvailable
    row = buffers.empty_transition(spec)
    row_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(row))
    huge = dataclasses.replace(online, buffer_capacity=int(free // row_bytes) + 1)  # one seed's replay > free
    program = online_program(algo, explore, env, huge)
    run = RunConfig(num_updates=2, num_seeds=2, updates_per_chunk=2, eval_every=0, eval_episodes=0)
    with pytest.raises(RunMemoryError, match=r"largest leaf .*buffer.*--online.buffer-capacity"):
        run_training(run, algo, demos, tmp_path / "run", quiet=True, program=program)
    assert not (tmp_path / "run").exists()
    shape = jax.eval_shape(jax.vmap(program.init, in_axes=(0, None)), jax.random.split(jax.random.key(0), 2), demos)
    total = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shape))
    assert check_memory(shape, 2, None) == total > 2 * free  # no budget known: sized, not refused
    keys = jax.eval_shape(lambda: jax.random.split(jax.random.key(0), 3))  # typed keys are sized too
    assert check_memory({"keys": keys, "x": jax.ShapeDtypeStruct((4,), jnp.float32)}, 1, free) == 3 * 8 + 16


def test_cli_online_refuses_an_offline_only_method(capsys):
    from mafis_jax.train_cli import main

    assert main(["--mode", "online", "--method", "bc"]) == 2
    err = capsys.readouterr().err
    assert "--mode online is for mafis, mifq, adversarial, magail (got --method bc)" in err


def test_online_script_skips_mamujoco_without_data(tmp_path, capsys):
    from experiments import online

    task = "mamujoco/walker2d_2x3"
    empty = tmp_path / "data"
    empty.mkdir()
    assert online.main(["--tasks", task, "--data-dir", str(empty), "--results-dir", str(tmp_path),
                        "--runs-dir", str(tmp_path / "runs"), "--checkpoints-dir", str(tmp_path / "ck"),
                        "--quiet"]) == 0
    assert f"skipped: no {empty / 'mamujoco_walker2d_2x3.h5'}" in capsys.readouterr().out
    assert json.loads((tmp_path / "table1_online.json").read_text())["rows"] == []
    assert "walker2d_2x3 | skipped" in (tmp_path / "table1_online.md").read_text()
    # a results directory of its own keeps its seed-0 runs beside it, not in the committed ones
    from mafis_jax.experiment import CHECKPOINTS_DIR, RESULTS_DIR, checkpoints_dir_for

    assert checkpoints_dir_for(tmp_path) == tmp_path / "checkpoints"
    assert checkpoints_dir_for(RESULTS_DIR) == CHECKPOINTS_DIR == online.REPO / "experiments" / "checkpoints"


def test_checkpoint_keeps_zero_size_leaves(tmp_path):
    """An online run's env state holds zero-size MJX arrays (``act`` without activations),
    which orbax refuses to save; the checkpoint stores a placeholder and restores the shape."""
    from mafis_jax import checkpoint as ckpt

    tree = {"act": jnp.zeros((5, 20, 0), jnp.float32), "qpos": jnp.arange(6.0).reshape(2, 3),
            "key": jax.random.key(3)}
    ckpt.save_checkpoint(tmp_path, 0, tree)
    back = ckpt.restore_checkpoint(tmp_path, jax.eval_shape(lambda: tree))
    assert back["act"].shape == (5, 20, 0) and back["act"].dtype == jnp.float32
    np.testing.assert_array_equal(back["qpos"], tree["qpos"])
    np.testing.assert_array_equal(jax.random.key_data(back["key"]), jax.random.key_data(tree["key"]))


def test_online_script_reuses_the_offline_table_row(tmp_path):
    """Offline MAFIS at equal updates comes from table1's row and run when they match (no
    second training), and not when the data, the budget or the run's step differ."""
    from experiments import online
    from mafis_jax import checkpoint as ckpt
    from mafis_jax.plotting import learning_curve

    task, source = "mamujoco/ant_2x4", {"kind": "expert", "sha1": "abc"}
    same = dict(updates=7, seeds=2, profile="quick", final_episodes=10, source=source)
    run_dir = tmp_path / "t1" / "mamujoco_ant_2x4" / "mafis_offline"
    ckpt.save_checkpoint(run_dir, 7, {"w": jnp.ones(2)})
    with open(run_dir / "metrics.jsonl", "w") as f:
        for seed, r in enumerate((10.0, 30.0)):
            f.write(json.dumps({"step": 5, "seed": seed, "eval/return": r}) + "\n")
    row = {"task": task, "method": "mafis", "mode": "offline", "episodes": 10, "updates": 7, "seeds": 2,
           "profile": "quick", "data": source, "return_mean": 20.0, "return_std": 10.0,
           "per_seed_return": [10.0, 30.0]}
    rows = online.offline_rows_to_reuse([row], run_dir, task, **same)
    assert rows == [row]
    steps, values = learning_curve(run_dir)
    np.testing.assert_array_equal(steps, [5])
    np.testing.assert_array_equal(values, [[10.0, 30.0]])
    # other data, another budget, or a run that stands elsewhere: trained anew (None)
    assert online.offline_rows_to_reuse([row], run_dir, task, **{**same, "source": {**source, "sha1": "new"}}) is None
    assert online.offline_rows_to_reuse([row], run_dir, task, **{**same, "updates": 8}) is None
    assert online.offline_rows_to_reuse([row], tmp_path / "elsewhere", task, **same) is None
