"""The BlackPanther bot (``BlackPantherBot`` in LAMDA-RL/MAFIS
``mafis_discrete/src/miner/bots.py`` 21-536, commit 8dcb069) as a jitted policy.

The authors call ``find_gold`` with ``mod=0`` (``next_action``, 401), so its recursive
look-ahead and the other players' targets inside it are off; what remains:

* Its view (``get_state``, 39-130): gold amounts, land 0, forest -1, traps always -10 (a
  cleared trap is not noticed), swamps -5 escalated to -20 / -40 / -100 whenever a player's
  position changed onto them since its last decision. That is exactly when the game
  escalates them (an entry is a change of position), so the swamp values here are the
  game's current swamp costs. Its rest count is inferred: 0 unless its energy rose since
  its last decision, then the previous count + 1 (113-116). ``stepLeft`` is 100 at its first
  decision and one less at each later one (= 100 - steps played).
* A layered search from its cell (``find_gold``, 208-257): layers 0 .. stepLeft, cells with
  view <= -50 blocked (its own cell excepted), move costs (needed / lost) gold 4/4, land 1/1,
  forest 20/13, traps and swamps their view; rests inserted before a move by
  ``count_free_time`` (455-479) with gains 0 / 12 / 28 / 50 / 100; a cell keeps the fewest
  steps, then the most energy, then the first writer in the row-major scan. Here each layer
  relaxes all cells at once with that order of preference, which is the same result.
* The target (283-336): among golds reached in fewer than stepLeft steps, the first
  maximum of ``gold_craft / (steps to reach + steps to craft)`` from the ``craft``
  simulation (348-370), compared by cross-multiplication as the original does; its action
  is the first move of the path (craft when on the target; rest when nothing qualifies).
* Rest override (404-453): the others' targets (``player_target``, 145-206, with energy
  ``max(stepLeft // 2, 1)``) lower the energy it wants to keep when they converge on its
  own gold; ``count_free_time`` > 0 turns the action into a rest.

It ignores the learners' mask, so it can run out of energy (status 2).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.goldminer import game as G

__all__ = ["blackpanther_action", "view_map", "find_gold_search", "player_target", "craft_plan"]

_INC = np.array([0, 12, 28, 50, 100], np.int32)
_UNREACHED = 10000
_BLOCKED = -3
_OPPOSITE = (1, 0, 3, 2)
# Candidates for a cell, in the row-major order of their source cell: the source of a move
# down is above (index - 21), of a move right to the left (-1), left (+1), up (+21).
_SOURCE_ORDER = (3, 1, 0, 2)

# The search keeps one i32 key per cell, ordered as the search prefers its labels: steps
# (bits 16-22; 127 = not reached), then more energy (bits 6-15 hold 767 - energy, so energies
# -256 .. 767 fit), then the candidate's rank (bits 3-5: 0 for the cell's label so far, 1-4
# for the sources in ``_SOURCE_ORDER``), then the first action (bits 0-2). The best of a
# cell's candidates is then one ``minimum``; the rank is cleared once the layer is done.
_ST_SHIFT, _EN_SHIFT, _RANK_SHIFT = 16, 6, 3
_EN_MAX, _EN_MASK = 767, 1023
_NOT_REACHED = 127
_EMPTY_KEY = _NOT_REACHED << _ST_SHIFT
_RANK_CLEAR = ~(7 << _RANK_SHIFT)


def view_map(state: G.GameState) -> jax.Array:
    """i32[9, 21]: the bot's view of the map (see the module docstring)."""
    v = jnp.zeros((G.HEIGHT, G.WIDTH), jnp.int32)
    v = jnp.where(state.initial == G.FOREST, -1, v)
    v = jnp.where(state.initial == G.TRAP, -10, v)
    v = jnp.where(state.initial == G.SWAMP, -state.cost, v)
    return jnp.where(state.cell > 0, state.cell, v)


def _needs(view: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(energy needed, energy lost) to enter each cell (bots.py 238-248)."""
    need = jnp.select([view > 0, view == 0, view == -1], [4, 1, 20], -view)
    lost = jnp.select([view > 0, view == 0, view == -1], [4, 1, 13], -view)
    return need, lost


def _gain(rests):
    """Energy gained by ``rests`` (0..4) rests in a row: ``_INC[rests]`` without a gather."""
    out = jnp.zeros_like(rests)
    for r in range(1, 5):
        out = jnp.where(rests == r, int(_INC[r]), out)
    return out


def _first_rest(energy, need):
    """Smallest r in 0..4 with energy + gain[r] > need (the ``while`` loops' exit)."""
    return jnp.minimum(sum((energy + int(g) <= need).astype(jnp.int32) for g in _INC), 4)


def _rest_find_gold(energy, need):
    """``count_free_time(energy, 50, 0, need)`` (bots.py 455-479)."""
    r0 = jnp.where(energy < 8, 3, jnp.where(energy < 26, 2, 0))
    return jnp.where(energy > need, 0, jnp.maximum(r0, _first_rest(energy, need)))


def _layered_search(view, x, y, energy, step_left, rest_rule, stop_at_gold):
    """The layered search of ``find_gold`` / ``player_target`` on packed keys.

    Layer ``stp`` relaxes every cell from the cells whose steps equal ``stp`` (those are
    final by then: a source of layer ``s`` only writes steps > ``s``). A candidate replaces a
    cell's label only if it has fewer steps, or as many and more energy; on a full tie the
    label so far wins, then the earlier source of the row-major scan.

    Returns:
        (layers run i32[], steps i32[9, 21], energy i32[9, 21], first action i32[9, 21],
        gold found bool[]): with ``stop_at_gold`` the loop ends after the first layer that
        holds gold.
    """
    ys, xs = jnp.meshgrid(jnp.arange(G.HEIGHT), jnp.arange(G.WIDTH), indexing="ij")
    start = (xs == x) & (ys == y)
    open_ = (view > -50) | start
    need, lost = _needs(view)
    source_is_start = [G.neighbour(start, _OPPOSITE[d], False) for d in _SOURCE_ORDER]
    start_key = (_EN_MAX - energy) << _EN_SHIFT | 5
    key = jnp.where(start, start_key, _EMPTY_KEY).astype(jnp.int32)

    def relax(stp, key):
        best = key
        for rank, d in enumerate(_SOURCE_ORDER, start=1):
            src = G.neighbour(key, _OPPOSITE[d], _EMPTY_KEY)
            src_en = _EN_MAX - ((src >> _EN_SHIFT) & _EN_MASK)
            rests = rest_rule(src_en, need)
            n_en = src_en - lost + _gain(rests)
            n_fa = jnp.where(source_is_start[rank - 1], d, src & 7)
            cand = (
                (stp + 1 + rests) << _ST_SHIFT
                | (_EN_MAX - n_en) << _EN_SHIFT
                | rank << _RANK_SHIFT
                | n_fa
            )
            best = jnp.minimum(best, jnp.where((src >> _ST_SHIFT) == stp, cand, _EMPTY_KEY))
        # Blocked cells keep the empty key, so they never count as reached or pending.
        return jnp.where(open_, best & _RANK_CLEAR, key)

    def cond(c):
        stp, key, found = c
        st = key >> _ST_SHIFT
        pending = jnp.any((st >= stp) & (st < _NOT_REACHED))
        return (stp <= step_left) & pending & ~found

    def body(c):
        stp, key, _ = c
        found = jnp.any(((key >> _ST_SHIFT) == stp) & (view > 0)) if stop_at_gold else False
        return stp + 1, relax(stp, key), jnp.asarray(found)

    stp, key, found = jax.lax.while_loop(cond, body, (jnp.int32(0), key, jnp.asarray(False)))
    st = key >> _ST_SHIFT
    reached = st != _NOT_REACHED
    steps = jnp.where(reached, st, jnp.where(open_, _UNREACHED, _BLOCKED))
    en = jnp.where(reached, _EN_MAX - ((key >> _EN_SHIFT) & _EN_MASK), 0)
    fa = jnp.where(reached, key & 7, 5)
    return stp, steps, en, fa, found


def find_gold_search(view, x, y, energy, step_left):
    """``find_gold``'s layered search: (steps i32[9, 21], energy i32[9, 21], first action
    i32[9, 21]); 10000 = not reached, -3 = blocked; first action 5 at the start cell."""
    _, st, en, fa, _ = _layered_search(view, x, y, energy, step_left, _rest_find_gold, False)
    return st, en, fa


def player_target(view, x, y, energy, step_left):
    """``player_target`` (bots.py 145-206): (steps i32[] to its target + 1, or -1;
    target flat cell i32[]). The richest gold of the first layer holding gold."""
    stp, st, _, _, found = _layered_search(view, x, y, energy, step_left, _first_rest, True)
    # Found in layer s = stp - 1 (whose cells the later relaxation leaves as they were);
    # returned as s + 1 only if the loop reaches layer s + 1.
    layer_gold = ((st == stp - 1) & (view > 0)).reshape(-1)
    target = jnp.argmax(jnp.where(layer_gold, view.reshape(-1), -1)).astype(jnp.int32)
    ok = found & (stp <= step_left)
    return jnp.where(ok, stp, -1), jnp.where(ok, target, -1)


def craft_plan(gold, energy, step_left):
    """``craft`` (bots.py 348-370) unrolled, elementwise on i32[K] arrays:
    (gold crafted, energy left, craft steps; rest turns are not counted, as there)."""

    def cond(c):
        return ~jnp.all(c[-1])

    def body(c):
        gold, e, left, acc_g, acc_s, out_g, out_e, out_s, done = c
        lanc = gold % 50
        units = gold // 50 + (lanc > 0)
        lanc = jnp.where(lanc > 0, lanc, 50)
        s = jnp.minimum(units, left)
        ret = ~done & (s * 4 < e)
        out_g = jnp.where(ret, acc_g + s * 50 + 50 - lanc, out_g)
        out_e = jnp.where(ret, e - s * 4, out_e)
        out_s = jnp.where(ret, acc_s + s, out_s)
        s2 = e // 4
        units2 = units - s2
        e2 = e - s2 * 4
        left2 = left - s2
        ft = jnp.where(left2 <= 4, 1, jnp.where(left2 <= 9, 2, 3))
        go = ~done & ~ret
        acc_g = jnp.where(go, acc_g + s2 * 50 + 50 - lanc, acc_g)
        acc_s = jnp.where(go, acc_s + s2, acc_s)
        gold = jnp.where(go, units2 * 50 + 50 - lanc, gold)
        e = jnp.where(go, jnp.minimum(e2 + _gain(ft), 50), e)
        left = jnp.where(go, left2 - ft, left)
        return gold, e, left, acc_g, acc_s, out_g, out_e, out_s, done | ret

    z = jnp.zeros_like(gold)
    init = (gold, energy, step_left + z, z, z, z, z, z, jnp.zeros(gold.shape, bool))
    out = jax.lax.while_loop(cond, body, init)
    return out[5], out[6], out[7]


def _count_free_time(energy, max_e, free_count, need):
    """``count_free_time`` (bots.py 455-479) for one decision."""
    old = jnp.select([free_count == 1, free_count == 2, free_count == 3], [12, 28, 50], 0)
    e = energy - old
    max_e = jnp.maximum(jnp.minimum(max_e, 50), need)
    res = jnp.where(e < max_e - 42, 3, jnp.where(e < max_e - 24, 2, 0))
    res = jnp.maximum(res, _first_rest(e + old, need))
    return jnp.where((free_count == 0) & (e > need), 0, res - free_count)


def blackpanther_action(state: G.GameState, player, prev_energy, prev_free):
    """One decision of the BlackPanther bot.

    Args:
        state: the game before the step.
        player: i32[] its player index.
        prev_energy, prev_free: i32[] its energy and inferred rest count at its last decision
            (ignored at step 0).

    Returns:
        (action i32[], energy i32[], rest count i32[]) — the last two are its new memory.
    """
    view = view_map(state)
    step_left = G.MAX_STEPS - state.step
    x, y = state.pos[player, 0], state.pos[player, 1]
    energy = state.energy[player]
    free = jnp.where(state.step == 0, 0, jnp.where(prev_energy >= energy, 0, prev_free + 1))

    st, en, fa = find_gold_search(view, x, y, energy, step_left)
    cells = G.gold_cells(state.initial)
    cells0 = jnp.maximum(cells, 0)
    flat_view = view.reshape(-1)
    g_amt = flat_view[cells0]
    g_st = st.reshape(-1)[cells0]
    ok = (cells >= 0) & (g_amt > 0) & (g_st < step_left)
    gc, _, sc = craft_plan(jnp.where(ok, g_amt, 50), en.reshape(-1)[cells0], step_left - g_st)
    total = g_st + sc

    def choose(carry, xs):
        tgt, tg, ts = carry
        k, ok_k, gc_k, total_k = xs
        up = ok_k & (tg * total_k < gc_k * ts)
        return (jnp.where(up, k, tgt), jnp.where(up, gc_k, tg), jnp.where(up, total_k, ts)), None

    init = (jnp.int32(-1), jnp.int32(-10000), jnp.int32(1))
    (tgt, tg, _), _ = jax.lax.scan(choose, init, (jnp.arange(G.MAX_GOLDS), ok, gc, total))
    action = jnp.where(tg < 0, G.REST, fa.reshape(-1)[cells0[jnp.maximum(tgt, 0)]])

    is_move = action < 4
    a = jnp.clip(action, 0, 3)
    nx = jnp.where(is_move, x + jnp.asarray(G.DX)[a], x)
    ny = jnp.where(is_move, y + jnp.asarray(G.DY)[a], y)
    v_next = view[jnp.clip(ny, 0, G.HEIGHT - 1), jnp.clip(nx, 0, G.WIDTH - 1)]
    need = jnp.where(action == G.CRAFT, 5, _needs(v_next)[0])

    max_e = step_left * 5 + 1
    others = jnp.arange(3) + (jnp.arange(3) >= player)
    ox, oy = state.pos[others, 0], state.pos[others, 1]
    inside = (ox >= 0) & (ox < G.WIDTH) & (oy >= 0) & (oy < G.HEIGHT)
    e_other = jnp.maximum(step_left // 2, 1)
    sstep, starget = jax.vmap(player_target, in_axes=(None, 0, 0, None, None))(
        view, jnp.clip(ox, 0, G.WIDTH - 1), jnp.clip(oy, 0, G.HEIGHT - 1), e_other, step_left
    )
    mine = inside & (sstep > 0) & (starget == y * G.WIDTH + x)
    cnt = jnp.sum(mine)
    total_s = jnp.sum(jnp.where(mine, sstep, 0))
    here = view[y, x]
    num = here + 50 * total_s
    gq = jnp.where(num >= here * (cnt + 1), here // 50, -(-num // (50 * (cnt + 1))))
    max_e = jnp.where((here > 0) & (cnt > 0), jnp.minimum(max_e, gq * 5 + 1), max_e)
    rest = _count_free_time(energy, max_e, free, need) > 0
    action = jnp.where(rest, G.REST, action)
    return action.astype(jnp.int32), energy, free
