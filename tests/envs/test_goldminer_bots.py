"""The three Gold Miner bots on hand-made maps, the DeepMind bot's path search against a
brute-force enumeration of shortest paths, and BlackPanther's layered searches against a
cell-by-cell scan. (Decision-by-decision agreement with the authors'
own bots is in test_goldminer_parity.py, which needs their checkout.)"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.goldminer import game as G
from envs.goldminer.blackpanther import (
    blackpanther_action,
    craft_plan,
    find_gold_search,
    player_target,
)
from envs.goldminer.deepmind import count_turns, deepmind_decision, least_damage_paths
from envs.goldminer.greedy import greedy_action

LEFT, RIGHT, UP, DOWN, REST, CRAFT = 0, 1, 2, 3, 4, 5


def make(gold, pos, energy=50, cells=(), step=0):
    initial = np.zeros((G.HEIGHT, G.WIDTH), np.int32)
    amounts = np.zeros_like(initial)
    for (x, y), code in dict(cells).items():
        initial[y, x] = code
    for (x, y), g in gold.items():
        initial[y, x], amounts[y, x] = 1, g
    game = G.game_from_layout(initial, amounts, pos, energy)
    return game.replace(step=jnp.int32(step))


@pytest.fixture(scope="module")
def bots():
    return dict(
        greedy=jax.jit(greedy_action),
        deepmind=jax.jit(deepmind_decision),
        blackpanther=jax.jit(blackpanther_action),
    )


def test_least_damage_paths_brute_force():
    rng = np.random.default_rng(0)
    dmg = rng.integers(1, 5, size=(G.HEIGHT, G.WIDTH)).astype(np.int32)
    f, parent, md = jax.jit(least_damage_paths)(jnp.asarray(dmg), 3, 2)
    f, parent = np.asarray(f), np.asarray(parent)
    for tx, ty in [(7, 6), (0, 0), (3, 8), (9, 2), (4, 3)]:
        dx, dy = tx - 3, ty - 2
        steps = [(int(np.sign(dx)), 0)] * abs(dx) + [(0, int(np.sign(dy)))] * abs(dy)
        best = None
        for order in set(itertools.permutations(steps)):  # every shortest (monotone) path
            x, y, cost = 3, 2, 0
            for sx, sy in order:
                x, y = x + sx, y + sy
                cost += dmg[y, x]
            best = cost if best is None else min(best, cost)
        assert f[ty, tx] == best
        # Following the parents back is a monotone path of that damage.
        x, y, cost = tx, ty, 0
        while (x, y) != (3, 2):
            cost += dmg[y, x]
            d = parent[y, x]
            x, y = x + int(G.DX[d]), y + int(G.DY[d])
        assert cost == best


def test_count_turns_rules():
    # Energy 10 along damages [4, 4, 4, 3]: 10-4=6, 6-4=2, then 2 <= 4 with 11 damage left:
    # 12 + 2 > 11 so +12 without a turn (the C++'s else branch) -> 14-4=10, 10-3.
    path = jnp.asarray([[4, 4, 4, 3] + [0] * 24, [3] * 20 + [0] * 8], jnp.int32)
    cnt = count_turns(jnp.int32(10), path, jnp.asarray([4, 20]))
    # Second: 20 steps of 3 from 10 energy, by the C++ loop spelled out.
    e, c = 10, 20
    p = [3] * 20
    for i, d in enumerate(p):
        s = sum(p[i:])
        if e <= d:
            if 29 + e <= s:
                c, e = c + 3, 50
            elif 12 + e <= s:
                c, e = c + 2, e + 29
            else:
                e += 12
        e -= d
    np.testing.assert_array_equal(cnt, [4, c])


def _scan(view, x0, y0, energy, step_left, find_gold):
    """BlackPanther's layered search (bots.py 145-257) spelled out cell by cell: layers in
    order, sources in row-major order, a label replaced only by fewer steps or as many and
    more energy. Returns (steps, energy, first action) as the jitted search does, or, for
    ``player_target`` (find_gold False), (steps to the target + 1, flat target) or (-1, -1)."""
    gains = [0, 12, 28, 50, 100]
    h, w = view.shape
    step = np.where(view <= -50, -3, 10000)
    step[y0, x0] = 0
    en = np.zeros_like(step)
    en[y0, x0] = energy
    first = np.full_like(step, 5)
    target, target_gold = (-1, -1), -10000
    for stp in range(step_left + 1):
        if not find_gold and target_gold > 0:
            return stp, target[1] * w + target[0]
        for y, x in itertools.product(range(h), range(w)):
            if step[y, x] != stp:
                continue
            if not find_gold and view[y, x] > max(target_gold, 0):
                target, target_gold = (x, y), view[y, x]
            for d in range(4):
                nx, ny = x + int(G.DX[d]), y + int(G.DY[d])
                if not (0 <= nx < w and 0 <= ny < h) or step[ny, nx] < 0:
                    continue
                v = view[ny, nx]
                need, lost = (
                    (4, 4) if v > 0 else (1, 1) if v == 0 else (20, 13) if v == -1 else (-v, -v)
                )
                e = en[y, x]
                rests = 0
                if find_gold and e <= need:  # count_free_time(e, 50, 0, need)
                    rests = 3 if e < 8 else 2 if e < 26 else 0
                while e + gains[rests] <= need:
                    rests += 1
                n_step, n_en = stp + 1 + rests, e - lost + gains[rests]
                if n_step < step[ny, nx] or (n_step == step[ny, nx] and n_en > en[ny, nx]):
                    step[ny, nx], en[ny, nx] = n_step, n_en
                    first[ny, nx] = d if (x, y) == (x0, y0) else first[y, x]
    if not find_gold:
        return -1, -1
    return step, en, first


def test_blackpanther_searches_match_a_cell_by_cell_scan():
    rng = np.random.default_rng(3)
    codes = np.array([0, 0, 0, -1, -1, -10, -5, -20, -40, -100, 50, 300, 1250])
    fg, pt = jax.jit(find_gold_search), jax.jit(player_target)
    for trial in range(12):
        view = rng.choice(codes, size=(G.HEIGHT, G.WIDTH)).astype(np.int32)
        x, y = int(rng.integers(G.WIDTH)), int(rng.integers(G.HEIGHT))
        energy = int(rng.choice([1, 3, 7, 15, 30, 50]))
        step_left = int(rng.choice([3, 20, 100]))
        args = (jnp.asarray(view), jnp.int32(x), jnp.int32(y), jnp.int32(energy), step_left)
        want = _scan(view, x, y, energy, step_left, find_gold=True)
        for name, got, ref in zip(
            ("steps", "energy", "first action"), fg(*args), want, strict=True
        ):
            np.testing.assert_array_equal(np.asarray(got), ref, err_msg=f"trial {trial}: {name}")
        got_pt = tuple(int(v) for v in pt(*args))
        assert got_pt == _scan(view, x, y, energy, step_left, find_gold=False), trial


def test_craft_plan_matches_the_recursion():
    def craft(gold, energy, step_left):  # bots.py 348-370, for multiples of 50
        units = gold // 50
        step = min(units, step_left)
        if step * 4 < energy:
            return step * 50, energy - step * 4, step
        step = energy // 4
        units -= step
        energy -= step * 4
        step_left -= step
        ft = 1 if step_left <= 4 else 2 if step_left <= 9 else 3
        ng, ne, ns = craft(units * 50, min(energy + [0, 12, 28, 50][ft], 50), step_left - ft)
        return step * 50 + ng, ne, step + ns

    cases = [
        (50, 50, 100),
        (1250, 50, 100),
        (1250, 3, 100),
        (600, 20, 12),
        (1000, 9, 6),
        (800, 40, 3),
    ]
    g, e, s = (jnp.asarray(v, jnp.int32) for v in zip(*cases, strict=True))
    got = np.stack([np.asarray(x) for x in jax.jit(craft_plan)(g, e, s)], 1)
    np.testing.assert_array_equal(got, [craft(*c) for c in cases])


def test_greedy_crafts_on_gold_and_walks_monotonically(bots):
    key = jax.random.key(0)
    g = make({(5, 5): 300, (9, 1): 500, (20, 8): 50}, [(0, 0), (0, 0), (5, 5), (12, 7)], energy=30)
    a, target = bots["greedy"](key, g, jnp.int32(2), jnp.int32(-1))
    assert int(a) == CRAFT and int(target) in (5 * 21 + 5, 1 * 21 + 9)
    # Player 3 at (12, 7) with target (9, 1) kept: moves left or up, or rests (energy < 38).
    seen = set()
    for k in jax.random.split(key, 40):
        a, target = bots["greedy"](k, g, jnp.int32(3), jnp.int32(1 * 21 + 9))
        seen.add(int(a))
        assert int(target) == 1 * 21 + 9
    assert seen == {LEFT, UP, REST}


def test_greedy_retargets_when_its_gold_is_low(bots):
    g = make({(5, 5): 50, (6, 5): 500, (20, 8): 500}, [(0, 0), (0, 0), (0, 0), (4, 5)])
    targets = {
        int(bots["greedy"](k, g, jnp.int32(3), jnp.int32(5 * 21 + 5))[1])
        for k in jax.random.split(jax.random.key(1), 30)
    }
    assert targets == {5 * 21 + 5, 5 * 21 + 6}  # the two nearest, 50 included


def test_deepmind_decisions_on_hand_made_maps(bots):
    dm = bots["deepmind"]
    zero = jnp.int32(0)
    # Off gold: walks toward the better value per distance (the near 500, not the far 1000).
    g = make({(8, 4): 500, (20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (5, 4)])
    assert int(dm(g, jnp.int32(3), zero)[0]) == RIGHT
    # On gold with energy > 5 and a share >= 50: craft.
    g = make({(5, 4): 500, (20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (5, 4)], energy=30)
    assert int(dm(g, jnp.int32(3), zero)[0]) == CRAFT
    # On gold with energy 5: rest, planning 2 more rests when no danger is near.
    g = make({(5, 4): 500, (20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (5, 4)], energy=5)
    a, free = dm(g, jnp.int32(3), zero)
    assert int(a) == REST and int(free) == 2
    # A pending planned rest is played first and counted down.
    a, free = dm(g.replace(energy=jnp.full((4,), 40, jnp.int32)), jnp.int32(3), jnp.int32(2))
    assert int(a) == REST and int(free) == 1
    # No gold within T = 99 - step: rest.
    g = make({(20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (0, 0)], step=80)
    assert int(dm(g, jnp.int32(3), zero)[0]) == REST


def test_blackpanther_decisions_on_hand_made_maps(bots):
    bp = bots["blackpanther"]
    z = jnp.int32(0)
    g = make({(5, 4): 500, (20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (5, 4)], energy=40, step=3)
    assert int(bp(g, jnp.int32(3), jnp.int32(40), z)[0]) == CRAFT
    g = make({(9, 4): 500, (20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (5, 4)], energy=40, step=3)
    assert int(bp(g, jnp.int32(3), jnp.int32(40), z)[0]) == RIGHT
    # Energy 3 next to a gold that costs 4 to enter: it rests.
    g = make({(6, 4): 500, (20, 8): 1000}, [(0, 0), (0, 0), (0, 0), (5, 4)], energy=3, step=3)
    a, energy, free = bp(g, jnp.int32(3), jnp.int32(3), z)
    assert int(a) == REST and int(energy) == 3 and int(free) == 0
    # Its rest count rises while its energy does.
    _, _, free = bp(
        g.replace(energy=jnp.full((4,), 15, jnp.int32)), jnp.int32(3), jnp.int32(3), jnp.int32(1)
    )
    assert int(free) == 2
