"""Probe: does MIFQ's monotone mixer collapse onto its state bias? Diagnostics of a trained run.

MIFQ's offline loss is E_D[V_tot(s) - Q_tot(s, a)] + chi^2 term >= 0: V_i = logsumexp Q_i
is at least Q_i(a_i) and the mixer is monotone, so V_tot >= Q_tot at the same state. Its
zero is reached either by Q_i(tau_i, a_expert) dominating (imitation) or by the mixer's
slope dQ_tot/dQ_i going to 0 (Q_tot = V_tot = the hypernetwork bias, the agents' Q_i
untrained). This reads every seed of an ``experiments/table1.py --methods mifq`` run
(``runs/table1/<task>/mifq_offline``) and a fresh initialization, and records
``algo.diagnostics`` on all demonstration steps (mixer slope, greedy agreement with the
expert, the implicit reward's correlation with the env reward) in
``experiments/results/mifq_collapse_probe_<task>.json``.

    python experiments/mifq_collapse_probe.py --task mpe/simple_spread
    python experiments/mifq_collapse_probe.py --task mpe/simple_spread --run runs/online/mpe_simple_spread/mifq_online
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


@dataclass(frozen=True, kw_only=True)
class ProbeArgs:
    """MIFQ diagnostics of a trained offline run vs its initialization."""

    task: str = "mpe/simple_spread"
    """The MPE task whose table1.py MIFQ run is read."""
    runs_dir: Path = REPO / "runs" / "table1"
    """experiments/table1.py's runs directory."""
    run: Path | None = None
    """Read this MIFQ run directory instead (e.g. ``runs/online/<task>/mifq_online`` of
    ``experiments/online.py --method mifq``); the JSON name then ends in ``_<its name>``."""
    results_dir: Path = REPO / "experiments" / "results"
    """Where the JSON goes."""


def main(argv: list[str] | None = None) -> int:
    import jax
    import jax.numpy as jnp
    import tyro

    from envs import make
    from mafis_jax import checkpoint as ckpt
    from mafis_jax.algos.common import abstract_demos
    from mafis_jax.algos.mifq import make_mifq, mifq_config_from_dict
    from mafis_jax.data import load_demonstrations_with_meta
    from mafis_jax.hardware import device_name
    from mafis_jax.presets import DATA_DIR, task_name
    from mafis_jax.types import EnvSpec

    args = tyro.cli(ProbeArgs, args=argv, prog="experiments/mifq_collapse_probe.py")
    run = args.run or args.runs_dir / task_name(args.task) / "mifq_offline"
    config = ckpt.read_config(run)
    env = make(args.task)
    spec = EnvSpec.from_env(env)
    algo = make_mifq(mifq_config_from_dict(config["algo_config"]), spec)
    demos, _ = load_demonstrations_with_meta(DATA_DIR / f"{task_name(args.task)}.h5", env)
    demos = jax.tree.map(jnp.asarray, demos)
    target = jax.eval_shape(algo.init, jax.random.key(0), abstract_demos(spec))
    diag = jax.jit(algo.diagnostics)
    as_dict = lambda d: {k: float(v) for k, v in d.items()}
    trained = []
    for seed in range(config["run"]["num_seeds"]):
        state = ckpt.restore_params_for_policy(run, target, seed=seed, step=None)
        trained.append({"seed": seed, "step": int(state.step), **as_dict(diag(state, demos))})
    init = as_dict(diag(algo.init(jax.random.key(0), demos), demos))
    out = {"task": args.task, "run": str(run.relative_to(REPO) if run.is_relative_to(REPO) else run),
           "device": device_name(),
           "at_init": init, "trained": trained,
           "chance_agreement": 1.0 / spec.num_actions}
    suffix = "" if args.run is None else f"_{run.name}"
    path = args.results_dir / f"mifq_collapse_probe_{task_name(args.task)}{suffix}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"init: {init}\ntrained: {trained}\n-> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
