"""Online MAFIS throughput: env steps/s and updates/s of the compiled online loop.

The default case is MaMuJoCo Ant 2x4 with the paper's settings (20 envs, N = 20 Langevin
samples, K = 25 steps, 5 env steps per update, batch 1000 expert + 1000 replay transitions),
beside the authors' critic update alone (``AUTHORS_CRITIC_UPDATE_MS``, measured on an H100:
their loop does at most 1 / 0.1057 = 9.46 updates/s, Python env steps not counted). The same command times the update alone (the offline chunk, batch 1000
expert transitions), the baseline that the env steps and the replay half add to, and the two
other parts of an online update apart: ``env_only`` (the env steps under random actions) and,
for continuous tasks, ``behaviour_only`` (the behaviour policy's SGLD for every env).
``--variant`` overrides the sampler with a named variant of ``experiments.bench_update``.

Throughput does not depend on what the demonstrations contain, so without a shipped
``<task>.h5`` it uses uniformly random demonstrations of the same shapes. The env is
``envs.make(task, **preset.env_options)``; its physics profile is recorded in the JSON.

Both programs (the online chunk and the offline chunk) are compiled ahead of time in
threads at once (XLA compiles outside the GIL), then the update alone and the online loop
are timed in that order; the JSON is rewritten after each phase (its ``status`` says how far
it got), so a run stopped by a time limit still keeps what it measured.

    python -m experiments.bench_online --updates 50 --repeats 3      # GPU, the paper's Ant
    python -m experiments.bench_online --task mpe/simple_spread --profile quick --updates 20
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp

from mafis_jax.presets import DATA_DIR, task_name
from mafis_jax.results import write_results

REPO = Path(__file__).resolve().parents[1]

AUTHORS_CRITIC_UPDATE_MS = 105.7  # LAMDA-RL/MAFIS critic update (train_MAFIS) on an H100


@dataclass(frozen=True, kw_only=True)
class BenchArgs:
    """Time the compiled online loop (and the update alone) of one task."""

    task: str = "mamujoco/ant_2x4"
    """Env id (its preset gives the algorithm and online settings)."""
    profile: Literal["quick", "paper"] = "paper"
    """The preset's paper hyper-parameters, or its smaller CPU ones."""
    num_envs: int | None = None
    """Override the preset's online environments per seed (the paper: 20 for MaMuJoCo)."""
    seeds: int = 1
    """Seeds vmapped together (throughput is reported per seed and for all)."""
    updates: int = 200
    """Updates per timed chunk."""
    repeats: int = 3
    """Timed chunks (median reported) after the compiling one."""
    demo_episodes: int = 2
    """Random demonstration episodes when the task has no shipped data."""
    variant: str | None = None
    """Override the preset's sampler with a named variant of ``experiments.bench_update``
    (implementation, precision, Pallas tiling; e.g. xla_bf16out, pallas_steps_b128_w8_s3_k64_n128_c64)."""
    buffer_capacity: int | None = None
    """Override the preset's replay capacity (to check that a write costs O(rows), not O(capacity))."""
    out: Path | None = None
    """Results JSON (default: experiments/results/bench_online_<task>_<platform>.json)."""
    protocol: Literal["mafisjax", "authors"] = "mafisjax"
    """The loop to time: ours, or the authors' (``mafis_jax.config.protocol_configs``; continuous:
    250 updates per 50 vectorised steps of 20 envs, so ``--updates`` must be a multiple of 250)."""
    warmup_transitions: int = 2000
    """The authors' protocol: random transitions before the first update (theirs: 1e5; it runs
    once, inside the untimed warm-up call)."""
    authors: Path | None = None
    """A copy of LAMDA-RL/MAFIS (git-ignored): also time their loop at the same ratio, per
    vectorised step 5 x (their ``train_MAFIS`` + ``soft_update`` on B + B rows) + their
    behaviour sampler for every env + ``num_envs`` MuJoCo C steps of the task (continuous only)."""
    authors_repeats: int = 10
    """Timed calls of each part of the authors' loop (median reported)."""


def _demos(env, args: BenchArgs):
    from mafis_jax.data import load_demonstrations
    from mafis_jax.data.synthetic import random_demonstrations

    shipped = DATA_DIR / f"{task_name(env.id)}.h5"
    if shipped.is_file():
        return load_demonstrations(shipped, env), str(shipped)
    return random_demonstrations(env, jax.random.key(0), args.demo_episodes), f"random x {args.demo_episodes}"


def _physics(env) -> dict | None:
    """The MJX solver settings the env runs with (MaMuJoCo), for the record."""
    model = getattr(env, "mj_model", None)
    if model is None:
        return None
    import mujoco

    opt = model.opt
    return {"integrator": mujoco.mjtIntegrator(opt.integrator).name, "timestep": float(opt.timestep),
            "iterations": int(opt.iterations), "ls_iterations": int(opt.ls_iterations),
            "substeps_per_env_step": int(getattr(env, "num_substeps", getattr(env.spec, "frame_skip", 0)))}


def _resolved(cfg) -> list[str]:
    """What "auto" becomes on this backend: [implementation, precision]."""
    from mafis_jax.fused_langevin import resolve_implementation, resolve_precision

    return [resolve_implementation(cfg.sgld.implementation), resolve_precision(cfg.sgld.precision)]


def _compile(fn, *example):
    """Ahead-of-time compile ``fn`` for ``example``: (compiled, seconds)."""
    t0 = time.perf_counter()
    compiled = fn.lower(*example).compile()
    return compiled, time.perf_counter() - t0


def _time(compiled, state, keys, data, n, repeats):
    """One warm-up call, then ``repeats`` timed calls: (warm-up s, median s, all s, state)."""
    t0 = time.perf_counter()
    state, m = compiled(state, keys, jnp.asarray(0, jnp.int32), data)
    jax.block_until_ready(m)
    warmup_s = time.perf_counter() - t0
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        state, m = compiled(state, keys, jnp.asarray((r + 1) * n, jnp.int32), data)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    return warmup_s, statistics.median(times), times, state


def _env_only(env, num_envs: int, steps: int):
    """``run(state, key) -> (state, total reward)``: ``steps`` vmapped steps of ``num_envs``
    envs under uniformly random actions (auto-reset), the env's share of the online loop."""

    def body(state, key):
        keys = jax.random.split(key, num_envs)
        state, ts = jax.vmap(env.step)(keys, state, jax.vmap(env.sample_actions)(keys))
        return state, ts.reward.sum()

    def run(state, key):
        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, rewards.sum()

    return run


def _behaviour_only(explore, num_envs: int, steps: int):
    """``run(learner, key, obs [B, n, o], global_state [B, s]) -> actions``: the behaviour
    policy (SGLD from the current soft-Q) of ``num_envs`` envs, ``steps`` times in a row."""
    act = jax.vmap(explore, in_axes=(None, 0, None, 0, 0, None, None))

    def run(learner, key, obs, global_state):
        def body(total, k):
            _, a = act(learner, jax.random.split(k, num_envs), None, obs, global_state, None, jnp.bool_(False))
            return total + a.sum(), None

        return jax.lax.scan(body, jnp.float32(0), jax.random.split(key, steps))[0]

    return run


def _time_plain(compiled, args, repeats):
    """One warm-up call, then ``repeats`` timed calls of ``compiled(*args)``: (median s, all s)."""
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


class _Box:
    """The one attribute the authors' constructors read from a gym Box: ``shape``."""

    def __init__(self, shape):
        self.shape = tuple(shape)


_Box.__name__ = "Box"


def _authors_loop(args: BenchArgs, env, env_options: dict, spec, cfg, online) -> dict:
    """The authors' continuous loop at the ratio of ``online``, timed part by part (their
    runner, ``off_policy_base_runner.py`` 162-214 at 8dcb069): per vectorised step one
    behaviour action for every env (``get_actions``: N chains of their ``langevin_mcmc_s_a``
    weighted by k(s), the highest-Q sample), ``num_envs`` env steps, and updates/step x
    (``train_MAFIS`` on B expert + B replay rows, then ``soft_update``). The env steps are
    MuJoCo C ``mj_step`` calls of the task's model (their gym envs step the same C physics,
    in subprocesses); random inputs of the task's shapes."""
    import os

    os.environ.setdefault("TORCHDYNAMO_DISABLE", "1")  # eager: their @torch.compile needs a toolchain
    import mujoco
    import numpy as np
    import torch

    root = Path(args.authors).resolve()
    sys.path.insert(0, str(root / "mafis_cont"))
    from mafis.algorithms.critics.soft_twin_continuous_q_critic import (
        SoftTwinContinuousQCritic,
        langevin_mcmc_s_a,
    )

    dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    n, B, s, E = spec.num_agents, cfg.batch_size, cfg.sgld, online.num_envs
    a_cfg = {"sample_num": s.num_samples, "critic_lr": cfg.lr, "gamma": cfg.gamma, "polyak": cfg.target_tau,
             "use_proper_time_limits": True, "batch_size": B, "noise": s.sigma, "langevin_steps": s.num_steps,
             "alpha": cfg.alpha, "langevin_step_size": s.eps, "hidden_sizes": list(cfg.network.critic_hidden),
             "activation_func": "relu"}
    critic = SoftTwinContinuousQCritic(a_cfg, _Box((spec.state_size,)), _Box((spec.obs_size,)),
                                       [_Box((spec.act_dim,))] * n, n, "EP", device=dev)
    rng = np.random.default_rng(0)
    f = lambda *shape: rng.standard_normal(shape).astype(np.float32)
    R = 2 * B
    obs, nobs, share, nshare = f(n, R, spec.obs_size), f(n, R, spec.obs_size), f(R, spec.state_size), f(R, spec.state_size)
    act = rng.uniform(-1, 1, (n, R, spec.act_dim)).astype(np.float32)
    zeros, valid, gamma = np.zeros((R, 1), np.float32), np.ones((n, R, 1), np.float32), np.full((R, 1), 0.99, np.float32)

    def update():
        critic.turn_on_grad()
        critic.train_MAFIS(obs, share, act, zeros, valid, zeros, nobs, nshare, gamma)
        critic.turn_off_grad()
        critic.soft_update()
        sync()

    eobs = torch.from_numpy(f(n, E, 1, spec.obs_size)).to(dev)
    eshare = torch.from_numpy(f(n, E, 1, spec.state_size)).to(dev)

    def behaviour():  # get_actions (runner 473-517) on this device
        N = s.num_samples
        critic.turn_on_grad()
        rep, rep_s = torch.repeat_interleave(eobs, N, dim=2), torch.repeat_interleave(eshare, N, dim=2)
        w = critic.mixer(rep_s).sigmoid().squeeze(-1).transpose(1, 0).detach()
        a0 = (2 * torch.rand(n, E, N, spec.act_dim) - 1).to(dev)
        a = langevin_mcmc_s_a(critic.critic, rep, a0, num_iterations=s.num_steps, noise_scale=s.sigma, alpha=cfg.alpha,
                              epsilon=s.eps, grad_clip=10, delta_clip=0.5, margin_clip=1.0, sampler_stepsize_init=1,
                              sampler_stepsize_final=1e-5, weight=w)
        q = critic.critic(rep, a)
        idx = q.max(2)[1].unsqueeze(-1).expand(-1, -1, -1, spec.act_dim)
        out = torch.gather(a, 2, idx).cpu().squeeze(2)
        critic.turn_off_grad()
        return out

    from envs import make

    model = make(env.id, **{**env_options, "profile": "reference"}).mj_model  # Gymnasium's solver settings
    datas = [mujoco.MjData(model) for _ in range(E)]
    substeps = int(getattr(env, "num_substeps", 0) or getattr(getattr(env, "spec", None), "frame_skip", 1) or 1)

    def env_steps():
        for d in datas:
            d.ctrl[:] = rng.uniform(-1, 1, model.nu)
            for _ in range(substeps):
                mujoco.mj_step(model, d)

    def med(fn):
        fn()
        ts = []
        for _ in range(args.authors_repeats):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        return 1000 * statistics.median(ts)

    t_up, t_act, t_env = med(update), med(behaviour), med(env_steps)
    per_step_updates = online.updates_per_iteration / online.env_steps_per_update
    step = per_step_updates * t_up + t_act + t_env
    return {
        "torch": torch.__version__, "device": str(dev),
        "commit": (root / "COMMIT").read_text().strip() if (root / "COMMIT").is_file() else None,
        "update_ms": round(t_up, 3), "behaviour_ms_all_envs": round(t_act, 3),
        "env_step_ms_all_envs": round(t_env, 3), "mujoco_substeps": substeps,
        "updates_per_vectorised_step": per_step_updates,
        "ms_per_vectorised_env_step": round(step, 3),
        "ms_per_update": round(step / per_step_updates, 3),
        "what": "their loop at this ratio: updates/step x (train_MAFIS + soft_update) + get_actions for every env "
                "+ num_envs MuJoCo C env steps (sequential here; their runner steps envs in subprocesses)",
    }


def _write(out: Path, result: dict) -> None:
    write_results(out, result)


def main(argv: list[str] | None = None) -> int:
    import dataclasses

    import tyro

    from envs import make
    from mafis_jax.algos.mafis import make_explore_step, make_mafis
    from mafis_jax.config import RunConfig
    from mafis_jax.presets import load_preset
    from mafis_jax.train import make_train_chunk, online_program, seed_keys, split_root
    from mafis_jax.types import EnvSpec

    args = tyro.cli(BenchArgs, args=argv, prog="python -m experiments.bench_online")
    preset = load_preset(args.task)
    cfg, _ = preset.profile(args.profile)
    if args.variant:
        from experiments.bench_update import variant_config

        try:
            over = variant_config(args.variant)
        except ValueError as err:
            raise SystemExit(f"bench_online: --variant: {err}") from None
        cfg = dataclasses.replace(cfg, sgld=dataclasses.replace(cfg.sgld, **over))
    over = {k: v for k, v in (("num_envs", args.num_envs), ("buffer_capacity", args.buffer_capacity)) if v}
    online = dataclasses.replace(preset.online, **over)
    env = make(args.task, **preset.env_options)
    spec = EnvSpec.from_env(env)
    if args.protocol != "mafisjax":
        from mafis_jax.config import protocol_configs

        cfg, online = protocol_configs(cfg, online, args.protocol, discrete=spec.is_discrete,
                                       episode_length=env.episode_length, online_mode=True,
                                       warmup_transitions=args.warmup_transitions,
                                       authors_epoch=preset.authors_epoch)
        online = dataclasses.replace(online, **over)
    if args.updates % online.updates_per_iteration:
        raise ValueError(f"--updates ({args.updates}) must be a multiple of the loop's updates per iteration "
                         f"({online.updates_per_iteration})")
    algo = make_mafis(cfg, spec)
    demos, data_note = _demos(env, args)
    data = jax.device_put(demos)
    keys = jax.vmap(split_root)(seed_keys(RunConfig(num_seeds=args.seeds)))
    program = online_program(algo, make_explore_step(cfg, spec), env, online)
    state = jax.jit(jax.vmap(program.init, in_axes=(0, None)))(keys.init, data)
    learner = jax.jit(jax.vmap(algo.init, in_axes=(0, None)))(keys.init, data)
    vm = lambda chunk: jax.jit(jax.vmap(chunk, in_axes=(0, 0, None, None)), donate_argnums=(0,))
    n = args.updates
    start = jnp.asarray(0, jnp.int32)

    dev = jax.devices()[0]
    out = args.out or REPO / "experiments" / "results" / (
        f"bench_online_{task_name(args.task)}_{dev.platform}.json")
    result = {
        "task": args.task,
        "profile": args.profile,
        "env_options": dict(preset.env_options),
        "env_profile": getattr(env, "profile", None),
        "env_physics": _physics(env),
        "online": online.to_dict(),
        "batch": {"expert": cfg.batch_size, "replay": cfg.batch_size},
        "sgld": {"num_samples": cfg.sgld.num_samples, "num_steps": cfg.sgld.num_steps,
                 "implementation": cfg.sgld.implementation, "precision": cfg.sgld.precision,
                 "resolved": _resolved(cfg), "variant": args.variant,
                 "pallas": {k: getattr(cfg.sgld, k) for k in ("pallas_block_rows", "pallas_num_warps", "pallas_num_stages",
                                                            "pallas_block_k", "pallas_block_cols", "pallas_chunk")}},
        "critic_hidden": list(cfg.network.critic_hidden),
        "mixer_hidden": list(cfg.network.mixer_hidden),
        "seeds": args.seeds,
        "updates_per_chunk": n,
        "repeats": args.repeats,
        "data": data_note,
        "authors_critic_update_ms": AUTHORS_CRITIC_UPDATE_MS,
        "status": "compiling",
    }
    _write(out, result)
    t0 = time.perf_counter()
    # the two parts of an online update besides the gradient step, timed apart (seed 0)
    env_steps = n * online.env_steps_per_update // online.updates_per_iteration  # vectorised steps per chunk
    # jitted: run eagerly, MJX's reset dispatches op by op (the suspected cause of a GPU run that
    # stalled here, before any compile finished)
    env_state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(1), online.num_envs))[0]
    learner0 = jax.tree.map(lambda x: x[0], learner)
    obs0, gs0 = data.obs[0, : online.num_envs], data.global_state[0, : online.num_envs]
    explore = make_explore_step(cfg, spec)
    with ThreadPoolExecutor(4) as pool:  # all compiles at once: XLA releases the GIL
        on_job = pool.submit(_compile, vm(program.make_chunk(n)), state, keys.train, start, data)
        off_job = pool.submit(_compile, vm(make_train_chunk(algo, n)), learner, keys.train, start, data)
        env_job = pool.submit(_compile, jax.jit(_env_only(env, online.num_envs, env_steps)),
                              env_state, jax.random.key(2))
        # continuous tasks only: a discrete behaviour step also needs GRU carries and masks
        act_job = None if spec.is_discrete else pool.submit(
            _compile, jax.jit(_behaviour_only(explore, online.num_envs, env_steps)),
            learner0, jax.random.key(3), obs0, gs0)
        (on_fn, on_compile), (off_fn, off_compile) = on_job.result(), off_job.result()
        env_fn, env_compile = env_job.result()
        act_fn, act_compile = act_job.result() if act_job else (None, 0.0)
    result["compile_s"] = {"online": round(on_compile, 1), "update_only": round(off_compile, 1),
                           "env_only": round(env_compile, 1), "behaviour_only": round(act_compile, 1),
                           "all_wall": round(time.perf_counter() - t0, 1),
                           "note": "the four programs compiled concurrently in four threads"}
    result["status"] = "compiled"
    _write(out, result)

    off_warm, off_s, off_times, _ = _time(off_fn, learner, keys.train, data, n, args.repeats)
    result["update_only"] = {
        "warmup_call_s": round(off_warm, 3), "chunk_s_median": round(off_s, 4),
        "chunk_s": [round(t, 4) for t in off_times],
        "updates_per_second_per_seed": round(n / off_s, 2), "ms_per_update": round(1000 * off_s / n, 3),
        "what": "the offline chunk: B expert transitions per update, SGLD, the gradient step (the baseline)",
    }
    result["status"] = "update_only timed"
    _write(out, result)

    for name, fn, fn_args, what in (
        ("env_only", env_fn, (env_state, jax.random.key(2)),
         f"{online.env_steps_per_update} vmapped steps of {online.num_envs} envs per update, random actions"),
        ("behaviour_only", act_fn, (learner0, jax.random.key(3), obs0, gs0),
         f"{online.env_steps_per_update} behaviour-policy calls (SGLD from the soft-Q) of {online.num_envs} "
         "envs per update, one seed"),
    ):
        if fn is None:
            continue
        part_s, part_times = _time_plain(fn, fn_args, args.repeats)
        result[name] = {"chunk_s_median": round(part_s, 4), "chunk_s": [round(t, 4) for t in part_times],
                        "ms_per_update": round(1000 * part_s / n, 3), "what": what}
    result["status"] = "parts timed"
    _write(out, result)

    on_warm, on_s, on_times, state = _time(on_fn, state, keys.train, data, n, args.repeats)
    ups = n / on_s
    ms = 1000 * on_s / n
    result["online_loop"] = {
        "warmup_call_s": round(on_warm, 3), "chunk_s_median": round(on_s, 4),
        "chunk_s": [round(t, 4) for t in on_times],
        "updates_per_second_per_seed": round(ups, 2),
        "env_steps_per_second_per_seed": round(ups * online.transitions_per_update, 1),
        "env_steps_per_second_all_seeds": round(ups * online.transitions_per_update * args.seeds, 1),
        "ms_per_update": round(ms, 3),
        "vectorised_env_steps_per_chunk": env_steps,
        "ms_per_vectorised_env_step": round(1000 * on_s / env_steps, 3),
        "ms_per_transition": round(1000 * on_s / (env_steps * online.num_envs), 4),
        "buffer_rows_after": int(jax.device_get(state.buffer.count)[0]),
        "what": "per update: 5 steps of every env (SGLD behaviour policy, buffer writes), then B expert + "
        "B replay transitions, SGLD, the gradient step",
    }
    result["online_over_update_only"] = round(ms / (1000 * off_s / n), 2)
    result["protocol"] = args.protocol
    if args.authors is not None and not spec.is_discrete:
        result["status"] = "timing the authors' loop"
        _write(out, result)
        result["authors_loop"] = _authors_loop(args, env, dict(preset.env_options), spec, cfg, online)
        ours_step = result["online_loop"]["ms_per_vectorised_env_step"]
        theirs_step = result["authors_loop"]["ms_per_vectorised_env_step"]
        result["authors_loop"]["ours_over_theirs_per_vectorised_step"] = round(ours_step / theirs_step, 4)
        result["speedup_vs_authors_loop"] = round(theirs_step / ours_step, 2)
        result["target_speedup"] = 10.0
        result["target_met"] = bool(theirs_step / ours_step >= 10.0)
        result["note"] = (
            "speedup = the authors' loop per vectorised env step (their updates at the same ratio, their "
            "behaviour sampler for every env, MuJoCo C env steps), timed in this command, over ours")
    else:
        result["speedup_vs_authors_update_only"] = round(AUTHORS_CRITIC_UPDATE_MS / ms, 2)
        result["note"] = (
            f"speedup = a recorded time of the authors' critic update ({AUTHORS_CRITIC_UPDATE_MS} ms on an H100, "
            "no env steps) over our whole online update (env steps, buffer writes, expert+replay batch, SGLD, the "
            "gradient step): a lower bound on the speedup over their loop, which also steps Python envs between "
            "updates; pass --authors to time their loop in the same command")
    result["status"] = "done"
    _write(out, result)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
