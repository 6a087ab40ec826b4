"""Gold Miner against the authors' game: the same fixed learner policies in both, 500
episodes per task; distributions of the learners' and bots' scores and of episode lengths.

    PYTHONPATH=$PWD python experiments/goldminer_parity.py --authors PATH_TO_MAFIS_CHECKOUT \\
        [--pybind11-include DIR] [--episodes 500]

writes ``experiments/results/goldminer_parity_cpu.json`` (per task and policy: means,
standard deviations, the mean gap in standard errors, two-sample KS D and p).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.goldminer import authors
from envs.goldminer.blackpanther import blackpanther_action, view_map
from envs.goldminer.deepmind import deepmind_decision
from envs.goldminer.scripted import collect_states
from mafis_jax.hardware import device_name


def ours(level: str, policy: str, episodes: int, seed: int) -> tuple[dict, float]:
    t0 = time.perf_counter()
    metrics = authors.our_metrics(
        envs.make(f"goldminer/{level}"), policy, jax.random.key(seed), episodes
    )
    return metrics, time.perf_counter() - t0


def decisions(root, build, num_games) -> dict:
    """Agreement of our bots' decisions with theirs on the states of Hard games."""
    s = collect_states(envs.make("goldminer/hard"), jax.random.key(7), num_games, 100)
    bp, dm = authors.import_their_bots(root, build)
    games = jax.tree.map(np.asarray, s.game)
    p_bp, p_dm = np.asarray(s.bot_player[:, 0]), np.asarray(s.bot_player[:, 1])
    ours_bp, _, free = jax.vmap(blackpanther_action)(
        s.game, s.bot_player[:, 0], s.bp_energy[:, 0], s.bp_free[:, 0]
    )
    views = np.asarray(jax.vmap(view_map)(s.game))
    ours_dm, _ = jax.vmap(deepmind_decision)(
        s.game, s.bot_player[:, 1], jnp.zeros_like(s.bot_player[:, 1])
    )
    theirs_bp = np.asarray(authors.blackpanther_decisions(bp, games, p_bp, views, np.asarray(free)))
    theirs_dm = np.asarray(authors.deepmind_decisions(dm, games, p_dm))
    return dict(
        states=int(len(p_bp)),
        blackpanther_agreement=float(np.mean(theirs_bp == np.asarray(ours_bp))),
        deepmind_agreement=float(np.mean(theirs_dm == np.asarray(ours_dm))),
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--authors", required=True, help="a LAMDA-RL/MAFIS checkout")
    p.add_argument(
        "--pybind11-include", default=None, help="default: the pybind11 package's headers"
    )
    p.add_argument("--build", default="third_party/build")
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--levels", nargs="*", default=["easy", "medium", "hard"])
    p.add_argument("--policies", nargs="+", default=["random", "craft_nearest"])
    p.add_argument(
        "--decisions", type=int, default=0, help="Hard games (x 100 states) for the decision check"
    )
    p.add_argument("--out", default="experiments/results/goldminer_parity_cpu.json")
    args = p.parse_args()
    build = authors.build_miner_cpp(args.authors, args.build, args.pybind11_include)
    out_path = Path(args.out)
    result = json.loads(out_path.read_text()) if out_path.exists() else {}
    result.update(device=device_name(), episodes=args.episodes, seed=args.seed)
    if args.decisions:
        result["decisions"] = decisions(args.authors, build, args.decisions)
        print(result["decisions"])
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(result, indent=1))
    tasks = result.setdefault("tasks", {})
    for level in args.levels:
        for policy in args.policies:
            a, t_ours = ours(level, policy, args.episodes, args.seed)
            b, t_theirs = authors.their_metrics(
                args.authors, build, level, policy, args.episodes, args.seed
            )
            rows = authors.compare(a, b)
            ok = all(r["ks_p"] > 0.01 and r["gap_in_se"] < 3 for r in rows.values())
            tasks[f"{level}/{policy}"] = dict(
                metrics=rows, passed=ok, seconds_ours=t_ours, seconds_theirs=t_theirs
            )
            print(level, policy, "passed" if ok else "FAILED")
            for name, r in rows.items():
                print(
                    f"  {name:18s} ours {r['ours_mean']:8.1f} theirs {r['theirs_mean']:8.1f} "
                    f"gap {r['gap_in_se']:.2f} se  KS p {r['ks_p']:.3f}"
                )
            out_path.parent.mkdir(parents=True, exist_ok=True)
            out_path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
