"""experiments/speaker_listener_probe.py: its reading of the env's observations, and its
statistics on episodes built by hand."""

import itertools
import json

import jax
import numpy as np

from envs import make
from experiments.speaker_listener_probe import ENV_ID, diagnose


def _episodes(goal, offsets_end, words, speed_end=0.1, steps=3):
    """E episodes of ``steps`` steps: the speaker sees LANDMARK colours of ``goal``; the
    listener's landmark offsets at the last observation are ``offsets_end`` f[E, 3, 2]."""
    from envs.mpe.simple_speaker_listener import LANDMARK_COLORS

    num = len(goal)
    obs = np.zeros((num, steps + 1, 2, 11), np.float32)
    obs[:, :, 0, :3] = LANDMARK_COLORS[goal][:, None]
    obs[:, -1, 1, 2:8] = np.asarray(offsets_end).reshape(num, 6)
    obs[:, -1, 1, 0] = speed_end
    actions = np.zeros((num, steps, 2), np.int32)
    actions[:, :, 0] = np.asarray(words)[:, None]
    rewards = -np.ones((num, steps, 2), np.float32)
    return obs, actions, rewards


def test_the_speakers_colour_names_the_goal_and_the_listener_sees_landmark_offsets():
    env = make(ENV_ID)
    for k in range(6):
        state, ts = env.reset(jax.random.key(k))
        obs = np.asarray(ts.obs)
        goal = int(state.goal[0])
        assert obs[0, :3].argmax() == goal
        offsets = np.asarray(state.landmark_pos - state.agent_pos[1]).ravel()
        np.testing.assert_allclose(obs[1, 2:8], offsets, atol=1e-6)


def test_diagnose_counts_words_and_where_the_listener_ends():
    goal = np.array([0, 1, 2, 0])
    far = [3.0, 3.0]
    offsets = [
        [[0.1, 0.0], far, far],   # goal 0, ends at landmark 0 (right, 0.1 away)
        [far, [0.0, 0.3], far],   # goal 1, right, 0.3 away
        [[0.5, 0.0], far, far],   # goal 2, ends nearest landmark 0 (wrong, 0.5 from it)
        [[0.2, 0.0], far, far],   # goal 0, right, 0.2 away
    ]
    words = [1, 0, 2, 2]          # goal 0 gets word 1 once and word 2 once
    d = diagnose(*_episodes(goal, offsets, words))
    np.testing.assert_allclose(d["word_table"], [[0, 0.5, 0.5], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_allclose(d["goal_x_nearest_at_end"], [[1, 0, 0], [0, 1, 0], [1, 0, 0]])
    assert d["ends_nearest_goal"] == 0.75
    np.testing.assert_allclose(d["dist_to_goal_when_right"], 0.2, rtol=1e-6)
    np.testing.assert_allclose(d["dist_to_nearest_when_wrong"], 0.5, rtol=1e-6)
    np.testing.assert_allclose(d["end_speed"], 0.1, rtol=1e-6)
    assert d["return_mean"] == -3.0


def test_agreement_by_distance_bins_the_listeners_distance_to_the_goal():
    from experiments.speaker_listener_probe import agreement_by_distance

    goal = np.array([0, 2])
    steps = 2
    obs, _, _ = _episodes(goal, np.zeros((2, 3, 2)), [0, 0], steps=steps)
    # listener-to-goal offsets per step: episode 0 at 0.05 then 0.4; episode 1 at 0.2 then 1.0
    for e, g, ds in ((0, 0, (0.05, 0.4)), (1, 2, (0.2, 1.0))):
        for t, dist in enumerate(ds):
            obs[e, t, 1, 2 + 2 * g] = dist
    policy = np.array([[1, 2], [3, 4]])
    expert = np.array([[1, 0], [3, 4]])
    mask = np.array([[True, True], [True, False]])  # the last step of episode 1 is padding
    rows = agreement_by_distance(policy, expert, obs, mask)
    assert [r["steps"] for r in rows] == [1, 1, 1, 0]
    assert [r["agreement"] for r in rows] == [1.0, 1.0, 0.0, None]
    assert rows[-1]["bin"] == [0.6, None]


def test_agent_rewards_sum_to_the_joint_soft_bellman_reward(tmp_path):
    """The per-agent shares of the implicit reward add up to Q_tot(s, a) - gamma (1 - term)
    V(s') with V(s') by brute force over the joint actions (available ones only), for a
    MAFIS run trained briefly on random speaker-listener episodes; and the binned report
    counts every real step once."""
    from experiments.speaker_listener_probe import agent_rewards, reward_by_distance
    from mafis_jax.config import MafisConfig, NetworkConfig, RunConfig
    from mafis_jax.data import make_meta, save_demonstrations
    from mafis_jax.data.synthetic import random_demonstrations
    from mafis_jax.experiment import prepare_task, train_method
    from mafis_jax.networks import make_networks
    from mafis_jax.policy import load_policy
    from mafis_jax.types import EnvSpec

    env = make(ENV_ID)
    demos = random_demonstrations(env, jax.random.key(1), 3)
    path = save_demonstrations(tmp_path / "d.h5", demos, make_meta(env, source="random"))
    task = prepare_task(ENV_ID, path, say=lambda s: None)
    cfg = MafisConfig(network=NetworkConfig(gru_hidden=8, mixer_hidden=(8,)), batch_size=3,
                      truncation="terminal")
    run = RunConfig(num_updates=3, num_seeds=1, updates_per_chunk=3, eval_every=0, eval_episodes=0,
                    final_eval_episodes=1)
    train_method(task, "mafis", run_dir=tmp_path / "r", run_cfg=run, algo_cfg=cfg, quiet=True, say=lambda s: None)
    policy = load_policy(tmp_path / "r")
    r = agent_rewards(tmp_path / "r", policy, demos)  # [E, T, 2]

    spec = EnvSpec.from_dict(json.loads((tmp_path / "r" / "config.json").read_text())["spec"])
    nets = make_networks(cfg.network, spec)
    q = np.asarray(nets.agent_q_sequence(policy.params.net, policy.params.norm, demos.obs), np.float64)
    k = np.asarray(nets.mixer(policy.params.net, policy.params.norm, demos.global_state), np.float64)
    avail = np.asarray(demos.avail_actions)
    num, steps = demos.actions.shape[:2]
    expect = np.zeros((num, steps))
    for e, t in itertools.product(range(num), range(steps)):
        a = demos.actions[e, t]
        q_tot = sum(k[e, t, i] * q[e, t, i, a[i]] for i in range(2))
        joint = [sum(k[e, t + 1, i] * q[e, t + 1, i, b[i]] for i in range(2))
                 for b in itertools.product(range(5), range(5)) if avail[e, t + 1, 0, b[0]] and avail[e, t + 1, 1, b[1]]]
        v_next = cfg.alpha * np.log(np.sum(np.exp(np.asarray(joint) / cfg.alpha)))
        last = t == steps - 1  # terminal truncation: the time limit ends the episode
        expect[e, t] = q_tot - (0.0 if (last or demos.terminated[e, t]) else cfg.gamma * v_next)
    np.testing.assert_allclose(r.sum(-1), expect, rtol=1e-4, atol=1e-4)

    report = reward_by_distance(r, demos.rewards.mean(-1), demos.obs, demos.mask)
    assert sum(b["steps"] for b in report["bins"]) == int(demos.mask.sum())
    assert len(report["corr"]) == 3 and all(-1 <= c <= 1 for c in report["corr"])
