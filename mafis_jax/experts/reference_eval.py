"""An expert's return in the reference simulator: ``gymnasium_robotics.mamujoco_v1`` (MuJoCo C).

Our experts train on MJX (``envs.mamujoco``, the "fast" solver profile). To show that the
return they reach is a property of the task and not of our simulator, the same policy acts
in the reference env: with ``obs_mode="global"`` agent ``i``'s observation is the reference's
``state()`` (Gymnasium's single-agent observation) followed by ``one_hot(i)``, which equals
ours to 1e-5 (tests/envs/test_mamujoco.py), and agent ``i``'s action goes to the reference's
``agent_i`` unchanged (the same partition order). Returns are the sum over steps of the
mean-over-agents reward, as in :mod:`mafis_jax.rollout`; an episode ends at the reference's
termination or its 1000-step time limit.

CPU only (a host loop over MuJoCo C steps, the policy jitted): about a second per
1000-step episode.

    python -m mafis_jax.experts.reference_eval experiments/experts/mamujoco_ant_2x4 --episodes 100
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mafis_jax.policy import Policy, load_policy

__all__ = ["REFERENCE_TASKS", "make_reference_env", "evaluate_in_reference", "main"]

# Our env id -> gymnasium_robotics.mamujoco_v1 (scenario, agent_conf).
REFERENCE_TASKS: dict[str, tuple[str, str]] = {
    "mamujoco/ant_2x4": ("Ant", "2x4"),
    "mamujoco/halfcheetah_2x3": ("HalfCheetah", "2x3"),
    "mamujoco/walker2d_2x3": ("Walker2d", "2x3"),
}


def make_reference_env(env_id: str):
    """The reference parallel env (PettingZoo API, MuJoCo C) of one of our MaMuJoCo ids."""
    if env_id not in REFERENCE_TASKS:
        raise ValueError(f"no gymnasium_robotics reference for {env_id!r}; known: {', '.join(REFERENCE_TASKS)}")
    from gymnasium_robotics import mamujoco_v1

    scenario, conf = REFERENCE_TASKS[env_id]
    return mamujoco_v1.parallel_env(scenario, conf, agent_obsk=1)


def evaluate_in_reference(
    expert: str | Path | Policy, episodes: int = 100, *, seed: int = 0, max_steps: int | None = None
) -> dict[str, Any]:
    """Roll the deterministic policy of ``expert`` in the reference env.

    Args:
        expert: an expert run directory (``load_policy`` opens it) or a :class:`Policy` whose
            ``info["env_options"]`` has ``obs_mode="global"``.
        episodes: number of episodes; episode ``e`` starts from ``reset(seed=seed + e)``.
        seed: the first episode's reset seed.
        max_steps: cut every episode after this many steps (tests); None runs to the end.
    Returns:
        ``{"return_mean", "return_std", "length_mean", "returns" (list), "num_episodes",
        "seed", "simulator", "env", "seconds"}``.
    Raises:
        ValueError: an env without a reference, or a policy not trained on global observations.
    """
    policy = expert if isinstance(expert, Policy) else load_policy(expert)
    obs_mode = policy.info.get("env_options", {}).get("obs_mode", "local")
    if obs_mode != "global":
        raise ValueError(f"evaluate_in_reference needs an obs_mode='global' policy (the reference's state() "
                         f"is the global observation); this one has obs_mode={obs_mode!r}")
    ref = make_reference_env(policy.env_id)
    agents = list(ref.possible_agents)
    n = len(agents)
    eye = np.eye(n, dtype=np.float32)
    step = jax.jit(policy.step_fn)
    key = jax.random.key(seed)  # deterministic policies ignore it; kept for the signature
    returns, lengths = [], []
    t0 = time.time()
    for e in range(episodes):
        ref.reset(seed=seed + e)
        carry, first, ret, t = policy.init_carry(), jnp.asarray(True), 0.0, 0
        while True:
            state = np.asarray(ref.state(), np.float32)
            obs = np.concatenate([np.broadcast_to(state, (n, state.shape[0])), eye], axis=1)
            carry, actions = step(policy.params, key, carry, jnp.asarray(obs), None, first)
            actions = np.asarray(actions, np.float64)
            _, rewards, term, trunc, _ = ref.step({a: actions[i] for i, a in enumerate(agents)})
            ret += float(np.mean([rewards[a] for a in agents]))
            t, first = t + 1, jnp.asarray(False)
            if any(term.values()) or any(trunc.values()) or (max_steps is not None and t >= max_steps):
                break
        returns.append(ret)
        lengths.append(t)
    ref.close()
    r = np.asarray(returns)
    return {
        "return_mean": float(r.mean()),
        "return_std": float(r.std()),
        "length_mean": float(np.mean(lengths)),
        "returns": [float(x) for x in r],
        "num_episodes": int(episodes),
        "seed": int(seed),
        "max_steps": max_steps,
        "simulator": "gymnasium_robotics.mamujoco_v1 (MuJoCo C)",
        "env": "{}/{} agent_obsk=1".format(*REFERENCE_TASKS[policy.env_id]),
        "seconds": time.time() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    """Evaluate a run in the reference env and record it under ``"reference_eval"`` in the
    run's ``eval.json`` and (when it exists) ``<results-dir>/<task>.json``."""
    p = argparse.ArgumentParser(prog="python -m mafis_jax.experts.reference_eval", description=main.__doc__)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--results-dir", type=Path, default=Path("experiments/results/experts"))
    args = p.parse_args(argv)
    result = evaluate_in_reference(args.run_dir, args.episodes, seed=args.seed)
    result["command"] = f"python -m mafis_jax.experts.reference_eval {args.run_dir} --episodes {args.episodes} --seed {args.seed}"
    for path in (args.run_dir / "eval.json", args.results_dir / f"{args.run_dir.name}.json"):
        if path.is_file():
            d = json.loads(path.read_text())
            d["reference_eval"] = result
            path.write_text(json.dumps(d, indent=2) + "\n")
    print(f"{args.run_dir}: reference (MuJoCo C) return over {args.episodes} episodes "
          f"{result['return_mean']:.2f} +- {result['return_std']:.2f}, length {result['length_mean']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
