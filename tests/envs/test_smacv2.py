"""The SMACv2 stand-in: registry and shapes, determinism, masks and observations against a
loop-by-loop numpy transcription of SMACv2's rules, reward scale on a scripted win, team
draws (copying, 10_vs_11's extra enemy, reflected starts, agent order), truncation, one
trace per step, and PettingZoo's ``parallel_api_test``.

One env (terran_5_vs_5) is compiled once per module; the generator tests compile only the
draw. SMACv2 itself needs StarCraft II, so the oracles here transcribe its rules. There is no
step-for-step comparison with JaxMARL's SMAX: this simulator is not built on it and differs
from it on purpose (unit figures, shields, reward, chasing, enemy targeting), so the two are
never meant to agree step for step.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.smacv2 import TASKS
from envs.smacv2.env import NUM_NON_ATTACK
from envs.smacv2.generator import sample_episode, type_probabilities
from envs.smacv2.heuristics import heuristic_actions, heuristic_step_fn
from envs.smacv2.units import RACES, TYPES, UNIT, sc2_sort_rank
from mafis_jax.evaluate import summarize
from mafis_jax.rollout import rollout as rollout_episodes

MARINE, MARAUDER = TYPES.index("marine"), TYPES.index("marauder")


@pytest.fixture(scope="module")
def env():
    return envs.make("smacv2/terran_5_vs_5")


@pytest.fixture(scope="module")
def fns(env):
    step = chex.assert_max_traces(env.step, n=1)
    return jax.jit(env.reset), jax.jit(step), jax.jit(env.reset_to)


@pytest.fixture(scope="module")
def rollout(env, fns):
    """40 steps of uniformly random allies from key 0: [(state, ts, actions)]."""
    reset, step, _ = fns
    key = jax.random.key(0)
    state, ts = reset(key)
    out = []
    for t in range(40):
        k_act, k_step = jax.random.split(jax.random.fold_in(key, t))
        a = env.sample_actions(k_act, ts.avail_actions)
        out.append((state, ts, a))
        state, ts = step(k_step, state, a)
        if ts.done:
            state, ts = reset(jax.random.fold_in(key, 1000 + t))
    return out


def test_six_tasks_registered_with_smacv2_sizes():
    assert set(TASKS) <= set(envs.registered()) and len(TASKS) == 6
    for env_id, (race, n, m) in TASKS.items():
        env = envs.make(env_id)
        s = int(race == "protoss")
        assert env.num_agents == n and env.num_actions == 6 + m
        # SMACv2's get_obs_size / get_state_size with obs_own_pos, 3 type bits, no last action
        assert env.obs_size == 4 + m * (8 + s) + (n - 1) * (8 + s) + 6 + s
        assert env.state_size == n * (7 + s) + m * (6 + s)
        state, ts = jax.eval_shape(env.reset, jax.random.key(0))
        assert ts.obs.shape == (n, env.obs_size) and ts.global_state.shape == (env.state_size,)
        assert ts.avail_actions.shape == (n, 6 + m) and ts.reward.shape == (n,)
        assert state.pos.shape == (n + m, 2)
    assert envs.make("smacv2/terran_5_vs_5").obs_size == 82  # 4 + 5*8 + 4*8 + 6
    with pytest.raises(ValueError, match="race"):
        envs.make("smacv2/terran_5_vs_5", race="human")


def test_deterministic_under_a_key(env, fns):
    reset, step, _ = fns
    s1, t1 = reset(jax.random.key(3))
    s2, t2 = reset(jax.random.key(3))
    s3, _ = reset(jax.random.key(4))
    chex.assert_trees_all_equal((s1, t1), (s2, t2))
    assert not np.array_equal(np.asarray(s1.pos), np.asarray(s3.pos))
    a = env.sample_actions(jax.random.key(5), t1.avail_actions)
    chex.assert_trees_all_equal(step(jax.random.key(6), s1, a), step(jax.random.key(7), s2, a))


def _oracle(env, state):
    """SMACv2's avail actions, obs and state for our state, unit by unit in Python."""
    n, m, s = env.n, env.m, int(env.race.has_shields)
    pos, hp, sh = (
        np.asarray(state.pos, np.float64),
        np.asarray(state.health),
        np.asarray(state.shield),
    )
    types, alive = np.asarray(state.types), np.asarray(state.health) > 0
    bits = env.race.bits

    def unit(first, d, sight, i, j):
        f = [first, d / sight, (pos[j, 0] - pos[i, 0]) / sight, (pos[j, 1] - pos[i, 1]) / sight]
        f += [hp[j] / UNIT.health[types[j]]] + ([sh[j] / UNIT.shield[types[j]]] if s else [])
        f += [0.0] * 3
        f[5 + s + bits[types[j]]] = 1.0
        return f

    avail = np.zeros((n, 6 + m), bool)
    obs = np.zeros((n, env.obs_size), np.float32)
    for i in range(n):
        if not alive[i]:
            avail[i, 0] = True
            continue
        avail[i, 1] = True
        x, y = pos[i]
        for k, (dx, dy) in enumerate([(0, 1), (0, -1), (1, 0), (-1, 0)]):
            px, py = int(x + dx), int(y + dy)  # int() truncates toward zero, as in can_move
            avail[i, 2 + k] = 0 <= px < 32 and 0 <= py < 32
        shoot, sight = max(UNIT.shoot_range[types[i]], 2.0), UNIT.sight[types[i]]
        o = list(avail[i, 2:6].astype(float))
        for j in range(n, n + m):
            d = np.hypot(*(pos[j] - pos[i]))
            avail[i, 6 + j - n] = alive[j] and d <= shoot
            o += (
                unit(avail[i, 6 + j - n], d, sight, i, j)
                if alive[j] and d < sight
                else [0.0] * (8 + s)
            )
        for j in range(n):
            if j == i:
                continue
            d = np.hypot(*(pos[j] - pos[i]))
            o += unit(1.0, d, sight, i, j) if alive[j] and d < sight else [0.0] * (8 + s)
        own = [hp[i] / UNIT.health[types[i]]] + ([sh[i] / UNIT.shield[types[i]]] if s else [])
        own += [x / 32, y / 32, 0.0, 0.0, 0.0]
        own[3 + s + bits[types[i]]] = 1.0
        obs[i] = o + own
    return avail, obs


def test_masks_and_observations_match_smacv2_rules(env, rollout):
    saw_dead = saw_attack = 0
    for state, ts, _ in rollout:
        avail, obs = _oracle(env, state)
        np.testing.assert_array_equal(np.asarray(ts.avail_actions), avail)
        np.testing.assert_allclose(np.asarray(ts.obs), obs, atol=1e-5)
        dead = np.asarray(state.health[: env.n]) <= 0
        assert np.all(avail[dead, 0]) and not np.any(avail[dead, 1:])  # dead: only no-op
        assert not np.any(avail[~dead, 0])
        saw_dead += dead.sum()
        saw_attack += avail[:, NUM_NON_ATTACK:].sum()
    assert saw_dead > 0 and saw_attack > 0  # the rollout exercised both cases


def test_protoss_observations_with_shields():
    """Shield fractions follow health fractions in SMACv2's layout."""
    env = envs.make("smacv2/protoss_5_vs_5")
    stalker, zealot = TYPES.index("stalker"), TYPES.index("zealot")
    types = np.array([stalker, stalker, zealot, zealot, zealot])
    ally_pos = np.array([[4.0, 4.0], [5.0, 9.0], [9.0, 6.0], [12.0, 3.0], [14.0, 8.0]])
    enemy_pos = ally_pos[::-1] + np.array(
        [[3.0, 1.0], [5.0, -2.0], [7.0, 0.5], [9.0, 0.0], [12.0, 1.0]]
    )
    state = env.initial_state(types, types[::-1], ally_pos, enemy_pos)
    frac = jnp.linspace(0.2, 1.0, 10)
    state = state.replace(shield=state.shield * frac, health=state.health * frac[::-1])
    state = state.replace(health=state.health.at[2].set(0.0).at[7].set(0.0))
    ts = jax.jit(env.observe)(state)
    avail, obs = _oracle(env, state)
    np.testing.assert_array_equal(np.asarray(ts.avail_actions), avail)
    np.testing.assert_allclose(np.asarray(ts.obs), obs, atol=1e-5)
    assert not np.asarray(ts.obs)[2].any()


def test_global_state_layout(env, rollout):
    state, ts, _ = rollout[-1]
    g = np.asarray(ts.global_state)
    allies, enemies = g[: 5 * 7].reshape(5, 7), g[5 * 7 :].reshape(5, 6)
    pos, hp, types = np.asarray(state.pos), np.asarray(state.health), np.asarray(state.types)
    for i in range(10):
        row = allies[i] if i < 5 else enemies[i - 5]
        if hp[i] <= 0:
            assert not row.any()
            continue
        assert row[0] == pytest.approx(hp[i] / UNIT.health[types[i]])
        xy = row[2:4] if i < 5 else row[1:3]
        np.testing.assert_allclose(xy, (pos[i] - 16) / 32, atol=1e-6)
        assert row[-3 + RACES["terran"].bits[types[i]]] == 1 and row[-3:].sum() == 1


def test_scripted_win_scores_twenty(env, fns):
    """Five marauders against five marines: the focus-fire script wins, the scaled return is
    20 (all enemy health + 10 per kill + 200, over max_reward)."""
    _, step, reset_to = fns
    state, ts = _lines(reset_to)
    assert float(state.max_reward) == 10 * 5 + 200 + 5 * 45
    act = jax.jit(heuristic_actions(env, "focus"))
    total, rewards = 0.0, []
    for _ in range(env.episode_length):
        state, ts = step(jax.random.key(0), state, act(ts.obs, ts.avail_actions))
        rewards.append(float(ts.reward[0]))
        np.testing.assert_array_equal(np.asarray(ts.reward), ts.reward[0])  # one team reward
        if ts.done:
            break
    total = sum(rewards)
    assert bool(ts.terminated) and bool(ts.info["won"]) and not bool(ts.truncated)
    assert bool(env.battle_won(ts.global_state)) and not bool(env.battle_won(_lines(reset_to)[1].global_state))
    assert min(rewards) >= 0
    assert total == pytest.approx(20.0, abs=1e-3)


def test_time_limit_is_truncation(env, fns):
    reset, step, _ = fns
    state, ts = reset(jax.random.key(1))
    stop = jnp.ones((env.n,), jnp.int32)
    state, ts = step(jax.random.key(0), state.replace(step=jnp.int32(env.episode_length - 2)), stop)
    assert not bool(ts.done)
    state, ts = step(jax.random.key(0), state, stop)
    assert bool(ts.truncated) and not bool(ts.terminated)


def _lines(reset_to):
    """Five marauders at x = 10 against five marines at x = 24 (out of range)."""
    ally_pos = np.array([[10.0, 14.0 + i] for i in range(5)], np.float32)
    enemy_pos = np.array([[24.0, 12.0 + 2 * i] for i in range(5)], np.float32)
    return reset_to(
        jnp.full((5,), MARAUDER),
        jnp.full((5,), MARINE),
        jnp.asarray(ally_pos),
        jnp.asarray(enemy_pos),
    )


def test_invalid_actions_are_flagged_and_stop(env, fns):
    _, step, reset_to = fns
    state, ts = _lines(reset_to)
    attack_far = jnp.full((env.n,), NUM_NON_ATTACK, jnp.int32)
    assert not np.any(np.asarray(ts.avail_actions)[:, NUM_NON_ATTACK])
    s1, t1 = step(jax.random.key(0), state, attack_far)
    s2, t2 = step(jax.random.key(0), state, jnp.ones((env.n,), jnp.int32))
    assert np.all(np.asarray(t1.info["invalid_actions"])) and not np.any(
        np.asarray(t2.info["invalid_actions"])
    )
    np.testing.assert_array_equal(np.asarray(s1.pos[: env.n]), np.asarray(s2.pos[: env.n]))


def test_step_traced_once(env, fns, rollout):
    _, step, _ = fns
    for state, _, a in rollout[:3]:
        step(jax.random.key(0), state, a)  # assert_max_traces(n=1) raises on a retrace


@pytest.mark.parametrize("race,n,m", [("terran", 5, 5), ("zerg", 10, 11)])
def test_teams_positions_and_order(race, n, m):
    num = 2000
    draw = jax.jit(jax.vmap(lambda k: sample_episode(k, RACES[race], n, m, 32.0, 32.0)))
    ep = jax.tree.map(np.asarray, draw(jax.random.split(jax.random.key(0), num)))
    allowed = RACES[race].types
    assert np.isin(ep.ally_types, allowed).all() and np.isin(ep.enemy_types, allowed).all()
    rank = sc2_sort_rank()
    for e in range(200):
        # enemies copy the team (the allies are re-ordered, so compare as multisets)
        np.testing.assert_array_equal(np.sort(ep.enemy_types[e, :n]), np.sort(ep.ally_types[e]))
        # the first n enemies stand at the allies' positions reflected in x = 16
        refl = np.stack([32 - ep.ally_pos[e, :, 0], ep.ally_pos[e, :, 1]], -1)
        np.testing.assert_allclose(
            refl[np.lexsort(refl.T)],
            ep.enemy_pos[e, :n][np.lexsort(ep.enemy_pos[e, :n].T)],
            atol=1e-5,
        )
        # agent order: by SC2 type id rank, then x
        key = rank[ep.ally_types[e]] * 100 + ep.ally_pos[e, :, 0]
        assert np.all(np.diff(key) > 0)
    assert ep.ally_pos[..., 0].min() >= 0 and ep.ally_pos[..., 0].max() <= 15
    assert ep.enemy_pos[..., 0].min() >= 16 and ep.enemy_pos[..., 0].max() <= 32
    # each type drawn with probability 0.5 (4 sigma on num * n draws)
    p = type_probabilities(RACES[race])
    freq = np.bincount(ep.ally_types.ravel(), minlength=6) / ep.ally_types.size
    assert np.all(np.abs(freq - p) < 4 * np.sqrt(0.25 / ep.ally_types.size))
    if m > n:
        # the extra enemy is drawn from the race's weights (SMAX's is always a marine)
        extra = ep.enemy_types[:, n:].ravel()
        freq = np.bincount(extra, minlength=6) / extra.size
        assert np.all(np.abs(freq - p) < 4 * np.sqrt(0.25 / extra.size)), freq
        assert not np.any(extra == MARINE)


def test_pettingzoo_parallel_api(env):
    from pettingzoo.test import parallel_api_test

    from envs.pettingzoo import to_parallel_env

    parallel_api_test(to_parallel_env(env, seed=0), num_cycles=60)


def test_evaluation_reports_wins(env):
    """``EpisodeStats.wins`` (from ``ts.info["won"]``) agrees with the final global state: an
    episode is won when it terminated with every enemy dead. The focus-fire script wins some
    battles and loses others, so both outcomes are checked."""
    demos, stats = rollout_episodes(env, heuristic_step_fn(env), (), (), jax.random.key(3), 24)
    demos = demos.to_numpy()
    last = demos.global_state[np.arange(24), np.asarray(stats.lengths)]
    won = np.asarray(env.battle_won(last)) & demos.terminated.any(axis=1)
    np.testing.assert_array_equal(np.asarray(stats.wins), won)
    assert 0 < won.sum() < 24
    assert summarize(stats)["win_rate"] == pytest.approx(won.mean())
