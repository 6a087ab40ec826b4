"""Play the authors' Gold Miner (a checkout of LAMDA-RL/MAFIS given on the command line) with
fixed learner policies, for the statistical parity test and the speed benchmark.

Nothing of theirs is copied here: their C++ DeepMind bot is compiled from their checkout with
pybind11 into a scratch folder (:func:`build_miner_cpp`), and their Python game is imported
from their ``mafis_discrete/src`` in a separate process (their package is also called
``envs``), run as::

    python -m envs.goldminer.authors --authors PATH --build DIR --level easy \\
        --policy random --episodes 500 --seed 0 --out result.json

Learner policies (the same rules as :func:`envs.goldminer.scripted.craft_else_nearest`):
``random`` = uniform over the legal actions; ``craft_nearest`` = craft when legal, else the
first legal move (in action order) that brings the player closer (Manhattan) to the nearest
gold (row-major first among equals), else a uniform legal action.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import sysconfig
import time
import types
from pathlib import Path

SRC = Path("mafis_discrete") / "src"
CPP_FILES = ("main.cpp", "boardgame.cpp", "player.cpp", "gold.cpp", "remote.cpp")


def find_pybind11_include() -> str | None:
    """pybind11's header folder: the ``pybind11`` package's, else ``$PYBIND11_INCLUDE``."""
    try:
        import pybind11

        return pybind11.get_include()
    except ImportError:
        return os.environ.get("PYBIND11_INCLUDE")


def build_miner_cpp(
    authors: str | os.PathLike, out_dir: str | os.PathLike, pybind11_include: str | None = None
) -> Path:
    """Compile the authors' ``miner_cpp`` module into ``out_dir``; returns the folder.

    ``pybind11_include`` defaults to :func:`find_pybind11_include`."""
    src = Path(authors) / SRC / "miner" / "heuristic" / "src"
    missing = [f for f in CPP_FILES if not (src / f).exists()]
    if missing:
        raise FileNotFoundError(
            f"{src}: missing {missing}; is {authors} a LAMDA-RL/MAFIS checkout?"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = out / ("miner_cpp" + sysconfig.get_config_var("EXT_SUFFIX"))
    if not target.exists():
        include = pybind11_include or find_pybind11_include()
        if include is None:
            raise RuntimeError(
                "building the authors' C++ bot needs pybind11's headers: pip install pybind11, "
                "or set PYBIND11_INCLUDE (or pass the folder)"
            )
        cmd = [
            "c++", "-O2", "-shared", "-fPIC", "-std=c++14",
            f"-I{include}", f"-I{sysconfig.get_paths()['include']}",
            *[str(src / f) for f in CPP_FILES], "-o", str(target),
        ]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling the authors' C++ bot failed:\n{done.stderr[-2000:]}")
    return out


def run_authors(authors, build, level, policy, episodes, seed, python=sys.executable) -> dict:
    """Run this file as a subprocess; returns its JSON result."""
    authors, build = Path(authors).resolve(), Path(build).resolve()
    out = build / f"authors_{level}_{policy}_{episodes}_{seed}.json"
    cmd = [
        python, str(Path(__file__).resolve()), "--authors", str(authors), "--build", str(build), "--level", level,
        "--policy", policy, "--episodes", str(episodes), "--seed", str(seed), "--out", str(out),
    ]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run(cmd, check=True, env=env, cwd=str(Path(authors) / SRC))
    return json.loads(out.read_text())


def _nearest_gold_move(game, user, avail, np):
    golds = [g for g in game.stepState.golds if g.amount > 0]
    if not golds:
        return None
    dist = [abs(g.posx - user.posx) + abs(g.posy - user.posy) for g in golds]
    goal = golds[int(np.argmin(dist))]  # first minimum: row-major among equals
    d0 = min(dist)
    dx, dy = [-1, 1, 0, 0], [0, 0, -1, 1]
    for a in range(4):
        if (
            avail[a]
            and abs(goal.posx - user.posx - dx[a]) + abs(goal.posy - user.posy - dy[a]) < d0
        ):
            return a
    return None


def _play(args):
    src = Path(args.authors) / SRC
    here = Path(__file__).resolve().parent
    sys.path = [str(src), str(Path(args.build).resolve())] + [
        p for p in sys.path if Path(p or ".").resolve() != here
    ]
    pkg = types.ModuleType("envs")  # their envs package without its __init__ (torch, gym)
    pkg.__path__ = [str(src / "envs")]
    sys.modules["envs"] = pkg
    os.chdir(src)  # GameSocket reads "miner/Maps" relative to the working directory
    import numpy as np

    from envs.miner_wrapper import MinerWrapper

    np.random.seed(args.seed)
    random.seed(args.seed)
    env = MinerWrapper(key=f"miner_{args.level}_2_vs_2", time_limit=100)
    rows = []
    t0 = time.perf_counter()
    for _ in range(args.episodes):
        env.reset()
        done, ret, length, info = False, 0.0, 0, {}
        while not done:
            avail = env.get_avail_actions()
            actions = []
            for i in range(2):
                legal = [k for k in range(6) if avail[i][k]]
                a = None
                if args.policy == "craft_nearest":
                    if avail[i][5]:
                        a = 5
                    else:
                        a = _nearest_gold_move(env._env, env._env.bots[i], avail[i], np)
                actions.append(random.choice(legal) if a is None else a)
            reward, done, info = env.step(actions)
            ret += float(reward)
            length += 1
        kinds = [type(b).__name__.replace("Bot", "").lower() for b in env.bots]
        scores = [int(env._env.bots[i].score) for i in range(4)]
        rows.append(
            dict(
                team_return=ret,
                length=length,
                scores=scores,
                bot_kinds=kinds,
                status=[int(env._env.bots[i].status) for i in range(4)],
                battle_won=bool(info.get("battle_won", False)),
            )
        )
    seconds = time.perf_counter() - t0
    Path(args.out).write_text(
        json.dumps(dict(episodes=rows, seconds=seconds, steps=sum(r["length"] for r in rows)))
    )


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--authors", required=True)
    p.add_argument("--build", required=True)
    p.add_argument("--level", choices=["easy", "medium", "hard"], required=True)
    p.add_argument("--policy", choices=["random", "craft_nearest"], required=True)
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    _play(p.parse_args())


def ks_2samp(a, b) -> tuple[float, float]:
    """Two-sample Kolmogorov-Smirnov statistic and its asymptotic p-value (the Kolmogorov
    series with Stephens' small-sample correction); conservative on discrete data."""
    import numpy as np

    a, b = np.sort(np.asarray(a, float)), np.sort(np.asarray(b, float))
    grid = np.concatenate([a, b])
    d = float(
        np.max(
            np.abs(
                np.searchsorted(a, grid, "right") / len(a)
                - np.searchsorted(b, grid, "right") / len(b)
            )
        )
    )
    en = np.sqrt(len(a) * len(b) / (len(a) + len(b)))
    lam = (en + 0.12 + 0.11 / en) * d
    if lam < 1e-3:
        return d, 1.0
    k = np.arange(1, 101)
    p = float(2 * np.sum((-1.0) ** (k - 1) * np.exp(-2 * (k * lam) ** 2)))
    return d, min(max(p, 0.0), 1.0)


def episode_metrics(scores, bot_kinds_per_episode, lengths) -> dict:
    """Per-episode samples: team_return, learner_0, bots_total, bot_<kind> per distinct
    kind, length. ``scores`` [N, 4]; ``bot_kinds_per_episode`` [N][2] (players 2, 3)."""
    import numpy as np

    scores = np.asarray(scores)
    out = {
        "team_return": scores[:, :2].sum(1),
        "learner_0": scores[:, 0],
        "bots_total": scores[:, 2:].sum(1),
        "length": np.asarray(lengths),
    }
    kinds = sorted({k for ks in bot_kinds_per_episode for k in ks})
    if len(kinds) == 2:
        for kind in kinds:
            out[f"bot_{kind}"] = np.asarray(
                [
                    s[2 + list(ks).index(kind)]
                    for s, ks in zip(scores, bot_kinds_per_episode, strict=True)
                ]
            )
    return out


def our_metrics(env, policy: str, key, episodes: int) -> dict:
    """:func:`episode_metrics` of ``episodes`` of our game with fixed learners ``policy``
    (``envs.goldminer.scripted.play_episodes``), keyed like the authors' runs."""
    import jax

    from envs.goldminer.scripted import play_episodes

    out = jax.device_get(play_episodes(env, policy, key, episodes))
    kinds = []
    for bp in out["bot_player"]:
        per_player = [None, None]
        for j, kind in enumerate(env.bots):
            per_player[int(bp[j]) - 2] = kind
        kinds.append(per_player)
    return episode_metrics(out["scores"], kinds, out["length"])


def their_metrics(
    authors, build, level: str, policy: str, episodes: int, seed: int
) -> tuple[dict, float]:
    """:func:`episode_metrics` of the authors' game (:func:`run_authors`) and its seconds."""
    r = run_authors(authors, build, level, policy, episodes, seed)
    rows = r["episodes"]
    metrics = episode_metrics(
        [x["scores"] for x in rows], [x["bot_kinds"] for x in rows], [x["length"] for x in rows]
    )
    return metrics, r["seconds"]


def compare(ours: dict, theirs: dict) -> dict:
    """Per metric: both means, standard errors, the mean gap in standard errors, KS D and p."""
    import numpy as np

    rows = {}
    for name in ours:
        a, b = np.asarray(ours[name], float), np.asarray(theirs[name], float)
        se = float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))
        gap = float(abs(a.mean() - b.mean()))
        d, p = ks_2samp(a, b)
        rows[name] = dict(
            ours_mean=float(a.mean()), ours_std=float(a.std(ddof=1)),
            theirs_mean=float(b.mean()), theirs_std=float(b.std(ddof=1)),
            gap_in_se=(gap / se) if se > 0 else (0.0 if gap == 0 else float("inf")),
            ks_d=d, ks_p=p,
        )  # fmt: skip
    return rows


def import_their_bots(authors, build):
    """(BlackPantherBot, miner_cpp.Miner) imported from their checkout and the built module."""
    src = Path(authors) / SRC
    sys.path[:0] = [str(src), str(Path(build).resolve())]
    try:
        import miner_cpp
        from miner.bots import BlackPantherBot
    finally:
        del sys.path[:2]
    return BlackPantherBot, miner_cpp.Miner


def _players(game):
    return [
        types.SimpleNamespace(
            playerId=i,
            posx=int(game.pos[i, 0]),
            posy=int(game.pos[i, 1]),
            score=int(game.score[i]),
            energy=int(game.energy[i]),
            status=int(game.status[i]),
        )
        for i in range(4)
    ]


def blackpanther_decisions(BlackPantherBot, games, players, views, free_counts) -> list[int]:
    """Their ``next_action`` on our states. ``games``: a GameState of numpy arrays with a
    leading batch axis; ``views`` [N, 9, 21]; ``players``, ``free_counts`` [N]."""
    import numpy as np

    bot = BlackPantherBot(env=None)
    actions = []
    for n in range(len(players)):
        p = int(players[n])
        pos, energy, step = games.pos[n], games.energy[n], int(games.step[n])
        state = views[n].reshape(-1).tolist()
        state += [int(pos[p, 0]), int(pos[p, 1]), int(energy[p]), int(free_counts[n]), 100 - step]
        for q in range(4):
            if q != p:
                state += [int(pos[q, 0]), int(pos[q, 1])]
        actions.append(int(bot.next_action(np.asarray(state))))
    return actions


def deepmind_decisions(Miner, games, players) -> list[int]:
    """Their C++ ``get_best_move`` on our states (no planned rests pending), built as the
    wrapper builds it: the initial map at construction with ``T = 100 - steps played``, then
    one ``update`` with the current players and golds (which decrements ``T``)."""
    import numpy as np

    actions = []
    ns = types.SimpleNamespace
    for n in range(len(players)):
        initial, cell = games.initial[n], games.cell[n]
        ys, xs = np.nonzero(initial > 0)
        golds0 = [ns(posx=int(x), posy=int(y), amount=50) for y, x in zip(ys, xs, strict=True)]
        ys, xs = np.nonzero(initial <= 0)
        obstacles = [
            ns(posx=int(x), posy=int(y), type=-int(initial[y, x]))
            for y, x in zip(ys, xs, strict=True)
        ]
        info = ns(
            width=21, height=9, steps=100 - int(games.step[n]), obstacles=obstacles, golds=golds0
        )
        miner = Miner(ns(playerId=1, posx=0, posy=0, energy=50, gameinfo=info))
        ys, xs = np.nonzero(cell > 0)
        golds = [
            ns(posx=int(x), posy=int(y), amount=int(cell[y, x]))
            for y, x in zip(ys, xs, strict=True)
        ]
        game_n = ns(
            pos=games.pos[n], score=games.score[n], energy=games.energy[n], status=games.status[n]
        )
        miner.update(ns(players=_players(game_n), golds=golds))
        actions.append(int(miner.get_best_move(int(players[n]))))
        miner.exit_game()
    return actions
