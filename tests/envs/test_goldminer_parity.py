"""Gold Miner against the authors' game (LAMDA-RL/MAFIS), skipped unless ``MAFIS_AUTHORS``
points at a checkout of it. Their C++ DeepMind bot is compiled with pybind11 (the ``pybind11``
package, or headers named by ``PYBIND11_INCLUDE``) into a temporary folder.

* Decisions: on states from our Hard games, their ``BlackPantherBot.next_action`` and their
  C++ ``get_best_move`` against ours. BlackPanther is deterministic given its view: every
  decision must agree. The C++ bot breaks ties between equal-damage paths in its priority
  queue's order, which is not reproducible: most decisions must agree.
* Statistics: 500 episodes per task and learner policy in both games; the learners' and the
  bots' scores and the episode lengths must pass a two-sample KS test (p > 0.01) with means
  within 3 standard errors.

    MAFIS_AUTHORS=/path/to/MAFIS pytest -m slow tests/envs/test_goldminer_parity.py
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.goldminer import authors
from envs.goldminer.blackpanther import blackpanther_action, view_map
from envs.goldminer.deepmind import deepmind_decision
from envs.goldminer.scripted import collect_states

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not os.environ.get("MAFIS_AUTHORS"),
        reason="MAFIS_AUTHORS (a LAMDA-RL/MAFIS checkout) not set",
    ),
]
EPISODES = int(os.environ.get("MAFIS_PARITY_EPISODES", "500"))


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    include = authors.find_pybind11_include()
    if include is None:
        pytest.skip("pybind11 not installed and PYBIND11_INCLUDE not set")
    return authors.build_miner_cpp(
        os.environ["MAFIS_AUTHORS"], tmp_path_factory.mktemp("miner_cpp"), include
    )


@pytest.fixture(scope="module")
def their_bots(build):
    return authors.import_their_bots(os.environ["MAFIS_AUTHORS"], build)


@pytest.fixture(scope="module")
def hard_states():
    """Pre-step states of 16 Hard games over 100 steps, uniform-legal learners."""
    return collect_states(envs.make("goldminer/hard"), jax.random.key(7), 16, 100)


def test_blackpanther_decisions_match_authors(their_bots, hard_states):
    s = hard_states
    player = s.bot_player[:, 0]  # Hard: bot 0 is BlackPanther
    ours, _, free = jax.jit(jax.vmap(blackpanther_action))(
        s.game, player, s.bp_energy[:, 0], s.bp_free[:, 0]
    )
    views = jax.jit(jax.vmap(view_map))(s.game)
    games = jax.tree.map(np.asarray, s.game)
    theirs = authors.blackpanther_decisions(
        their_bots[0], games, np.asarray(player), np.asarray(views), np.asarray(free)
    )
    bad = np.flatnonzero(np.asarray(theirs) != np.asarray(ours))
    assert bad.size == 0, f"{bad.size} of {len(theirs)} decisions differ, e.g. states {bad[:10]}"


def test_deepmind_decisions_match_authors(their_bots, hard_states):
    s = hard_states
    player = s.bot_player[:, 1]  # Hard: bot 1 is DeepMind
    ours, _ = jax.jit(jax.vmap(deepmind_decision))(s.game, player, jnp.zeros_like(player))
    games = jax.tree.map(np.asarray, s.game)
    theirs = authors.deepmind_decisions(their_bots[1], games, np.asarray(player))
    agree = float(np.mean(np.asarray(theirs) == np.asarray(ours)))
    assert agree > 0.95, f"{agree:.3f} of {len(theirs)} decisions agree"


@pytest.mark.parametrize("policy", ["random", "craft_nearest"])
@pytest.mark.parametrize("level", ["easy", "medium", "hard"])
def test_score_and_length_distributions_match_authors(build, level, policy):
    theirs, _ = authors.their_metrics(
        os.environ["MAFIS_AUTHORS"], build, level, policy, EPISODES, 0
    )
    ours = authors.our_metrics(envs.make(f"goldminer/{level}"), policy, jax.random.key(1), EPISODES)
    stats = authors.compare(ours, theirs)
    bad = {k: v for k, v in stats.items() if not (v["ks_p"] > 0.01 and v["gap_in_se"] < 3)}
    assert not bad, f"{level}/{policy}: {bad}"
