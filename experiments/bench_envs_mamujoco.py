"""MaMuJoCo on MJX: throughput (both profiles, beside brax's MJX envs) and fidelity.

    python -m experiments.bench_envs_mamujoco --out experiments/results/bench_envs_mamujoco_gpu.json
    python -m experiments.bench_envs_mamujoco --mode fidelity --out experiments/results/bench_envs_mamujoco_fidelity.json

Throughput (``--mode throughput``). For each task, profile and batch size B, one jitted call
runs a ``lax.scan`` of ``steps`` vmapped ``env.step`` calls over B envs with uniformly random
actions drawn inside the scan (no auto-reset: every env steps its physics on every step,
terminated or not, which is what the time measures), carrying a reward sum so nothing is
dead code. brax's MJX envs (``brax.envs.get_environment(name, backend="mjx")``, raw
``env.step``, no wrappers) run the same way in the same process as the speed anchor. All
programs are lowered first (most wanted first: fast profile and brax at 8192 envs, then the
other sizes, the reference profile last) and compiled concurrently in threads (XLA compiles
release the GIL); each is timed as soon as it is compiled: ``warmup`` untimed calls (>= 2:
the first call after a compile can be several times slower), then the median of ``repeats``
calls. env-steps/s = B * steps / seconds. Each row also records the fraction of envs whose
final qpos is finite: a diverged (NaN) physics state can make MJX's solver exit early and
look fast. ``--wall-budget-s`` bounds the whole run: what is not timed by then is listed under
``not_finished``, failures under ``failed``, and the JSON is written after every program.

Fidelity (``--mode fidelity``; CPU is enough). For each task, two fixed policies (an open-loop
sine gait and a fixed random linear policy ``tanh(W s)`` on the global state), 20 episodes
each from the reference's reset states (seeds 0..19, copied with ``reset_to``): the mean
return of our env (``--fidelity-profiles``) against ``gymnasium_robotics.mamujoco_v1``
(MuJoCo C) playing the same policy. Also records the CPU compile time of one jitted step.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import json
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import tyro

import envs
from mafis_jax.results import provenance, write_results

TASKS = ("mamujoco/ant_2x4", "mamujoco/halfcheetah_2x3", "mamujoco/walker2d_2x3")
BRAX_NAMES = {
    "mamujoco/ant_2x4": "ant",
    "mamujoco/halfcheetah_2x3": "halfcheetah",
    "mamujoco/walker2d_2x3": "walker2d",
}
REFERENCE_NAMES = {
    "mamujoco/ant_2x4": ("Ant", "2x4"),
    "mamujoco/halfcheetah_2x3": ("HalfCheetah", "2x3"),
    "mamujoco/walker2d_2x3": ("Walker2d", "2x3"),
}


@dataclasses.dataclass(frozen=True, kw_only=True)
class MamujocoBenchConfig:
    """MaMuJoCo throughput (GPU) and fidelity (CPU) measurements."""

    mode: str = "throughput"
    """"throughput", "fidelity" or "both"."""
    tasks: tuple[str, ...] | None = None
    """env ids (default: the three paper tasks)."""
    batch_sizes: tuple[int, ...] | None = None
    """numbers of parallel envs (default 1024 8192 16384)."""
    profiles: tuple[str, ...] = ("fast", "reference")
    """solver profiles to time."""
    steps: int = 20
    """env steps per timed call, fast profile and brax."""
    reference_steps: int = 4
    """env steps per timed call, reference profile (slow: RK4, 100 solver iterations)."""
    reference_batch_sizes: tuple[int, ...] | None = None
    """batch sizes for the reference profile (default: batch_sizes)."""
    brax_batch_sizes: tuple[int, ...] | None = None
    """batch sizes for brax (default: batch_sizes)."""
    repeats: int = 5
    """timed calls per measurement; the median is reported."""
    warmup: int = 2
    """untimed calls before the timed ones (the first call after compile can be slow)."""
    wall_budget_s: float | None = None
    """stop waiting for compiles after this many seconds from the start of the throughput
    run; programs not yet timed are listed under ``not_finished`` (the JSON is written)."""
    baselines: tuple[str, ...] = ("brax",)
    """speed anchors to time, where importable."""
    variants: tuple[str, ...] = ()
    """other fast-profile settings to time beside it (names in ``VARIANTS``)."""
    variant_tasks: tuple[str, ...] = ("mamujoco/ant_2x4",)
    variant_batch_sizes: tuple[int, ...] = (8192,)
    compile_threads: int = 12
    """programs compiled concurrently."""
    fidelity_episodes: int = 20
    fidelity_profiles: tuple[str, ...] = ("fast",)
    """profiles to play against MuJoCo C: fast, reference or variant_<name> (``VARIANTS``)."""
    fidelity_json: str | None = None
    """embed an earlier fidelity result (e.g. measured on CPU) into this JSON."""
    out: str | None = None
    """write the results JSON here."""


# ---------------------------------------------------------------------------- throughput


# Alternatives to a task's fast profile (fields of SolverProfile replaced), timed as
# ``ours_variant_<name>`` to choose between settings in the same command.
VARIANTS = {
    # the first fast Ant profile: RK4 at the XML's timestep, 1 solver iteration
    "rk4_1iter": dict(integrator="rk4", substeps_per_frame=1, iterations=1),
    # Euler at the XML's timestep with the fast profile's iterations
    "euler_full_step": dict(integrator="euler", substeps_per_frame=1),
    # the fast profile with the solver loop at a fixed trip count (same physics)
    "fixed_iterations": dict(fixed_iterations=True),
    # both: half the substeps and no solver-loop read-backs
    "fixed_iterations_full_step": dict(fixed_iterations=True, integrator="euler", substeps_per_frame=1),
    # every loop of a step traced in line (same physics as fixed_iterations)
    "unrolled": dict(unroll="step"),
    # the same at the XML's timestep: half the copies, so half the compile time
    "unrolled_full_step": dict(unroll="step", integrator="euler", substeps_per_frame=1),
    # the solver's loops traced in line, the substeps a loop: one substep's copies to compile
    "unrolled_solver": dict(unroll="solver"),
    "unrolled_solver_full_step": dict(unroll="solver", integrator="euler", substeps_per_frame=1),
}


def _variant_fields(name: str) -> dict:
    """The SolverProfile fields that variant ``name`` replaces; an unknown name is an error."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; expected one of {sorted(VARIANTS)}")
    return VARIANTS[name]


# One env and one jitted step / reset per (task, profile), shared by every batch size: the
# per-env step is traced once (jit caches its jaxpr) and only batched again per program, so
# lowering the same task at another batch size skips MJX's Python tracing.
@functools.cache
def _ours_env(task: str, profile: str):
    if profile.startswith("variant_"):
        cls = type(envs.make(task))
        prof = dataclasses.replace(cls.spec.fast_profile, **_variant_fields(profile[len("variant_") :]))
        spec = dataclasses.replace(cls.spec, fast_profile=prof)
        env = type(cls.__name__ + "Variant", (cls,), {"spec": spec})(profile="fast")
    else:
        env = envs.make(task, profile=profile)
    return env, jax.jit(env.step), jax.jit(env.reset), jax.jit(env.sample_actions)


@functools.cache
def _brax_env(task: str):
    from brax import envs as brax_envs

    env = brax_envs.get_environment(BRAX_NAMES[task], backend="mjx")
    return env, jax.jit(env.step), jax.jit(env.reset)


def _ours_program(task: str, profile: str, batch: int, steps: int):
    env, step, reset, sample = _ours_env(task, profile)

    def body(carry, key):
        state, total = carry
        keys = jax.random.split(key, batch)
        actions = jax.vmap(sample)(keys)
        state, ts = jax.vmap(step)(keys, state, actions)
        return (state, total + ts.reward[:, 0]), None

    def run(carry, key):
        return jax.lax.scan(body, carry, jax.random.split(key, steps))[0]

    def init(key):
        state, _ = jax.vmap(reset)(jax.random.split(key, batch))
        return state, jnp.zeros((batch,), jnp.float32)

    return init, run, lambda carry: carry[0].data.qpos


def _brax_program(task: str, batch: int, steps: int):
    env, step, reset = _brax_env(task)

    def body(carry, key):
        state, total = carry
        actions = jax.random.uniform(key, (batch, env.action_size), minval=-1.0, maxval=1.0)
        state = jax.vmap(step)(state, actions)
        return (state, total + state.reward), None

    def run(carry, key):
        return jax.lax.scan(body, carry, jax.random.split(key, steps))[0]

    def init(key):
        return jax.vmap(reset)(jax.random.split(key, batch)), jnp.zeros((batch,), jnp.float32)

    return init, run, lambda carry: carry[0].pipeline_state.qpos


def _hlo_counts(exe) -> dict:
    """Instruction counts of a compiled program's optimised HLO (every computation, loop
    bodies once each): ``fusion`` and ``custom-call`` are kernel launches, ``while`` loops
    and ``conditional`` branches the control flow the runtime drives from the host."""
    try:
        text = exe.as_text()
    except Exception as e:  # some backends keep no text
        return {"unavailable": f"{type(e).__name__}: {e}"[:200]}
    return {op: text.count(f" {op}(") for op in ("fusion", "custom-call", "while", "conditional")}


def _time_program(exe, init_exe, qpos_of, key, warmup: int, repeats: int):
    """(seconds per timed call, finite-reward fraction, finite-qpos fraction) of one program."""
    carry = jax.block_until_ready(exe(init_exe(key), key))
    for i in range(warmup - 1):
        carry = jax.block_until_ready(exe(carry, jax.random.fold_in(key, 1000 + i)))
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        carry = jax.block_until_ready(exe(carry, jax.random.fold_in(key, i + 1)))
        times.append(time.perf_counter() - start)
    reward_ok = float(np.mean(np.isfinite(np.asarray(carry[1]))))
    qpos_ok = float(np.mean(np.all(np.isfinite(np.asarray(qpos_of(carry))), axis=-1)))
    return times, reward_ok, qpos_ok


def run_throughput(cfg, dump=lambda partial: None) -> dict:
    tasks = getattr(cfg, "tasks", None) or TASKS
    batches = getattr(cfg, "batch_sizes", None) or (1024, 8192, 16384)
    profiles = getattr(cfg, "profiles", ("fast", "reference"))
    baselines = getattr(cfg, "baselines", ("brax",))
    steps = getattr(cfg, "steps", 20)
    ref_steps = getattr(cfg, "reference_steps", 4)
    repeats = max(1, getattr(cfg, "repeats", 5))
    warmup = max(1, getattr(cfg, "warmup", 2))
    budget = getattr(cfg, "wall_budget_s", None)
    ref_batches = getattr(cfg, "reference_batch_sizes", None) or batches
    brax_batches = getattr(cfg, "brax_batch_sizes", None) or batches
    key = jax.random.key(0)
    t_start = time.perf_counter()

    def over_budget() -> bool:
        return budget is not None and time.perf_counter() - t_start > budget

    jobs, skipped, failed, not_finished = [], {}, {}, []
    rows: dict = {}
    timed: set = set()
    lock = threading.Lock()

    def locked_dump(partial: dict) -> None:
        with lock:
            dump(partial)

    def watchdog() -> None:
        # The main thread can be stuck in one long trace or compile past the budget: write
        # what is timed and leave (compiles in worker threads cannot be interrupted).
        with lock:
            left = [str(j[0]) for j in jobs if str(j[0]) not in timed | set(skipped) | set(failed)]
            dump(
                {
                    "throughput": rows,
                    "skipped": skipped,
                    "failed": failed,
                    "not_finished": left,
                    "partial": True,
                    "stopped_by_watchdog_at_s": time.perf_counter() - t_start,
                }
            )
            print(f"wall budget {budget} s exceeded: wrote partial results, exiting", flush=True)
            os._exit(0)

    dog = None
    if budget is not None:
        dog = threading.Timer(budget + 15.0, watchdog)
        dog.daemon = True
        dog.start()
    locked_dump({"throughput": rows, "partial": True, "started": True})
    for task in tasks:
        for batch in batches:
            for profile in profiles:
                n = steps if profile == "fast" else ref_steps
                if profile == "fast" or batch in ref_batches:
                    jobs.append(
                        (
                            (task, f"ours_{profile}", batch, n),
                            lambda t=task, p=profile, b=batch, n=n: _ours_program(t, p, b, n),
                        )
                    )
            if "brax" in baselines and batch in brax_batches:
                jobs.append(
                    (
                        (task, "brax_mjx", batch, steps),
                        lambda t=task, b=batch: _brax_program(t, b, steps),
                    )
                )
            for name in getattr(cfg, "variants", ()):
                _variant_fields(name)
                if task in getattr(cfg, "variant_tasks", ()) and batch in getattr(
                    cfg, "variant_batch_sizes", ()
                ):
                    jobs.append(
                        (
                            (task, f"ours_variant_{name}", batch, steps),
                            lambda t=task, v=name, b=batch: _ours_program(
                                t, f"variant_{v}", b, steps
                            ),
                        )
                    )

    # Most wanted first (lowered, compiled and timed first; a run cut short still has
    # them): fast and brax at 8192 envs, then the other sizes, the reference profile last.
    def rank(ident):
        task, impl, batch, _ = ident
        return (
            impl == "ours_reference",
            batch != 8192,
            impl.startswith("ours_variant"),
            tasks.index(task),
        )

    jobs.sort(key=lambda j: rank(j[0]))

    # Trace + lower sequentially (Python), compile concurrently (XLA releases the GIL).
    threads = getattr(cfg, "compile_threads", 12)
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=threads)

    def compile_one(ident, low_run, low_init):
        start = time.perf_counter()
        exe = low_run.compile()
        return ident, exe, low_init.compile(), time.perf_counter() - start, _hlo_counts(exe)

    futures, qpos_fns = {}, {}
    for ident, make in jobs:
        if over_budget():
            not_finished.append(str(ident))
            continue
        try:
            init, run, qpos_of = make()
            carry_shape = jax.eval_shape(init, key)
            low = jax.jit(run).lower(carry_shape, key), jax.jit(init).lower(key)
        except Exception as e:  # brax missing or broken on this JAX: record why
            skipped[str(ident)] = f"{type(e).__name__}: {e}"[:500]
            continue
        qpos_fns[ident] = qpos_of
        futures[pool.submit(compile_one, ident, *low)] = ident
    lower_s = time.perf_counter() - t_start

    exes: dict = {}

    def record(ident, times, reward_ok, qpos_ok, **extra):
        task, impl, batch, n = ident
        med = statistics.median(times)
        row = rows.setdefault(task, {}).setdefault(impl, {}).setdefault(str(batch), {})
        row.update(
            env_steps_per_s=batch * n / med,
            step_latency_ms=1000.0 * med / n,
            seconds_per_call_median=med,
            seconds_per_call=times,
            steps_per_call=n,
            warmup_calls=warmup,
            reward_sums_finite_fraction=reward_ok,
            qpos_finite_fraction=qpos_ok,
            finished_at_s=time.perf_counter() - t_start,
            **extra,
        )
        print(
            f"{task:28s} {impl:15s} B={batch:6d} {batch * n / med:12.0f} env-steps/s  "
            f"(median of {repeats}, finite qpos {qpos_ok:.3f}, "
            f"compiles running {extra.get('compiles_running_while_timed', 0)})",
            flush=True,
        )
        timed.add(str(ident))
        locked_dump({"throughput": rows, "skipped": skipped, "failed": failed, "partial": True})
        return row

    pending = set(futures)
    # time each program as soon as it is compiled (compiles use the CPU, timing the GPU)
    while pending and not over_budget():
        timeout = None if budget is None else max(0.0, budget - (time.perf_counter() - t_start))
        done, pending = concurrent.futures.wait(
            pending, timeout=timeout, return_when=concurrent.futures.FIRST_COMPLETED
        )
        if not done:  # out of budget: report the rest as unfinished
            break
        for future in done:
            ident = futures[future]
            if over_budget():
                not_finished.append(str(ident))
                continue
            try:
                _, exe, init_exe, compile_s, hlo = future.result()
                running = sum(not f.done() for f in pending)
                timing = _time_program(exe, init_exe, qpos_fns[ident], key, warmup, repeats)
            except Exception as e:  # a failed compile or run is recorded, the rest go on
                failed[str(ident)] = f"{type(e).__name__}: {e}"[:500]
                continue
            exes[ident] = exe, init_exe
            record(
                ident, *timing, compile_s_concurrent=compile_s, compiles_running_while_timed=running,
                compiled_hlo_counts=hlo,
            )

    # Programs timed while other compiles ran (host threads busy: MJX's solver loops sync
    # with the host) are timed again on a quiet host if the budget allows; the first
    # numbers stay in the row as *_while_compiling.
    if not pending:
        for ident in sorted(exes, key=rank):
            task, impl, batch, _ = ident
            row = rows[task][impl][str(batch)]
            if not row.get("compiles_running_while_timed"):
                continue
            estimate = 2.0 * row["seconds_per_call_median"] * (warmup + repeats) + 1.0
            if budget is not None and time.perf_counter() - t_start + estimate > budget:
                continue
            first = {
                "env_steps_per_s_while_compiling": row["env_steps_per_s"],
                "seconds_per_call_while_compiling": row["seconds_per_call"],
                "compiles_running_while_first_timed": row["compiles_running_while_timed"],
            }
            try:
                timing = _time_program(*exes[ident], qpos_fns[ident], key, warmup, repeats)
            except Exception as e:
                failed[str(ident) + " retime"] = f"{type(e).__name__}: {e}"[:500]
                continue
            record(ident, *timing, compiles_running_while_timed=0, **first)
    not_finished += [str(futures[f]) for f in pending]
    for f in pending:
        f.cancel()
    pool.shutdown(wait=False, cancel_futures=True)
    if dog is not None:
        dog.cancel()
    return {
        "throughput": rows,
        "skipped": skipped,
        "failed": failed,
        "not_finished": not_finished,
        "wall_budget_s": budget,
        "lower_s_total": lower_s,
        "wall_s_total": time.perf_counter() - t_start,
    }


# ---------------------------------------------------------------------------- fidelity


# Per task (gait, linear) amplitudes, chosen so that the reference's episodes are long and
# their returns have a small spread over seeds (measured on 10 C episodes): Ant 0.15 / 0.2
# (1000-step episodes), HalfCheetah 0.5 / 0.5, Walker2d 0.2 / 0.2 (open loop, the walker
# falls after ~50-70 steps; the return then measures the time to fall).
AMPLITUDES = {
    "mamujoco/ant_2x4": (0.15, 0.2),
    "mamujoco/halfcheetah_2x3": (0.5, 0.5),
    "mamujoco/walker2d_2x3": (0.2, 0.2),
}


def _gait(t: np.ndarray, nu: int, dt: float, amplitude: float) -> np.ndarray:
    """Open-loop sine gait f32[..., nu] in actuator order: A sin(2 pi 1.5 Hz t dt + j pi / 2)."""
    phase = np.pi * np.arange(nu) / 2.0
    return amplitude * np.sin(2 * np.pi * 1.5 * dt * np.asarray(t)[..., None] + phase)


def _linear_weights(nu: int, state_size: int, seed: int = 0) -> np.ndarray:
    """W of the fixed random linear policy ``A tanh(W s)`` on the global state ``s``."""
    return np.random.default_rng(seed).normal(0.0, 1.0 / np.sqrt(state_size), (nu, state_size))


def _reference_returns(
    task: str, policy: str, num_episodes: int
) -> tuple[list[float], list[int], list]:
    from gymnasium_robotics import mamujoco_v1

    ref = mamujoco_v1.parallel_env(*REFERENCE_NAMES[task])
    u = ref.single_agent_env.unwrapped
    nu = u.model.nu
    w = _linear_weights(nu, ref.state().shape[0])
    amp_gait, amp_linear = AMPLITUDES[task]
    returns, lengths, starts = [], [], []
    for ep in range(num_episodes):
        ref.reset(seed=ep)
        starts.append((u.data.qpos.copy(), u.data.qvel.copy()))
        total, t = 0.0, 0
        while True:
            ctrl = (
                _gait(t, nu, u.dt, amp_gait)
                if policy == "gait"
                else amp_linear * np.tanh(w @ ref.state())
            )
            acts = ref.map_global_action_to_local_actions(ctrl)
            _, rew, term, trunc, _ = ref.step(acts)
            total += rew["agent_0"]
            t += 1
            if term["agent_0"] or trunc["agent_0"]:
                break
        returns.append(total)
        lengths.append(t)
    return returns, lengths, starts


def _our_returns(env, policy: str, starts) -> tuple[np.ndarray, np.ndarray]:
    nu = env.mj_model.nu
    w = jnp.asarray(_linear_weights(nu, env.state_size), jnp.float32)
    order = jnp.asarray(env.partition.actuator_order)  # (agent, j) -> actuator
    amp_gait, amp_linear = AMPLITUDES[env.id]
    gait = jnp.asarray(_gait(np.arange(env.episode_length), nu, env.dt, amp_gait), jnp.float32)

    def to_agents(ctrl):
        return ctrl[order].reshape(env.num_agents, env.act_dim)

    def episode(qpos, qvel):
        state, ts = env.reset_to(qpos, qvel)

        def body(carry):
            t, state, ts, alive, total, length = carry
            ctrl = gait[t] if policy == "gait" else amp_linear * jnp.tanh(w @ ts.global_state)
            state, ts = env.step(jax.random.key(0), state, to_agents(ctrl))
            total = total + jnp.where(alive, ts.reward[0], 0.0)
            length = length + alive
            alive = alive & ~ts.done
            return t + 1, state, ts, alive, total, length

        # A while loop, not a scan: under vmap it stops when the last episode has ended
        # (the walker's open-loop episodes last ~50-70 of the 1000 steps).
        zero = jnp.zeros((), jnp.int32)
        init = (zero, state, ts, jnp.asarray(True), jnp.zeros((), jnp.float32), zero)
        *_, total, length = jax.lax.while_loop(lambda c: c[3], body, init)
        return total, length

    qpos = jnp.asarray(np.stack([s[0] for s in starts]), jnp.float32)
    qvel = jnp.asarray(np.stack([s[1] for s in starts]), jnp.float32)
    total, length = jax.jit(jax.vmap(episode))(qpos, qvel)
    return np.asarray(total), np.asarray(length)


def _compile_seconds(task: str, profile: str) -> dict:
    """Wall and process-CPU seconds of ``jax.jit(env.step).lower(...).compile()`` (trace,
    lower and compile; the CPU time does not grow with other processes' load, and on an idle
    machine the two agree)."""
    env = _ours_env(task, profile)[0]
    state, _ = jax.eval_shape(env.reset, jax.random.key(0))
    actions = jnp.zeros((env.num_agents, env.act_dim))
    wall, cpu = time.perf_counter(), time.process_time()
    jax.jit(env.step).lower(jax.random.key(0), state, actions).compile()
    return {
        "wall_s": time.perf_counter() - wall,
        "process_cpu_s": time.process_time() - cpu,
        "load_average_1min": os.getloadavg()[0],
    }


def run_fidelity(cfg) -> dict:
    tasks = getattr(cfg, "tasks", None) or TASKS
    num = getattr(cfg, "fidelity_episodes", 20)
    profiles = getattr(cfg, "fidelity_profiles", ("fast",))
    out: dict = {}
    for task in tasks:
        out[task] = {"compile_step_s": {}}
        for profile in profiles:
            out[task]["compile_step_s"][profile] = _compile_seconds(task, profile)
        for policy in ("gait", "linear"):
            ref_ret, ref_len, starts = _reference_returns(task, policy, num)
            row = {
                "reference_mujoco_c": {
                    "mean_return": float(np.mean(ref_ret)),
                    "std_return": float(np.std(ref_ret)),
                    "mean_length": float(np.mean(ref_len)),
                    "returns": [float(r) for r in ref_ret],
                }
            }
            for profile in profiles:
                env = _ours_env(task, profile)[0]
                start = time.perf_counter()
                ret, length = _our_returns(env, policy, starts)
                ref_mean = float(np.mean(ref_ret))
                rel = float((np.mean(ret) - ref_mean) / abs(ref_mean))
                row[f"ours_{profile}"] = {
                    "mean_return": float(np.mean(ret)),
                    "std_return": float(np.std(ret)),
                    "mean_length": float(np.mean(length)),
                    "relative_difference": rel,
                    "within_5_percent": abs(rel) <= 0.05,
                    "within_2_percent": abs(rel) <= 0.02,
                    "returns": [float(r) for r in ret],
                    "seconds_incl_compile": time.perf_counter() - start,
                }
                print(
                    f"{task:28s} {policy:6s} {profile:9s} ours {np.mean(ret):9.2f}  C {ref_mean:9.2f}  "
                    f"rel {rel:+.3f}",
                    flush=True,
                )
            out[task][policy] = row
    return {"fidelity": out}


def run(cfg, dump=lambda partial: None) -> dict:
    """Run the benchmark for ``cfg`` (any object with the fields of :class:`MamujocoBenchConfig`;
    missing ones take its defaults). ``dump`` receives partial results after each throughput
    measurement."""
    mode = getattr(cfg, "mode", "throughput")
    result: dict = {}
    if mode in ("throughput", "both"):
        result.update(run_throughput(cfg, dump))
    if mode in ("fidelity", "both"):
        result.update(run_fidelity(cfg))
    path = getattr(cfg, "fidelity_json", None)
    if path:
        result["fidelity_embedded_from"] = {"path": path, **json.loads(Path(path).read_text())}
    return result


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(MamujocoBenchConfig, args=argv, prog="python -m experiments.bench_envs_mamujoco")

    def write(result: dict) -> None:
        report = {
            "benchmark": "bench_envs_mamujoco",
            "mujoco_version": mujoco.__version__,
            "host_load_average_1_5_15min": os.getloadavg(),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "config": dataclasses.asdict(cfg),
            **result,
        }
        if cfg.out:
            write_results(cfg.out, report)
        else:
            print(json.dumps({"provenance": provenance(), **report}, indent=2))

    result = run(cfg, dump=write if cfg.out else lambda partial: None)
    write(result)
    if cfg.out:
        print(f"wrote {cfg.out}", flush=True)
    if result.get("not_finished"):
        # compiles still running in worker threads cannot be interrupted: leave now
        sys.stdout.flush()
        os._exit(0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
