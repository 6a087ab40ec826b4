"""Probe: where does a simple_speaker_listener policy lose return: the speaker's words or the
listener's moves?

The speaker sees the goal landmark's colour and says one of three words; the listener sees the
landmarks' offsets and the word, and is rewarded by -|pos - goal|^2 each step. For each run
directory (any ``load_policy`` run: MAFIS, BC, the expert) this rolls ``--episodes`` episodes
with the run's own execution rule and records, in
``experiments/results/speaker_listener_probe.json``:

* ``word_table`` (f[3 goals, 3 words]): how often the speaker says each word for each goal
  (a code the listener can read has one word per goal with probability 1);
* ``goal_x_nearest_at_end`` (f[3, 3]): for each goal, which landmark the listener is nearest
  to at the episode's last step;
* ``ends_nearest_goal``: the fraction of episodes that end nearest the goal;
  ``dist_to_goal_when_right`` and ``dist_to_nearest_when_wrong`` (medians): whether the
  listener settles on a landmark or stops between them;
* ``end_speed``: the median of the listener's observed speed at the last step;
* ``listener_agreement_by_goal_distance``: on the demonstrations' states (the policy's
  recurrent state carried along the expert's observations), how often the listener's greedy
  action equals the expert's, by the listener's distance to the goal at that step
  (:data:`DISTANCE_BINS`);
* ``own_states_agreement_by_goal_distance``: the same on the states of the policy's own
  rollouts above, against the expert policy's action there (``--expert``, deterministic,
  its recurrent state carried along the same observations): whether the policy does what the
  expert would do where the demonstrations never went.
* ``implicit_reward_by_goal_distance`` (MAFIS runs): the learned reward
  r = Q_tot(s, a) - gamma (1 - term) V(s') split into each agent's share (:func:`agent_rewards`),
  its mean per distance bin beside the env reward's, and its correlation with the env reward,
  on the demonstrations and on the policy's own rollouts: which agent's reward ranks the
  steps against the env's, and where.

    python -m experiments.speaker_listener_probe experiments/checkpoints/protocol_authors/mafis_online/mpe_simple_speaker_listener experiments/checkpoints/bc_offline/mpe_simple_speaker_listener experiments/experts/mpe_simple_speaker_listener
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

REPO = Path(__file__).resolve().parents[1]
ENV_ID = "mpe/simple_speaker_listener"
DISTANCE_BINS = (0.0, 0.1, 0.3, 0.6, np.inf)
"""Edges of the listener-to-goal distance bins of the agreement statistic."""


@dataclass(frozen=True, kw_only=True)
class ProbeArgs:
    """Speaker and listener diagnostics of trained simple_speaker_listener runs."""

    runs: tyro.conf.Positional[tuple[Path, ...]]
    """Run directories (``load_policy``) to read, in the order they are reported."""
    episodes: int = 200
    seed: int = 7
    """The rollout key is ``jax.random.key(seed)``."""
    data: Path = REPO / "experiments" / "data" / "mpe_simple_speaker_listener.h5"
    """The demonstrations whose states the agreement statistic reads."""
    expert: Path = REPO / "experiments" / "experts" / "mpe_simple_speaker_listener"
    """The expert run that labels the policies' own states."""
    out: Path = REPO / "experiments" / "results" / "speaker_listener_probe.json"


def goal_and_distances(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """i[E] the goal landmark (from the speaker's colour) and f[E, T+1, 3] the listener's
    distance to each landmark, from observations f32[E, T+1, 2, 11] (:func:`diagnose`)."""
    offsets = obs[:, :, 1, 2:8].reshape(*obs.shape[:2], 3, 2)
    return obs[:, 0, 0, :3].argmax(-1), np.linalg.norm(offsets, axis=-1)


def diagnose(obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> dict:
    """The probe's statistics of recorded episodes.

    Args:
        obs: f32[E, T+1, 2, 11]; the speaker's entries 0..2 are the goal's colour, the
            listener's are [vel (2), landmark_j - pos (6), the word (3)].
        actions: i32[E, T, 2]; the speaker's word in 0..2 (3, 4 are unavailable to it).
        rewards: f32[E, T, 2].
    """
    goal, dist_all = goal_and_distances(obs)
    words = actions[:, :, 0].ravel()
    said = words < 3  # the speaker's actions 3 and 4 are unavailable: never counted as words
    word_table = np.zeros((3, 3))
    np.add.at(word_table, (np.repeat(goal, actions.shape[1])[said], words[said]), 1.0)
    word_table /= np.maximum(word_table.sum(1, keepdims=True), 1.0)
    dist = dist_all[:, -1]
    nearest = dist.argmin(-1)
    right = nearest == goal
    confusion = np.zeros((3, 3))
    np.add.at(confusion, (goal, nearest), 1.0)
    confusion /= np.maximum(confusion.sum(1, keepdims=True), 1.0)
    return {
        "return_mean": float(rewards[:, :, 0].sum(1).mean()),
        "word_table": np.round(word_table, 3).tolist(),
        "goal_x_nearest_at_end": np.round(confusion, 3).tolist(),
        "ends_nearest_goal": float(right.mean()),
        "dist_to_goal_when_right": float(np.median(dist[right, goal[right]])) if right.any() else None,
        "dist_to_nearest_when_wrong": float(np.median(dist.min(-1)[~right])) if (~right).any() else None,
        "end_speed": float(np.median(np.linalg.norm(obs[:, -1, 1, :2], axis=-1))),
    }


def distance_bins(obs: np.ndarray, mask: np.ndarray):
    """``(bin label [lo, hi or None], bool[E, T] its real steps)`` per :data:`DISTANCE_BINS`
    bin of the listener's distance to the goal, from observations f32[E, T+1, 2, 11] and
    ``mask`` bool[E, T]."""
    num, steps = mask.shape
    goal, dist_all = goal_and_distances(obs)
    dist = dist_all[np.arange(num), :steps, goal]
    for lo, hi in zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:], strict=True):
        yield [lo, None if np.isinf(hi) else hi], mask & (dist >= lo) & (dist < hi)


def agreement_by_distance(greedy: np.ndarray, expert: np.ndarray, obs: np.ndarray, mask: np.ndarray) -> list:
    """Listener agreement with the expert per distance bin.

    Args:
        greedy, expert: i32[E, T] the listener's actions (the policy's greedy one, the expert's).
        obs: f32[E, T+1, 2, 11] the demonstrations' observations (goal from the speaker's).
        mask: bool[E, T] real steps.
    Returns:
        One ``{"bin": [lo, hi], "steps": k, "agreement": fraction or None}`` per bin.
    """
    return [{"bin": label, "steps": int(sel.sum()),
             "agreement": float((greedy[sel] == expert[sel]).mean()) if sel.any() else None}
            for label, sel in distance_bins(obs, np.asarray(mask, bool))]


def agent_rewards(run: Path, policy, episodes) -> np.ndarray:
    """f32[E, T, n]: each agent's share of a MAFIS run's implicit reward on ``episodes``
    (``policy``: ``load_policy(run)``).

    r_i = k_i(s) Q_i(tau_i, a_i) - gamma (1 - term) V_i(s'), with V_i = alpha logsumexp_a
    (k_i(s') Q_i(tau_i', a) / alpha); their sum over agents is r = Q_tot(s, a) - gamma (1 - term)
    V(s'), the reward the soft-IQ objective implies (V factorizes per agent, Eq. 7). The run's
    networks read ``episodes`` (a Demonstrations: obs f32[E, T+1, n, o], global_state,
    actions i32[E, T, n], avail_actions, terminated, mask) with the recurrent state carried
    along their observations; with the run's ``truncation`` "terminal" an episode's last step
    counts as a termination, as in its loss.
    """
    import jax.numpy as jnp

    from mafis_jax import losses
    from mafis_jax.config import config_from_dict
    from mafis_jax.networks import make_networks
    from mafis_jax.types import EnvSpec

    cfg = config_from_dict(policy.info["config"])
    spec = EnvSpec.from_dict(json.loads((Path(run) / "config.json").read_text())["spec"])
    nets = make_networks(cfg.network, spec)
    net, norm = policy.params.net, policy.params.norm
    q = nets.agent_q_sequence(net, norm, jnp.asarray(episodes.obs))  # [E, T+1, n, A]
    k = nets.mixer(net, norm, jnp.asarray(episodes.global_state))  # [E, T+1, n]
    avail = None if episodes.avail_actions is None else jnp.asarray(episodes.avail_actions)
    v = losses.factorized_soft_value_terms(q, k, cfg.alpha, avail)  # V_i [E, T+1, n]
    actions = jnp.asarray(episodes.actions)
    q_taken = jnp.take_along_axis(q[:, :-1], actions[..., None], axis=-1)[..., 0]
    mask = jnp.asarray(episodes.mask)
    term = jnp.asarray(episodes.terminated)
    if cfg.truncation == "terminal":
        term = term | losses.last_step(mask)
    keep = 1.0 - term.astype(jnp.float32)
    return np.asarray(k[:, :-1] * q_taken - cfg.gamma * keep[..., None] * v[:, 1:])


def reward_by_distance(rewards: np.ndarray, env_rewards: np.ndarray, obs: np.ndarray, mask: np.ndarray) -> dict:
    """Per-agent learned rewards f32[E, T, n] against the env's f32[E, T] on the same steps,
    binned by the listener's distance to the goal (obs f32[E, T+1, 2, 11], mask bool[E, T]):
    ``{"corr": [speaker, listener, sum], "bins": [{"bin", "steps", "env", "speaker",
    "listener"}]}`` (means over the bin's steps)."""
    m = mask.astype(bool)
    parts = [rewards[..., 0], rewards[..., 1], rewards.sum(-1)]
    corr = [float(np.corrcoef(p[m], env_rewards[m])[0, 1]) for p in parts]
    named = (("env", env_rewards), ("speaker", parts[0]), ("listener", parts[1]))
    bins = [{"bin": label, "steps": int(sel.sum()),
             **{name: float(a[sel].mean()) if sel.any() else None for name, a in named}}
            for label, sel in distance_bins(obs, m)]
    return {"corr": corr, "bins": bins}


def greedy_policy(run: Path):
    """The run's policy with its discrete execution set to greedy (runs without that
    setting, such as the deterministic expert, as they are)."""
    from mafis_jax.policy import load_policy

    algo_config = json.loads((run / "config.json").read_text()).get("algo_config")
    if isinstance(algo_config, dict) and "discrete_execution" in algo_config:
        return load_policy(run, {"algo_config": {**algo_config, "discrete_execution": "greedy"}})
    return load_policy(run)


def listener_actions_along(policy, obs, avail) -> np.ndarray:
    """i32[E, T]: ``policy``'s listener action at each step of given episodes, its recurrent
    state carried along their observations ``obs`` f32[E, T+1, 2, 11] (``avail`` likewise)."""
    import jax
    import jax.numpy as jnp

    def episode(obs, avail):
        def step(carry, t):
            carry, actions = policy.step_fn(policy.params, jax.random.key(0), carry, obs[t], avail[t], t == 0)
            return carry, actions[1]

        return jax.lax.scan(step, policy.init_carry_fn(), jnp.arange(obs.shape[0] - 1))[1]

    return np.asarray(jax.jit(jax.vmap(episode))(obs, avail))


def main(argv: list[str] | None = None) -> int:
    import jax

    from envs import make
    from mafis_jax.data import load_demonstrations
    from mafis_jax.policy import load_policy
    from mafis_jax.results import write_results
    from mafis_jax.rollout import make_rollout

    args = tyro.cli(ProbeArgs, args=argv, prog="python -m experiments.speaker_listener_probe")
    demos = load_demonstrations(args.data)
    expert_np = [np.asarray(x) for x in (demos.obs, demos.actions, demos.mask)]
    expert = greedy_policy(args.expert)
    rows = []
    for run in args.runs:
        policy = load_policy(run)
        if policy.env_id != ENV_ID:
            raise ValueError(f"{run}: a {policy.env_id} run; this probe reads {ENV_ID} runs only")
        roll = make_rollout(make(ENV_ID), policy.step_fn, policy.init_carry_fn, args.episodes, record=True)
        rolled, _ = roll(policy.params, jax.random.key(args.seed))
        row = {"run": str(run), "algo": policy.info.get("algo"), "step": policy.info.get("step"),
               **diagnose(np.asarray(rolled.obs), np.asarray(rolled.actions), np.asarray(rolled.rewards))}
        if Path(run).resolve() != args.expert.resolve():
            greedy = greedy_policy(Path(run))
            on_demos = listener_actions_along(greedy, demos.obs, demos.avail_actions)
            row["listener_agreement_by_goal_distance"] = agreement_by_distance(
                on_demos, expert_np[1][:, :, 1], expert_np[0], expert_np[2])
            mine = listener_actions_along(greedy, rolled.obs, rolled.avail_actions)
            labels = listener_actions_along(expert, rolled.obs, rolled.avail_actions)
            row["own_states_agreement_by_goal_distance"] = agreement_by_distance(
                mine, labels, np.asarray(rolled.obs), np.asarray(rolled.mask))
        if policy.info.get("algo") == "mafis":
            row["implicit_reward_by_goal_distance"] = {
                name: reward_by_distance(agent_rewards(run, policy, eps), np.asarray(eps.rewards).mean(-1),
                                         np.asarray(eps.obs), np.asarray(eps.mask))
                for name, eps in (("demonstrations", demos), ("own_rollouts", rolled))
            }
        print(f"{run}: return {row['return_mean']:.2f}, ends nearest the goal {row['ends_nearest_goal']:.3f}, "
              f"median distance when right {row['dist_to_goal_when_right']:.3f}")
        rows.append(row)
    write_results(args.out, {"env_id": ENV_ID, "episodes": args.episodes, "seed": args.seed,
                             "data": str(args.data), "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
