"""The authors' online loops on reduced shapes: updates per vectorised step, warm-up before
the first update, the replay that holds only the last iteration's episodes, absorbing rows.

The env is envs.probe.Corridor (2 agents, 4 steps).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from envs.probe import Corridor
from mafis_jax import buffers
from mafis_jax.algos.mafis import make_explore_step, make_mafis
from mafis_jax.config import (
    AUTHORS_CONTINUOUS_WARMUP,
    MafisConfig,
    NetworkConfig,
    OnlineConfig,
    SGLDConfig,
    apply_online_protocol,
    apply_protocol,
)
from mafis_jax.rollout import rollout
from mafis_jax.train import make_online_init, make_online_train_chunk
from mafis_jax.types import EnvSpec, TransitionBatch


def _algo(env, discrete: bool):
    spec = EnvSpec.from_env(env)
    cfg = MafisConfig.paper_defaults(
        discrete=discrete, batch_size=4,
        network=NetworkConfig(gru_hidden=8, critic_hidden=(8, 8), mixer_hidden=(8,), mixer_dropout=0.0),
        sgld=SGLDConfig(num_steps=2, num_samples=2, implementation="xla"),
    )
    cfg = apply_protocol(cfg, "authors", discrete=discrete)
    demos, _ = rollout(env, env.expert_step, (), None, jax.random.key(7), 8)
    return make_mafis(cfg, spec), make_explore_step(cfg, spec), jax.device_put(demos)


def _run(env, algo, explore, demos, online, num_updates):
    init = jax.jit(make_online_init(algo, env, online))
    state = init(jax.random.key(0), demos)
    chunk = jax.jit(make_online_train_chunk(algo, explore, env, online, num_updates))
    state, metrics = chunk(state, jax.random.key(1), 0, demos)
    return state, metrics


def test_authors_online_configs():
    c = apply_online_protocol(OnlineConfig(), "authors", discrete=False, episode_length=1000)
    assert (c.num_envs, c.env_steps_per_update, c.updates_per_iteration) == (20, 50, 250)
    assert c.updates_per_iteration / c.env_steps_per_update == 5  # updates per vectorised step
    assert c.transitions_per_update == 4  # 0.25 updates per transition
    assert c.warmup_steps * c.num_envs == AUTHORS_CONTINUOUS_WARMUP and c.warmup_before_updates
    assert (c.buffer_capacity, c.absorbing_rows) == (1_000_000, 10)
    assert apply_online_protocol(OnlineConfig(), "authors", discrete=False, episode_length=1000,
                                 warmup_transitions=41).warmup_steps == 3
    d = apply_online_protocol(OnlineConfig(), "authors", discrete=True, episode_length=25)
    assert (d.num_envs, d.env_steps_per_update, d.buffer_capacity, d.updates_per_iteration) == (16, 25, 16, 5)
    assert d.same_batch and d.warmup_steps == 0
    assert apply_online_protocol(c, "mafisjax", discrete=False, episode_length=1) is c


def test_gold_miner_takes_two_authors_updates_per_batch():
    """runalgo.sh runs Gold Miner with epoch=2 and MPE/SMACv2 with epoch=5."""
    from mafis_jax.config import MafisConfig, protocol_configs
    from mafis_jax.presets import load_preset

    for env_id, epoch in (("goldminer/easy", 2), ("smacv2/terran_5_vs_5", 5), ("mpe/simple_spread", 5)):
        preset = load_preset(env_id)
        assert preset.authors_epoch == epoch
        _, o = protocol_configs(MafisConfig(), preset.online, "authors", discrete=True, episode_length=100,
                                online_mode=True, authors_epoch=preset.authors_epoch)
        assert o.updates_per_iteration == epoch and o.num_envs == 16


def test_absorbing_transitions_rows():
    M, n = 3, 2
    rows = TransitionBatch(
        obs=jnp.ones((M, n, 2)), global_state=jnp.ones((M, 2)), actions=jnp.ones((M, n, 1)),
        rewards=jnp.ones((M, n)), next_obs=jnp.full((M, n, 2), 2.0), next_global_state=jnp.full((M, 2), 2.0),
        terminated=jnp.array([False, True, False]), mask=jnp.ones((M,), bool),
    )
    out, valid = buffers.absorbing_transitions(rows, 2)
    np.testing.assert_array_equal(valid, [True, True, True, False, False, True, True, False, False])
    np.testing.assert_array_equal(out.next_obs[1], 0.0)
    np.testing.assert_array_equal(out.next_global_state[1], 0.0)
    np.testing.assert_array_equal(np.asarray(out.next_obs)[[0, 2]], 2.0)
    for f in ("obs", "actions", "next_obs", "rewards"):
        np.testing.assert_array_equal(getattr(out, f)[3:], 0.0)
    assert out.mask[3:].all() and not out.terminated[3:].any()
    buf = buffers.add(buffers.init_buffer(jax.tree.map(lambda x: x[0], rows), 10), out, valid)
    assert int(buf.count) == 5


def test_sample_without_replacement():
    row = {"x": jnp.zeros(()), "mask": jnp.zeros((), bool)}
    buf = buffers.init_buffer(row, 6)
    buf = buffers.add(buf, {"x": jnp.arange(6.0), "mask": jnp.ones((6,), bool)})
    got = buffers.sample(buf, jax.random.key(0), 6, replace=False)
    assert sorted(np.asarray(got["x"]).tolist()) == list(range(6)) and got["mask"].all()
    part = buffers.add(buffers.init_buffer(row, 6), {"x": jnp.arange(4.0), "mask": jnp.ones((4,), bool)})
    got = buffers.sample(part, jax.random.key(1), 5, replace=False)
    assert int(got["mask"].sum()) == 4  # the fifth draw is an unwritten row, masked
    assert sorted(np.asarray(got["x"])[np.asarray(got["mask"])].tolist()) == [0, 1, 2, 3]


def test_first_distinct_is_sequential_draws_with_repeats_skipped():
    rng = np.random.default_rng(0)
    for _ in range(20):
        draws = rng.integers(0, rng.integers(3, 40), size=int(rng.integers(5, 60)))
        brute = list(dict.fromkeys(draws.tolist()))  # first occurrences, in draw order
        k = int(rng.integers(1, len(brute) + 1))
        got, num = buffers.first_distinct(jnp.asarray(draws), k)
        assert got.tolist() == brute[:k] and int(num) == len(brute)


def test_sample_without_replacement_past_the_window_is_uniform_over_subsets():
    """40 written rows of a 400-row buffer, 2 drawn (past the 16-row window: the iid path):
    distinct written rows, every one of the 780 pairs about equally often."""
    row = {"x": jnp.zeros((), jnp.int32), "mask": jnp.zeros((), bool)}
    count, k, n = 40, 2, 40000
    buf = buffers.add(buffers.init_buffer(row, 400), {"x": jnp.arange(count), "mask": jnp.ones((count,), bool)})
    assert count > buffers.WINDOW_FACTOR * k
    got = jax.vmap(lambda key: buffers.sample(buf, key, k, replace=False))(jax.random.split(jax.random.key(0), n))
    x = np.asarray(got["x"])
    assert got["mask"].all() and (x[:, 0] != x[:, 1]).all() and x.max() < count
    pairs = np.bincount(np.sort(x, 1) @ np.array([count, 1]), minlength=count * count)
    cells = pairs[np.triu_indices(count, 1)[0] * count + np.triu_indices(count, 1)[1]]
    assert cells.sum() == n
    expected = n / cells.size
    chi2, df = float(((cells - expected) ** 2 / expected).sum()), cells.size - 1
    assert abs(chi2 - df) < 5 * np.sqrt(2 * df), (chi2, df)
    big = buffers.add(buffers.init_buffer(row, 20000), {"x": jnp.arange(5000), "mask": jnp.ones((5000,), bool)})
    for i in range(3):
        x = np.asarray(buffers.sample(big, jax.random.key(i), 500, replace=False)["x"])
        assert len(set(x.tolist())) == 500 and x.max() < 5000


def test_authors_continuous_loop_shapes():
    """Warm-up before update 0, G updates per K vectorised steps, absorbing rows at terminations."""
    env = Corridor(continuous=True, goal=1.05)
    algo, _, demos = _algo(env, discrete=False)

    def explore(state, key, carry, obs, global_state, avail, first):  # push right: a termination per step
        return carry, jnp.ones((2, 1), jnp.float32)

    online = OnlineConfig(num_envs=2, env_steps_per_update=3, updates_per_iteration=4, warmup_steps=5,
                          warmup_before_updates=True, absorbing_rows=2, buffer_capacity=512,
                          replay_without_replacement=True)
    state, metrics = _run(env, algo, explore, demos, online, 8)
    assert int(state.env_step) == 5 + 2 * 3  # the warm-up once, iterations at updates 0 and 4
    assert float(metrics["env_steps"]) == 2 * 11
    b = jax.tree.map(np.asarray, state.buffer.data)
    count = int(state.buffer.count)
    real = ~((b.obs == 0).all((-1, -2)) & (b.actions == 0).all((-1, -2)) & (b.next_obs == 0).all((-1, -2)))
    real, term = real[:count], b.terminated[:count]
    n_term = int(term.sum())
    assert n_term >= 2 * 5  # every policy step after the first from a reset state reaches the goal
    assert int(real.sum()) == 2 * 11  # one real row per env step
    assert count == 2 * 11 + 2 * n_term  # plus two absorbing rows per termination
    np.testing.assert_array_equal(b.next_obs[:count][term], 0.0)  # s' = 0 at a termination
    assert b.mask[:count].all()


def _scan_paths(jaxpr, length, path=()):
    """The primitive names enclosing every scan of ``length`` steps in ``jaxpr``."""
    found = []
    for eqn in jaxpr.eqns:
        here = path + (eqn.primitive.name,)
        if eqn.primitive.name == "scan" and eqn.params["length"] == length:
            found.append(path)
        for sub in jax.core.jaxprs_in_params(eqn.params):
            found += _scan_paths(sub, length, here)
    return found


def test_authors_warm_up_is_one_branch_under_vmap():
    """Vmapped over seeds, the warm-up stays a branch taken before update 0, never a select
    that would step the whole warm-up at every update."""
    env = Corridor(continuous=True, goal=1.05)
    algo, explore, demos = _algo(env, discrete=False)
    online = OnlineConfig(num_envs=2, env_steps_per_update=3, updates_per_iteration=4, warmup_steps=7,
                          warmup_before_updates=True, buffer_capacity=64)
    init = jax.vmap(make_online_init(algo, env, online), in_axes=(0, None))
    state = init(jax.random.split(jax.random.key(0), 2), demos)
    chunk = jax.vmap(make_online_train_chunk(algo, explore, env, online, 8), in_axes=(0, 0, None, None))
    jaxpr = jax.make_jaxpr(chunk)(state, jax.random.split(jax.random.key(1), 2), 0, demos).jaxpr
    paths = _scan_paths(jaxpr, online.warmup_steps)
    assert paths and all(p[-1] == "cond" and "scan" not in p for p in paths), paths
    state, _ = jax.jit(chunk)(state, jax.random.split(jax.random.key(1), 2), 0, demos)
    np.testing.assert_array_equal(state.env_step, [7 + 2 * 3] * 2)


def test_authors_discrete_loop_replay_and_shared_batch():
    """One iteration = one episode length of steps; the replay keeps only the last iteration's
    episodes; the G updates of an iteration see one expert batch (recorded draws)."""
    env = Corridor(continuous=False, goal=3.0)
    algo, explore, demos = _algo(env, discrete=True)
    seen = []
    orig = algo.sample_batch

    def spy(key, data):
        batch = orig(key, data)
        jax.debug.callback(lambda a: seen.append(np.asarray(a)), batch.actions)
        return batch

    algo = dataclasses.replace(algo, sample_batch=spy)
    online = dataclasses.replace(
        apply_online_protocol(OnlineConfig(), "authors", discrete=True, episode_length=env.episode_length),
        num_envs=4, buffer_capacity=4, updates_per_iteration=3,
    )
    state, metrics = _run(env, algo, explore, demos, online, 6)
    jax.effects_barrier()
    assert int(state.env_step) == 2 * env.episode_length  # two iterations of one episode length
    assert int(state.buffer.count) == 4  # only the newest episodes
    assert float(metrics["replay_valid"]) == 1.0
    assert len(seen) == 6
    assert all(np.array_equal(seen[0], seen[i]) for i in (1, 2)) and np.array_equal(seen[3], seen[5])
    assert not np.array_equal(seen[0], seen[3])
